"""Helpers shared by the vector commands (monoplot, project, transfer, area)."""

from __future__ import annotations

import logging

log = logging.getLogger("glmono")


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
