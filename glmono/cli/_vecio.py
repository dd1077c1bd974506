"""Helpers shared by the vector commands (monoplot, project, transfer, area)."""

from __future__ import annotations

import logging

from ..errors import InputError

log = logging.getLogger("glmono")


def check_output_path(path, overwrite):
    import os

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
    if a.is_geographic:
        _check_lon_lat(layer, a, source)
    if a == b:
        return layer
    t = Transformer.from_crs(a, b, always_xy=True)

    def fn(c):
        if c.shape[1] == 3:
            return np.column_stack(t.transform(c[:, 0], c[:, 1], c[:, 2]))
        return np.column_stack(t.transform(c[:, 0], c[:, 1]))

    geoms = np.array([None if g is None else shapely.transform(g, fn, include_z=shapely.has_z(g))
                      for g in layer.geometry], dtype=object)
    present = [g for g in geoms if g is not None and not shapely.is_empty(g)]
    if present and not np.all(np.isfinite(shapely.get_coordinates(present))):
        raise InputError(f"{source}: the coordinates cannot be transformed from {a.name} to "
                         f"{b.name} (is the layer's CRS right?)")
    log.info("%s: transformed from %s to %s", source, a.name, b.name)
    return layer.replace(geoms, crs=b.to_wkt())


def _check_lon_lat(layer, crs, source):
    """A layer in a geographic CRS whose coordinates are no longer/latitudes (typically a
    GeoJSON of projected coordinates, which by the GeoJSON rules is WGS 84) -> InputError."""
    import numpy as np
    import shapely

    present = [g for g in layer.geometry if g is not None and not shapely.is_empty(g)]
    if not present:
        return
    xy = shapely.get_coordinates(present)
    if np.any(~np.isfinite(xy)) or np.any(np.abs(xy[:, 0]) > 360) or \
            np.any(np.abs(xy[:, 1]) > 90):
        raise InputError(f"{source}: the layer's CRS is {crs.name} (geographic) but its "
                         "coordinates are not longitudes/latitudes; a GeoJSON without a "
                         "'crs' member is WGS 84 by the GeoJSON rules: save the layer with "
                         "its CRS (e.g. as GeoPackage)")


def report(result, what, n):
    if result.lines_split:
        log.warning("%d line(s) were split into %d pieces (no terrain under part of them, "
                    "or a depth edge / occlusion)", result.lines_split, result.pieces)
    if result.empty:
        log.warning("%d of %d feature(s) %s and were left out", len(result.empty), n, what)
