"""glmono transfer: vectors drawn on photo A → the same ground in photo B."""

from __future__ import annotations

import click

from .options import dem_options, handle_errors, output_options, verbosity


@click.command("transfer", short_help="Photo A vectors -> photo B vectors via the DEM.")
@click.argument("camera_a", type=click.Path(dir_okay=False))
@click.argument("camera_b", type=click.Path(dir_okay=False))
@click.argument("vectors", type=click.Path(dir_okay=False))
@dem_options
@output_options
@click.option("--qgis-y", is_flag=True, help="Input and output use y = -row (QGIS).")
@verbosity
@handle_errors
def command(camera_a, camera_b, vectors, dem_path, dem_crs, no_curvature, max_distance, dem_nodata,
            clearance, output, overwrite, qgis_y, verbose, quiet):
    """Monoplot VECTORS (drawn on photo A) onto the DEM, then project that ground into
    photo B, removing what B cannot see."""
    import numpy as np

    from ..monoplot import monoplot
    from ..vectorio import read_vectors, write_vectors
    from ..vectors import project
    from ..workflow import clearance_metadata, load_camera, open_terrain
    from ._vecio import check_output_path, report

    check_output_path(output, overwrite)
    cam_a = load_camera(camera_a, no_curvature=no_curvature, clearance=clearance)
    cam_b = load_camera(camera_b, no_curvature=no_curvature, clearance=clearance)
    layer = read_vectors(vectors, qgis_y=qgis_y)
    terrain = open_terrain(dem_path, [cam_a, cam_b], camera_paths=[camera_a, camera_b],
                           dem_crs=dem_crs, max_distance=max_distance, dem_nodata=dem_nodata)
    ground = monoplot(cam_a, terrain, layer.geometry)
    report(ground, "see no terrain in photo A", len(layer))
    res = project(cam_b, terrain, ground.geometry)
    report(res, "are not visible in photo B", len(layer))
    keep = np.array([g is not None for g in res.geometry], dtype=bool)
    write_vectors(output, layer.replace(res.geometry, keep=keep, crs=None),
                  overwrite=overwrite, qgis_y=qgis_y,
                  metadata=clearance_metadata([cam_a, cam_b], terrain))
