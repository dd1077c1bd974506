"""glmono lut: per-pixel world coordinates of a photo (photo geometry)."""

from __future__ import annotations

import click

from .options import (
    dem_options,
    handle_errors,
    memory_bytes,
    memory_option,
    output_options,
    progress,
    verbosity,
)


@click.command("lut")
@click.argument("camera_path", metavar="CAMERA", type=click.Path(dir_okay=False))
@dem_options
@output_options
@memory_option
@verbosity
@handle_errors
def command(camera_path, dem_path, dem_crs, no_curvature, max_distance, dem_nodata, clearance,
            output, overwrite, memory_limit, verbose, quiet):
    """Per-pixel world X, Y, Z of the photo seen by CAMERA, into OUTPUT (.tif or .npz).

    Float64, NaN where a pixel sees no terrain. The TIFF has 3 bands (X, Y, Z) in photo
    geometry with the CRS in its GLMONO_CRS tag; the .npz adds depth (z_cam, metres).
    Heights are TRUE heights in the DEM's datum. A LUT larger than a quarter of
    --memory-limit is computed and written block by block (TIFF only).
    """
    import functools
    import logging

    from ..io import check_output
    from ..workflow import check_lut_output, load_camera, make_lut, open_terrain

    log = logging.getLogger("glmono")
    check_output(output, overwrite)
    budget = memory_bytes(memory_limit)
    cam = load_camera(camera_path, no_curvature=no_curvature, clearance=clearance)
    check_lut_output(output, cam, memory_limit=budget, overwrite=overwrite)
    terrain = open_terrain(dem_path, cam, camera_paths=camera_path, dem_crs=dem_crs,
                           max_distance=max_distance, memory_limit=budget, dem_nodata=dem_nodata)
    stats = make_lut(output, cam, terrain, overwrite=overwrite, memory_limit=budget,
                     progress=functools.partial(progress, quiet=quiet))
    W, H = cam.image_size
    if not stats["hit"]:
        log.warning("no pixel of the photo sees the terrain (sky, or the DEM is out of view)")
    else:
        log.info("%d x %d pixels, %.1f %% see terrain at %.0f to %.0f m", W, H,
                 100 * stats["hit"] / stats["pixels"], stats["dmin"], stats["dmax"])
    log.info("wrote %s", output)
