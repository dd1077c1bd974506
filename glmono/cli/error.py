"""glmono error: per-pixel 1σ ground position uncertainty of a photo (photo geometry)."""

from __future__ import annotations

import click

from .options import dem_options, handle_errors, output_options, progress, verbosity


@click.command("error")
@click.argument("camera_path", metavar="CAMERA", type=click.Path(dir_okay=False))
@dem_options
@output_options
@click.option("--ortho-grid", is_flag=True,
              help="Write the map on the DEM grid (GeoTIFF in the DEM's CRS) instead of in "
                   "photo geometry.")
@click.option("--components", default=None, is_flag=False, flag_value="all",
              metavar="[SOURCES]",
              help="Add per-source bands: all of camera,pixel,dem (no value) or a comma list.")
@click.option("--pixel-sigma", type=float, default=1.0, show_default=True,
              help="Pointing precision of a point drawn on the photo (pixels, 1 sigma).")
@click.option("--dem-sigma", type=float, default=0.5, show_default=True,
              help="Vertical error of the DEM (metres, 1 sigma).")
@click.option("--stride", type=int, default=4, show_default=True,
              help="Propagate at every STRIDE-th pixel and interpolate the rest.")
@click.option("--method", type=click.Choice(["linear", "sampled", "auto"]), default="linear",
              show_default=True,
              help="linear: linearised propagation (fast). sampled: Monte Carlo of the exact "
                   "ray-terrain intersection (--draws rays cast per sample; adds "
                   "sigma_h_se; the right sigma on rough DEMs at grazing view, where the "
                   "linear one is too small). auto: linear where linear_ok is 1, sampled "
                   "elsewhere.")
@click.option("--draws", type=int, default=200, show_default=True,
              help="Monte Carlo draws of --method sampled/auto (sampling error of sigma "
                   "about 1/sqrt(2 DRAWS) for a Gaussian spread, more for heavy tails).")
@click.option("--check/--no-check", default=True, show_default=True,
              help="Add the band linear_ok: 1 where the linear sigma agrees within 15 % with "
                   "the exact intersection at +-1 sigma of every input (checked on a grid 8 "
                   "strides apart), 0 where the map should not be trusted.")
@click.option("--preview", type=click.Path(dir_okay=False), default=None,
              help="Also write a PNG colour map of the horizontal sigma (metres).")
@verbosity
@handle_errors
def command(camera_path, dem_path, dem_crs, no_curvature, max_distance, dem_nodata, clearance,
            output, overwrite, ortho_grid, components, pixel_sigma, dem_sigma, stride, method,
            draws, check, preview, verbose, quiet):
    """Per-pixel 1-sigma ground uncertainty of the photo seen by CAMERA, into OUTPUT (.tif).

    Sources (independent, summed): the camera calibration covariance (camera.json
    calibration.covariance), the pointing precision --pixel-sigma and the DEM vertical
    error --dem-sigma. Float32 bands, NaN where a pixel sees no terrain:

    \b
      sigma_h        horizontal 1 sigma, sqrt(trace) of the horizontal covariance (m)
      sigma_h_major  major semi-axis of the horizontal 1-sigma ellipse (m)
      sigma_ray      1 sigma along the viewing ray (m)
      incidence      angle between the ray and the surface normal (deg, 90 = grazing)
      distance       slant distance from the camera (m)
      sigma_h_<src>, sigma_ray_<src>   per source, with --components
      linear_ok      1 where the linear sigma passed the exact +-1 sigma check, 0 where
                     not (rough DEM at grazing rays: use --method sampled there); --check
      sigma_h_se     sampling standard error of sigma_h (m), --method sampled/auto

    The photo-geometry TIFF has no geotransform; the CRS is in its GLMONO_CRS tag.
    """
    import functools
    import logging

    import numpy as np

    from ..workflow import (
        check_error_map_output,
        check_options,
        load_camera,
        make_error_map,
        open_terrain,
        parse_components,
    )

    log = logging.getLogger("glmono")
    check_error_map_output(output, preview, overwrite=overwrite)
    check_options(stride=stride, pixel_sigma=pixel_sigma, dem_sigma=dem_sigma, draws=draws,
                  max_distance=max_distance)
    sources = parse_components(components)
    cam = load_camera(camera_path, no_curvature=no_curvature, clearance=clearance)
    terrain = open_terrain(dem_path, cam, camera_paths=camera_path, dem_crs=dem_crs,
                           max_distance=max_distance, dem_nodata=dem_nodata)
    emap = make_error_map(output, cam, terrain, pixel_sigma=pixel_sigma, dem_sigma=dem_sigma,
                          stride=stride, components=sources, method=method, check=check,
                          draws=draws, ortho_grid=ortho_grid, preview=preview,
                          overwrite=overwrite, progress=functools.partial(progress, quiet=quiet))
    h = emap.samples[0]
    if emap.hit.any():
        log.info("sigma_h: median %.2f m, 95th percentile %.2f m over %.1f %% of the photo",
                 float(np.nanmedian(h)), float(np.nanpercentile(h, 95)),
                 100 * emap.hit.mean())
    if preview is not None:
        log.info("wrote %s", preview)
    log.info("wrote %s", output)
