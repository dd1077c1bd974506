"""glmono register: the camera from the photo, a DEM and a rough position (no GCPs)."""

from __future__ import annotations

import click

from .options import dem_nodata_option, handle_errors, output_options, verbosity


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
@click.option("--columns", default=None, help="GCP column mapping, e.g. name=id,x_img=u.")
@click.option("--ortho", "ortho_path", type=click.Path(dir_okay=False), default=None,
              help="Any georeferenced image: colours the synthetic view that is matched "
                   "with the photo (default: the DEM's hillshade).")
@click.option("--mask", "mask_path", type=click.Path(dir_okay=False), default=None,
              help="Image whose white pixels are ignored (frame, caption, people).")
@click.option("--no-curvature", is_flag=True, help="Turn off Earth curvature and refraction.")
@click.option("--max-distance", type=float, default=None,
              help="Ignore terrain farther than this from the position (metres).")
@click.option("--report", "report_path", type=click.Path(dir_okay=False), default=None,
              help="Write a PNG: detected and DEM skylines, automatic GCPs, heading scores.")
@output_options
@verbosity
@handle_errors
def command(photo_path, dem_path, dem_crs, dem_nodata, position_text, position_sigma,
            position_crs, position_from_exif, height_above_ground, fov, gcps_path, columns,
            ortho_path, mask_path, no_curvature, max_distance, report_path, output,
            overwrite, verbose, quiet):
    """Find the camera of PHOTO from the DEM and a rough position, with no GCPs.

    Give the position as --position X Y [Z] (the DEM's CRS, or --position-crs), or
    --position-from-exif. The photo's skyline is matched with the DEM's (a panorama
    rendered from the position), then a synthetic view with the photo (automatic GCPs,
    also written beside OUTPUT as a CSV for glmono calibrate). Refuses, with one line
    saying what to give, when the photo cannot be registered with confidence.
    """
    import logging
    from pathlib import Path

    from ..errors import InputError
    from ..io import check_output
    from ..photo import read_photo
    from ..register import register_photo, write_gcps_csv
    from ..skyline import read_mask
    from .options import progress

    log = logging.getLogger("glmono")
    check_output(output, overwrite)
    csv_path = Path(output).with_name(Path(output).stem + "_gcps.csv")
    check_output(csv_path, overwrite)
    if report_path is not None:
        check_output(report_path, overwrite)
        if not str(report_path).lower().endswith(".png"):
            raise InputError(f"{report_path}: the report is written as PNG (.png)")
    photo = read_photo(photo_path)
    rgb = photo.as_rgb8()
    H, W = rgb.shape[:2]
    mask = read_mask(mask_path, (W, H)) if mask_path else None
    position_args = None
    if position_text is not None:
        try:
            position_args = [float(v) for v in position_text.split()]
        except ValueError:
            raise InputError(f"--position takes 2 or 3 numbers (X Y [Z]), got "
                             f"{position_text!r}") from None
    xyz, terrain = _position_and_terrain(photo_path, dem_path, dem_crs, position_args,
                                         position_crs, position_from_exif,
                                         height_above_ground, max_distance, dem_nodata)
    gcps = None
    if gcps_path is not None:
        from ..gcps import fill_heights, read_gcps

        gcps = fill_heights(read_gcps(gcps_path, columns), terrain)
    crs = terrain.crs.to_string()
    stages = ["skyline", "panorama", "search", "refine headings", "skyline fit",
              "matching + calibration", "check"]
    with progress(total=len(stages), desc="register", quiet=quiet, unit="stage") as bar:
        reg = register_photo(rgb, terrain, xyz, position_sigma=position_sigma, fov=fov,
                             gcps=gcps, drape_path=ortho_path, mask=mask,
                             curvature=not no_curvature, crs=crs,
                             progress=lambda name: bar.update(1))
    cam = reg.result.camera
    record = dict(cam.calibration, photo=str(photo_path), gcp_file=str(csv_path))
    click.echo(f"pan {cam.pan:.2f}°, tilt {cam.tilt:.2f}°, roll {cam.roll:.2f}°, "
               f"f {cam.f:.1f} px, k1 {cam.k1:.4f}, position "
               f"{cam.position[0]:.2f} {cam.position[1]:.2f} {cam.position[2]:.2f}")
    n_auto = 0 if reg.auto_gcps is None else len(reg.auto_gcps)
    rmse = reg.result.rmse_px
    click.echo(f"skyline RMS {reg.skyline_rmse_px:.2f} px over {100 * reg.skyline_match:.0f} "
               f"% of it; ambiguity {reg.ambiguity:.2f}; {n_auto} automatic GCPs"
               + (f", RMSE {rmse:.2f} px" if rmse == rmse else ""))
    for w in reg.result.warnings:
        log.warning("%s", w)
    if report_path is not None:
        from ..report import plot_registration

        plot_registration(reg, rgb, report_path, overwrite=overwrite)
        log.info("wrote %s", report_path)
    if reg.auto_gcps is not None:
        write_gcps_csv(reg.result, csv_path, overwrite=overwrite)
        log.info("wrote %s", csv_path)
    else:
        record["gcp_file"] = None
    cam.replace(calibration=record).save(output)
    log.info("wrote %s", output)


def _position_and_terrain(photo_path, dem_path, dem_crs, position_args, position_crs,
                          from_exif, height_above_ground, max_distance, dem_nodata=None):
    """The camera position (x, y, z) in the DEM's CRS and the DEM around it."""
    import math

    import numpy as np

    from ..errors import InputError
    from ..terrain import dem_extent, load_dem

    if from_exif and position_args:
        raise InputError("give either --position or --position-from-exif, not both")
    if from_exif:
        lon, lat, alt = _exif_position(photo_path)
        values, position_crs = [lon, lat] + ([alt] if alt is not None else []), "EPSG:4326"
    elif position_args:
        values = list(position_args)
    else:
        raise InputError("give the camera position: --position X Y [Z] (or "
                         "--position-from-exif)")
    if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values):
        raise InputError(f"--position takes 2 or 3 numbers (X Y [Z]), got "
                         f"{' '.join(map(str, values))}")
    dem_crs_obj, bounds = dem_extent(dem_path, dem_crs)
    x, y = values[0], values[1]
    if position_crs is not None:
        from pyproj import CRS, Transformer

        try:
            src = CRS.from_user_input(position_crs)
        except Exception:
            raise InputError(f"--position-crs: not a CRS: {position_crs!r}") from None
        x, y = Transformer.from_crs(src, dem_crs_obj, always_xy=True).transform(x, y)
    left, bottom, right, top = bounds
    if not (left <= x <= right and bottom <= y <= top):
        raise InputError(f"--position {x:.2f} {y:.2f} is outside the DEM {dem_path} "
                         f"({left:.0f}..{right:.0f}, {bottom:.0f}..{top:.0f}); check "
                         "--position-crs and --dem-crs")
    window = None
    if max_distance is not None:
        if not (max_distance > 0):
            raise InputError(f"--max-distance must be positive, got {max_distance}")
        window = (x - max_distance, y - max_distance, x + max_distance, y + max_distance)
    terrain = load_dem(dem_path, dem_crs=dem_crs, bounds=window, nodata=dem_nodata)
    ground = float(terrain.height_at(np.array([x]), np.array([y]))[0])
    if len(values) == 3:
        z = values[2]
    elif math.isfinite(ground):
        z = ground + height_above_ground
    else:
        raise InputError(f"--position {x:.2f} {y:.2f}: the DEM has no height there; give Z")
    return np.array([x, y, z]), terrain


def _exif_position(photo_path):
    """(longitude, latitude, altitude or None) from the photo's EXIF GPS tags."""
    from PIL import Image

    from ..errors import InputError

    try:
        with Image.open(photo_path) as im:
            gps = im.getexif().get_ifd(0x8825)
    except OSError as exc:
        raise InputError(f"{photo_path}: cannot read EXIF ({exc})") from None
    if not gps or 2 not in gps or 4 not in gps:
        raise InputError(f"{photo_path}: the photo has no EXIF GPS position; give "
                         "--position X Y [Z]")

    def degrees(dms, ref):
        d, m, s = (float(v) for v in dms)
        value = d + m / 60.0 + s / 3600.0
        return -value if str(ref).upper() in ("S", "W") else value

    lat = degrees(gps[2], gps.get(1, "N"))
    lon = degrees(gps[4], gps.get(3, "E"))
    alt = float(gps[6]) * (-1.0 if gps.get(5) == 1 else 1.0) if 6 in gps else None
    return lon, lat, alt
