"""glmono ortho: orthophoto of a photo on the DEM, only where the camera saw."""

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


@click.command("ortho")
@click.argument("photo_path", metavar="PHOTO", type=click.Path(dir_okay=False))
@click.argument("camera_path", metavar="CAMERA", type=click.Path(dir_okay=False))
@dem_options
@output_options
@click.option("--res", type=float, default=None,
              help="Cell size in metres (default: the DEM's; finer is allowed).")
@click.option("--bounds", nargs=4, type=float, default=None,
              metavar="LEFT BOTTOM RIGHT TOP",
              help="Extent in the DEM's CRS (default: the part of the DEM the camera sees).")
@click.option("--resampling", type=click.Choice(["nearest", "bilinear", "area"]),
              default=None,
              help="Photo sampling; area averages the photo over each cell's footprint "
                   "[default: bilinear; nearest for a palette (label) image].")
@click.option("--quality", "quality_path", type=click.Path(dir_okay=False), default=None,
              help="Also write a float32 GeoTIFF: distance (m), incidence angle (deg), "
                   "ground size of a photo pixel (m).")
@click.option("--cog", is_flag=True, help="Write a Cloud Optimized GeoTIFF.")
@memory_option
@verbosity
@handle_errors
def command(photo_path, camera_path, dem_path, dem_crs, no_curvature, max_distance, dem_nodata,
            clearance, output, overwrite, res, bounds, resampling, quality_path, cog, memory_limit,
            verbose, quiet):
    """Orthophoto of PHOTO taken by CAMERA, on the DEM, into OUTPUT (GeoTIFF).

    The photo's bands and sample type (8/16-bit, gray or RGB) plus an alpha band:
    0 = not seen (occluded, outside the frame, beyond --max-distance, or no DEM).
    In the DEM's CRS, aligned to the DEM's grid (or to multiples of --res).

    A palette (indexed-colour) PHOTO is a label image: the output is one band of its
    class indices (nearest sampling, nothing interpolated), the palette as the GeoTIFF's
    colour map, nodata where the camera did not see the ground (glmono.labels).
    """
    import functools
    import logging

    from ..errors import InputError
    from ..io import check_output
    from ..workflow import check_options, load_camera, make_ortho, open_photo_for, open_terrain

    log = logging.getLogger("glmono")
    check_output(output, overwrite)
    if quality_path is not None:
        check_output(quality_path, overwrite)
    check_options(res=res, bounds=bounds or None, dem=dem_path, dem_crs=dem_crs,
                  max_distance=max_distance)
    budget = memory_bytes(memory_limit)
    cam = load_camera(camera_path, no_curvature=no_curvature, clearance=clearance)
    from ..labels import is_palette_image

    if is_palette_image(photo_path):
        if resampling not in (None, "nearest"):
            raise InputError(f"{photo_path}: a palette (label) image is resampled with "
                             f"--resampling nearest (class values must not be "
                             f"interpolated), not {resampling}")
        if quality_path is not None or cog:
            raise InputError(f"{photo_path}: --quality and --cog are not available for "
                             "a palette (label) image")
        return _label_ortho(photo_path, cam, camera_path, dem_path, dem_crs, max_distance,
                            budget, output, overwrite, res, bounds, log, quiet, dem_nodata)
    resampling = resampling or "bilinear"
    photo = open_photo_for(photo_path, cam)  # TIFF: by photo tile
    terrain = open_terrain(dem_path, cam, camera_paths=camera_path, dem_crs=dem_crs,
                           max_distance=max_distance, memory_limit=budget, dem_nodata=dem_nodata)
    grid = make_ortho(output, cam, terrain, photo, res=res, bounds=bounds or None,
                      max_distance=max_distance, resampling=resampling,
                      quality=quality_path, cog=cog, overwrite=overwrite,
                      memory_limit=budget, progress=functools.partial(progress, quiet=quiet))
    log.info("wrote %s: %d x %d cells of %g m", output, grid.width, grid.height, grid.res_x)


def _label_ortho(photo_path, cam, camera_path, dem_path, dem_crs, max_distance, budget,
                 output, overwrite, res, bounds, log, quiet, dem_nodata=None):
    import functools

    from ..workflow import make_label_ortho, open_terrain

    terrain = open_terrain(dem_path, cam, camera_paths=camera_path, dem_crs=dem_crs,
                           max_distance=max_distance, memory_limit=budget,
                           dem_nodata=dem_nodata)
    lmap = make_label_ortho(output, cam, terrain, photo_path, res=res, bounds=bounds or None,
                            max_distance=max_distance, overwrite=overwrite,
                            progress=functools.partial(progress, quiet=quiet))
    log.info("wrote %s: %d x %d cells of %g m, %d classes", output, lmap.grid.width,
             lmap.grid.height, lmap.grid.res_x, len(lmap.classes))
