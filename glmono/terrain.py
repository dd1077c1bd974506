"""DEMs: reading with rasterio (window, nodata, CRS) and the triangulated surface.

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

import contextlib
import dataclasses
import logging
import math
import os
from dataclasses import dataclass

import numpy as np

from .errors import DemError

log = logging.getLogger("glmono")

#: default LOD error bound: a decimated DEM moves no surface point by more than this in
#: the photo (pixels, by reprojection)
LOD_BOUND_PX = 0.25
#: a level of detail keeps at least this many cells a side
LOD_MIN_CELLS = 16
#: decimation factors tried (powers of two)
LOD_FACTORS = (1, 2, 4, 8, 16, 32, 64)
#: bytes per DEM cell on the way to the GL side (float64 heights, float32 pair, texture)
DEM_BYTES_PER_CELL = 32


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


#: the patch of DEM centres standing above a camera is searched this many cells around it
#: (its own ground; farther up a hillside behind it is terrain it may look at)
CLEARANCE_SEARCH_CELLS = 2


@dataclass(frozen=True)
class GroundAtCamera:
    """The DEM surface at a camera's own position, its uncertainty there, and how far
    the camera stands above it (see :func:`ground_at_camera`).

    A coarse or smoothed DEM flattens summits, ridges and roofs, where cameras stand: its
    surface at the camera can lie metres above the real viewpoint. All values in metres.

    Attributes
    ----------
    surface : height of the triangulated surface at the camera's (x, y); NaN off the DEM.
    above : camera height minus surface (negative = the camera is under the surface).
    relief : max - min of the 3x3 cell centres around the centre nearest the camera.
    cell_size : the DEM's cell size there (the larger of dx, dy).
    uncertainty : the surface's own uncertainty at the camera: relief / 2, the height
        change across one cell at the local slope (the 3x3 centres span two cells; the
        true ground can stand anywhere between two centres a cell apart).
    clearance : default clearance radius (horizontal metres, Camera.clearance) for the
        products: 0 unless the camera is doubtful (under the surface, or above it by less
        than its uncertainty) AND cell centres next to it stand above it; then the
        distance to the farthest centre of the 8-connected patch of centres above the
        camera that touches its cell (searched CLEARANCE_SEARCH_CELLS cells around) plus
        half a cell, so that every triangle touching the patch is ignored.
    """

    surface: float
    above: float
    relief: float
    cell_size: float
    uncertainty: float
    clearance: float = 0.0

    @property
    def on_dem(self) -> bool:
        return bool(np.isfinite(self.surface))

    @property
    def under(self) -> bool:
        """The camera is under the DEM's surface at its own position."""
        return self.on_dem and self.above < 0

    @property
    def doubtful(self) -> bool:
        """Under the surface, or above it by less than the surface's uncertainty there."""
        return self.on_dem and self.above < self.uncertainty

    def warning(self, what: str = "the camera") -> str | None:
        """One line for a doubtful camera (None otherwise), with the numbers."""
        if not self.doubtful:
            return None
        where = (f"{-self.above:.1f} m under the DEM's surface" if self.under else
                 f"only {self.above:.1f} m above the DEM's surface")
        return (f"{what} is {where} at its own position (surface {self.surface:.1f} m; "
                f"the {self.cell_size:g} m cells around it span {self.relief:.1f} m of "
                f"relief, so the surface there is uncertain by ~{self.uncertainty:.1f} m)")

    def to_dict(self) -> dict:
        """JSON-ready numbers (NaN -> None)."""
        def num(v):
            return None if not np.isfinite(v) else round(float(v), 3)

        return {"surface": num(self.surface), "above": num(self.above),
                "relief": num(self.relief), "cell_size": num(self.cell_size),
                "uncertainty": num(self.uncertainty), "clearance": num(self.clearance)}


#: a camera under the DEM's surface by more than this AND more than the relief of the cells
#: around it is an error (a wrong height, datum or CRS), not the DEM's resolution
UNDER_TERRAIN_TOLERANCE_M = 10.0


def camera_ground(terrain, camera) -> GroundAtCamera | None:
    """:func:`ground_at_camera` of a camera over a :class:`Terrain` or a
    :class:`DemSampler`; None for other height sources (no grid)."""
    if isinstance(terrain, Terrain):
        return ground_at_camera(terrain, camera.position)
    if isinstance(terrain, DemSampler):
        return terrain.ground_at_camera(camera.position)
    return None


def resolve_clearance(camera, terrain: Terrain) -> float:
    """The clearance (metres) the render passes use for ``camera`` over ``terrain``:
    camera.clearance, or when it is None the default of :func:`ground_at_camera`."""
    if camera.clearance is not None:
        return float(camera.clearance)
    return ground_at_camera(terrain, camera.position).clearance


def check_camera_ground(terrain, camera, name: str = "camera",
                        dem: str | None = None) -> GroundAtCamera | None:
    """Check a camera against the DEM surface at its own position.

    Logs a warning with the numbers when the camera is doubtful (under the surface, or
    above it by less than its uncertainty) and the clearance the products use then;
    CameraError when it is more than UNDER_TERRAIN_TOLERANCE_M and the relief of the
    cells around it under the surface (a wrong height or CRS, not the DEM's resolution).
    Returns the :class:`GroundAtCamera` (None when ``terrain`` has no grid).
    """
    ground = camera_ground(terrain, camera)
    if ground is None or not ground.doubtful:
        return ground
    if -ground.above > max(UNDER_TERRAIN_TOLERANCE_M, ground.relief):
        from .errors import CameraError

        raise CameraError(f"{name}: the camera is {-ground.above:.1f} m under the terrain of "
                          f"{dem or getattr(terrain, 'source', 'the DEM')} (more than the "
                          f"{ground.relief:.1f} m of relief of the cells around it: check "
                          "its height and CRS)", input="camera")
    clearance = camera.clearance if camera.clearance is not None else ground.clearance
    if clearance > 0:
        effect = f"; the products ignore the DEM within {clearance:.1f} m of it (the clearance)"
    elif ground.under:
        effect = "; with no clearance the products see the inside of the DEM's surface there"
    else:
        effect = ""
    log.warning("%s: %s%s", name, ground.warning(), effect)
    return ground


def ground_at_camera(terrain: Terrain, position) -> GroundAtCamera:
    """The DEM surface at ``position`` (x, y, z world metres) and its uncertainty there.

    terrain : a :class:`Terrain` holding the cells around the position (a window is
    enough: the 3x3 centres around it, and :data:`CLEARANCE_SEARCH_CELLS` around for the
    clearance). Off the DEM everything is NaN and the clearance 0.
    """
    x, y, z = (float(v) for v in position[:3])
    cell = float(max(terrain.dx, terrain.dy))
    surface = float(terrain.height_at(np.array([x]), np.array([y]))[0])
    c = int(round((x - terrain.x0) / terrain.dx - 0.5))
    r = int(round((terrain.y0 - y) / terrain.dy - 0.5))
    H = terrain.heights
    near = H[max(0, r - 1):max(0, r + 2), max(0, c - 1):max(0, c + 2)]
    near = near[np.isfinite(near)] if near.size else near
    if not np.isfinite(surface) or near.size == 0:
        nan = math.nan
        return GroundAtCamera(surface=nan, above=nan, relief=nan, cell_size=cell,
                              uncertainty=nan)
    relief = float(near.max() - near.min())
    ground = GroundAtCamera(surface=surface, above=z - surface, relief=relief,
                            cell_size=cell, uncertainty=0.5 * relief)
    if not ground.doubtful:
        return ground
    return dataclasses.replace(ground, clearance=_patch_above(terrain, x, y, z, r, c))


def _patch_above(terrain: Terrain, x: float, y: float, z: float, r: int, c: int) -> float:
    """Clearance radius: farthest centre of the 8-connected patch of centres above ``z``
    around the camera (seeded by the centres of its block), plus half a cell; 0 when no
    centre there stands above the camera."""
    from scipy import ndimage

    n = CLEARANCE_SEARCH_CELLS
    rows, cols = terrain.shape
    r0, r1 = max(0, r - n), min(rows, r + n + 1)
    c0, c1 = max(0, c - n), min(cols, c + n + 1)
    above = np.nan_to_num(terrain.heights[r0:r1, c0:c1], nan=-np.inf) > z
    labels, _ = ndimage.label(above, structure=np.ones((3, 3), bool))
    fr = (terrain.y0 - y) / terrain.dy - 0.5 - r0
    fc = (x - terrain.x0) / terrain.dx - 0.5 - c0
    seeds = {int(labels[i, j]) for i in (math.floor(fr), math.floor(fr) + 1)
             for j in (math.floor(fc), math.floor(fc) + 1)
             if 0 <= i < labels.shape[0] and 0 <= j < labels.shape[1] and labels[i, j]}
    if not seeds:
        return 0.0
    ii, jj = np.nonzero(np.isin(labels, list(seeds)))
    cx = terrain.x0 + (jj + c0 + 0.5) * terrain.dx
    cy = terrain.y0 - (ii + r0 + 0.5) * terrain.dy
    return float(np.hypot(cx - x, cy - y).max() + 0.5 * max(terrain.dx, terrain.dy))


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
        heights = _heights(data, nodata)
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

        lon0, lat0, lon1, lat1 = (terrain.bounds[0], terrain.bounds[1], terrain.bounds[2],
                                  terrain.bounds[3])
        info = query_utm_crs_info(datum_name="WGS 84", area_of_interest=AreaOfInterest(
            lon0, lat0, lon1, lat1))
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


def _heights(data: np.ma.MaskedArray, nodata: float | None) -> np.ndarray:
    """float64 heights of a masked read, NaN for masked, non-finite and ``nodata``."""
    z = np.ma.filled(data.astype(np.float64), np.nan)
    bad = ~np.isfinite(z)
    if nodata is not None:
        bad |= z == float(nodata)
    z[bad] = np.nan
    return z


#: suspect_nodata: a value held by at least this share of the window's edge cells...
SUSPECT_EDGE_SHARE = 0.25
#: ... and this many cells in all, lying farther than this share of the other cells'
#: height range outside it, is probably missing data
SUSPECT_GAP_SHARE = 0.5
SUSPECT_MIN_CELLS = 10
_suspects_warned: set = set()


def suspect_nodata(heights: np.ndarray) -> tuple[float, int, float, float] | None:
    """A constant impossible value in a DEM that declares no nodata: (value, cells,
    lowest and highest other height) or None.

    The candidate is the commonest value of the grid's edge cells (where the missing
    data around a survey or a map sheet lies); it is suspect when it fills at least
    SUSPECT_EDGE_SHARE of the edges and SUSPECT_MIN_CELLS cells, and lies outside the
    range of the other heights by more than SUSPECT_GAP_SHARE of that range (6,891 cells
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
    if hi > lo and gap > SUSPECT_GAP_SHARE * (hi - lo):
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
        yield r, _heights(data, nodata)


def lod_errors(z: np.ndarray, x0: float, y0: float, dx: float, dy: float, cameras,
               factors=LOD_FACTORS) -> dict[int, float]:
    """Upper bound (pixels) of how far decimating the heights ``z`` (a chunk of rows whose
    top-left corner is x0, y0) by each factor k moves a surface point in any camera.

    The decimated mesh takes every k-th centre; its triangles' diagonals run along the
    fine diagonals, so the two meshes differ most at fine vertices: dz = the largest
    |fine height - coarse mesh height| over the fine vertices of each coarse cell (exact).
    Seen at depth z_cam, a vertical move dz shifts a point in the photo by at most
    f * dz * sqrt(1 + r^2) / z_cam times the slope of the distortion (r = normalized
    radius; z_cam taken at the near corner of the cell). Cells outside every camera's
    frame (with their projected size as margin) do not count; a cell reaching the
    camera's own plane rejects k. Returns {k: px}; consecutive chunks must overlap by one
    row (the coarse cells of a chunk end at its last row).
    """
    out = {}
    rows, cols = z.shape
    for k in factors:
        rc, cc = (rows - 1) // k, (cols - 1) // k
        if k == 1 or rc < 1 or cc < 1:
            out[k] = 0.0
            continue
        Z = z[:rc * k + 1, :cc * k + 1]
        Zc = Z[::k, ::k]
        z00, z01 = Zc[:-1, :-1, None, None], Zc[:-1, 1:, None, None]
        z10, z11 = Zc[1:, :-1, None, None], Zc[1:, 1:, None, None]
        t = np.arange(k) / k
        b = t[None, :, None, None].transpose(0, 2, 1, 3)  # (1, 1, k, 1) down, per row
        a = t[None, None, None, :]                         # (1, 1, 1, k) east, per col
        lower = z00 + b * (z10 - z00) + a * (z11 - z10)
        upper = z00 + a * (z01 - z00) + b * (z11 - z01)
        coarse = np.where(b >= a, lower, upper)            # (rc, cc, k, k)
        fine = Z[:rc * k, :cc * k].reshape(rc, k, cc, k).transpose(0, 2, 1, 3)
        with np.errstate(all="ignore"), _quiet_nan():
            dz = np.nanmax(np.abs(fine - coarse), axis=(2, 3))
            top = np.nanmax(fine, axis=(2, 3))
            bot = np.nanmin(fine, axis=(2, 3))
        del lower, upper, coarse
        ok = np.isfinite(dz) & (dz > 0)
        if not ok.any():
            out[k] = 0.0
            continue
        rr, cc_ = np.nonzero(ok)
        xs = x0 + (cc_ * k + 0.5 * k + 0.5) * dx
        ys = y0 - (rr * k + 0.5 * k + 0.5) * dy
        zc = 0.5 * (top[ok] + bot[ok])
        d = dz[ok]
        half = k * max(dx, dy) + 0.5 * (top[ok] - bot[ok]) + d
        worst = 0.0
        for cam in cameras:
            W, H = cam.image_size
            uv, depth = cam.project(np.stack([xs, ys, zc], 1), return_depth=True)
            zmin = depth - half
            fmax = max(cam.f, cam.focal_y)
            with np.errstate(all="ignore"):
                margin = fmax * half / np.maximum(zmin, 1e-9)
                inside = (uv[:, 0] >= -0.5 - margin) & (uv[:, 0] <= W - 0.5 + margin) \
                    & (uv[:, 1] >= -0.5 - margin) & (uv[:, 1] <= H - 0.5 + margin)
            near = depth + half > 0  # not wholly behind the camera
            if np.any(near & (zmin <= 0)):
                worst = math.inf
                break
            sel = inside & (zmin > 0)
            if not sel.any():
                continue
            xn = (np.clip(uv[sel, 0], -0.5, W - 0.5) - cam.cx) / cam.f
            yn = (np.clip(uv[sel, 1], -0.5, H - 0.5) - cam.cy) / cam.focal_y
            r2 = xn * xn + yn * yn
            slope = 1.0 + 3 * abs(cam.k1) * r2 + 5 * abs(cam.k2) * r2 ** 2 \
                + 7 * abs(cam.k3) * r2 ** 3 + 6 * (abs(cam.p1) + abs(cam.p2)) * np.sqrt(r2)
            px = fmax * d[sel] * np.sqrt(1.0 + r2) * slope / zmin[sel]
            worst = max(worst, float(px.max()))
        out[k] = worst
    return out


@contextlib.contextmanager
def _quiet_nan():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


def choose_lod(errors: dict[int, float], shape, bound_px: float | None,
               budget_cells: int | None) -> tuple[int, float]:
    """The decimation factor: the largest whose error bound is <= bound_px (None = no LOD
    by error), but at least the smallest that fits budget_cells and the GL size limit.
    Returns (k, its error bound in pixels)."""
    from .gl.passes import MAX_TILE

    rows, cols = shape
    need = 1
    for k in LOD_FACTORS:
        need = k
        cells = (-(-rows // k)) * (-(-cols // k))
        fits = (budget_cells is None or cells <= budget_cells) and \
            -(-rows // k) <= MAX_TILE and -(-cols // k) <= MAX_TILE
        if fits:
            break
    k = need
    if bound_px is not None:
        for f in LOD_FACTORS:
            if f > k and errors.get(f, math.inf) <= bound_px:
                k = f
    return k, errors.get(k, math.inf)


def _read_lod(src, name, window, crs, cameras, bound_px, budget_cells, forced,
              nodata=None) -> Terrain:
    """Read ``window`` decimated by the LOD factor (forced, or chosen by choose_lod)."""
    t = src.window_transform(window)
    x0, y0, dx, dy = t.c, t.f, t.a, -t.e
    rows, cols = int(window.height), int(window.width)
    chunk = max(64, (1 << 22) // max(1, cols) // 64 * 64)  # ~4 M cells a chunk
    cams = list(cameras) if isinstance(cameras, (list, tuple)) else \
        ([cameras] if cameras is not None else [])
    if forced is not None:
        k, err = int(forced), math.nan
        if cams:
            errors = {}
            for r, z in _read_chunks(src, window, chunk, overlap=1, nodata=nodata):
                e = lod_errors(z, x0, y0 - r * dy, dx, dy, cams, (k,))
                errors[k] = max(errors.get(k, 0.0), e[k])
            err = errors[k]
    else:
        errors = dict.fromkeys(LOD_FACTORS, 0.0)
        cand = LOD_FACTORS if bound_px is not None else ()
        if cand and rows * cols > 4:
            valid = False
            for r, z in _read_chunks(src, window, chunk, overlap=1, nodata=nodata):
                valid = valid or bool(np.isfinite(z).any())
                e = lod_errors(z, x0, y0 - r * dy, dx, dy, cams, cand)
                for f in cand:
                    errors[f] = max(errors[f], e[f])
            if not valid:
                raise DemError(f"{name}: the DEM holds no valid heights (all nodata)")
            # keep at least LOD_MIN_CELLS coarse cells a side
            for f in cand:
                if -(-min(rows, cols) // f) < LOD_MIN_CELLS:
                    errors[f] = math.inf
        k, err = choose_lod(errors, (rows, cols), bound_px, budget_cells)
    if k == 1:
        heights = np.full((rows, cols), np.nan)
        for r, z in _read_chunks(src, window, chunk, nodata=nodata):
            heights[r:r + z.shape[0]] = z
        return Terrain(heights, x0, y0, dx, dy, crs, name)
    # every k-th centre, from the window's first: coarse centre i = fine centre i * k
    R, C = -(-rows // k), -(-cols // k)
    heights = np.full((R, C), np.nan)
    step = chunk // k * k or k
    for r, z in _read_chunks(src, window, step, nodata=nodata):
        sub = z[::k, ::k]
        heights[r // k:r // k + sub.shape[0]] = sub
    if bound_px is not None and err > bound_px:
        log.warning("%s: DEM window of %dx%d cells decimated by %d to fit the memory budget "
                    "and the GL limit; surface points move by up to %.2g px in the photo "
                    "(more than the %.2g px bound)", name, cols, rows, k, err, bound_px)
    else:
        log.info("%s: DEM window of %dx%d cells read at level of detail 1/%d (%dx%d cells; "
                 "surface moves <= %.3g px in the photo)", name, cols, rows, k, C, R, err)
    return Terrain(heights, x0 + 0.5 * dx - 0.5 * k * dx, y0 - 0.5 * dy + 0.5 * k * dy,
                   k * dx, k * dy, crs, name, k, (x0, y0, dx, dy), float(err))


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
