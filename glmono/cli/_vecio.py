"""Helpers shared by the vector commands (monoplot, project, transfer, area)."""

from __future__ import annotations

import logging

log = logging.getLogger("glmono")


def load_camera(path, no_curvature: bool):
    """Camera from JSON; --no-curvature turns curvature off (warning if it was on)."""
    from ..camera import Camera

    cam = Camera.load(path)
    if no_curvature and cam.curvature:
        if cam.calibration:
            log.warning("%s: calibrated with Earth curvature on; --no-curvature overrides it",
                        path)
        cam = cam.replace(curvature=False)
    return cam


def load_terrain(dem_path, dem_crs, cameras=(), max_distance=None):
    """The DEM, read only around what the cameras see (a window per DESIGN.md)."""
    import rasterio

    from ..errors import DemError
    from ..terrain import camera_view_bounds, load_dem

    bounds = None
    try:
        with rasterio.open(dem_path) as src:
            b = tuple(src.bounds)
            geographic = src.crs is not None and src.crs.is_geographic
    except Exception:  # load_dem gives the proper one-line error
        b, geographic = None, True
    if b is not None and not geographic and cameras:
        boxes = [camera_view_bounds(c, b, max_distance) for c in cameras]
        boxes = [x for x in boxes if x is not None]
        if not boxes:
            raise DemError(f"{dem_path}: the camera sees none of the DEM")
        bounds = (min(x[0] for x in boxes), min(x[1] for x in boxes),
                  max(x[2] for x in boxes), max(x[3] for x in boxes))
    return load_dem(dem_path, dem_crs=dem_crs, bounds=bounds)


def check_output_path(path, overwrite):
    import os

    from ..errors import InputError
    from ..io import check_output
    from ..vectors import VECTOR_EXTENSIONS

    if os.path.splitext(str(path))[1].lower() not in VECTOR_EXTENSIONS:
        raise InputError(f"{path}: vector output must end in "
                         f"{', '.join(sorted(VECTOR_EXTENSIONS))}")
    check_output(path, overwrite)


def to_crs(layer, crs, source):
    """Transform a world layer's geometries into ``crs`` (pyproj); no CRS = assumed."""
    import numpy as np
    import shapely
    from pyproj import CRS, Transformer

    if layer.crs is None:
        log.warning("%s: the layer has no CRS; assuming the DEM's", source)
        return layer
    a, b = CRS.from_user_input(layer.crs), CRS.from_user_input(crs)
    if a == b:
        return layer
    t = Transformer.from_crs(a, b, always_xy=True)

    def fn(c):
        if c.shape[1] == 3:
            return np.column_stack(t.transform(c[:, 0], c[:, 1], c[:, 2]))
        return np.column_stack(t.transform(c[:, 0], c[:, 1]))

    geoms = np.array([None if g is None else shapely.transform(g, fn, include_z=shapely.has_z(g))
                      for g in layer.geometry], dtype=object)
    log.info("%s: transformed from %s to %s", source, a.name, b.name)
    return layer.replace(geoms, crs=b.to_wkt())


def report(result, what, n):
    if result.lines_split:
        log.warning("%d line(s) were split into %d pieces (no terrain under part of them, "
                    "or a depth edge / occlusion)", result.lines_split, result.pieces)
    if result.empty:
        log.warning("%d of %d feature(s) %s and were left out", len(result.empty), n, what)
