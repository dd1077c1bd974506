"""glmono monoplot: vectors drawn on the photo → georeferenced 3D vectors."""

from __future__ import annotations

import click

from .options import dem_options, handle_errors, output_options, verbosity


@click.command("monoplot", short_help="Photo vectors -> georeferenced 3D vectors.")
@click.argument("camera", type=click.Path(dir_okay=False))
@click.argument("vectors", type=click.Path(dir_okay=False))
@dem_options
@output_options
@click.option("--qgis-y", is_flag=True,
              help="The input was drawn in QGIS on the un-georeferenced photo (y = -row).")
@click.option("--depth-jump", type=float, default=0.05, show_default=True,
              help="Relative depth step between neighbouring pixels that counts as an edge.")
@verbosity
@handle_errors
def command(camera, vectors, dem_path, dem_crs, no_curvature, max_distance, output,
            overwrite, qgis_y, depth_jump, verbose, quiet):
    """Map points, lines and polygons drawn on the photo (pixel coordinates, v down) onto
    the DEM. Writes them in the DEM's CRS with true heights as Z (.gpkg, .shp, .geojson).
    Polygons keep only the ground the camera saw inside them; lines are split where they
    leave the terrain or cross a depth edge."""
    import numpy as np

    from ..vectors import monoplot, read_vectors, write_vectors
    from ._vecio import check_output_path, report
    from .common import load_camera, load_terrain

    check_output_path(output, overwrite)
    cam = load_camera(camera, no_curvature)
    layer = read_vectors(vectors, qgis_y=qgis_y)
    terrain = load_terrain(dem_path, cam, camera, dem_crs, max_distance)
    res = monoplot(cam, terrain, layer.geometry, depth_jump=depth_jump)
    report(res, "see no terrain", len(layer))
    keep = np.array([g is not None for g in res.geometry], dtype=bool)
    out = layer.replace(res.geometry, keep=keep, crs=terrain.crs.to_wkt())
    write_vectors(output, out, overwrite=overwrite)
