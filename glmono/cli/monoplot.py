"""glmono monoplot: vectors drawn on the photo → georeferenced 3D vectors."""

from __future__ import annotations

import click

from .options import dem_options, handle_errors, output_options, verbosity


@click.command("monoplot", short_help="Photo vectors or label images -> georeferenced 3D "
                                      "vectors.")
@click.argument("camera", type=click.Path(dir_okay=False))
@click.argument("vectors", metavar="VECTORS|LABELS", type=click.Path(dir_okay=False))
@dem_options
@output_options
@click.option("--qgis-y", is_flag=True,
              help="The input was drawn in QGIS on the un-georeferenced photo (y = -row).")
@click.option("--depth-jump", type=float, default=0.05, show_default=True,
              help="Relative depth step between neighbouring pixels that counts as an edge.")
@click.option("--sigma", "with_sigma", is_flag=True,
              help="Add each feature's expected 1-sigma ground error (median and largest "
                   "over its vertices, metres) as fields sigma_h_med_m and sigma_h_max_m.")
@click.option("--pixel-sigma", type=click.FloatRange(min=0), default=1.0, show_default=True,
              help="Pointing precision of the drawing (pixels), for --sigma.")
@click.option("--dem-sigma", type=click.FloatRange(min=0), default=0.0, show_default=True,
              help="Vertical DEM error (metres), for --sigma.")
@click.option("--classes", "classes_path", type=click.Path(dir_okay=False), default=None,
              help="Label image: CSV table value,name[,colour] (value = index, or colour "
                   "#rrggbb of an RGB label image).")
@click.option("--nodata", default=None,
              help="Label image: the unlabelled value (default 0 / black; transparent "
                   "pixels are always unlabelled); a colour #rrggbb for RGB images.")
@click.option("--res", type=float, default=None,
              help="Label image: cell size (m) of the map grid the classes are vectorised "
                   "on (default: the DEM's); the polygons' resolution.")
@verbosity
@handle_errors
def command(camera, vectors, dem_path, dem_crs, no_curvature, max_distance, dem_nodata, clearance,
            output, overwrite, qgis_y, depth_jump, with_sigma, pixel_sigma, dem_sigma, classes_path,
            nodata, res, verbose, quiet):
    """Map points, lines and polygons drawn on the photo (pixel coordinates, v down) onto
    the DEM. Writes them in the DEM's CRS with true heights as Z (.gpkg, .shp, .geojson).
    Polygons keep only the ground the camera saw inside them; lines are split where they
    leave the terrain or cross a depth edge.

    LABELS (.png, .tif): a label image of the photo's size (palette, single-band integer,
    or RGB whose colours are the classes) gives one MultiPolygon Z per class: the seen
    ground of the class on a map grid of --res (a clean coverage: shared boundaries,
    holes where hidden), with class, name, colour, cells, planimetric_m2, surface_m2."""
    from ..workflow import check_options, load_camera, make_monoplot, open_terrain
    from ._vecio import check_output_path, report

    check_output_path(output, overwrite)
    check_options(pixel_sigma=pixel_sigma, dem_sigma=dem_sigma, max_distance=max_distance)
    cam = load_camera(camera, no_curvature=no_curvature, clearance=clearance)
    from ..labels import is_label_image_path

    if is_label_image_path(vectors):
        return _monoplot_labels(cam, camera, vectors, dem_path, dem_crs, max_distance,
                                output, overwrite, classes_path, nodata, res, with_sigma,
                                quiet, dem_nodata)
    terrain = open_terrain(dem_path, cam, camera_paths=camera, dem_crs=dem_crs,
                           max_distance=max_distance, dem_nodata=dem_nodata)
    layer, res = make_monoplot(output, cam, terrain, vectors, qgis_y=qgis_y,
                               depth_jump=depth_jump, sigma=with_sigma,
                               pixel_sigma=pixel_sigma, dem_sigma=dem_sigma,
                               overwrite=overwrite)
    report(res, "see no terrain", len(layer))


def parse_nodata(nodata):
    """--nodata: an int, a colour (kept as text for RGB images), or None."""
    if nodata is None:
        return None
    try:
        return int(nodata)
    except ValueError:
        return nodata


def _monoplot_labels(cam, camera_path, labels_path, dem_path, dem_crs, max_distance,
                     output, overwrite, classes_path, nodata, res, with_sigma, quiet,
                     dem_nodata=None):
    import functools
    import logging

    from ..errors import InputError
    from ..workflow import make_label_polygons, open_terrain
    from .options import progress

    if with_sigma:
        raise InputError("--sigma: not available for label images (vector input only)")
    terrain = open_terrain(dem_path, cam, camera_paths=camera_path, dem_crs=dem_crs,
                           max_distance=max_distance, dem_nodata=dem_nodata)
    lmap, layer = make_label_polygons(output, cam, terrain, labels_path,
                                      classes=classes_path, nodata=parse_nodata(nodata),
                                      res=res, max_distance=max_distance,
                                      overwrite=overwrite,
                                      progress=functools.partial(progress, quiet=quiet))
    logging.getLogger("glmono").info("%s: %d class(es) on a %g m grid -> %s", labels_path,
                                     len(layer), lmap.grid.res_x, output)
