"""glmono area: planimetric and surface areas per feature or class."""

from __future__ import annotations

import click

from .options import dem_nodata_option, handle_errors, verbosity


@click.command("area", short_help="Planimetric and surface areas (table + CSV).")
@click.argument("vectors", metavar="VECTORS|CLASSES.tif", type=click.Path(dir_okay=False))
@click.option("--dem", "dem_path", required=True, type=click.Path(dir_okay=False),
              help="Digital elevation model (any GDAL raster).")
@click.option("--dem-crs", default=None, help="CRS of a DEM file that carries none.")
@dem_nodata_option
@click.option("--mask", type=click.Path(dir_okay=False), default=None,
              help="Viewshed GeoTIFF (uint8, 1 = seen): also give areas inside it.")
@click.option("--by", "by", default=None, help="Group (dissolve) polygons by this field.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="CSV table.")
@click.option("--overwrite", is_flag=True, help="Replace an existing output file.")
@verbosity
@handle_errors
def command(vectors, dem_path, dem_crs, dem_nodata, mask, by, output, overwrite, verbose, quiet):
    """Planimetric and surface area (over the DEM's triangulated surface) of each polygon
    of VECTORS, or of each class with --by, optionally inside --mask, with percentages.
    Printed as a table and written as CSV. Geographic inputs are computed in a local UTM
    CRS.

    A classified GeoTIFF (one integer band, e.g. a label orthophoto of glmono ortho)
    gives one row per class value (its cells outside nodata)."""
    import os

    from ..area import areas, mask_geometry
    from ..dem import load_dem
    from ..errors import InputError
    from ..io import atomic_path, check_output
    from ..labels import class_layer
    from ..vectorio import read_vectors, to_crs
    from ..workflow import class_area_table

    check_output(output, overwrite)
    raster = os.path.splitext(str(vectors))[1].lower() in (".tif", ".tiff")
    if raster:
        if by is not None:
            raise InputError("--by: only for vector input (a classified raster is "
                             "grouped by its class values)")
        layer, keys = class_layer(vectors)
        by = "class"
    else:
        layer = read_vectors(vectors)
        keys = layer.column(by, vectors) if by is not None else None
    if mask is not None and not os.path.exists(mask):
        raise InputError(f"{mask}: mask file not found")
    terrain = load_dem(dem_path, dem_crs=dem_crs, nodata=dem_nodata)
    table = class_area_table(vectors, terrain) if raster and mask is None else None
    if table is None:
        layer = to_crs(layer, terrain.crs, vectors)
        m = mask_geometry(mask, terrain.crs) if mask is not None else None
        table = areas(terrain, layer.geometry, mask=m, keys=keys, key_name=by or "feature")
    if not quiet:
        click.echo(table.format())
    with atomic_path(output, overwrite=overwrite) as tmp:
        table.to_csv(tmp)

