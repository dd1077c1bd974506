"""glmono viewshed: the DEM cells a camera (or all of several cameras) sees."""

from __future__ import annotations

import click

from .options import dem_options, handle_errors, output_options, progress, verbosity


@click.command("viewshed")
@click.argument("camera_path", metavar="CAMERA", type=click.Path(dir_okay=False))
@dem_options
@output_options
@click.option("--intersect", "others", multiple=True, type=click.Path(dir_okay=False),
              metavar="CAMERA2", help="Another camera: keep the cells seen by all of them "
                                      "(repeat the option for more).")
@verbosity
@handle_errors
def command(camera_path, dem_path, dem_crs, no_curvature, max_distance, dem_nodata, clearance,
            output, overwrite, others, verbose, quiet):
    """Viewshed of CAMERA on the DEM's grid into OUTPUT (uint8 GeoTIFF).

    1 = seen inside the photo frame, 0 = not seen, 255 = no DEM (nodata).
    """
    import functools
    import logging

    from ..io import check_output
    from ..workflow import check_options, load_camera, make_viewshed, open_terrain

    log = logging.getLogger("glmono")
    check_output(output, overwrite)
    check_options(max_distance=max_distance)
    paths = [camera_path, *others]
    cams = [load_camera(p, no_curvature=no_curvature, clearance=clearance) for p in paths]
    terrains = [open_terrain(dem_path, c, camera_paths=p, dem_crs=dem_crs,
                             max_distance=max_distance, dem_nodata=dem_nodata)
                for c, p in zip(cams, paths, strict=True)]
    out = make_viewshed(output, cams, dem_path, dem_crs=dem_crs, max_distance=max_distance,
                        overwrite=overwrite, terrains=terrains,
                        progress=functools.partial(progress, quiet=quiet), dem_nodata=dem_nodata)
    log.info("wrote %s: %d cells seen", output, int(out.seen.sum()))
