"""glmono register: the camera from the photo, a DEM and a rough position (no GCPs)."""

from __future__ import annotations

import click

from .options import (
    dem_nodata_option,
    handle_errors,
    memory_bytes,
    memory_option,
    output_options,
    verbosity,
)


class _RegisterCommand(click.Command):
    """Lets --position take two or three numbers (X Y [Z]): the numbers after it are
    joined into one value before click parses the line."""

    def parse_args(self, ctx, args):
        args = list(args)
        if "--position" in args:
            i = args.index("--position")
            j = i + 1
            while j < len(args) and j < i + 4 and _is_number(args[j]):
                j += 1
            args[i + 1:j] = [" ".join(args[i + 1:j])]
        return super().parse_args(ctx, args)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


@click.command("register", cls=_RegisterCommand)
@click.argument("photo_path", metavar="PHOTO", type=click.Path(dir_okay=False))
@click.option("--dem", "dem_path", required=True, type=click.Path(dir_okay=False),
              help="Digital elevation model (any GDAL raster).")
@click.option("--dem-crs", default=None,
              help="CRS of a DEM file that carries none (e.g. EPSG:32632).")
@dem_nodata_option
@click.option("--position", "position_text", default=None, metavar="X Y [Z]",
              help="Camera position (the DEM's CRS, or --position-crs); without Z the "
                   "camera stands --height-above-ground over the DEM.")
@click.option("--position-sigma", type=float, default=10.0, show_default=True,
              help="Standard deviation of the position (metres): a weighted prior.")
@click.option("--position-crs", default=None,
              help="CRS of --position (e.g. EPSG:4326: then X = longitude, Y = latitude).")
@click.option("--position-from-exif", is_flag=True,
              help="Take the position from the photo's EXIF GPS tags.")
@click.option("--height-above-ground", type=float, default=1.7, show_default=True,
              help="Camera height over the DEM when Z is not given (metres).")
@click.option("--fov", nargs=2, type=float, default=(15.0, 110.0), show_default=True,
              metavar="MIN MAX", help="Horizontal field-of-view search range (degrees).")
@click.option("--gcps", "gcps_path", type=click.Path(dir_okay=False), default=None,
              help="Hand-picked GCPs (CSV/GeoJSON) fitted with the automatic ones.")
@click.option("--gcp-crs", default=None,
              help="CRS of the --gcps world coordinates (default: the DEM's).")
@click.option("--columns", default=None, help="GCP column mapping, e.g. name=id,x_img=u.")
@click.option("--ortho", "ortho_path", type=click.Path(dir_okay=False), default=None,
              help="Any georeferenced image: colours the synthetic view that is matched "
                   "with the photo (default: the DEM's hillshade).")
@click.option("--mask", "mask_path", type=click.Path(dir_okay=False), default=None,
              help="Image whose white pixels are ignored (frame, caption, people).")
@click.option("--no-auto-mask", is_flag=True,
              help="Do not look for a printed frame, caption strip or burnt-in text "
                   "(a timestamp) to leave out.")
@click.option("--no-curvature", is_flag=True, help="Turn off Earth curvature and refraction.")
@click.option("--max-distance", type=float, default=None,
              help="Ignore terrain farther than this from the position (metres).")
@click.option("--report", "report_path", type=click.Path(dir_okay=False), default=None,
              help="Write a PNG: detected and DEM skylines, automatic GCPs, heading scores.")
@memory_option
@output_options
@verbosity
@handle_errors
def command(photo_path, dem_path, dem_crs, dem_nodata, position_text, position_sigma,
            position_crs, position_from_exif, height_above_ground, fov, gcps_path, gcp_crs,
            columns,
            ortho_path, mask_path, no_auto_mask, no_curvature, max_distance, report_path,
            memory_limit, output, overwrite, verbose, quiet):
    """Find the camera of PHOTO from the DEM and a rough position, with no GCPs.

    Give the position as --position X Y [Z] (the DEM's CRS, or --position-crs), or
    --position-from-exif. The photo's skyline is matched with the DEM's (a panorama
    rendered from the position), then a synthetic view with the photo (automatic GCPs,
    also written beside OUTPUT as a CSV for glmono calibrate). Refuses, with one line
    saying what to give, when the photo cannot be registered with confidence.
    """
    import functools
    import logging

    from ..errors import InputError
    from ..io import check_output
    from ..workflow import register_from_files, registration_gcp_path, save_registration
    from .options import progress

    log = logging.getLogger("glmono")
    budget = memory_bytes(memory_limit)
    check_output(output, overwrite)
    check_output(registration_gcp_path(output), overwrite)
    if report_path is not None:
        check_output(report_path, overwrite)
        if not str(report_path).lower().endswith(".png"):
            raise InputError(f"{report_path}: the report is written as PNG (.png)")
    position = None
    if position_text is not None:
        try:
            position = [float(v) for v in position_text.split()]
        except ValueError:
            raise InputError(f"--position takes 2 or 3 numbers (X Y [Z]), got "
                             f"{position_text!r}") from None
    reg, rgb = register_from_files(
        photo_path, dem_path, position=position, position_crs=position_crs,
        from_exif=position_from_exif, position_sigma=position_sigma,
        height_above_ground=height_above_ground, fov=fov, gcps=gcps_path, gcp_crs=gcp_crs,
        columns=columns, ortho=ortho_path, mask=mask_path, auto_mask=not no_auto_mask,
        curvature=not no_curvature, dem_crs=dem_crs, dem_nodata=dem_nodata,
        max_distance=max_distance, memory_limit=budget,
        progress=functools.partial(progress, quiet=quiet))
    cam = reg.result.camera
    click.echo(f"pan {cam.pan:.2f}°, tilt {cam.tilt:.2f}°, roll {cam.roll:.2f}°, "
               f"f {cam.f:.1f} px, k1 {cam.k1:.4f}, position "
               f"{cam.position[0]:.2f} {cam.position[1]:.2f} {cam.position[2]:.2f}")
    n_auto = 0 if reg.auto_gcps is None else len(reg.auto_gcps)
    rmse = reg.result.rmse_px
    click.echo(f"skyline RMS {reg.skyline_rmse_px:.2f} px over {100 * reg.skyline_match:.0f} "
               f"% of it; ambiguity {reg.ambiguity:.2f}; {n_auto} automatic GCPs"
               + (f", RMSE {rmse:.2f} px" if rmse == rmse else ""))
    if reg.print_mask is not None and reg.print_mask.bands:
        click.echo(f"left out as not landscape: {reg.print_mask.summary()}")
    for w in reg.result.warnings:
        log.warning("%s", w)
    if report_path is not None:
        from ..report import plot_registration

        plot_registration(report_path, reg, rgb, overwrite=overwrite)
        log.info("wrote %s", report_path)
    save_registration(output, reg, photo=photo_path, overwrite=overwrite)
    log.info("wrote %s", output)
