"""glmono reorient: a time-lapse frame's own rotation against a calibrated reference."""

from __future__ import annotations

import click

from .options import dem_nodata_option, handle_errors, output_options, verbosity


@click.command("reorient")
@click.argument("photo", type=click.Path(dir_okay=False))
@click.option("--reference", nargs=2, required=True, type=click.Path(dir_okay=False),
              metavar="REF_PHOTO REF_CAMERA",
              help="The reference frame and its calibrated camera.json.")
@click.option("--mask", "mask_path", type=click.Path(dir_okay=False), default=None,
              help="Image of the photo's size: features only where it is not 0 (black = "
                   "ignore a timestamp overlay, a logo, the mast).")
@click.option("--dem", "dem_path", type=click.Path(dir_okay=False), default=None,
              help="DEM (optional): drop features on the sky and clouds, weight distant "
                   "terrain over near ground.")
@click.option("--dem-crs", default=None, help="CRS of a DEM file that carries none.")
@dem_nodata_option
@output_options
@verbosity
@handle_errors
def command(photo, reference, mask_path, dem_path, dem_crs, dem_nodata, output, overwrite,
            verbose, quiet):
    """Find PHOTO's rotation against a calibrated reference frame; write its camera.

    The camera keeps the reference's position and lens (f, principal point, distortion)
    and gets its own pan, tilt and roll, found from the two photos alone (a pure rotation
    maps one onto the other through the camera model). Prints the rotation (frame minus
    reference: pan about the vertical, tilt about the camera's horizontal axis, roll about
    the optical axis, degrees), the largest pixel shift it causes, the residual (px) and
    the share of feature matches that agree. Exits with an error when the frame cannot be
    aligned (fog, a covered lens, another scene) rather than writing a wrong camera.
    """
    import logging

    from ..io import check_output
    from ..workflow import prepare_reference, reorient_frame

    log = logging.getLogger("glmono")
    check_output(output, overwrite)
    ref_photo, ref_camera = reference
    ref = prepare_reference(ref_photo, ref_camera, mask=mask_path, dem=dem_path,
                            dem_crs=dem_crs, dem_nodata=dem_nodata)
    result = reorient_frame(photo, ref, output, overwrite=overwrite)
    dpan, dtilt, droll = result.rotation_deg
    click.echo(f"rotation: pan {dpan:+.4f}°, tilt {dtilt:+.4f}°, roll {droll:+.4f}° "
               f"({result.angle_deg:.4f}°, up to {result.shift_px:.2f} px)")
    click.echo(f"residual {result.rmse_px:.2f} px; {result.n_inliers} of {result.n_matches} "
               f"matches agree ({100 * result.inlier_share:.0f} %)")
    for w in result.warnings:
        log.warning(w)
    log.info("wrote %s", output)
