"""The one visibility rule: when is a world point seen by the camera?

A point is **seen** when it projects inside the photo frame (pixel centres at integer
(u, v), the frame's edge at -0.5 and W - 0.5 / H - 0.5) and nothing the camera sees at
that photo position lies in front of it by more than the tolerance::

    z_cam(point) <= reference + tol,   tol = cell_factor * DEM cell size + relative * z_cam

z_cam is the depth along the optical axis (metres). The **reference** depth comes from a
depth image in photo geometry (the top-down pass's depth map, a LUT's depth band; NaN or
negative = sky): the nearest pixel centre's depth, or the bilinear depth of the 2x2
centres around the point when that is larger and none of them is sky (smooth surfaces at
grazing view, where the nearest centre sees the ground a little in front). A point whose
nearest pixel sees no terrain has nothing in front of it (a skyline, a sub-pixel sliver):
seen. The error map on the DEM grid takes the exact ray-cast depth at the point's own
photo position as its reference (no depth image), with the same tolerance.

The tolerance absorbs the depth image's sampling (half a DEM cell: the surface between
the triangles' vertices and a point on them) and the float32 precision of a GL depth
(0.2 % of the depth). :data:`VISIBILITY` holds the values every product uses: the
top-down shader (orthophoto alpha, viewshed), :func:`glmono.lookup.visible_pixels`,
:func:`glmono.vectors.project` and the error map on the DEM grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Visibility:
    """The visibility tolerances (see the module docstring).

    cell_factor : metres of tolerance per metre of DEM cell size (0.5: half a cell);
    relative : tolerance as a fraction of the point's z_cam (0.002 = 0.2 %).
    """

    cell_factor: float = 0.5
    relative: float = 0.002

    def tolerance(self, cell_size: float, depth):
        """The tolerance in metres at z_cam ``depth`` (array or scalar, metres)."""
        return self.cell_factor * float(cell_size) + self.relative * np.asarray(depth)

    @staticmethod
    def reference(depth_image: np.ndarray, uv) -> tuple[np.ndarray, np.ndarray]:
        """(reference depth (n,), sky (n,) bool) at photo positions ``uv`` (n, 2) from a
        depth image (H, W) in metres, NaN or negative where a pixel sees no terrain.

        sky : the nearest pixel sees no terrain (the point counts as seen). Positions
        are clamped to the frame's pixels (as the GL texture is)."""
        img = np.asarray(depth_image, dtype=float)
        H, W = img.shape
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        uv = np.column_stack([np.clip(np.nan_to_num(uv[:, 0]), -1.0, W),
                              np.clip(np.nan_to_num(uv[:, 1]), -1.0, H)])
        i0 = np.floor(uv[:, 0])
        j0 = np.floor(uv[:, 1])
        fu, fv = uv[:, 0] - i0, uv[:, 1] - j0
        i0 = i0.astype(np.intp)
        j0 = j0.astype(np.intp)

        def at(di, dj):
            d = img[np.clip(j0 + dj, 0, H - 1), np.clip(i0 + di, 0, W - 1)]
            return np.where(d >= 0, d, np.nan)  # negative: sky, as NaN

        d00, d10, d01, d11 = at(0, 0), at(1, 0), at(0, 1), at(1, 1)
        right, down = fu >= 0.5, fv >= 0.5
        nearest = np.where(down, np.where(right, d11, d01), np.where(right, d10, d00))
        bilinear = ((d00 * (1 - fu) + d10 * fu) * (1 - fv)
                    + (d01 * (1 - fu) + d11 * fu) * fv)
        skyline = np.isnan(d00) | np.isnan(d10) | np.isnan(d01) | np.isnan(d11)
        ref = np.where(skyline, nearest, np.fmax(nearest, bilinear))
        return ref, np.isnan(nearest)

    def seen_behind(self, depth, reference, sky, cell_size: float) -> np.ndarray:
        """(n,) bool: points at z_cam ``depth`` are not hidden behind ``reference``
        (sky: nothing in front). The frame test is the caller's."""
        depth = np.asarray(depth, dtype=float)
        with np.errstate(invalid="ignore"):
            return np.asarray(sky, bool) | (depth <= np.asarray(reference, dtype=float)
                                            + self.tolerance(cell_size, depth))

    def seen(self, camera, depth_image: np.ndarray, xyz, cell_size: float):
        """World points (n, 3) -> (uv (n, 2), z_cam (n,), seen (n,) bool) against a depth
        image of the camera (a LUT's depth, :attr:`glmono.lookup.Lut.depth`)."""
        uv, depth = camera.project(np.asarray(xyz, dtype=float), return_depth=True)
        inside = np.all(np.isfinite(uv), axis=1) & camera.in_frame(uv) & (depth > 0)
        ref, sky = self.reference(depth_image, uv)
        return uv, depth, inside & self.seen_behind(depth, ref, sky, cell_size)


#: the tolerances of every product
VISIBILITY = Visibility()
