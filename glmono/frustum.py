"""Which parts of a DEM can appear in a photo: conservative tests in float64.

The depth map and the top-down pass (gl/topdown.py) compute every DEM cell and output
cell in full, seen or not, so they only draw the DEM blocks that may hold a point the
camera sees inside its frame (the depth map: and the margin of its textures).
A block is kept unless it is proven unseen: its bounding box (the heights of its vertices
and one more ring of vertices, as the camera sees them with curvature) lies entirely
outside one face of the frame's viewing cone, beyond --max-distance, or in a hole.
Culling never changes a result: the cells it skips are the cells the pass would write
as not seen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera import Camera
from .grids import OutputGrid
from .terrain import Terrain

#: margin (normalized image units) around the frame's cone: covers the float32 model in
#: the shader and the frame boundary between its samples
CONE_MARGIN = 1e-3
#: at most about this many blocks (their boxes are tested on the CPU for every pass)
MAX_BLOCKS = 16384
MIN_BLOCK = 16


def frame_cone(camera: Camera, margin_px: float = 0.0
               ) -> tuple[float, float, float, float] | None:
    """(x_lo, x_hi, y_lo, y_hi): bounds of the undistorted normalized coordinates of every
    ray through the frame (pixel edges -0.5 .. W - 0.5, grown by margin_px pixels),
    widened by CONE_MARGIN; a point whose camera-frame coordinates fall outside
    x_lo z <= x <= x_hi z, y_lo z <= y <= y_hi z projects outside it. None when it has
    pixels without a ray."""
    W, H = camera.image_size
    xn, yn = camera.normalized_rays(camera.frame_edge(max(2, W // 4 + 1), max(2, H // 4 + 1),
                                                      margin_px))
    if not (np.all(np.isfinite(xn)) and np.all(np.isfinite(yn))):
        return None
    m = CONE_MARGIN
    return (float(xn.min()) - m, float(xn.max()) + m, float(yn.min()) - m,
            float(yn.max()) + m)


def block_size(shape: tuple[int, int]) -> int:
    """Side (DEM cells) of the blocks for a DEM of ``shape``: at least MIN_BLOCK, large
    enough for at most about MAX_BLOCKS blocks."""
    rows, cols = shape
    return max(MIN_BLOCK, math.ceil(math.sqrt(rows * cols / MAX_BLOCKS)))


def _block_height_range(heights: np.ndarray, T: int):
    """(lo, hi) (nbr, nbc): min and max of the vertices of each block (vertex rows i T ..
    (i + 1) T, columns likewise) and one more ring around it, NaN where all are holes."""
    rows, cols = heights.shape
    nbr, nbc = max(1, math.ceil((rows - 1) / T)), max(1, math.ceil((cols - 1) / T))
    pad = np.full((nbr * T + 3, nbc * T + 3), np.nan)
    pad[1:rows + 1, 1:cols + 1] = heights  # pad[k + 1] = vertex row k
    win = np.lib.stride_tricks.sliding_window_view(pad, (T + 3, T + 3))[::T, ::T]
    with np.errstate(invalid="ignore"):
        return np.fmin.reduce(win, axis=(2, 3)), np.fmax.reduce(win, axis=(2, 3))


@dataclass(frozen=True)
class ViewBlocks:
    """The DEM's blocks (block_size() cells between vertex rows and columns: together
    they tile the mesh) and which of them may hold a point seen inside the frame.

    keep : (nbr, nbc) bool, blocks north to south, west to east.
    xs : (nbc + 1,) x of the block edges (west to east, metres); ys : (nbr + 1,) y of the
        block edges (north to south).
    """

    keep: np.ndarray
    xs: np.ndarray
    ys: np.ndarray

    def cell_bands(self, shape: tuple[int, int], rows_per_band: int = 64) -> list:
        """Rectangles (col0, row0, cols, rows) of DEM cells (a cell: the square between
        vertex rows r, r + 1 and columns c, c + 1 of a DEM of ``shape``) holding every
        cell of a kept block: bands of whole blocks about rows_per_band rows high, each
        from its first to its last kept block column."""
        rows, cols = shape
        nbr, nbc = self.keep.shape
        T = block_size(shape)
        step = max(1, rows_per_band // T)
        out = []
        for i0 in range(0, nbr, step):
            any_kept = self.keep[i0:i0 + step].any(axis=0)
            if not any_kept.any():
                continue
            j = np.flatnonzero(any_kept)
            c0, c1 = j[0] * T, min((j[-1] + 1) * T, cols - 1)
            r0, r1 = i0 * T, min((i0 + step) * T, rows - 1)
            if c1 > c0 and r1 > r0:
                out.append((int(c0), int(r0), int(c1 - c0), int(r1 - r0)))
        return out

    def window_rects(self, grid: OutputGrid, window, bin_px: int = 64) -> list:
        """Scissor rectangles (x, y, w, h) in the window's pixels (x = column, y = row
        from the window's top row) covering every cell of ``window`` (col0, row0, w, h)
        of ``grid`` whose centre lies in a kept block: whole bins of bin_px cells (a
        multiple of 2, so derivative quads stay whole), merged along rows."""
        c0, r0, w, h = window
        nbx, nby = -(-w // bin_px), -(-h // bin_px)
        # cell-centre x of each bin's first and last column, y of its first and last row
        px0 = np.arange(nbx) * bin_px
        px1 = np.minimum(px0 + bin_px, w) - 1
        x_min = grid.left + (c0 + px0 + 0.5) * grid.res_x
        x_max = grid.left + (c0 + px1 + 0.5) * grid.res_x
        py0 = np.arange(nby) * bin_px
        py1 = np.minimum(py0 + bin_px, h) - 1
        y_max = grid.top - (r0 + py0 + 0.5) * grid.res_y
        y_min = grid.top - (r0 + py1 + 0.5) * grid.res_y
        nbr, nbc = self.keep.shape
        # blocks j with xs[j] <= x_max and xs[j + 1] >= x_min (rows alike, y decreasing)
        j_lo = np.searchsorted(self.xs[1:], x_min, "left")
        j_hi = np.searchsorted(self.xs[:-1], x_max, "right") - 1
        neg = -self.ys
        i_lo = np.searchsorted(neg[1:], -y_max, "left")
        i_hi = np.searchsorted(neg[:-1], -y_min, "right") - 1
        j_ok = (j_lo <= j_hi) & (j_lo < nbc) & (j_hi >= 0)
        i_ok = (i_lo <= i_hi) & (i_lo < nbr) & (i_hi >= 0)
        j_lo, j_hi = np.clip(j_lo, 0, nbc - 1), np.clip(j_hi, 0, nbc - 1)
        i_lo, i_hi = np.clip(i_lo, 0, nbr - 1), np.clip(i_hi, 0, nbr - 1)
        # kept blocks in each bin's block range: a summed-area table
        sat = np.zeros((nbr + 1, nbc + 1), np.int64)
        sat[1:, 1:] = self.keep.cumsum(0).cumsum(1)
        I0, J0 = np.meshgrid(i_lo, j_lo, indexing="ij")
        I1, J1 = np.meshgrid(i_hi + 1, j_hi + 1, indexing="ij")
        count = sat[I1, J1] - sat[I0, J1] - sat[I1, J0] + sat[I0, J0]
        kept = (count > 0) & i_ok[:, None] & j_ok[None, :]
        rects = []
        for by in range(nby):
            row = np.concatenate([[False], kept[by], [False]]).astype(np.int8)
            edges = np.flatnonzero(np.diff(row))
            for a, b in zip(edges[::2], edges[1::2], strict=True):
                x0, x1 = a * bin_px, min(b * bin_px, w)
                y0, y1 = by * bin_px, min((by + 1) * bin_px, h)
                rects.append((int(x0), int(y0), int(x1 - x0), int(y1 - y0)))
        return rects


def view_blocks(camera: Camera, terrain: Terrain, *, max_distance: float | None = None,
                margin_px: float = 0.0) -> ViewBlocks:
    """The DEM blocks that may hold a point seen inside the frame grown by margin_px
    pixels (:class:`ViewBlocks`)."""
    rows, cols = terrain.shape
    T = block_size(terrain.shape)
    lo, hi = _block_height_range(terrain.heights, T)
    nbr, nbc = lo.shape
    vr = np.minimum(np.arange(nbr + 1) * T, rows - 1)   # vertex rows of block edges
    vc = np.minimum(np.arange(nbc + 1) * T, cols - 1)
    xs = terrain.x0 + (vc + 0.5) * terrain.dx            # block edge x (west to east)
    ys = terrain.y0 - (vr + 0.5) * terrain.dy            # block edge y (north to south)
    keep = np.isfinite(lo).ravel()
    # the box around each block: one more ring of vertices, heights as the camera sees
    # them (curvature lowers a point by c D^2, D its horizontal distance to the camera)
    C = camera.center
    bx0 = np.broadcast_to(xs[:-1][None, :] - terrain.dx, (nbr, nbc)).ravel()
    bx1 = np.broadcast_to(xs[1:][None, :] + terrain.dx, (nbr, nbc)).ravel()
    by1 = np.broadcast_to(ys[:-1][:, None] + terrain.dy, (nbr, nbc)).ravel()
    by0 = np.broadcast_to(ys[1:][:, None] - terrain.dy, (nbr, nbc)).ravel()
    ex = np.maximum(0.0, np.maximum(bx0 - C[0], C[0] - bx1))
    ey = np.maximum(0.0, np.maximum(by0 - C[1], C[1] - by1))
    d2_min = ex ** 2 + ey ** 2
    d2_max = (np.maximum(np.abs(bx0 - C[0]), np.abs(bx1 - C[0])) ** 2
              + np.maximum(np.abs(by0 - C[1]), np.abs(by1 - C[1])) ** 2)
    if max_distance:
        keep &= d2_min <= (1.001 * max_distance) ** 2
    cone = frame_cone(camera, margin_px)
    if cone is not None:
        c = camera.curvature_coefficient
        drop = np.stack([c * d2_min, c * d2_max])
        with np.errstate(invalid="ignore"):
            z0 = lo.ravel() - drop.max(axis=0)
            z1 = hi.ravel() - drop.min(axis=0)
        corners = np.stack([np.stack([xx, yy, zz], axis=-1)
                            for xx in (bx0, bx1) for yy in (by0, by1) for zz in (z0, z1)],
                           axis=1)                       # (n, 8, 3)
        pc = (corners - C) @ camera.R.T                  # camera frame
        x_lo, x_hi, y_lo, y_hi = cone
        x, y, z = pc[..., 0], pc[..., 1], pc[..., 2]
        with np.errstate(invalid="ignore"):
            outside = ((x < x_lo * z).all(axis=1) | (x > x_hi * z).all(axis=1)
                       | (y < y_lo * z).all(axis=1) | (y > y_hi * z).all(axis=1))
        keep &= ~outside
    return ViewBlocks(keep.reshape(nbr, nbc), xs, ys)


def camera_view_bounds(camera, dem_bounds, max_distance: float | None = None):
    """Bounds (left, bottom, right, top) of the DEM area the camera can see.

    The horizontal wedge of the frame's rays (from the camera out to max_distance, or to
    the far corner of the DEM) intersected with the DEM bounds. When the frame looks
    steeply down or spans more than 180° of azimuth, the whole disc is used.
    """
    left, bottom, right, top = dem_bounds
    C = camera.center
    corners = np.array([[left, bottom], [left, top], [right, bottom], [right, top]])
    far = float(np.max(np.hypot(corners[:, 0] - C[0], corners[:, 1] - C[1])))
    radius = far if max_distance is None else min(far, float(max_distance))
    W, H = camera.image_size
    n = 33
    u = np.concatenate([np.linspace(-0.5, W - 0.5, n), np.full(n, W - 0.5),
                        np.linspace(W - 0.5, -0.5, n), np.full(n, -0.5)])
    v = np.concatenate([np.full(n, -0.5), np.linspace(-0.5, H - 0.5, n),
                        np.full(n, H - 0.5), np.linspace(H - 0.5, -0.5, n)])
    # corner pixels of a folded model have no ray: fall back to a pinhole frame
    rays = camera.rays(np.stack([u, v], 1))
    if not np.isfinite(rays).all():
        rays = camera.replace(k1=0.0, k2=0.0, k3=0.0, p1=0.0, p2=0.0).rays(np.stack([u, v], 1))
    az = np.arctan2(rays[:, 0], rays[:, 1])
    horiz = np.hypot(rays[:, 0], rays[:, 1])
    # the azimuth span, unwrapped around the optical axis
    axis_az = math.atan2(camera.R[2, 0], camera.R[2, 1])
    rel = (az - axis_az + math.pi) % (2 * math.pi) - math.pi
    if horiz.min() < 1e-6 or np.ptp(rel) >= math.pi * 0.999:
        pts = C[:2] + radius * np.stack([np.sin(np.linspace(0, 2 * math.pi, 64)),
                                         np.cos(np.linspace(0, 2 * math.pi, 64))], 1)
    else:
        arc = axis_az + np.linspace(rel.min(), rel.max(), 32)
        pts = np.vstack([C[:2], C[:2] + radius * np.stack([np.sin(arc), np.cos(arc)], 1)])
    b = (max(left, pts[:, 0].min()), max(bottom, pts[:, 1].min()),
         min(right, pts[:, 0].max()), min(top, pts[:, 1].max()))
    if b[0] >= b[2] or b[1] >= b[3]:
        return None
    return b
