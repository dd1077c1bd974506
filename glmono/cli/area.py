"""glmono area: planimetric and surface areas per feature or class."""

from __future__ import annotations

import click

from .options import handle_errors, verbosity


@click.command("area", short_help="Planimetric and surface areas (table + CSV).")
@click.argument("vectors", metavar="VECTORS|CLASSES.tif", type=click.Path(dir_okay=False))
@click.option("--dem", "dem_path", required=True, type=click.Path(dir_okay=False),
              help="Digital elevation model (any GDAL raster).")
@click.option("--dem-crs", default=None, help="CRS of a DEM file that carries none.")
@click.option("--mask", type=click.Path(dir_okay=False), default=None,
              help="Viewshed GeoTIFF (uint8, 1 = seen): also give areas inside it.")
@click.option("--by", "by", default=None, help="Group (dissolve) polygons by this field.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="CSV table.")
@click.option("--overwrite", is_flag=True, help="Replace an existing output file.")
@verbosity
@handle_errors
def command(vectors, dem_path, dem_crs, mask, by, output, overwrite, verbose, quiet):
    """Planimetric and surface area (over the DEM's triangulated surface) of each polygon
    of VECTORS, or of each class with --by, optionally inside --mask, with percentages.
    Printed as a table and written as CSV. Geographic inputs are computed in a local UTM
    CRS.

    A classified GeoTIFF (one integer band, e.g. a label orthophoto of glmono ortho)
    gives one row per class value (its cells outside nodata)."""
    import os

    from ..area import areas, mask_geometry
    from ..errors import InputError
    from ..io import atomic_path, check_output
    from ..terrain import load_dem
    from ..vectors import read_vectors
    from ._vecio import to_crs

    check_output(output, overwrite)
    raster = os.path.splitext(str(vectors))[1].lower() in (".tif", ".tiff")
    if raster:
        if by is not None:
            raise InputError("--by: only for vector input (a classified raster is "
                             "grouped by its class values)")
        layer, keys = _class_layer(vectors)
        by = "class"
    else:
        layer = read_vectors(vectors)
        keys = layer.column(by, vectors) if by is not None else None
    if mask is not None and not os.path.exists(mask):
        raise InputError(f"{mask}: mask file not found")
    terrain = load_dem(dem_path, dem_crs=dem_crs)
    table = _cell_table(vectors, terrain) if raster and mask is None else None
    if table is None:
        layer = to_crs(layer, terrain.crs, vectors)
        m = mask_geometry(mask, terrain.crs) if mask is not None else None
        table = areas(layer.geometry, terrain, mask=m, keys=keys, key_name=by or "feature")
    if not quiet:
        click.echo(table.format())
    with atomic_path(output, overwrite=overwrite) as tmp:
        table.to_csv(tmp)


def _class_layer(path):
    """(Layer of one polygon per class, class values) of a classified raster."""
    import numpy as np

    from ..labels import raster_class_polygons, read_label_raster
    from ..vectors import Layer

    values, transform, crs, _ = read_label_raster(path)
    geoms, present = raster_class_polygons(values, transform)
    return Layer(np.array(geoms, dtype=object), crs=crs.to_wkt()), np.array(present)


def _cell_table(path, terrain):
    """The AreaTable of a north-up classified raster in the DEM's CRS, summed cell by
    cell (glmono.labels.class_areas, the same areas as clipping its polygons); None for
    a raster in another CRS."""
    import numpy as np
    from pyproj import CRS

    from ..area import AreaTable
    from ..grids import OutputGrid
    from ..labels import class_areas, dense_codes, read_label_raster

    values, t, crs, _ = read_label_raster(path)
    if t.e >= 0 or not CRS.from_wkt(crs.to_wkt()).equals(terrain.crs):
        return None
    grid = OutputGrid(t.c, t.f, t.a, -t.e, values.shape[1], values.shape[0])
    codes, present = dense_codes(values)
    plan, surf = class_areas(codes, grid, terrain, len(present))
    return AreaTable("class", present, plan, surf, None, None, np.zeros(len(present)))
