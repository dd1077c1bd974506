"""Reading DEMs with rasterio: the file's CRS and nodata, a window, the window the
cameras see (at a level of detail, glmono.lod), suspect nodata values, a sampler that
reads only around given points, and reprojection of a geographic DEM."""

from __future__ import annotations

import logging
import math
import os

import numpy as np

from .errors import DemError
from .frustum import camera_view_bounds
from .ground import CLEARANCE_SEARCH_CELLS, GroundAtCamera, ground_at_camera
from .lod import DEM_BYTES_PER_CELL, LOD_BOUND_PX, _read_lod
from .terrain import Terrain

log = logging.getLogger("glmono")


def _parse_crs(value, what: str):
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    try:
        return CRS.from_user_input(value)
    except CRSError:
        raise DemError(f"{what}: cannot understand the CRS {value!r}") from None


def open_dem(name: str):
    """rasterio.open a DEM file; DemError naming the file when it is missing, empty or
    not a raster (the one place DEM files are opened)."""
    import rasterio
    from rasterio.errors import RasterioIOError

    local = "://" not in name and not name.startswith("/vsi")
    if local and not os.path.exists(name):
        raise DemError(f"{name}: DEM file not found")
    if local and os.path.isdir(name):
        raise DemError(f"{name}: the DEM is a folder, not a raster file")
    if local and os.path.getsize(name) == 0:
        raise DemError(f"{name}: the DEM file is empty (0 bytes)")
    try:
        src = rasterio.open(name)
    except RasterioIOError as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DemError(f"{name}: not a readable DEM raster ({msg})") from None
    if src.count < 1:
        src.close()
        raise DemError(f"{name}: the DEM file holds no raster band")
    return src


def load_dem(path: str | os.PathLike, dem_crs=None, crs=None, bounds=None,
             max_cells: int | None = None, lod_cameras=None,
             lod_bound_px: float | None = None, lod_budget: int | None = None,
             lod_factor: int | None = None, nodata: float | None = None) -> Terrain:
    """Read a DEM (any GDAL raster, band 1) into a :class:`Terrain`.

    dem_crs : CRS to assume when the file carries none (else a DemError).
    crs : reproject to this projected CRS. A geographic DEM is reprojected to its local
        UTM zone (pyproj's estimate) when crs is not given, with a notice.
    bounds : (left, bottom, right, top) in the DEM's own CRS: read only the cells
        intersecting it (a window read; the rest of the file is never loaded).
    max_cells : refuse (DemError) when the window holds more cells than this.
    lod_cameras, lod_bound_px, lod_budget, lod_factor : level of detail (see
        :func:`choose_lod`): read the window decimated by the factor chosen for these
        cameras (or ``lod_factor``), in row chunks (bounded memory).
    nodata : a value that marks missing cells, besides the file's own nodata value
        (``--dem-nodata``: for files that declare none).
    Nodata cells (the file's nodata value, ``nodata`` or NaN) become NaN holes. A file
    without a nodata value whose window holds many cells of one value far outside the
    rest's range, the commonest on the window's edges (0 or -9999 around a mountain
    range), gets a warning naming it (:func:`suspect_nodata`).
    """
    from rasterio.errors import RasterioIOError
    from rasterio.windows import Window

    name = os.fspath(path)
    src = open_dem(name)
    with src:
        file_crs = src.crs
        if file_crs is None:
            if dem_crs is None:
                raise DemError(f"{name}: the DEM has no CRS; give its CRS (e.g. EPSG:32632)",
                               input="dem_crs")
            file_crs = _parse_crs(dem_crs, name)
        else:
            file_crs = _parse_crs(file_crs.to_wkt(), name)
            if dem_crs is not None:
                log.debug("%s: the DEM CRS given is ignored, the file has a CRS", name)
        t = src.transform
        if t.b != 0 or t.d != 0:
            raise DemError(f"{name}: rotated or sheared grids are not supported; warp the DEM "
                           "to a north-up grid first (gdalwarp)")
        if t.a <= 0 or t.e >= 0:
            raise DemError(f"{name}: the DEM must be north-up with positive cell sizes")
        window = Window(0, 0, src.width, src.height)
        if bounds is not None:
            window = _cell_window(bounds, t, src.width, src.height)
            if window is None:
                raise DemError(f"{name}: the requested area lies outside the DEM")
        if max_cells is not None and window.width * window.height > max_cells:
            raise DemError(f"{name}: the area to read holds {window.width * window.height:,} "
                           f"cells, more than the limit of {max_cells:,} (limit the distance)",
                           input="max_distance")
        if lod_cameras is not None or lod_factor is not None:
            terrain = _read_lod(src, name, window, file_crs, lod_cameras, lod_bound_px,
                                lod_budget, lod_factor, nodata)
            if not np.isfinite(terrain.heights).any():
                raise DemError(f"{name}: the DEM holds no valid heights (all nodata)")
            if src.nodata is None and nodata is None:
                _warn_suspect_nodata(terrain.heights, name)
            return terrain
        try:
            data = src.read(1, window=window, masked=True)
        except RasterioIOError as exc:
            cause = exc.__cause__ or exc.__context__
            text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            if "previous exception" in text and cause is not None and str(cause):
                text = str(cause).splitlines()[0]
            raise DemError(f"{name}: cannot read the DEM: the file is damaged or truncated "
                           f"({text})") from None
        heights = _heights(data, nodata, name)
        wt = src.window_transform(window)
        if not np.isfinite(heights).any():
            raise DemError(f"{name}: the DEM holds no valid heights (all nodata)")
        if src.nodata is None and nodata is None:
            _warn_suspect_nodata(heights, name)
        terrain = Terrain(heights, wt.c, wt.f, wt.a, -wt.e, file_crs, name)
    target = _parse_crs(crs, name) if crs is not None else None
    if target is None and file_crs.is_geographic:
        from pyproj.aoi import AreaOfInterest
        from pyproj.database import query_utm_crs_info

        # the zone of the DEM's centre (of a wide DEM's bounds pyproj lists every zone
        # they touch, the westernmost first: 32N for Svalbard's 10-35 E, 34N at its centre)
        lon = 0.5 * (terrain.bounds[0] + terrain.bounds[2])
        lat = 0.5 * (terrain.bounds[1] + terrain.bounds[3])
        info = query_utm_crs_info(datum_name="WGS 84", area_of_interest=AreaOfInterest(
            lon, lat, lon, lat))
        if not info:
            raise DemError(f"{name}: cannot choose a UTM zone for this DEM; give the "
                           "world CRS", input="crs")
        target = _parse_crs(f"{info[0].auth_name}:{info[0].code}", name)
        log.warning("%s: geographic DEM reprojected to %s (%s:%s)", name, info[0].name,
                    info[0].auth_name, info[0].code)
    if target is not None and target != file_crs:
        terrain = reproject_terrain(terrain, target)
    return terrain


def dem_extent(path: str | os.PathLike, dem_crs=None):
    """(pyproj CRS, bounds (left, bottom, right, top)) of a DEM file, reading no cells."""

    name = os.fspath(path)
    with open_dem(name) as src:
        crs = src.crs
        bounds = tuple(src.bounds)
    if crs is None:
        if dem_crs is None:
            raise DemError(f"{name}: the DEM has no CRS; give its CRS (e.g. EPSG:32632)",
                           input="dem_crs")
        return _parse_crs(dem_crs, name), bounds
    return _parse_crs(crs.to_wkt(), name), bounds


def load_dem_for_cameras(path: str | os.PathLike, cameras, dem_crs=None,
                         max_distance: float | None = None,
                         max_cells: int | None = None, lod: bool = False,
                         memory_limit: int | None = None,
                         lod_bound_px: float | None = LOD_BOUND_PX,
                         lod_factor: int | None = None,
                         nodata: float | None = None) -> Terrain:
    """Read only the window of a DEM that the cameras can see (see camera_view_bounds).

    cameras : one Camera or a list of them (the window covers what any of them sees).
    A projected DEM is read by window; a geographic one is read whole and reprojected to
    the first camera's CRS (or its UTM zone). DemError when no camera sees any of it.
    lod : read a projected DEM's window at a level of detail: decimated by the largest
    factor (power of 2) that moves no surface point by more than lod_bound_px in any
    camera (lod_errors), and at least by what fits memory_limit (bytes; a quarter of it
    for the DEM) and the GL limit of 16384 cells a side; lod_factor forces one.
    nodata : as in :func:`load_dem`.
    """
    from pyproj import CRS

    cameras = list(cameras) if isinstance(cameras, (list, tuple)) else [cameras]
    name = os.fspath(path)
    check_max_distance(max_distance)
    crs, bounds = dem_extent(path, dem_crs)
    target = None
    if cameras and cameras[0].crs:
        try:
            target = CRS.from_user_input(cameras[0].crs)
        except Exception:
            target = None
    reproject_first = crs.is_geographic or (target is not None and not target.is_geographic
                                            and _crs_differs(target, crs))
    terrain = load_dem(path, dem_crs=dem_crs, crs=target, nodata=nodata) if reproject_first \
        else None
    full = terrain.bounds if terrain is not None else bounds
    views = [camera_view_bounds(c, full, max_distance) for c in cameras]
    views = [v for v in views if v is not None]
    if not views:
        raise DemError(f"{name}: the camera does not look at this DEM (its view lies outside "
                       "the DEM's bounds: check the CRS of the camera and DEM)")
    view = (min(v[0] for v in views), min(v[1] for v in views), max(v[2] for v in views),
            max(v[3] for v in views))
    if terrain is not None:
        return terrain.window(view)
    if not lod and lod_factor is None:
        return load_dem(path, dem_crs=dem_crs, bounds=view, max_cells=max_cells,
                        nodata=nodata)
    budget = None if memory_limit is None else max(1, memory_limit // 4 // DEM_BYTES_PER_CELL)
    return load_dem(path, dem_crs=dem_crs, bounds=view, max_cells=max_cells,
                    lod_cameras=cameras, lod_bound_px=lod_bound_px, lod_budget=budget,
                    lod_factor=lod_factor, nodata=nodata)


def check_max_distance(max_distance) -> None:
    """InputError unless max_distance is None or a positive finite number of metres."""
    if max_distance is not None and not (math.isfinite(max_distance) and max_distance > 0):
        from .errors import InputError

        raise InputError(f"the maximum distance must be a positive number of metres, got "
                         f"{max_distance}", input="max_distance")


#: void codes that are never heights: cells holding one of these, or a magnitude of at
#: least VOID_MAGNITUDE (a float32 fill such as -3.4e38), are missing data, whether or not
#: the file declares them (a file that declares none; a mosaic that declares -9999 and
#: holds -32768 from another source)
VOID_CODES = (-9999.0, -32767.0, -32768.0, -99999.0)
VOID_MAGNITUDE = 1e30


def _heights(data: np.ma.MaskedArray, nodata: float | None,
             name: str | None = None) -> np.ndarray:
    """float64 heights of a masked read, NaN for masked, non-finite and ``nodata``, and
    for the :data:`VOID_CODES` not masked already (with a warning once per file
    ``name`` and value)."""
    z = np.ma.filled(data.astype(np.float64), np.nan)
    bad = ~np.isfinite(z)
    if nodata is not None:
        bad |= z == float(nodata)
    void = ~bad & (np.isin(z, VOID_CODES) | (np.abs(z) >= VOID_MAGNITUDE))
    if void.any():
        _warn_void(z[void], name or "the DEM")
        bad |= void
    z[bad] = np.nan
    return z


def _warn_void(values: np.ndarray, name: str) -> None:
    """The one-line notice that void codes were taken as missing data (once per file
    and value)."""
    for value in np.unique(values):
        key = (name, float(value), "void")
        if key not in _suspects_warned:
            _suspects_warned.add(key)
            log.warning("%s: cells of %g taken as missing data (a common void code, "
                        "not declared as the file's nodata)", name, value)


#: suspect_nodata: a value held by at least this share of the window's edge cells...
SUSPECT_EDGE_SHARE = 0.25
#: ... and this many cells in all, lying farther than this share of the other cells'
#: height range outside it, is probably missing data
SUSPECT_GAP_SHARE = 0.5
SUSPECT_MIN_CELLS = 10
#: ... and at least this far (metres) from them: the sea at 0 beside a window of a coast
#: at 40-44 m (a calving front's GCPs) is plausible
SUSPECT_MIN_GAP_M = 100.0
_suspects_warned: set = set()


def suspect_nodata(heights: np.ndarray) -> tuple[float, int, float, float] | None:
    """A constant impossible value in a DEM that declares no nodata: (value, cells,
    lowest and highest other height) or None.

    The candidate is the commonest value of the grid's edge cells (where the missing
    data around a survey or a map sheet lies); it is suspect when it fills at least
    SUSPECT_EDGE_SHARE of the edges and SUSPECT_MIN_CELLS cells, and lies outside the
    range of the other heights by more than SUSPECT_GAP_SHARE of that range and
    SUSPECT_MIN_GAP_M (6,891 cells
    of exactly 0 around terrain of 2,000-4,150 m: yes; a lake at 1,200 m or the sea at 0
    next to a coast: no).
    """
    h = heights
    if h.ndim != 2 or min(h.shape) < 2:
        return None
    edges = np.concatenate([h[0], h[-1], h[1:-1, 0], h[1:-1, -1]])
    edges = edges[np.isfinite(edges)]
    if edges.size == 0:
        return None
    values, counts = np.unique(edges, return_counts=True)
    k = int(np.argmax(counts))
    value = float(values[k])
    if counts[k] < SUSPECT_EDGE_SHARE * edges.size:
        return None
    same = h == value
    n = int(np.count_nonzero(same))
    rest = h[~same & np.isfinite(h)]
    if n < SUSPECT_MIN_CELLS or rest.size == 0:
        return None
    lo, hi = float(rest.min()), float(rest.max())
    gap = max(lo - value, value - hi)
    if hi > lo and gap > max(SUSPECT_GAP_SHARE * (hi - lo), SUSPECT_MIN_GAP_M):
        return value, n, lo, hi
    return None


def _warn_suspect_nodata(heights: np.ndarray, name: str) -> None:
    """The one-line warning of :func:`suspect_nodata` (once per file and value)."""
    found = suspect_nodata(heights)
    if found is None or (name, found[0]) in _suspects_warned:
        return
    value, n, lo, hi = found
    _suspects_warned.add((name, value))
    log.warning("%s: %s cells hold exactly %g around terrain of %.0f to %.0f m and the file "
                "declares no nodata value; if they are missing data, declare it "
                "(--dem-nodata %g)", name, f"{n:,}", value, lo, hi, value)


def _read_chunks(src, window, rows: int, overlap: int = 0, nodata: float | None = None):
    """(row offset in the window, heights float64 with NaN holes) in chunks of rows (plus
    ``overlap`` rows of the next chunk)."""
    from rasterio.errors import RasterioIOError
    from rasterio.windows import Window

    for r in range(0, int(window.height), rows):
        h = min(rows + overlap, int(window.height) - r)
        win = Window(window.col_off, window.row_off + r, window.width, h)
        try:
            data = src.read(1, window=win, masked=True)
        except RasterioIOError as exc:
            text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise DemError(f"{src.name}: cannot read the DEM: the file is damaged or "
                           f"truncated ({text})") from None
        yield r, _heights(data, nodata, src.name)


class DemSampler:
    """Heights of a DEM at scattered points, reading only small windows around them.

    For calibration, where only GCP heights and the terrain around candidate cameras are
    needed: a national mosaic is never loaded whole. ``height_at`` has the semantics of
    :meth:`Terrain.height_at` (the triangulated surface; NaN outside or in holes). A DEM
    that must be reprojected (geographic, or ``crs`` differs) is loaded whole once.
    """

    #: a points' bounding box with more cells than this is read point by point
    MAX_WINDOW_CELLS = 4_000_000

    def __init__(self, path, dem_crs=None, crs=None, nodata: float | None = None):
        self.path = path
        self.dem_crs = dem_crs
        self.nodata = nodata
        file_crs, self.bounds = dem_extent(path, dem_crs)
        target = _parse_crs(crs, os.fspath(path)) if crs is not None else None
        self._whole = None
        if file_crs.is_geographic or (target is not None and _crs_differs(target, file_crs)):
            self._whole = load_dem(path, dem_crs=dem_crs, crs=target, nodata=nodata)
            self.crs = self._whole.crs
            self.bounds = self._whole.bounds  # in self.crs, as for a projected DEM
        else:
            self.crs = file_crs
            with open_dem(os.fspath(path)) as src:
                self._cell = (abs(src.transform.a), abs(src.transform.e))

    def height_at(self, x, y) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if self._whole is not None:
            return self._whole.height_at(x, y)
        out = np.full(x.shape, np.nan)
        left, bottom, right, top = self.bounds
        ok = np.isfinite(x) & np.isfinite(y) & (x >= left) & (x <= right) & (y >= bottom) \
            & (y <= top)
        if not ok.any():
            return out
        xs, ys = x[ok], y[ok]
        dx, dy = self._cell
        cells = (np.ptp(xs) / dx + 3) * (np.ptp(ys) / dy + 3)
        groups = [np.arange(xs.size)] if cells <= self.MAX_WINDOW_CELLS else \
            [np.array([i]) for i in range(xs.size)]
        vals = np.full(xs.size, np.nan)
        for g in groups:
            pad_x, pad_y = 2 * dx, 2 * dy
            b = (xs[g].min() - pad_x, ys[g].min() - pad_y, xs[g].max() + pad_x,
                 ys[g].max() + pad_y)
            try:
                window = load_dem(self.path, dem_crs=self.dem_crs, bounds=b,
                                  nodata=self.nodata)
            except DemError:
                continue  # no cells there (off the DEM or all nodata)
            vals[g] = window.height_at(xs[g], ys[g])
        out[ok] = vals
        return out


    @property
    def cell_size(self) -> tuple[float, float]:
        """(dx, dy) of the DEM's cells, metres."""
        if self._whole is not None:
            return (self._whole.dx, self._whole.dy)
        return self._cell

    def window_at(self, x: float, y: float, cells: int) -> Terrain | None:
        """The DEM around (x, y), ``cells`` cells each way (the whole DEM when it was
        loaded whole); None when no cell there holds data."""
        if self._whole is not None:
            return self._whole
        dx, dy = self._cell
        try:
            return load_dem(self.path, dem_crs=self.dem_crs, nodata=self.nodata,
                            bounds=(x - cells * dx, y - cells * dy, x + cells * dx,
                                    y + cells * dy))
        except DemError:  # no cells there
            return None

    def ground_at_camera(self, position) -> GroundAtCamera:
        """:func:`ground_at_camera` from a small window of the DEM around position."""
        window = self.window_at(float(position[0]), float(position[1]),
                                CLEARANCE_SEARCH_CELLS + 2)
        if window is None:
            nan = math.nan
            return GroundAtCamera(nan, nan, nan, max(self._cell), nan)
        return ground_at_camera(window, position)


def _crs_differs(a, b) -> bool:
    try:
        return not a.equals(b, ignore_axis_order=True)
    except TypeError:  # older pyproj
        return a != b


def _cell_window(bounds, transform, width: int, height: int, margin: int = 1):
    """The rasterio Window of the cells meeting bounds, grown by ``margin`` cells (so the
    triangles at its edge are complete), clipped to the raster; None when it is < 2x2."""
    from rasterio.windows import Window

    left, bottom, right, top = bounds
    x0, y0, dx, dy = transform.c, transform.f, transform.a, -transform.e
    c0 = max(0, int(math.floor((left - x0) / dx)) - margin)
    c1 = min(width, int(math.ceil((right - x0) / dx)) + margin)
    r0 = max(0, int(math.floor((y0 - top) / dy)) - margin)
    r1 = min(height, int(math.ceil((y0 - bottom) / dy)) + margin)
    if c1 - c0 < 2 or r1 - r0 < 2:
        return None
    return Window(c0, r0, c1 - c0, r1 - r0)


def reproject_terrain(terrain: Terrain, crs) -> Terrain:
    """Warp a terrain grid to another CRS (bilinear, NaN holes kept)."""
    from rasterio.warp import Resampling, calculate_default_transform, reproject

    rows, cols = terrain.shape
    transform, width, height = calculate_default_transform(
        terrain.crs.to_wkt(), crs.to_wkt(), cols, rows, *terrain.bounds)
    out = np.full((height, width), np.nan)
    reproject(terrain.heights, out, src_transform=terrain.transform,
              src_crs=terrain.crs.to_wkt(), src_nodata=np.nan, dst_transform=transform,
              dst_crs=crs.to_wkt(), dst_nodata=np.nan, resampling=Resampling.bilinear)
    return Terrain(out, transform.c, transform.f, transform.a, -transform.e, crs,
                   terrain.source)
