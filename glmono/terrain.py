"""The terrain: a DEM grid of heights and its triangulated surface (reading DEM files is
glmono.dem, the level of detail glmono.lod, the ground at a camera glmono.ground, the
camera's view window glmono.frustum.camera_view_bounds).

The surface (DESIGN.md): a cell's value is the height at the cell's centre; the mesh has a
vertex at every valid cell centre and two triangles per 2×2 block of valid centres, so it
ends at the outermost centres. Each block of centres (r, c), (r, c+1), (r+1, c),
(r+1, c+1) is split along the diagonal (r, c)–(r+1, c+1):

* half 0 = (r, c), (r+1, c), (r+1, c+1)   (lower-left in the map when rows run south)
* half 1 = (r, c), (r+1, c+1), (r, c+1)   (upper-right)

and its triangle id is ``2 * (r * (cols - 1) + c) + half``. The renderer, the exact CPU
intersection and the tests all use this one triangulation.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from .errors import DemError

log = logging.getLogger("glmono")


@dataclass(frozen=True)
class Terrain:
    """A north-up DEM grid (or a window of one) in a projected CRS.

    Attributes
    ----------
    heights : (rows, cols) float64, metres; NaN = no data (a hole: no triangles).
    x0, y0 : world coordinates of the grid's top-left CORNER (west and north edges).
    dx, dy : cell size in metres (both positive; rows run south).
    crs : pyproj.CRS of the world coordinates.
    source : where the heights came from (for messages).
    """

    heights: np.ndarray
    x0: float
    y0: float
    dx: float
    dy: float
    crs: object
    source: str = ""
    #: decimation factor of a level-of-detail grid (1 = the file's own cells)
    lod: int = 1
    #: (x0, y0, dx, dy) of the file's own grid when lod > 1 (output grids align to it)
    source_grid: tuple | None = None
    #: bound (pixels) of how far the level of detail moves a surface point in the photo
    lod_error_px: float = 0.0

    @property
    def native_grid(self) -> tuple[float, float, float, float]:
        """(x0, y0, dx, dy) of the DEM file's own grid (this one unless decimated)."""
        return self.source_grid or (self.x0, self.y0, self.dx, self.dy)

    @property
    def shape(self) -> tuple[int, int]:
        return self.heights.shape

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """Outer bounds of the cells: (left, bottom, right, top)."""
        rows, cols = self.shape
        return (self.x0, self.y0 - rows * self.dy, self.x0 + cols * self.dx, self.y0)

    @property
    def surface_bounds(self) -> tuple[float, float, float, float]:
        """Bounds of the mesh (outermost cell centres): (left, bottom, right, top)."""
        rows, cols = self.shape
        return (self.x0 + 0.5 * self.dx, self.y0 - (rows - 0.5) * self.dy,
                self.x0 + (cols - 0.5) * self.dx, self.y0 - 0.5 * self.dy)

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """x (cols,) and y (rows,) of the cell centres."""
        rows, cols = self.shape
        return (self.x0 + (np.arange(cols) + 0.5) * self.dx,
                self.y0 - (np.arange(rows) + 0.5) * self.dy)

    @property
    def transform(self):
        """The rasterio Affine of the grid."""
        from rasterio.transform import from_origin

        return from_origin(self.x0, self.y0, self.dx, self.dy)

    def crs_wkt(self) -> str:
        return self.crs.to_wkt() if self.crs is not None else ""

    # ---------------------------------------------------------------- surface queries
    def height_at(self, x, y) -> np.ndarray:
        """Height of the triangulated surface at world (x, y); NaN outside or in holes.

        Arrays of any (equal) shape in, the same shape out, metres.
        """
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        rows, cols = self.shape
        fc = (x - self.x0) / self.dx - 0.5  # fractional column of the centre grid
        fr = (self.y0 - y) / self.dy - 0.5
        c = np.floor(fc)
        r = np.floor(fr)
        # points exactly on the last centre line belong to the last block (the surface
        # ends there: anything past it is outside)
        c = np.where(fc == cols - 1, cols - 2, c)
        r = np.where(fr == rows - 1, rows - 2, r)
        inside = (c >= 0) & (c <= cols - 2) & (r >= 0) & (r <= rows - 2) & np.isfinite(fc) \
            & np.isfinite(fr)
        ci = np.where(inside, c, 0).astype(np.intp)
        ri = np.where(inside, r, 0).astype(np.intp)
        a = fc - ci  # 0..1 east within the block
        b = fr - ri  # 0..1 south within the block
        H = self.heights
        z00, z01 = H[ri, ci], H[ri, ci + 1]
        z10, z11 = H[ri + 1, ci], H[ri + 1, ci + 1]
        # half 0 (below the diagonal, b >= a): (r,c), (r+1,c), (r+1,c+1)
        lower = z00 + b * (z10 - z00) + a * (z11 - z10)
        # half 1 (a > b): (r,c), (r+1,c+1), (r,c+1)
        upper = z00 + a * (z01 - z00) + b * (z11 - z01)
        z = np.where(b >= a, lower, upper)
        valid = np.isfinite(z00) & np.isfinite(z01) & np.isfinite(z10) & np.isfinite(z11)
        return np.where(inside & valid, z, np.nan)

    def mesh(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The triangulated surface for CPU use.

        Returns vertices (rows*cols, 3) float64 world metres (NaN heights kept for holes),
        faces (m, 3) int64 vertex indices of the valid triangles, and their triangle ids
        (m,) int64 in the numbering of the module docstring.
        """
        rows, cols = self.shape
        xs, ys = self.cell_centres()
        X, Y = np.meshgrid(xs, ys)
        verts = np.stack([X.ravel(), Y.ravel(), self.heights.ravel()], axis=1)
        r, c = np.mgrid[0:rows - 1, 0:cols - 1]
        i00 = (r * cols + c).ravel()
        i01, i10, i11 = i00 + 1, i00 + cols, i00 + cols + 1
        H = self.heights
        ok = (np.isfinite(H[:-1, :-1]) & np.isfinite(H[:-1, 1:]) & np.isfinite(H[1:, :-1])
              & np.isfinite(H[1:, 1:])).ravel()
        cell = np.arange(ok.size)
        faces = np.concatenate([np.stack([i00, i10, i11], 1)[ok], np.stack([i00, i11, i01], 1)[ok]])
        ids = np.concatenate([2 * cell[ok], 2 * cell[ok] + 1])
        order = np.argsort(ids)
        return verts, faces[order], ids[order]

    def triangle_vertices(self, ids) -> np.ndarray:
        """World vertices (n, 3, 3) of triangles by id (heights NaN for holes)."""
        ids = np.asarray(ids, dtype=np.int64)
        rows, cols = self.shape
        half = ids % 2
        cell = ids // 2
        r, c = cell // (cols - 1), cell % (cols - 1)
        xs = self.x0 + (c + 0.5) * self.dx
        ys = self.y0 - (r + 0.5) * self.dy
        H = self.heights
        p00 = np.stack([xs, ys, H[r, c]], -1)
        p10 = np.stack([xs, ys - self.dy, H[r + 1, c]], -1)
        p11 = np.stack([xs + self.dx, ys - self.dy, H[r + 1, c + 1]], -1)
        p01 = np.stack([xs + self.dx, ys, H[r, c + 1]], -1)
        b = np.where(half[:, None] == 0, p10, p11)
        cc = np.where(half[:, None] == 0, p11, p01)
        return np.stack([p00, b, cc], axis=1)

    def window(self, bounds) -> Terrain:
        """The sub-grid whose cells intersect bounds (left, bottom, right, top)."""
        left, bottom, right, top = bounds
        rows, cols = self.shape
        c0 = max(0, int(math.floor((left - self.x0) / self.dx)))
        c1 = min(cols, int(math.ceil((right - self.x0) / self.dx)))
        r0 = max(0, int(math.floor((self.y0 - top) / self.dy)))
        r1 = min(rows, int(math.ceil((self.y0 - bottom) / self.dy)))
        if c1 - c0 < 2 or r1 - r0 < 2:
            raise DemError(f"{self.source}: the requested area holds fewer than 2x2 DEM cells")
        return Terrain(self.heights[r0:r1, c0:c1], self.x0 + c0 * self.dx,
                       self.y0 - r0 * self.dy, self.dx, self.dy, self.crs, self.source,
                       self.lod, self.source_grid, self.lod_error_px)
