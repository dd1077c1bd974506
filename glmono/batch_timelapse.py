"""Time-lapse by lookup: one top-down render with a coordinate texture gives where each
ortho cell samples the photo (:class:`SamplingMap`); every frame is then a numpy gather
(see glmono.batch)."""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .progress import report

log = logging.getLogger("glmono")


# ---------------------------------------------------------------------- time-lapse lookup

@dataclass(frozen=True)
class SamplingMap:
    """Where each seen ortho cell samples the photo, from one top-down render.

    grid : the OutputGrid; cells : (n,) flat indices (row * width + col) of the seen
    cells; u, v : (n,) float32 photo positions the renderer samples (integers for nearest
    and for skyline cells; clamped to the frame like the texture is); resampling :
    nearest or bilinear.
    """

    grid: object
    cells: np.ndarray
    u: np.ndarray
    v: np.ndarray
    resampling: str
    image_size: tuple[int, int]

    @classmethod
    def render(cls, camera, scene, grid, resampling="nearest", max_distance=None,
               map_tile=None) -> SamplingMap:
        """Render the top-down pass once with a coordinate texture (see module doc);
        map_tile : the side (cells) of the windows rendered at once."""
        from .gl.topdown import DepthView, TopDownPass
        from .ortho import map_tile_for

        if resampling not in ("nearest", "bilinear"):
            raise InputError(f"time-lapse lookup supports nearest and bilinear resampling, "
                             f"not {resampling!r}")
        W, H = camera.image_size
        coords = np.empty((H, W, 2), np.float32)
        coords[..., 0] = np.arange(W, dtype=np.float32)[None]
        coords[..., 1] = np.arange(H, dtype=np.float32)[:, None]
        cells, us, vs = [], [], []
        with DepthView(scene, camera) as depth, \
                TopDownPass(scene, camera, depth, coords, resampling, max_distance) as td:
            for c0, r0, w, h in grid.tiles(map_tile or map_tile_for()):
                tile = td.render(grid, (c0, r0, w, h))
                rr, cc = np.nonzero(tile.seen)
                cells.append(((rr + r0) * grid.width + cc + c0).astype(np.int64))
                us.append(tile.bands[0][rr, cc])
                vs.append(tile.bands[1][rr, cc])
        return cls(grid, np.concatenate(cells), np.concatenate(us), np.concatenate(vs),
                   resampling, (W, H))

    @functools.cached_property
    def _nearest(self):
        W = self.image_size[0]
        return self.v.astype(np.intp) * W + self.u.astype(np.intp)

    @functools.cached_property
    def _bilinear(self):
        """Flat indices of the 4 neighbours and the weights (n, 1) along u and v."""
        W, H = self.image_size
        u0, v0 = np.floor(self.u), np.floor(self.v)
        i0, j0 = u0.astype(np.intp), v0.astype(np.intp)
        i1, j1 = np.minimum(i0 + 1, W - 1), np.minimum(j0 + 1, H - 1)
        keys = (j0 * W + i0, j0 * W + i1, j1 * W + i0, j1 * W + i1)
        return keys, (self.u - u0)[:, None], (self.v - v0)[:, None]

    @functools.cached_property
    def _weights8(self):
        _, a, b = self._bilinear
        return np.rint(a * 256).astype(np.int32), np.rint(b * 256).astype(np.int32)

    @property
    def nbytes(self) -> int:
        return self.cells.nbytes + self.u.nbytes + self.v.nbytes

    def sample(self, array: np.ndarray) -> np.ndarray:
        """(n, bands) photo samples in the photo's dtype (what the renderer returns,
        scaled back as glmono.ortho does)."""
        H, W = array.shape[:2]
        if (W, H) != tuple(self.image_size):
            raise InputError(f"the frame is {W}x{H} pixels but the time-lapse camera's "
                             f"image_size is {self.image_size[0]}x{self.image_size[1]}")
        flat = array.reshape(H * W, -1)
        if self.resampling == "nearest":
            return flat[self._nearest]
        (k00, k01, k10, k11), a, b = self._bilinear
        p00, p01, p10, p11 = flat[k00], flat[k01], flat[k10], flat[k11]
        if array.dtype == np.uint8:
            # the renderer's 8-bit filter (llvmpipe; GPUs alike): weights rounded to
            # 1/256, fixed-point lerps x0 + ((x1 - x0) w + 128) >> 8
            wa, wb = self._weights8

            def lerp(x0, x1, w):
                x0 = x0.astype(np.int16)
                return x0 + (((x1.astype(np.int16) - x0).astype(np.int32) * w + 128) >> 8)

            return lerp(lerp(p00, p01, wa), lerp(p10, p11, wa), wb).astype(np.uint8)
        top = p00 * (1 - a) + p01 * a
        bottom = p10 * (1 - a) + p11 * a
        value = top * (1 - b) + bottom * b
        if array.dtype.kind == "u":
            top_value = np.iinfo(array.dtype).max
            return np.clip(np.rint(value), 0, top_value).astype(array.dtype)
        return value.astype(array.dtype)

    def tiles(self, photo, map_tile=None, progress=None):
        """What glmono.ortho.iter_ortho yields, made by lookup from ``photo``, in windows
        of ``map_tile`` cells a side; progress : a glmono.progress.Progress in windows."""
        from .ortho import map_tile_for

        grid = self.grid
        n = photo.color_bands
        dtype = photo.dtype
        amax = np.iinfo(dtype).max if dtype.kind == "u" else 1.0
        values = self.sample(photo.array)
        data = np.zeros((n, grid.height * grid.width), dtype)
        data[:, self.cells] = values[:, :n].T
        alpha = np.zeros(grid.height * grid.width, dtype)
        alpha[self.cells] = values[:, n] if photo.has_alpha else amax
        data = data.reshape(n, grid.height, grid.width)
        alpha = alpha.reshape(grid.height, grid.width)
        windows = list(grid.tiles(map_tile or map_tile_for()))
        report(progress, 0, len(windows))
        for c0, r0, w, h in windows:
            report(progress, 1, len(windows))
            yield ((c0, r0, w, h), np.ascontiguousarray(data[:, r0:r0 + h, c0:c0 + w]),
                   np.ascontiguousarray(alpha[r0:r0 + h, c0:c0 + w]), None)


