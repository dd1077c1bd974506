"""glmono calibrate: fit a camera to ground control points."""

from __future__ import annotations

import click

from .options import dem_nodata_option, handle_errors, output_options, verbosity


@click.command("calibrate")
@click.argument("gcps_path", metavar="GCPS", type=click.Path(dir_okay=False))
@click.option("--photo", type=click.Path(dir_okay=False),
              help="The photo (only its size is read; also the report's background).")
@click.option("--image-size", nargs=2, type=int, default=None, metavar="W H",
              help="Image size in pixels when no --photo is given.")
@click.option("--dem", "dem_path", type=click.Path(dir_okay=False), default=None,
              help="DEM: heights for GCPs without z, and a soft prior that keeps the "
                   "camera from standing far under its surface (far: beyond the "
                   "surface's own uncertainty there, from the local relief); never a "
                   "reason to return no camera.")
@click.option("--dem-crs", default=None, help="CRS of a DEM file that carries none.")
@dem_nodata_option
@click.option("--crs", default=None,
              help="World CRS of the camera (default: the DEM's, else the GCPs').")
@click.option("--gcp-crs", default=None, help="CRS of the GCP world coordinates.")
@click.option("--position-crs", default=None,
              help="CRS of --position and --prior-position (e.g. EPSG:4326 for a GNSS "
                   "survey: X = longitude, Y = latitude; Z kept).")
@click.option("--columns", default=None, metavar="MAPPING",
              help="Column names, e.g. 'name=id,x_img=u,y_img=v,x_world=x,y_world=y,"
                   "z_world=z,lstsq_IO=use'.")
@click.option("--free", "free_names", default=None, metavar="NAMES",
              help="Free parameters (comma separated: x,y,z,pan,tilt,roll,f,cx,cy,k1,k2,"
                   "k3,p1,p2,fy or position, orientation, pose, principal_point, distortion, "
                   "all = the 14 without fy). fy frees a separate vertical focal length "
                   "(non-square pixels). Default: pose and f, plus the lens terms "
                   "(k1, k2, principal point, k3, p1/p2) that lower the leave-one-out "
                   "error (the table says which and why).")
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
def command(gcps_path, photo, image_size, dem_path, dem_crs, dem_nodata, crs, gcp_crs,
            position_crs, columns,
            free_names, fix_names, position, pan, tilt, roll, focal, init_path,
            prior_position, prior_items, robust, use_all, no_curvature, no_loo,
            report_path, output, overwrite, verbose, quiet):
    """Fit a camera to the control points in GCPS and write it to OUTPUT (camera.json).

    GCPS is a CSV (id,u,v,x,y,z[,use][,sigma_px]) or GeoJSON table. Prints each GCP's
    residual (projected minus measured, px) and its leave-one-out residual (the camera
    fitted without it), the leave-one-out RMSE (what a new point can expect), the RMSE
    of the fitted GCPs and of the check points (use=0), which lens terms were freed and
    why, the free parameters with their standard deviations, and warnings (check points
    or frame corners outside the GCPs' hull, a camera under the DEM). Starts
    automatically when no initial values are given. --report draws the residuals and
    the GCPs' hull over the photo.
    """
    import logging

    from ..camera import Camera
    from ..errors import InputError
    from ..io import check_output
    from ..report import plot_residuals, residual_table
    from ..workflow import calibrate_from_files, save_camera

    log = logging.getLogger("glmono")
    check_output(output, overwrite)
    if report_path is not None:
        check_output(report_path, overwrite)
        if not str(report_path).lower().endswith(".png"):
            raise InputError(f"{report_path}: the report is written as PNG (.png)")
    initial: dict = {}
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
    done = calibrate_from_files(
        gcps_path, photo=photo, size=image_size or None,
        init=Camera.load(init_path) if init_path else None, dem=dem_path, dem_crs=dem_crs,
        dem_nodata=dem_nodata,
        crs=crs, gcp_crs=gcp_crs, position_crs=position_crs, columns=columns,
        use_all=use_all, initial=initial,
        priors=priors, free=free_names, fixed=fix_names, robust=robust,
        curvature=not no_curvature, loo=not no_loo)
    click.echo(residual_table(done.result, done.ground))
    if report_path is not None:
        plot_residuals(report_path, done.result, photo=photo, overwrite=overwrite)
        log.info("wrote %s", report_path)
    save_camera(output, done.camera, overwrite=overwrite)
    log.info("wrote %s", output)
