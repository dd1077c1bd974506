"""Viewsheds: which DEM cells a camera sees inside its photo frame.

A cell is seen when its centre (a vertex of the DEM surface, at the cell's own height)
projects inside the photo frame and its z_cam is within the visibility tolerance of the
camera's depth map (gl/topdown.py). Output on the DEM grid: uint8, 1 = seen, 0 = not,
255 = no DEM (the nodata value).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import numpy as np

from .camera import Camera
from .grids import OutputGrid
from .progress import report
from .terrain import Terrain

log = logging.getLogger("glmono")

NODATA = 255


def visible_cells(camera: Camera, terrain: Terrain, *, max_distance: float | None = None,
                  scene=None, depth=None, map_tile: int = 4096) -> np.ndarray:
    """(rows, cols) bool on the terrain grid: cell centre seen inside the photo frame.

    scene, depth : an existing passes.Scene of ``terrain`` and topdown.DepthView of the
    camera (reused when given). map_tile : the side (cells) of the windows rendered at
    once, as glmono.ortho.ortho_windows (the result does not depend on it).
    """
    from .gl.passes import MAX_TILE, scene_for
    from .gl.topdown import DepthView, TopDownPass

    rows, cols = terrain.shape
    grid = OutputGrid(terrain.x0, terrain.y0, terrain.dx, terrain.dy, cols, rows)
    own_depth = depth is None
    with scene_for(terrain, camera.center, scene) as scene:
        depth = depth or DepthView(scene, camera)
        out = np.zeros((rows, cols), bool)
        try:
            with TopDownPass(scene, camera, depth, max_distance=max_distance) as td:
                for c0, r0, w, h in grid.strips(map_tile * map_tile, MAX_TILE):
                    td.render(grid, (c0, r0, w, h), out_seen=out[r0:r0 + h])
        finally:
            if own_depth:
                depth.release()
    return out


def viewshed(camera: Camera, terrain: Terrain, *,
             max_distance: float | None = None) -> np.ndarray:
    """uint8 (rows, cols) on the terrain grid: 1 seen, 0 not, 255 no DEM."""
    out = visible_cells(camera, terrain, max_distance=max_distance).astype(np.uint8)
    out[~np.isfinite(terrain.heights)] = NODATA
    return out


@dataclass(frozen=True)
class Viewshed:
    """A (shared) viewshed on a DEM grid.

    data : uint8 (rows, cols), 1 = seen (by every camera), 0 = not, 255 = no DEM;
    grid : the OutputGrid (the DEM's cells); crs : pyproj CRS; clearances : each
    camera's clearance (metres) the products used.
    """

    data: np.ndarray
    grid: OutputGrid
    crs: object
    clearances: tuple[float, ...]

    @property
    def seen(self) -> np.ndarray:
        """(rows, cols) bool: seen."""
        return self.data == 1

    @property
    def cameras(self) -> int:
        return len(self.clearances)


def shared_viewshed(cameras: list[Camera], dem_path, *, dem_crs=None,
                    max_distance: float | None = None, terrains=None, scenes=None,
                    progress=None, dem_nodata: float | None = None) -> Viewshed:
    """The (shared) viewshed of ``cameras`` on the DEM file's grid.

    With several cameras a cell is 1 when every camera sees it. The result covers the
    whole DEM grid (each camera's DEM window is read around what it can see); cells
    outside every window are 0, DEM nodata is 255. A DEM in a geographic CRS is
    reprojected (dem.load_dem) and the result is on the reprojected grid.
    terrains : the cameras' DEM windows when already loaded (workflow.open_terrain).
    scenes : optional passes.Scene per camera (its terrain is that camera's DEM window,
    as load_dem_for_cameras reads it); reused instead of reading the DEM again.
    progress : a glmono.progress.Progress in cameras. dem_nodata : a value marking missing DEM
    cells besides the file's nodata (255 there).
    """
    import rasterio

    from .dem import load_dem_for_cameras
    from .ground import resolve_clearance

    name = os.fspath(dem_path)
    if scenes is not None:
        terrains = [s.terrain for s in scenes]
    else:
        scenes = [None] * len(cameras)
        if terrains is None:
            terrains = [load_dem_for_cameras(name, cam, dem_crs, max_distance,
                                             nodata=dem_nodata) for cam in cameras]
    with rasterio.open(name) as src:
        projected = terrains[0].crs.is_projected and (src.crs is None or
                                                      not src.crs.is_geographic)
        if projected:
            t = src.transform
            x0, y0, dx, dy = t.c, t.f, t.a, -t.e
            rows, cols = src.height, src.width
            valid = np.zeros((rows, cols), bool)
            for r0 in range(0, rows, 1024):
                win = rasterio.windows.Window(0, r0, cols, min(1024, rows - r0))
                block = src.read(1, window=win, masked=True)
                z = np.ma.filled(block.astype(float), np.nan)
                valid[r0:r0 + win.height] = np.isfinite(z) if dem_nodata is None \
                    else np.isfinite(z) & (z != float(dem_nodata))
    if not projected:
        t0 = terrains[0]
        x0, y0, dx, dy = t0.x0, t0.y0, t0.dx, t0.dy
        rows, cols = t0.shape
        valid = np.isfinite(t0.heights)
    seen = np.ones((rows, cols), bool)
    report(progress, 0, len(cameras))
    for i, (cam, ter, scene) in enumerate(zip(cameras, terrains, scenes, strict=True)):
        mask = visible_cells(cam, ter, max_distance=max_distance, scene=scene)
        c0 = int(round((ter.x0 - x0) / dx))
        r0 = int(round((y0 - ter.y0) / dy))
        full = np.zeros((rows, cols), bool)
        tr, tc = ter.shape
        rs, cs = slice(max(0, r0), min(rows, r0 + tr)), slice(max(0, c0), min(cols, c0 + tc))
        full[rs, cs] = mask[rs.start - r0:rs.stop - r0, cs.start - c0:cs.stop - c0]
        seen &= full
        log.debug("camera %d sees %d cells", i + 1, int(mask.sum()))
        report(progress, 1, len(cameras))
    out = seen.astype(np.uint8)
    out[~valid] = NODATA
    if not (out == 1).any():
        log.warning("%s: no DEM cell is seen by %s", name,
                    "the camera" if len(cameras) == 1 else "all the cameras")
    return Viewshed(out, OutputGrid(x0, y0, dx, dy, cols, rows), terrains[0].crs,
                    tuple(float(resolve_clearance(c, t))
                          for c, t in zip(cameras, terrains, strict=True)))


def write_viewshed(path, result: Viewshed, *, overwrite: bool = False) -> None:
    """Write a :class:`Viewshed` as a uint8 GeoTIFF (nodata 255); the GLMONO_CLEARANCE
    tag lists each camera's clearance (metres, comma separated)."""
    import rasterio
    from rasterio.crs import CRS as RioCRS

    from .io import GTIFF_OPTIONS, atomic_path, check_output
    from .lookup import clearance_tag

    check_output(path, overwrite)
    g = result.grid
    profile = dict(GTIFF_OPTIONS, width=g.width, height=g.height, count=1, dtype="uint8",
                   nodata=NODATA, crs=RioCRS.from_wkt(result.crs.to_wkt()),
                   transform=g.transform)
    with atomic_path(path, overwrite=overwrite) as tmp, rasterio.open(tmp, "w", **profile) \
            as dst:
        dst.write(result.data, 1)
        dst.set_band_description(1, "seen (1), not seen (0), no DEM (255)")
        dst.update_tags(GLMONO_PRODUCT="viewshed", GLMONO_CAMERAS=str(result.cameras),
                        GLMONO_CLEARANCE=",".join(clearance_tag(c)
                                                  for c in result.clearances))
