"""glmono render: a synthetic view of the DEM from the camera, to check alignment."""

from __future__ import annotations

import click

from .options import dem_options, handle_errors, output_options, progress, verbosity


@click.command("render")
@click.argument("camera_path", metavar="CAMERA", type=click.Path(dir_okay=False))
@dem_options
@click.option("--photo", type=click.Path(dir_okay=False), default=None,
              help="Blend the synthetic view with this photo.")
@click.option("--blend", type=click.FloatRange(0, 1), default=0.5, show_default=True,
              help="Weight of the synthetic view when blending with --photo.")
@click.option("--drape", type=click.Path(dir_okay=False), default=None,
              help="Drape this georeferenced raster (ortho, scanned map) on the terrain.")
@click.option("--drape-labels", type=click.Path(dir_okay=False), default=None,
              help="Write the classes of this classified map raster (one integer band) "
                   "as a label image in photo geometry instead (palette PNG/TIFF, exact "
                   "per pixel; 0 = no ground or no class).")
@click.option("--gcps", "gcps_path", type=click.Path(dir_okay=False), default=None,
              help="Mark these GCPs: observed pixel (ring) and where the camera projects "
                   "their world position (cross).")
@click.option("--columns", default=None, help="GCP column mapping, e.g. name=id,x_img=u.")
@click.option("--no-edges", is_flag=True, help="Do not draw silhouettes and skyline.")
@output_options
@verbosity
@handle_errors
def command(camera_path, dem_path, dem_crs, no_curvature, max_distance, dem_nodata, clearance,
            photo, blend, drape, drape_labels, gcps_path, columns, no_edges, output, overwrite,
            verbose, quiet):
    """Render the DEM as CAMERA sees it (photo size, distortion, occlusion) to a PNG.

    Hillshaded by default; --drape colours it with any georeferenced raster (the
    map → photo direction); --photo blends it with the photo; silhouettes and the
    skyline are drawn in red unless --no-edges.
    """
    import logging

    import numpy as np
    from PIL import Image

    from ..errors import InputError
    from ..io import atomic_path, check_output
    from ..lookup import compute_lut
    from ..progress import bar_progress
    from ..render import draw_gcps, read_drape, save_metadata, synthetic_view
    from ..workflow import clearance_metadata, load_camera, open_terrain

    log = logging.getLogger("glmono")
    check_output(output, overwrite)
    if not str(output).lower().endswith((".png", ".jpg", ".jpeg", ".tif", ".tiff")):
        raise InputError(f"{output}: the view must be written as .png, .jpg or .tif")
    if drape_labels and (drape or photo or gcps_path):
        raise InputError("--drape-labels: writes a label image; it cannot be combined with "
                         "--drape, --photo or --gcps")
    cam = load_camera(camera_path, no_curvature=no_curvature, clearance=clearance)
    photo_rgb = None
    if photo is not None:
        from ..photo import read_photo

        photo_rgb = read_photo(photo, expected_size=cam.image_size).as_rgb8()
    terrain = open_terrain(dem_path, cam, camera_paths=camera_path, dem_crs=dem_crs,
                           max_distance=max_distance, dem_nodata=dem_nodata)
    with progress(desc="render", quiet=quiet, unit="px") as bar:
        lut = compute_lut(cam, terrain, progress=bar_progress(bar))
    if not lut.hit.any():
        log.warning("no pixel of the photo sees the terrain")
    if drape_labels:
        from ..workflow import make_photo_labels

        values, _ = make_photo_labels(output, cam, terrain, drape_labels, lut=lut,
                                      overwrite=overwrite)
        log.info("wrote %s: %d class(es) on the photo", output,
                 len(np.unique(values[values > 0])))
        return
    colours = read_drape(drape, lut, terrain.crs_wkt()) if drape else None
    view = synthetic_view(lut, terrain, drape=colours, photo=photo_rgb, blend=blend,
                          edges=not no_edges)
    if gcps_path:
        from ..gcps import read_gcps

        table = read_gcps(gcps_path, columns=columns)
        view = draw_gcps(view, table.uv, cam.project(table.xyz), labels=table.ids)
    with atomic_path(output, overwrite=overwrite) as tmp:
        Image.fromarray(view).save(tmp, **save_metadata(output,
                                                        clearance_metadata(cam, terrain)))
    log.info("wrote %s", output)
