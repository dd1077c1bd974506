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
def command(camera_path, dem_path, dem_crs, no_curvature, max_distance, output, overwrite,
            ortho_grid, components, pixel_sigma, dem_sigma, stride, method, draws, check,
            preview, verbose, quiet):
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
    import logging

    from ..errors import CameraError, InputError
    from ..io import check_output
    from ..uncertainty import COMPONENTS, covariance_from_camera, error_map
    from .common import load_camera, load_terrain

    log = logging.getLogger("glmono")
    check_output(output, overwrite)
    if not str(output).lower().endswith((".tif", ".tiff")):
        raise InputError(f"{output}: the error map must be written as .tif or .tiff")
    if preview is not None:
        check_output(preview, overwrite)
        if not str(preview).lower().endswith(".png"):
            raise InputError(f"{preview}: the preview must be a .png file")
    if draws < 2:
        raise InputError(f"--draws must be at least 2, got {draws}")
    if stride < 1:
        raise InputError(f"--stride must be a positive integer, got {stride}")
    if not pixel_sigma >= 0 or not dem_sigma >= 0:
        raise InputError("--pixel-sigma and --dem-sigma must be >= 0")
    sources = ()
    if components is not None:
        sources = COMPONENTS if components == "all" else tuple(
            c.strip() for c in components.split(",") if c.strip())
        bad = [c for c in sources if c not in COMPONENTS]
        if bad or not sources:
            raise InputError(f"--components: unknown source(s) {bad or components!r}; choose "
                             f"from {','.join(COMPONENTS)}")
    cam = load_camera(camera_path, no_curvature)
    names, _ = covariance_from_camera(cam)
    if not names:
        if sources and set(sources) <= {"camera"}:
            raise CameraError(f"{camera_path}: the camera has no calibration covariance "
                              "(calibration.covariance); --components camera needs one")
        log.warning("%s: no calibration covariance in the camera: its component of the "
                    "error is zero (run glmono calibrate to get one)", camera_path)
    terrain = load_terrain(dem_path, cam, camera_path, dem_crs, max_distance)
    from ..gl.passes import Scene

    with Scene.create(terrain, origin=cam.center) as scene:
        with progress(desc="error", quiet=quiet, unit="px") as bar:
            emap = error_map(cam, terrain, pixel_sigma=pixel_sigma, dem_sigma=dem_sigma,
                             stride=stride, components=sources or False, scene=scene,
                             progress=bar.update, method=method, check=check, draws=draws)
        if not emap.hit.any():
            log.warning("%s: no pixel of the photo sees the terrain of %s (sky, or the DEM "
                        "is out of view): the error map is empty (all NaN)", camera_path,
                        dem_path)
        if ortho_grid:
            _write_ortho(cam, terrain, emap, output, overwrite, scene)
        else:
            _write_photo(emap, output, overwrite)
    import numpy as np

    h = emap.samples[0]
    if emap.hit.any():
        log.info("sigma_h: median %.2f m, 95th percentile %.2f m over %.1f %% of the photo",
                 float(np.nanmedian(h)), float(np.nanpercentile(h, 95)),
                 100 * emap.hit.mean())
    if preview is not None:
        write_preview(emap, preview, overwrite)
        log.info("wrote %s", preview)
    log.info("wrote %s", output)


def _tags(emap, product):
    return dict(GLMONO_CRS=emap.crs_wkt, GLMONO_PRODUCT=product,
                GLMONO_HEADLINE="sigma_h = sqrt(trace) of the horizontal covariance, metres",
                GLMONO_STRIDE=str(emap.stride), GLMONO_PIXEL_SIGMA=str(emap.pixel_sigma),
                GLMONO_DEM_SIGMA=str(emap.dem_sigma),
                GLMONO_CAMERA_PARAMS=",".join(emap.camera_params))


def _write_photo(emap, path, overwrite):
    import warnings

    import numpy as np
    import rasterio
    from rasterio.errors import NotGeoreferencedWarning

    from ..io import atomic_path
    from ..uncertainty import BAND_DESCRIPTIONS

    W, H = emap.image_size
    nb = len(emap.band_names)
    from ..io import GTIFF_OPTIONS

    profile = dict(GTIFF_OPTIONS, width=W, height=H, count=nb, dtype="float32", nodata=np.nan)
    with atomic_path(path, overwrite=overwrite) as tmp:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            with rasterio.open(tmp, "w", **profile) as dst:
                dst.update_tags(**_tags(emap, "error"))
                for i, name in enumerate(emap.band_names):
                    dst.set_band_description(i + 1, name)
                    dst.update_tags(i + 1, DESCRIPTION=BAND_DESCRIPTIONS[name])
                step = 512
                for r0 in range(0, H, step):
                    r1 = min(H, r0 + step)
                    dst.write(emap.rows(r0, r1), window=rasterio.windows.Window(0, r0, W,
                                                                                r1 - r0))


def ortho_values(cam, terrain, emap, scene=None):
    """The map's bands on the DEM grid: (nb, rows, cols) float32, NaN where unseen.

    Each valid cell centre (a vertex of the DEM mesh) is projected into the photo; it is
    seen when the exact ray through that position first meets the terrain at the cell
    (depth within 0.5 m + 0.2 %), and takes the photo-geometry map's value there.
    """
    import numpy as np

    from ..lookup import pixel_to_world

    rows, cols = terrain.shape
    xs, ys = terrain.cell_centres()
    X, Y = np.meshgrid(xs, ys)
    xyz = np.stack([X.ravel(), Y.ravel(), terrain.heights.ravel()], 1)
    out = np.full((len(emap.band_names), rows * cols), np.nan, dtype=np.float32)
    valid = np.flatnonzero(np.isfinite(xyz[:, 2]))
    uv, depth = cam.project(xyz[valid], return_depth=True)
    inframe = np.all(np.isfinite(uv), axis=1) & cam.in_frame(uv)
    sel, uv, depth = valid[inframe], uv[inframe], depth[inframe]
    if sel.size:
        hit = pixel_to_world(cam, terrain, uv, scene=scene)
        with np.errstate(invalid="ignore"):
            seen = hit[:, 3] >= depth - (0.5 + 2e-3 * depth)
        vals = emap.sample(uv[seen])
        out[:, sel[seen]] = vals.T
    return out.reshape(-1, rows, cols)


def _write_ortho(cam, terrain, emap, path, overwrite, scene):
    import numpy as np
    import rasterio

    from ..io import atomic_path
    from ..uncertainty import BAND_DESCRIPTIONS

    data = ortho_values(cam, terrain, emap, scene)
    rows, cols = terrain.shape
    from ..io import GTIFF_OPTIONS

    profile = dict(GTIFF_OPTIONS, width=cols, height=rows, count=data.shape[0],
                   dtype="float32", nodata=np.nan, crs=terrain.crs_wkt(),
                   transform=terrain.transform)
    with atomic_path(path, overwrite=overwrite) as tmp:
        with rasterio.open(tmp, "w", **profile) as dst:
            dst.update_tags(**_tags(emap, "error-ortho"))
            for i, name in enumerate(emap.band_names):
                dst.set_band_description(i + 1, name)
                dst.update_tags(i + 1, DESCRIPTION=BAND_DESCRIPTIONS[name])
            dst.write(data)


def write_preview(emap, path, overwrite=True, band="sigma_h"):
    """A PNG colour map of one band over the photo frame with a colour bar in metres."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import LogNorm, Normalize

    from ..io import atomic_path
    from ..uncertainty import BAND_DESCRIPTIONS

    W, H = emap.image_size
    s = emap.stride
    grid = emap.samples[emap.band_names.index(band)]
    step = max(1, int(np.ceil(max(grid.shape) / 1200)))
    grid = grid[::step, ::step]
    cell = s * step
    lo, hi = np.nanpercentile(grid, [1, 99]) if np.isfinite(grid).any() else (0.0, 1.0)
    norm = LogNorm(max(lo, 1e-3), max(hi, lo * 1.01, 1e-3 * 1.01)) if lo > 0 and hi / lo > 30 \
        else Normalize(lo, max(hi, lo + 1e-9))
    fig, ax = plt.subplots(figsize=(8, 8 * H / W + 0.8), dpi=150)
    try:
        ax.set_facecolor("#dddddd")
        im = ax.imshow(grid, cmap="viridis", norm=norm, interpolation="nearest",
                       extent=(-cell / 2, grid.shape[1] * cell - cell / 2,
                               grid.shape[0] * cell - cell / 2, -cell / 2))
        ax.set_xlim(-0.5, W - 0.5)
        ax.set_ylim(H - 0.5, -0.5)
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
        ax.set_title(f"{band}: {BAND_DESCRIPTIONS[band]}\npixel σ {emap.pixel_sigma:g} px, "
                     f"DEM σ {emap.dem_sigma:g} m; grey = no terrain", fontsize=9)
        cb = fig.colorbar(im, ax=ax, shrink=0.8)
        cb.set_label("metres")
        fig.tight_layout()
        with atomic_path(path, overwrite=overwrite) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
