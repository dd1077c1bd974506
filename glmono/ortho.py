"""Orthophotos: the oblique photo resampled onto a map grid, only where the camera saw.

For every output cell the top-down pass (gl/topdown.py) takes the exact DEM surface point
at the cell centre, projects it into the photo with the full camera model, keeps it when
it is inside the frame and not occluded (its z_cam within the visibility tolerance of
the camera's depth map), and samples the photo there (nearest, bilinear, or area:
mipmaps with the cell's footprint in the photo, so distant terrain is averaged).

Output: a GeoTIFF in the DEM's CRS with the photo's colour bands in its sample type plus
an alpha band (0 = not seen: occluded, outside the frame, beyond --max-distance or no
DEM; the dtype's maximum = seen). Large grids are rendered tile by tile and written
window by window; every cell is computed from its global index, so tiles have no seams.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from .api import require_camera, require_path
from .camera import Camera
from .frustum import camera_view_bounds
from .grids import OutputGrid, aligned_grid
from .photo import Photo, PhotoFile, check_photo_size
from .progress import report
from .terrain import Terrain

log = logging.getLogger("glmono")

#: bytes of GL targets and read-back buffers per output cell of a tile
BYTES_PER_CELL = 64
DEFAULT_MEMORY = 4096 * 1024 * 1024
QUALITY_BANDS = ("distance_m", "incidence_deg", "pixel_ground_size_m")
#: grids up to this many columns render in strips of whole rows (one GL target wide:
#: 16384 texels of gl.topdown.PACK = 4 cells)
STRIP_MAX_WIDTH = 65536


@dataclass(frozen=True)
class Ortho:
    """An orthophoto in memory.

    data : (bands, rows, cols) in the photo's sample type (colour bands, no alpha).
    alpha : (rows, cols) bool, True = seen.
    grid : the OutputGrid; crs : pyproj CRS; band_names : names of the colour bands.
    quality : (3, rows, cols) float32 distance (m), incidence (deg), pixel ground size
        (m), NaN where not seen; or None.
    """

    data: np.ndarray
    alpha: np.ndarray
    grid: OutputGrid
    crs: object
    band_names: tuple[str, ...]
    quality: np.ndarray | None = None


def ortho_grid(camera: Camera, terrain: Terrain, *, res=None, bounds=None,
               max_distance: float | None = None, seen=None, scene=None,
               depth=None) -> OutputGrid:
    """The output grid: ``bounds`` or the bounding box of the DEM cells the camera sees.

    res : cell size (m), default the DEM's (then aligned to the DEM's grid).
    seen : (rows, cols) bool cells seen (viewshed.visible_cells), computed when None.
    scene, depth : an existing passes.Scene of ``terrain`` and topdown.DepthView of the
    camera to compute ``seen`` with (reused).
    Camera seeing nothing and no bounds: the wedge camera_view_bounds (empty output).
    """
    dem_grid = terrain.native_grid  # the file's own grid, also under a level of detail
    res = (dem_grid[2], dem_grid[3]) if res is None else res
    if bounds is None:
        if seen is None:
            from .viewshed import visible_cells

            seen = visible_cells(camera, terrain, max_distance=max_distance, scene=scene,
                                 depth=depth)
        rr, cc = np.nonzero(seen)
        if rr.size:
            xs, ys = terrain.cell_centres()
            bounds = (xs[cc.min()] - terrain.dx, ys[rr.max()] - terrain.dy,
                      xs[cc.max()] + terrain.dx, ys[rr.min()] + terrain.dy)
        else:
            log.warning("the camera sees no terrain (sky, or the DEM is not in view): the "
                        "orthophoto is empty (all transparent)")
            bounds = camera_view_bounds(camera, terrain.bounds, max_distance) or \
                terrain.bounds
    return aligned_grid(bounds, res, dem_grid)


def map_tile_for(memory_limit: int = DEFAULT_MEMORY, *,
                 photo: Photo | PhotoFile | None = None, terrain: Terrain | None = None,
                 resampling: str = "bilinear") -> int:
    """Output tile side in cells so that one tile's GL targets and read-back buffers fit
    what ``memory_limit`` (bytes, the whole run's budget) leaves after the photo (its
    array unless a PhotoFile, and the textures of every photo tile), its depth maps and
    the DEM texture; at least 256
    cells, at most the GL limit; a tile gets at most a quarter of the budget."""
    from .gl.passes import MAX_TILE

    used = 0
    if photo is not None:
        n = photo.size[0] * photo.size[1] * len(photo.band_names) * photo.dtype.itemsize
        used += photo.resident_bytes + int(n * (4 / 3 if resampling == "area" else 1.0)) \
            + 4 * photo.size[0] * photo.size[1]
    if terrain is not None:
        used += 24 * terrain.heights.size  # heights (float64) + the RG32F texture
    left = max(memory_limit - used, memory_limit // 8)
    if photo is not None and used > memory_limit:
        log.warning("the photo and DEM alone need %.1f GiB, more than the memory limit "
                    "(%.1f GiB)", used / 2 ** 30, memory_limit / 2 ** 30)
    side = int(math.sqrt(max(1, min(left, memory_limit // 4)) / BYTES_PER_CELL))
    return max(256, min(MAX_TILE, side)) // 8 * 8


def _scale(values: np.ndarray, dtype: np.dtype) -> np.ndarray:
    if values.dtype == dtype:  # rendered in the photo's own type already (8-bit)
        return values
    if dtype.kind == "u":
        top = np.iinfo(dtype).max
        return np.clip(np.rint(values * top), 0, top).astype(dtype)
    return values.astype(dtype)


def ortho_windows(grid: OutputGrid, map_tile: int | None = None) -> list:
    """The windows (col0, row0, w, h) the orthophoto of ``grid`` is rendered in: strips
    of whole rows of about map_tile**2 cells (default map_tile_for()), which read back
    straight into band-planar arrays; squares of map_tile for grids wider than one GL
    target (STRIP_MAX_WIDTH)."""
    from .gl.passes import MAX_TILE

    map_tile = map_tile or map_tile_for()
    if grid.width > STRIP_MAX_WIDTH:
        return list(grid.tiles(map_tile))
    return list(grid.strips(map_tile * map_tile, MAX_TILE))


def _ortho_tiles(photo: Photo, camera: Camera, terrain: Terrain, grid: OutputGrid,
                 resampling: str, max_distance, quality: bool, map_tile, progress, scene,
                 photo_tile, data: np.ndarray | None = None, seen: np.ndarray | None = None,
                 depth=None):
    """Render ``grid`` window by window (:func:`ortho_windows`); yields (window, data,
    seen, photo_alpha, quality): data (colour bands, h, w) in the photo dtype, seen (h, w)
    bool, photo_alpha (h, w) the photo's own alpha band where seen (0 elsewhere) or None,
    quality (3, h, w) float32 NaN where not seen, or None.

    data, seen : optional arrays for the whole grid ((bands, rows, cols) photo dtype and
    (rows, cols) bool) that windows are rendered into (whole-row windows of 8-bit photos
    read straight into them); the yielded data and seen are then views of them.
    depth : an existing topdown.DepthView of the camera over ``scene``, made with the
    photo tile layout (reused, not released).
    """
    import contextlib

    from .gl.passes import scene_for
    from .gl.topdown import DepthView, TopDownPass, photo_tile_layout

    check_photo_size(photo, camera.image_size)
    n = photo.color_bands
    dtype = photo.dtype
    windows = ortho_windows(grid, map_tile)
    report(progress, 0, len(windows))
    layout = photo_tile_layout(*camera.image_size, photo_tile)
    with contextlib.ExitStack() as stack:
        scene = stack.enter_context(scene_for(terrain, camera.center, scene))
        if depth is None:
            depth = stack.enter_context(DepthView(scene, camera, layout))
        td = stack.enter_context(TopDownPass(scene, camera, depth, photo, resampling,
                                             max_distance, quality=quality))
        direct = td.band_dtype == dtype  # bands read back in the photo's own type
        for window in windows:
            c0, r0, w, h = window
            rows = (slice(r0, r0 + h), slice(c0, c0 + w))
            whole_rows = c0 == 0 and w == grid.width
            d = data[(slice(None),) + rows] if data is not None else np.empty((n, h, w), dtype)
            s = seen[rows] if seen is not None and whole_rows else None
            outs = [d[b] if direct and d[b].flags.c_contiguous else None for b in range(n)]
            tile = td.render(grid, window, outs + [None] * (td.bands - n), s)
            for b in range(n):
                if tile.bands[b] is not outs[b]:
                    d[b] = _scale(tile.bands[b], dtype)
            if seen is not None and s is None:
                seen[rows] = tile.seen
            palpha = _scale(tile.bands[n], dtype) if photo.has_alpha else None
            q = None
            if quality:
                q = np.where(tile.seen[None], tile.quality,
                             np.nan).astype(np.float32)
            vis = tile.seen
            del tile  # not kept alive while the next window renders
            report(progress, 1, len(windows))
            yield window, d, vis, palpha, q
            del d, vis, palpha, q


def iter_ortho(camera: Camera, terrain: Terrain, photo: Photo, *, grid: OutputGrid,
               resampling: str = "bilinear", max_distance: float | None = None,
               quality: bool = False, map_tile: int | None = None, progress=None,
               scene=None, photo_tile: int | None = None, depth=None):
    """Render ``grid`` window by window (:func:`ortho_windows` of ``map_tile``); yields
    (window, data, alpha, quality). progress : a glmono.progress.Progress in windows.

    scene : an existing passes.Scene of ``terrain`` made with the camera's centre as its
    origin (``Scene.create(terrain, origin=camera.center)``); reused, not released.
    depth : an existing topdown.DepthView of the camera over ``scene`` made with the photo
    tile layout of ``photo_tile``; reused, not released.

    window : (col0, row0, w, h); data : (bands, h, w) photo dtype; alpha : (h, w) in the
    photo dtype (0 or its maximum: 1.0 for float photos; times the photo's own alpha
    when it has one); quality : (3, h, w) float32 or None.
    photo_tile : photo tile side (gl.topdown.photo_tile_layout); None = one tile when the
    photo fits a GL texture (16384 px), else the largest tiles. Tiled and untiled give the
    same orthophoto (area sampling: up to footprints of PHOTO_TILE_MARGIN photo pixels).
    """
    require_camera(camera, "iter_ortho(camera, terrain, photo, *, grid, ...)")
    dtype = photo.dtype
    amax = np.iinfo(dtype).max if dtype.kind == "u" else 1.0
    for window, data, seen, palpha, q in _ortho_tiles(
            photo, camera, terrain, grid, resampling, max_distance, quality, map_tile,
            progress, scene, photo_tile, depth=depth):
        if palpha is not None:
            alpha = palpha
        else:  # (no int64 temporaries: this runs on every output cell)
            alpha = seen.astype(dtype)
            alpha *= amax
        del seen
        yield window, data, alpha, q
        del data, alpha, q


def _scene_and_depth(stack, photo: Photo, camera: Camera, terrain: Terrain, scene,
                     photo_tile: int | None):
    """(scene, depth): ``scene`` (a new passes.Scene when None) and one topdown.DepthView
    of the camera with the photo tile layout, for the default extent and the rendering;
    what is made here is released by ``stack`` (a contextlib.ExitStack). The photo's
    size is checked first (before the depth map is computed)."""
    from .gl.passes import scene_for
    from .gl.topdown import DepthView, photo_tile_layout

    check_photo_size(photo, camera.image_size)
    scene = stack.enter_context(scene_for(terrain, camera.center, scene))
    depth = stack.enter_context(DepthView(
        scene, camera, photo_tile_layout(*camera.image_size, photo_tile)))
    return scene, depth


def orthorectify(camera: Camera, terrain: Terrain, photo: Photo, *, res=None, bounds=None,
                 max_distance: float | None = None, resampling: str = "bilinear",
                 quality: bool = False, map_tile: int | None = None,
                 photo_tile: int | None = None) -> Ortho:
    """The orthophoto of ``photo`` in memory (see module docstring and :class:`Ortho`).

    res, bounds, max_distance : the output grid (:func:`ortho_grid`); resampling :
    "nearest", "bilinear" or "area"; quality : add the quality bands; map_tile : output
    window side in cells (:func:`ortho_windows`), photo_tile : photo texture tile side in
    pixels (:func:`iter_ortho`): neither changes the result.
    """
    import contextlib

    require_camera(camera, "orthorectify(camera, terrain, photo, *, res, bounds, ...)")
    with contextlib.ExitStack() as stack:
        scene, depth = _scene_and_depth(stack, photo, camera, terrain, None, photo_tile)
        grid = ortho_grid(camera, terrain, res=res, bounds=bounds,
                          max_distance=max_distance, scene=scene, depth=depth)
        # every cell is written by exactly one window
        data = np.empty((photo.color_bands, grid.height, grid.width), photo.dtype)
        alpha = np.empty((grid.height, grid.width), bool)
        qual = np.full((3, grid.height, grid.width), np.nan, np.float32) if quality \
            else None
        for (c0, r0, w, h), _, seen, palpha, q in _ortho_tiles(
                photo, camera, terrain, grid, resampling, max_distance, quality,
                map_tile, None, scene, photo_tile, data=data, seen=alpha, depth=depth):
            if palpha is not None:
                seen &= palpha > 0
            if q is not None:
                qual[:, r0:r0 + h, c0:c0 + w] = q
    return Ortho(data, alpha, grid, terrain.crs, photo.band_names[:photo.color_bands], qual)


def _profile(grid: OutputGrid, crs, count: int, dtype) -> dict:
    from rasterio.crs import CRS as RioCRS

    from .io import GTIFF_OPTIONS

    dtype = np.dtype(dtype)
    return dict(GTIFF_OPTIONS, width=grid.width, height=grid.height, count=count,
                dtype=dtype.name, crs=RioCRS.from_wkt(crs.to_wkt()) if crs else None,
                transform=grid.transform)


def write_ortho(path, camera: Camera, terrain: Terrain, photo: Photo, *, res=None,
                bounds=None, max_distance: float | None = None,
                resampling: str = "bilinear", quality_path=None, cog: bool = False,
                overwrite: bool = False, map_tile: int | None = None,
                progress=None, photo_tile: int | None = None,
                grid: OutputGrid | None = None, scene=None, source=None) -> OutputGrid:
    """Render and write the orthophoto (and the quality raster) window by window.

    Both files are written to temporary names and renamed at the end (nothing is left
    behind on error). cog : write a Cloud Optimized GeoTIFF (GDAL's COG driver, with
    overviews). progress : a glmono.progress.Progress in output windows. Other options
    as :func:`orthorectify`. Returns the grid.
    grid : the output grid when already known (else :func:`ortho_grid`); scene : a Scene
    to reuse (see :func:`iter_ortho`); source : callable(grid, quality, progress) yielding
    what :func:`iter_ortho` yields, in its place (the batch time-lapse path).
    """
    import contextlib

    import rasterio
    from rasterio.enums import ColorInterp

    from .ground import resolve_clearance
    from .io import atomic_path, check_output
    from .lookup import clearance_tag

    require_path(path, "write_ortho(path, camera, terrain, photo, *, res, ...)")
    require_camera(camera, "write_ortho(path, camera, terrain, photo, *, res, ...)")
    check_output(path, overwrite)
    if quality_path is not None:
        check_output(quality_path, overwrite)
    with contextlib.ExitStack() as stack:
        depth = None
        if source is None:
            scene, depth = _scene_and_depth(stack, photo, camera, terrain, scene, photo_tile)
        grid = grid or ortho_grid(camera, terrain, res=res, bounds=bounds,
                                  max_distance=max_distance, scene=scene, depth=depth)
        if source is None:
            def source(grid, quality, progress):
                return iter_ortho(camera, terrain, photo, grid=grid, resampling=resampling,
                                  max_distance=max_distance, quality=quality,
                                  map_tile=map_tile, progress=progress, scene=scene,
                                  photo_tile=photo_tile, depth=depth)
        n = photo.color_bands
        names = photo.band_names[:n]
        ci = [getattr(ColorInterp, b) for b in names] + [ColorInterp.alpha]
        tmp = stack.enter_context(atomic_path(path, overwrite=overwrite))
        plain = tmp.with_name(tmp.stem + ".plain.tif") if cog else tmp
        if cog:
            stack.callback(lambda: plain.unlink(missing_ok=True))
        qtmp = None
        if quality_path is not None:
            qtmp = stack.enter_context(atomic_path(quality_path, overwrite=overwrite))
        profile = _profile(grid, terrain.crs, n + 1, photo.dtype)
        if n == 3:
            profile["photometric"] = "RGB"
        with rasterio.open(plain, "w", **profile) as dst:
            dst.colorinterp = ci
            for i, b in enumerate(names + ("alpha",)):
                dst.set_band_description(i + 1, b)
            dst.update_tags(GLMONO_PRODUCT="ortho", GLMONO_RESAMPLING=resampling,
                            GLMONO_CLEARANCE=clearance_tag(resolve_clearance(camera, terrain)))
            qdst = None
            if qtmp is not None:
                qdst = stack.enter_context(rasterio.open(
                    qtmp, "w", nodata=np.nan, **_profile(grid, terrain.crs, 3, np.float32)))
                for i, b in enumerate(QUALITY_BANDS):
                    qdst.set_band_description(i + 1, b)
                qdst.update_tags(GLMONO_PRODUCT="ortho-quality")
            seen_any = False
            for (c0, r0, w, h), d, a, q in source(grid, qdst is not None, progress):
                win = rasterio.windows.Window(c0, r0, w, h)
                dst.write(d, indexes=list(range(1, n + 1)), window=win)
                dst.write(a, indexes=n + 1, window=win)
                seen_any = seen_any or bool(a.any())
                if qdst is not None:
                    qdst.write(q, window=win)
            if qdst is not None:
                qdst.close()
        if not seen_any and bounds is not None:
            log.warning("%s: no cell of the orthophoto is seen by the camera", path)
        if cog:
            from rasterio.shutil import copy as rio_copy

            rio_copy(plain, tmp, driver="COG", COMPRESS="DEFLATE", BIGTIFF="IF_SAFER",
                     NUM_THREADS="ALL_CPUS")
    return grid
