"""glmono calibrate: fit a camera to ground control points."""

from __future__ import annotations

import click

from .options import handle_errors, output_options, verbosity


@click.command("calibrate")
@click.argument("gcps_path", metavar="GCPS", type=click.Path(dir_okay=False))
@click.option("--photo", type=click.Path(dir_okay=False),
              help="The photo (only its size is read; also the report's background).")
@click.option("--image-size", nargs=2, type=int, default=None, metavar="W H",
              help="Image size in pixels when no --photo is given.")
@click.option("--dem", "dem_path", type=click.Path(dir_okay=False), default=None,
              help="DEM: heights for GCPs without z, and a check against cameras "
                   "under the terrain.")
@click.option("--dem-crs", default=None, help="CRS of a DEM file that carries none.")
@click.option("--crs", default=None,
              help="World CRS of the camera (default: the DEM's, else the GCPs').")
@click.option("--gcp-crs", default=None, help="CRS of the GCP world coordinates.")
@click.option("--columns", default=None, metavar="MAPPING",
              help="Column names, e.g. 'name=id,x_img=u,y_img=v,x_world=x,y_world=y,"
                   "z_world=z,lstsq_IO=use'.")
@click.option("--free", "free_names", default=None, metavar="NAMES",
              help="Free parameters (comma separated: x,y,z,pan,tilt,roll,f,cx,cy,k1,k2,"
                   "k3,p1,p2 or position, orientation, pose, principal_point, distortion, "
                   "all). Default: chosen from the number of GCPs.")
@click.option("--fix", "fix_names", default=None, metavar="NAMES",
              help="Parameters to hold at their initial values.")
@click.option("--position", nargs=3, type=float, default=None, metavar="X Y Z",
              help="Initial camera position (metres, world CRS).")
@click.option("--pan", type=float, default=None, help="Initial pan (degrees).")
@click.option("--tilt", type=float, default=None, help="Initial tilt (degrees).")
@click.option("--roll", type=float, default=None, help="Initial roll (degrees).")
@click.option("--f", "focal", type=float, default=None, help="Initial focal length (px).")
@click.option("--init", "init_path", type=click.Path(dir_okay=False), default=None,
              help="camera.json with initial values (options above override it).")
@click.option("--prior-position", nargs=4, type=float, default=None,
              metavar="X Y Z SIGMA", help="Prior on the position with sigma (metres).")
@click.option("--prior", "prior_items", multiple=True, nargs=3,
              type=(str, float, float), metavar="NAME VALUE SIGMA",
              help="Prior on one parameter (repeatable), e.g. --prior f 1480 50.")
@click.option("--robust", is_flag=True, help="Flag outlier GCPs and fit without them.")
@click.option("--use-all", is_flag=True, help="Fit every GCP, also those with use=0.")
@click.option("--no-curvature", is_flag=True, help="Turn off Earth curvature and refraction.")
@click.option("--no-loo", is_flag=True, help="Skip the leave-one-out diagnostic.")
@click.option("--report", "report_path", type=click.Path(dir_okay=False), default=None,
              help="Write a residual plot (PNG) over the photo.")
@output_options
@verbosity
@handle_errors
def command(gcps_path, photo, image_size, dem_path, dem_crs, crs, gcp_crs, columns,
            free_names, fix_names, position, pan, tilt, roll, focal, init_path,
            prior_position, prior_items, robust, use_all, no_curvature, no_loo,
            report_path, output, overwrite, verbose, quiet):
    """Fit a camera to the control points in GCPS and write it to OUTPUT (camera.json).

    GCPS is a CSV (id,u,v,x,y,z[,use][,sigma_px]) or GeoJSON table. Prints each GCP's
    residual (projected minus measured, px), the RMSE of the fitted GCPs and of the
    check points (use=0), the free parameters with their standard deviations, and
    warnings. Starts automatically when no initial values are given.
    """
    import logging

    import numpy as np

    from ..calibrate import calibrate
    from ..camera import Camera
    from ..errors import InputError
    from ..gcps import fill_heights, read_gcps, transform_gcps
    from ..io import check_output
    from ..report import plot_residuals, residual_table

    log = logging.getLogger("glmono")
    check_output(output, overwrite)
    if report_path is not None:
        check_output(report_path, overwrite)
        if not str(report_path).lower().endswith(".png"):
            raise InputError(f"{report_path}: the report is written as PNG (.png)")

    init_cam = Camera.load(init_path) if init_path else None
    size = _image_size(photo, image_size, init_cam)
    terrain = None
    if dem_path is not None:
        from ..terrain import DemSampler

        # heights at the GCPs and around candidate cameras only: a large DEM is never
        # read whole here
        terrain = DemSampler(dem_path, dem_crs=dem_crs, crs=crs)
    target = terrain.crs.to_string() if terrain is not None else crs
    if target is None and init_cam is not None:
        target = init_cam.crs
    gcps = read_gcps(gcps_path, columns)
    if gcp_crs is not None:
        if target is None:
            raise InputError(f"{gcps_path}: --gcp-crs needs a target CRS (--dem or --crs)")
        gcps = transform_gcps(gcps, gcp_crs, target)
    gcps = fill_heights(gcps, terrain)
    if use_all:
        gcps = gcps.with_use(np.ones(len(gcps), bool))

    initial: dict = {}
    if init_cam is not None:
        initial.update(dict(zip(("x", "y", "z", "pan", "tilt", "roll", "f", "cx", "cy",
                                 "k1", "k2", "k3", "p1", "p2"),
                                init_cam.to_vector().tolist(), strict=True)))
    for name, value in (("pan", pan), ("tilt", tilt), ("roll", roll), ("f", focal)):
        if value is not None:
            initial[name] = value
    if position is not None:
        initial["position"] = position
    priors: dict = {}
    if prior_position is not None:
        priors["position"] = prior_position
    for name, value, sigma in prior_items:
        priors[name] = (value, sigma)

    result = calibrate(gcps, size, free=free_names, fixed=fix_names, initial=initial,
                       priors=priors, robust=robust, terrain=terrain,
                       curvature=not no_curvature, crs=target, loo=not no_loo)
    on_dem = None
    record = dict(result.camera.calibration, gcp_file=str(gcps_path))
    if terrain is not None:
        from ..report import gcp_ground_checks
        from ..terrain import load_dem_for_cameras

        # the terrain the GCPs' rays cross: out to 1.5x the farthest GCP
        reach = 1.5 * float(np.max(np.hypot(*(gcps.xyz[:, :2] - result.camera.center[:2]).T)))
        view = load_dem_for_cameras(dem_path, result.camera, dem_crs=dem_crs,
                                    max_distance=reach + 100.0)
        on_dem = gcp_ground_checks(result, view)
        record["gcps"] = [dict(entry, landing_m=_num(land), ground_sigma_m=_num(sig))
                          for entry, land, sig in zip(record["gcps"], *on_dem, strict=True)]
    click.echo(residual_table(result, on_dem))
    if report_path is not None:
        plot_residuals(result, report_path, photo=photo, overwrite=overwrite)
        log.info("wrote %s", report_path)
    with_source = record
    result.camera.replace(calibration=with_source).save(output)
    log.info("wrote %s", output)


def _num(x) -> float | None:
    """A JSON-safe float (None for NaN)."""
    import math

    return float(x) if math.isfinite(float(x)) else None


def _image_size(photo, image_size, init_cam):
    """(W, H) from --photo (read lazily), --image-size, or the --init camera."""
    from ..errors import InputError

    if photo is not None and image_size:
        raise InputError("give either --photo or --image-size, not both")
    if photo is not None:
        from ..photo import photo_size

        return photo_size(photo)
    if image_size:
        if min(image_size) <= 0:
            raise InputError(f"--image-size must be positive, got {image_size}")
        return tuple(image_size)
    if init_cam is not None:
        return init_cam.image_size
    raise InputError("give the photo (--photo) or its size (--image-size W H)")
