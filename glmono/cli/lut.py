"""glmono lut: per-pixel world coordinates of a photo (photo geometry)."""

from __future__ import annotations

import click

from .options import dem_options, handle_errors, output_options, progress, verbosity


@click.command("lut")
@click.argument("camera_path", metavar="CAMERA", type=click.Path(dir_okay=False))
@dem_options
@output_options
@verbosity
@handle_errors
def command(camera_path, dem_path, dem_crs, no_curvature, max_distance, output, overwrite,
            verbose, quiet):
    """Per-pixel world X, Y, Z of the photo seen by CAMERA, into OUTPUT (.tif or .npz).

    Float64, NaN where a pixel sees no terrain. The TIFF has 3 bands (X, Y, Z) in photo
    geometry with the CRS in its GLMONO_CRS tag; the .npz adds depth (z_cam, metres).
    Heights are TRUE heights in the DEM's datum.
    """
    import logging

    import numpy as np

    from ..io import check_output
    from ..lookup import compute_lut, write_lut
    from .common import load_camera, load_terrain

    log = logging.getLogger("glmono")
    check_output(output, overwrite)
    if not str(output).lower().endswith((".tif", ".tiff", ".npz")):
        from ..errors import InputError

        raise InputError(f"{output}: the LUT must be written as .tif, .tiff or .npz")
    cam = load_camera(camera_path, no_curvature)
    terrain = load_terrain(dem_path, cam, camera_path, dem_crs, max_distance)
    W, H = cam.image_size
    with progress(total=W * H, desc="lut", quiet=quiet, unit="px") as bar:
        lut = compute_lut(cam, terrain, progress=bar.update)
    # the summary from every 4th pixel each way: cheap next to the LUT itself
    sample = lut.data[::4, ::4]
    hit = np.isfinite(sample[..., 3])
    if not hit.any() and not np.isfinite(lut.data[..., 3]).any():
        log.warning("no pixel of the photo sees the terrain (sky, or the DEM is out of view)")
    elif hit.any():
        d = np.linalg.norm(sample[hit][:, :3] - cam.center, axis=1)
        log.info("%d x %d pixels, about %.1f %% see terrain at %.0f to %.0f m", W, H,
                 100 * hit.mean(), d.min(), d.max())
    write_lut(lut, output, overwrite=overwrite)
    log.info("wrote %s", output)
