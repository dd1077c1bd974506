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
def command(camera_path, dem_path, dem_crs, no_curvature, max_distance, output, overwrite,
            memory_limit, verbose, quiet):
    """Per-pixel world X, Y, Z of the photo seen by CAMERA, into OUTPUT (.tif or .npz).

    Float64, NaN where a pixel sees no terrain. The TIFF has 3 bands (X, Y, Z) in photo
    geometry with the CRS in its GLMONO_CRS tag; the .npz adds depth (z_cam, metres).
    Heights are TRUE heights in the DEM's datum. A LUT larger than a quarter of
    --memory-limit is computed and written block by block (TIFF only).
    """
    import logging

    from ..errors import InputError
    from ..io import check_output
    from ..lookup import LUT_BYTES_PER_PIXEL, compute_lut, lut_tile_for, write_lut, write_lut_blocks
    from .common import load_camera, load_terrain

    log = logging.getLogger("glmono")
    check_output(output, overwrite)
    budget = memory_bytes(memory_limit)
    if not str(output).lower().endswith((".tif", ".tiff", ".npz")):
        raise InputError(f"{output}: the LUT must be written as .tif, .tiff or .npz")
    cam = load_camera(camera_path, no_curvature)
    W, H = cam.image_size
    in_memory = W * H * LUT_BYTES_PER_PIXEL <= budget // 4
    if not in_memory and str(output).lower().endswith(".npz"):
        raise InputError(f"{output}: a {W}x{H} LUT needs {W * H * LUT_BYTES_PER_PIXEL / 2**30:.1f}"
                         " GiB in memory for .npz, more than a quarter of --memory-limit; "
                         "write a .tif (streamed) or raise --memory-limit")
    terrain = load_terrain(dem_path, cam, camera_path, dem_crs, max_distance,
                           memory_limit=budget)
    tile = lut_tile_for(budget)
    with progress(total=W * H, desc="lut", quiet=quiet, unit="px") as bar:
        if in_memory:
            lut = compute_lut(cam, terrain, progress=bar.update, tile=tile)
            stats = lut_summary(lut, cam)
        else:
            log.info("%d x %d LUT written block by block (tiles of %d px)", W, H, tile)
            stats = write_lut_blocks(cam, terrain, output, overwrite=overwrite, tile=tile,
                                     progress=bar.update)
    if not stats["hit"]:
        log.warning("no pixel of the photo sees the terrain (sky, or the DEM is out of view)")
    else:
        log.info("%d x %d pixels, %.1f %% see terrain at %.0f to %.0f m", W, H,
                 100 * stats["hit"] / stats["pixels"], stats["dmin"], stats["dmax"])
    if in_memory:
        write_lut(lut, output, overwrite=overwrite)
    log.info("wrote %s", output)


def lut_summary(lut, cam) -> dict:
    """hit (pixels that see terrain), pixels, and the distance range dmin, dmax (m) from
    every 4th pixel each way: cheap next to the LUT itself."""
    import numpy as np

    hit = np.isfinite(lut.data[..., 3])
    stats = dict(hit=int(hit.sum()), pixels=hit.size)
    sample = lut.data[::4, ::4]
    seen = np.isfinite(sample[..., 3])
    if seen.any():
        d = np.linalg.norm(sample[seen][:, :3] - cam.center, axis=1)
        stats.update(dmin=float(d.min()), dmax=float(d.max()))
    elif stats["hit"]:
        d = np.linalg.norm(lut.xyz[hit] - cam.center, axis=1)
        stats.update(dmin=float(d.min()), dmax=float(d.max()))
    return stats
