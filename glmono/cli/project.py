"""glmono project: map vectors → photo geometry, occluded parts removed."""

from __future__ import annotations

import click

from .options import dem_options, handle_errors, output_options, verbosity


@click.command("project", short_help="Map vectors -> photo vectors (occlusion removed).")
@click.argument("camera", type=click.Path(dir_okay=False))
@click.argument("vectors", type=click.Path(dir_okay=False))
@dem_options
@output_options
@click.option("--qgis-y", is_flag=True, help="Write y = -row (QGIS's un-georeferenced form).")
@click.option("--overlay", "photo", type=click.Path(dir_okay=False), default=None,
              help="Also draw the result over this photo ...")
@click.option("--overlay-output", type=click.Path(dir_okay=False), default=None,
              help="... into this PNG (default: OUTPUT with .png).")
@click.option("--by", "by", default=None, help="Colour the overlay by this field (legend).")
@verbosity
@handle_errors
def command(camera, vectors, dem_path, dem_crs, no_curvature, max_distance, dem_nodata, clearance,
            output, overwrite, qgis_y, photo, overlay_output, by, verbose, quiet):
    """Project world points, lines and polygons (2D: draped on the DEM; 3D: at their Z)
    into the photo. The output is in pixel coordinates (v down, no CRS); what the terrain
    hides is removed, features wholly hidden are left out."""
    import os

    import numpy as np

    from ..errors import InputError
    from ..io import check_output
    from ..overlay import draw_overlay
    from ..vectorio import read_vectors, to_crs, write_vectors
    from ..vectors import project
    from ..workflow import clearance_metadata, load_camera, open_terrain
    from ._vecio import check_output_path, report

    check_output_path(output, overwrite)
    if by is not None and photo is None:
        raise InputError("--by: only used with --overlay PHOTO")
    if photo is not None:
        if not os.path.exists(photo):
            raise InputError(f"{photo}: photo not found")
        overlay_output = overlay_output or os.path.splitext(output)[0] + ".png"
        check_output(overlay_output, overwrite)
    cam = load_camera(camera, no_curvature=no_curvature, clearance=clearance)
    layer = read_vectors(vectors)
    if by is not None:
        layer.column(by, vectors)
    terrain = open_terrain(dem_path, cam, camera_paths=camera, dem_crs=dem_crs,
                           max_distance=max_distance, dem_nodata=dem_nodata)
    layer = to_crs(layer, terrain.crs, vectors)
    res = project(cam, terrain, layer.geometry)
    report(res, "are not visible from the camera", len(layer))
    keep = np.array([g is not None for g in res.geometry], dtype=bool)
    out = layer.replace(res.geometry, keep=keep, crs=None)
    write_vectors(output, out, overwrite=overwrite, qgis_y=qgis_y,
                  metadata=clearance_metadata(cam, terrain))
    if photo is not None:
        draw_overlay(overlay_output, photo, out, by=by, overwrite=overwrite)
