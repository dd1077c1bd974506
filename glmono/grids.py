"""Output raster grids (north up) and their alignment rules (DESIGN.md).

Output grids are aligned to multiples of the cell size (like gdalwarp's -tap), and to the
DEM's own grid when the cell size is the DEM's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import InputError


@dataclass(frozen=True)
class OutputGrid:
    """A north-up raster grid.

    left, top : world coordinates of the top-left CORNER (metres).
    res_x, res_y : cell size (both positive, metres; rows run south).
    width, height : number of columns and rows.
    Cell (col, row) has its centre at (left + (col + 0.5) res_x, top - (row + 0.5) res_y).
    """

    left: float
    top: float
    res_x: float
    res_y: float
    width: int
    height: int

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(left, bottom, right, top) of the outer cell edges."""
        return (self.left, self.top - self.height * self.res_y,
                self.left + self.width * self.res_x, self.top)

    @property
    def transform(self):
        from rasterio.transform import from_origin

        return from_origin(self.left, self.top, self.res_x, self.res_y)

    def tiles(self, map_tile: int):
        """Windows (col0, row0, w, h) covering the grid, at most ``map_tile`` cells a
        side.

        ``map_tile`` is rounded down to a multiple of 8 so the 2x2 quads of top-down
        fragments (4 cells each along a row: texture derivatives) line up the same way in
        every tile: tiled = untiled.
        """
        side = max(8, int(map_tile) // 8 * 8)
        for r0 in range(0, self.height, side):
            for c0 in range(0, self.width, side):
                yield c0, r0, min(side, self.width - c0), min(side, self.height - r0)

    def strips(self, cells: int, max_rows: int):
        """Windows (0, row0, width, h) of whole rows, about ``cells`` cells each (an even
        number of rows, at least 2, like :meth:`tiles`, at most ``max_rows``)."""
        rows = max(2, min(max_rows, int(cells) // self.width) // 2 * 2)
        for r0 in range(0, self.height, rows):
            yield 0, r0, self.width, min(rows, self.height - r0)


def _snap(value: float, origin: float, step: float, up: bool) -> float:
    k = (value - origin) / step
    k = math.ceil(k - 1e-9) if up else math.floor(k + 1e-9)
    return origin + k * step


def aligned_grid(bounds, res, dem_grid=None, max_cells: int | None = None) -> OutputGrid:
    """The output grid covering ``bounds`` (left, bottom, right, top) with cell size res.

    res : a positive number or (res_x, res_y), metres.
    dem_grid : (x0, y0, dx, dy) of the DEM: when res equals its cell size the grid is
        aligned to the DEM's cells; otherwise to multiples of res (gdalwarp -tap).
    max_cells : refuse (InputError) grids with more cells than this.
    """
    rx, ry = (res, res) if not isinstance(res, (tuple, list)) else res
    rx, ry = float(rx), float(ry)
    if not (rx > 0 and ry > 0 and math.isfinite(rx) and math.isfinite(ry)):
        raise InputError(f"the cell size must be a positive number of metres, got {res}",
                         input="res")
    left, bottom, right, top = (float(v) for v in bounds)
    if not (right > left and top > bottom):
        raise InputError(f"the bounds need left < right and bottom < top, got {bounds}",
                         input="bounds")
    ox = oy = 0.0
    if dem_grid is not None:
        x0, y0, dx, dy = dem_grid
        if math.isclose(rx, dx, rel_tol=1e-9) and math.isclose(ry, dy, rel_tol=1e-9):
            ox, oy, rx, ry = x0, y0, dx, dy
    l = _snap(left, ox, rx, up=False)
    r = _snap(right, ox, rx, up=True)
    t = _snap(top, oy, ry, up=True)
    b = _snap(bottom, oy, ry, up=False)
    width = max(1, int(round((r - l) / rx)))
    height = max(1, int(round((t - b) / ry)))
    if max_cells is not None and width * height > max_cells:
        raise InputError(f"the output would hold {width}x{height} cells, more than the "
                         f"limit of {max_cells:,}; use a larger cell size or smaller bounds",
                         input="res")
    return OutputGrid(l, t, rx, ry, width, height)
