"""Planimetric and surface areas of map polygons over the DEM's triangulated surface.

Surface area (exact for the triangulated surface of terrain.py): each DEM triangle is a
plane whose surface/planimetric factor is 1/cos θ = |n| / |n_z| (θ = its slope), so

    surface area = Σ_triangles area(polygon ∩ triangle footprint) / cos θ_triangle.

The clipping is vectorised with shapely (triangles wholly inside a polygon are not clipped).
Parts of a polygon off the mesh (outside the outermost cell centres, or in holes) add
their planimetric area to the surface area and a warning is logged.

Viewshed mask: a uint8 raster (DESIGN.md: 1 = seen), each cell a square; ``restrict``
areas are computed on polygon ∩ (union of the seen cells).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import shapely

from .api import require_terrain
from .errors import InputError
from .terrain import Terrain

log = logging.getLogger("glmono")


def surface_area(terrain: Terrain, polygon) -> tuple[float, float, float]:
    """(planimetric m², surface m², planimetric m² off the mesh) of one polygon (2D)."""
    require_terrain(terrain, "surface_area(terrain, polygon)")
    poly = shapely.force_2d(polygon)
    if poly is None or poly.is_empty:
        return 0.0, 0.0, 0.0
    plan = float(poly.area)
    rows, cols = terrain.shape
    x0, y0, dx, dy = terrain.x0, terrain.y0, terrain.dx, terrain.dy
    minx, miny, maxx, maxy = poly.bounds
    c0 = max(0, int(np.floor((minx - x0) / dx - 0.5)))
    c1 = min(cols - 2, int(np.floor((maxx - x0) / dx - 0.5)))
    r0 = max(0, int(np.floor((y0 - maxy) / dy - 0.5)))
    r1 = min(rows - 2, int(np.floor((y0 - miny) / dy - 0.5)))
    if c1 < c0 or r1 < r0:
        return plan, plan, plan
    r, c = np.mgrid[r0:r1 + 1, c0:c1 + 1]
    r, c = r.ravel(), c.ravel()
    cells = (r * (cols - 1) + c).astype(np.int64)
    ids = np.concatenate([2 * cells, 2 * cells + 1])
    tri = terrain.triangle_vertices(ids)  # (m, 3, 3)
    ok = np.isfinite(tri[..., 2]).all(axis=1)
    tri, ids = tri[ok], ids[ok]
    if not len(tri):
        return plan, plan, plan
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    factor = np.linalg.norm(n, axis=1) / np.abs(n[:, 2])
    rings = np.concatenate([tri[:, :, :2], tri[:, :1, :2]], axis=1)
    polys = shapely.polygons(rings)
    shapely.prepare(poly)
    inside = shapely.contains_properly(poly, polys)
    areas = np.where(inside, 0.5 * dx * dy, 0.0)
    part = ~inside & shapely.intersects(poly, polys)
    if part.any():
        areas[part] = _clipped_areas(poly, polys, np.concatenate([r, r])[ok],
                                     np.concatenate([c, c])[ok], part, terrain)
    on_mesh = float(areas.sum())
    off = max(0.0, plan - on_mesh)
    if off > 1e-9 * max(plan, 1.0):
        log.debug("%.1f m² of a polygon lie off the DEM surface", off)
    return plan, float((areas * factor).sum()) + off, off


def _clamp_integral(a, b0, b1):
    """∫ from 0 to a of clamp(s, b0, b1) ds (arrays broadcast; 0 <= b0 <= b1)."""
    lo = np.minimum(a, b0)
    mid = np.clip(a, b0, b1)
    return b0 * lo + 0.5 * (mid ** 2 - b0 ** 2) * (a > b0) + b1 * np.maximum(a - b1, 0.0)


def cell_surface_areas(terrain: Terrain, grid, strip: int = 256) -> np.ndarray:
    """(rows, cols) surface area (m²) of every cell of ``grid`` (a north-up
    glmono.grids.OutputGrid in the terrain's CRS) over the triangulated surface, exactly
    as :func:`surface_area` counts it for the cells' squares: each cell's overlap with
    each block (square between 4 DEM centres) is split in closed form by the block's
    diagonal (top-left to bottom-right) between its 2 triangles and weighted by their
    slope factors. Parts off the mesh (holes, beyond the outermost centres) count as
    flat. Computed in strips of ``strip`` rows."""
    dx, dy = terrain.dx, terrain.dy
    H = terrain.heights
    rows, cols = H.shape
    z00, z01, z10, z11 = H[:-1, :-1], H[:-1, 1:], H[1:, :-1], H[1:, 1:]
    # slope factors of the lower-left (00, 10, 11) and upper-right (00, 11, 01) triangles
    # of each block, padded by a ring of flat blocks (index [r + 1, c + 1] = block (r, c))
    lo, up = np.ones((rows + 1, cols + 1)), np.ones((rows + 1, cols + 1))
    with np.errstate(invalid="ignore"):
        lo[1:-1, 1:-1] = np.sqrt(1.0 + ((z11 - z10) / dx) ** 2 + ((z00 - z10) / dy) ** 2)
        up[1:-1, 1:-1] = np.sqrt(1.0 + ((z01 - z00) / dx) ** 2 + ((z01 - z11) / dy) ** 2)
    lo[~np.isfinite(lo)] = 1.0
    up[~np.isfinite(up)] = 1.0
    # cell edges in block units: u east (columns of centres), v south (rows of centres)
    ue = (grid.left + np.arange(grid.width + 1) * grid.res_x - terrain.x0) / dx - 0.5
    ve = (terrain.y0 - grid.top + np.arange(grid.height + 1) * grid.res_y) / dy - 0.5
    nx = int(np.ceil(grid.res_x / dx)) + 1
    ny = int(np.ceil(grid.res_y / dy)) + 1
    out = np.zeros((grid.height, grid.width))
    for s0 in range(0, grid.height, strip):
        v = ve[s0:min(grid.height, s0 + strip) + 1]
        acc = out[s0:s0 + len(v) - 1]
        for oy in range(ny):
            br = np.floor(v[:-1]) + oy
            b0 = np.clip(v[:-1] - br, 0.0, 1.0)[:, None]
            b1 = np.clip(v[1:] - br, 0.0, 1.0)[:, None]
            if not (b1 > b0).any():
                continue
            pr = np.clip(br + 1, 0, rows).astype(np.intp)[:, None]
            for ox in range(nx):
                bc = np.floor(ue[:-1]) + ox
                a0 = np.clip(ue[:-1] - bc, 0.0, 1.0)[None, :]
                a1 = np.clip(ue[1:] - bc, 0.0, 1.0)[None, :]
                if not (a1 > a0).any():
                    continue
                pc = np.clip(bc + 1, 0, cols).astype(np.intp)[None, :]
                total = (a1 - a0) * (b1 - b0)
                # the part with b >= a (south-west of the diagonal): the lower triangle
                lower = (a1 - a0) * b1 - (_clamp_integral(a1, b0, b1)
                                          - _clamp_integral(a0, b0, b1))
                acc += (lower * lo[pr, pc] + (total - lower) * up[pr, pc]) * (dx * dy)
    return out


#: blocks of DEM cells a side of the tiles the polygon is cut into before the triangles
#: on its boundary are clipped (each clipped against a small piece, not the whole)
CLIP_TILE = 32


def _clipped_areas(poly, polys, r, c, part, terrain) -> np.ndarray:
    """Areas of polys[part] ∩ poly, with poly cut into tiles of CLIP_TILE blocks first
    (a triangle of block (r, c) lies inside its tile, so clipping it with the tile's piece
    of poly gives the same area at a cost that does not grow with the whole outline)."""
    idx = np.flatnonzero(part)
    tr, tc = r[idx] // CLIP_TILE, c[idx] // CLIP_TILE
    out = np.zeros(len(idx))
    x0, y0, dx, dy = terrain.x0, terrain.y0, terrain.dx, terrain.dy
    key = tr * (int(tc.max()) + 1) + tc
    order = np.argsort(key, kind="stable")
    bounds = np.flatnonzero(np.r_[True, key[order][1:] != key[order][:-1], True])
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        sel = order[a:b]
        i, j = int(tr[sel[0]]), int(tc[sel[0]])
        left = x0 + (j * CLIP_TILE + 0.5) * dx
        top = y0 - (i * CLIP_TILE + 0.5) * dy
        piece = shapely.clip_by_rect(poly, left - dx, top - (CLIP_TILE + 1) * dy,
                                     left + (CLIP_TILE + 1) * dx, top + dy)
        out[sel] = shapely.area(shapely.intersection(polys[idx[sel]], piece))
    return out


def mask_geometry(path, crs=None):
    """The seen cells (value 1) of a uint8 viewshed raster as one (Multi)Polygon, in the
    raster's CRS, or transformed to ``crs`` (pyproj) when both are known and differ."""
    from rasterio.errors import RasterioError
    from rasterio.features import shapes

    from .io import open_raster

    with open_raster(path) as src:
        try:
            data = src.read(1)
        except RasterioError as exc:
            raise InputError(f"{path}: the mask raster cannot be read (truncated or "
                             f"corrupt: {str(exc).splitlines()[0]})") from None
        seen = data == 1
        geoms = [shapely.geometry.shape(s) for s, _ in shapes(
            seen.astype("uint8"), mask=seen, transform=src.transform)]
        mcrs = src.crs
    g = shapely.union_all(geoms) if geoms else shapely.Polygon()
    if crs is not None and mcrs is not None:
        from pyproj import CRS, Transformer

        a, b = CRS.from_user_input(mcrs.to_wkt()), CRS.from_user_input(crs)
        if a != b:
            t = Transformer.from_crs(a, b, always_xy=True)
            g = shapely.transform(g, lambda xy: np.column_stack(t.transform(xy[:, 0],
                                                                             xy[:, 1])))
    return g


@dataclass
class AreaTable:
    """Areas per feature or class. Columns (all m² or %), one row per key.

    keys : feature ids or class values. planimetric, surface : areas (m²);
    masked_planimetric, masked_surface : inside the mask (None without a mask);
    percent_planimetric, percent_surface : share of the total of all rows (%, inside the
    mask when there is one: the paper's 100 % = area of the shared viewshed covered).
    """

    key_name: str
    keys: list
    planimetric: np.ndarray
    surface: np.ndarray
    masked_planimetric: np.ndarray | None = None
    masked_surface: np.ndarray | None = None
    off_dem: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def percent_planimetric(self) -> np.ndarray:
        a = self.planimetric if self.masked_planimetric is None else self.masked_planimetric
        return 100.0 * a / a.sum() if a.sum() > 0 else np.zeros_like(a)

    @property
    def percent_surface(self) -> np.ndarray:
        a = self.surface if self.masked_surface is None else self.masked_surface
        return 100.0 * a / a.sum() if a.sum() > 0 else np.zeros_like(a)

    def columns(self) -> list[tuple[str, list]]:
        cols = [(self.key_name, list(self.keys)),
                ("planimetric_m2", self.planimetric.tolist()),
                ("surface_m2", self.surface.tolist()),
                ("surface_ratio", (self.surface / np.where(self.planimetric > 0,
                                                           self.planimetric, np.nan)).tolist())]
        if self.masked_planimetric is not None:
            cols += [("masked_planimetric_m2", self.masked_planimetric.tolist()),
                     ("masked_surface_m2", self.masked_surface.tolist())]
        cols += [("percent_planimetric", self.percent_planimetric.tolist()),
                 ("percent_surface", self.percent_surface.tolist())]
        return cols

    def to_csv(self, path) -> None:
        import csv

        cols = self.columns()
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([c for c, _ in cols])
            for i in range(len(self.keys)):
                w.writerow([_fmt(col[i]) for _, col in cols])

    def format(self) -> str:
        """A plain-text table (areas in m², percentages with 2 decimals)."""
        cols = self.columns()
        cells = [[c for c, _ in cols]] + [[_fmt(col[i], 2) for _, col in cols]
                                          for i in range(len(self.keys))]
        widths = [max(len(r[j]) for r in cells) for j in range(len(cols))]
        lines = ["  ".join(v.rjust(w) for v, w in zip(r, widths, strict=True)) for r in cells]
        return "\n".join(lines)


def _fmt(v, nd=4):
    if isinstance(v, float | np.floating):
        return "" if not np.isfinite(v) else f"{v:.{nd}f}"
    return str(v)


def areas(terrain: Terrain, geometries, *, mask=None, keys=None,
          key_name="id") -> AreaTable:
    """Areas of polygons in the terrain's CRS.

    geometries : (n,) shapely (Multi)Polygons (Z ignored). keys : (n,) class values to
    group by (each class's polygons are dissolved first, so overlaps count once), or None
    for one row per feature (keys = 0..n-1). mask : a polygon (see :func:`mask_geometry`).
    """
    require_terrain(terrain, "areas(terrain, geometries, *, mask, keys, key_name)")
    geoms = np.asarray(geometries, dtype=object)
    good = np.array([g is not None and shapely.get_type_id(g) in (3, 6) for g in geoms],
                    dtype=bool)
    if (~good).any():
        log.warning("%d feature(s) are not polygons and were skipped", int((~good).sum()))
    geoms = shapely.force_2d(np.where(good, geoms, shapely.Polygon()))
    bad = ~shapely.is_valid(geoms)
    if bad.any():
        geoms[bad] = shapely.make_valid(geoms[bad])
    if keys is None:
        order = list(range(len(geoms)))
        groups = [geoms[i] for i in order]
        out_keys = order
    else:
        keys = np.asarray(keys)
        out_keys = sorted(set(keys[good].tolist()), key=lambda k: (str(type(k)), k))
        groups = [shapely.union_all(geoms[good & (keys == k)]) for k in out_keys]
    res = [surface_area(terrain, g) for g in groups]
    plan = np.array([r[0] for r in res])
    surf = np.array([r[1] for r in res])
    off = np.array([r[2] for r in res])
    mp = ms = None
    if mask is not None:
        shapely.prepare(mask)
        mres = [surface_area(terrain, shapely.intersection(g, mask)) for g in groups]
        mp = np.array([r[0] for r in mres])
        ms = np.array([r[1] for r in mres])
    if (off > 1e-6 * np.maximum(plan, 1.0)).any():
        log.warning("%d polygon(s) reach beyond the DEM surface; those parts count as flat",
                    int((off > 1e-6 * np.maximum(plan, 1.0)).sum()))
    return AreaTable(key_name, out_keys, plan, surf, mp, ms, off)
