"""The built-in demo: a realistic synthetic scene, then the whole workflow as a user runs it.

:func:`make_scene` builds terrain with real-looking relief (fractal noise, a valley and a
ridge) in UTM 32N coordinates, a textured land-cover map draped on it, a camera whose
parameters (including lens distortion) the solver is not told, a "photo" rendered by
glmono's own renderer, GCPs picked from it with pixel noise, and polygons drawn on the
photo. :func:`run_workflow` then runs the commands (calibrate, render, lut, ortho,
viewshed, monoplot, area, error, register) exactly as a user would from the shell and
reports each result against the known truth.
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .camera import Camera
from .terrain import Terrain

#: the demo scene sits in UTM 32N near Finse, Norway
DEMO_EPSG = 32632
DEMO_ORIGIN = (415000.0, 6722000.0)  # top-left corner of the DEM


def fractal_relief(rows: int, cols: int, cell: float, seed: int = 7) -> np.ndarray:
    """Heights (rows, cols) in metres: fractal noise, a valley and a ridge, 900–1700 m."""
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(seed)
    z = np.zeros((rows, cols))
    for octave in range(6):
        sigma = max(rows, cols) / (4.0 * 2 ** octave)
        noise = gaussian_filter(rng.standard_normal((rows, cols)), sigma, mode="reflect")
        z += noise / (noise.std() + 1e-12) * 220.0 / 1.9 ** octave
    yy, xx = np.mgrid[0:rows, 0:cols]
    a, b = xx / cols, yy / rows
    z += -260.0 * np.exp(-((a - 0.45 - 0.15 * np.sin(3 * b)) / 0.16) ** 2)  # a valley
    z += 240.0 * np.exp(-((b - 0.62) / 0.05) ** 2) * (a > 0.25)  # a ridge across it
    z += 300.0 * b  # rising to the north-east
    z -= z.min()
    return 900.0 + z * (800.0 / z.max())


def land_cover(terrain: Terrain, cell: float, seed: int = 11):
    """A georeferenced RGB texture (rows, cols, 3) uint8 on a finer grid, and its grid.

    Colours by height and slope (forest, meadow, scree, snow) with field patches and
    noise, so that misalignments are visible in the ortho. Returns (rgb, x0, y0, cell).
    """
    from scipy.ndimage import gaussian_filter, zoom

    from .render import hillshade

    factor = terrain.dx / cell
    z = zoom(terrain.heights, factor, order=1)
    shade = zoom(hillshade(terrain), factor, order=1)
    rng = np.random.default_rng(seed)
    noise = gaussian_filter(rng.standard_normal(z.shape), 2.0)
    noise /= noise.std()
    forest = np.array([40, 80, 40.0])
    meadow = np.array([120, 160, 70.0])
    scree = np.array([140, 130, 120.0])
    snow = np.array([240, 242, 250.0])
    brown = np.array([150, 110, 70.0]) * 0.6
    # the blends' weights by height, shared by the three colour channels
    weights = [(w, 1 - w) for w in (np.clip((z - 1050) / 250, 0.0, 1.0),
                                    np.clip((z - 1400) / 150, 0.0, 1.0),
                                    np.clip((z - 1580 + 30 * noise) / 40, 0.0, 1.0))]
    # field patches: a checker of 120 m blocks, some ploughed brown
    # (block numbers are whole: summed and taken modulo 3 as integers, exactly)
    by = (np.arange(z.shape[0]) * cell // 120).astype(np.int64)
    bx = (np.arange(z.shape[1]) * cell // 120).astype(np.int64)
    fields = ((by[:, None] + bx[None, :]) % 3 == 0) & (z < 1200)
    light = 0.75 + 0.35 * shade
    grain = 12 * noise
    rgb = np.empty(z.shape + (3,), np.uint8)
    tmp = np.empty_like(z)
    for c in range(3):
        # one channel at a time (2-D arrays, in place): forest -> meadow -> scree -> snow
        ch = np.multiply(forest[c], weights[0][1])
        ch += np.multiply(meadow[c], weights[0][0], out=tmp)
        for (w, w1), top in zip(weights[1:], (scree, snow), strict=True):
            ch *= w1
            ch += np.multiply(top[c], w, out=tmp)
        ch[fields] = ch[fields] * 0.4 + brown[c]
        ch *= light
        ch += grain
        rgb[..., c] = np.clip(ch, 0.0, 255.0, out=ch)  # float bounds: 20x faster than int
    return rgb, terrain.x0, terrain.y0, cell


@dataclass
class DemoScene:
    """What make_scene wrote, and the truth the workflow is measured against."""

    folder: Path
    dem: Path
    texture: Path
    photo: Path
    gcps: Path
    drawn: Path
    truth: Camera
    terrain: Terrain
    files: dict = field(default_factory=dict)


def make_scene(folder: Path, image_size=(1200, 800), n_gcps: int = 30, seed: int = 3,
               pixel_noise: float = 0.5) -> DemoScene:
    """Write the demo inputs into ``folder`` (DEM, texture, photo, GCPs, drawn polygons)."""
    import rasterio
    from PIL import Image
    from pyproj import CRS

    from .lookup import compute_lut

    folder.mkdir(parents=True, exist_ok=True)
    crs = CRS.from_epsg(DEMO_EPSG)
    rows, cols, cell = 500, 500, 10.0
    heights = fractal_relief(rows, cols, cell)
    terrain = Terrain(heights, DEMO_ORIGIN[0], DEMO_ORIGIN[1], cell, cell, crs, "demo DEM")
    dem = folder / "dem.tif"
    _write_raster(dem, heights[None].astype("float32"), terrain.transform, crs)
    rgb, x0, y0, tcell = land_cover(terrain, 2.5)
    texture = folder / "landcover.tif"
    _write_raster(texture, np.moveaxis(rgb, -1, 0), rasterio.transform.from_origin(
        x0, y0, tcell, tcell), crs)

    # the true camera: 60 m above a shoulder in the north-west, looking east over the
    # valley (of 72 candidate viewpoints this one sees the most terrain)
    cx_, cy_ = DEMO_ORIGIN[0] + 1000.0, DEMO_ORIGIN[1] - 750.0
    ground = float(terrain.height_at(np.array([cx_]), np.array([cy_]))[0])
    W, H = image_size
    truth = Camera(image_size=(W, H), position=(cx_, cy_, ground + 60.0), pan=95.0,
                   tilt=-6.0, roll=1.2, f=0.85 * W, cx=(W - 1) / 2 + 6.0,
                   cy=(H - 1) / 2 - 4.0, k1=-0.12, k2=0.03, p1=4e-4, p2=-3e-4,
                   crs=f"EPSG:{DEMO_EPSG}")
    lut = compute_lut(truth, terrain)
    img = render_photo(lut, truth, terrain, texture)
    photo = folder / "photo.jpg"
    Image.fromarray(img).save(photo, quality=92)

    # GCPs: well-spread pixels that see terrain away from depth edges, with pixel noise
    from .render import depth_edges

    rng = np.random.default_rng(seed)
    ok = lut.hit & ~_grow(depth_edges(lut), 3)
    ok[:20] = ok[-20:] = False
    ok[:, :20] = ok[:, -20:] = False
    vs, us = np.nonzero(ok)
    cells_ = (us * 6 // W) * 4 + vs * 4 // H  # spread: pick from a 6 x 4 grid of blocks
    picks = []
    for block in rng.permutation(np.unique(cells_)):
        idx = np.flatnonzero(cells_ == block)
        picks.extend(rng.choice(idx, size=min(2, idx.size), replace=False))
    picks = np.array(picks[:n_gcps])
    uv_true = np.stack([us[picks], vs[picks]], 1).astype(float)
    xyz = lut.xyz[vs[picks], us[picks]]
    uv_obs = uv_true + rng.normal(0.0, pixel_noise, uv_true.shape)
    gcps = folder / "gcps.csv"
    with open(gcps, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "u", "v", "x", "y", "z", "use"])
        for i, (p, q) in enumerate(zip(uv_obs, xyz, strict=True)):
            use = 0 if i % 6 == 5 else 1  # every sixth point is a check point
            w.writerow([f"g{i + 1:02d}", f"{p[0]:.2f}", f"{p[1]:.2f}", f"{q[0]:.3f}",
                        f"{q[1]:.3f}", f"{q[2]:.3f}", use])

    # polygons drawn on the photo: three patches in the lower half, one across the ridge
    drawn = folder / "drawn_on_photo.geojson"
    polys = [
        [(0.10, 0.70), (0.30, 0.66), (0.34, 0.85), (0.12, 0.90)],
        [(0.55, 0.72), (0.80, 0.70), (0.78, 0.92), (0.58, 0.95)],
        [(0.40, 0.55), (0.60, 0.53), (0.62, 0.62), (0.42, 0.64)],
    ]
    feats = []
    for i, ring in enumerate(polys):
        coords = [[float(a * (W - 1)), float(b * (H - 1))] for a, b in ring]
        feats.append({"type": "Feature", "properties": {"id": i + 1, "class": ["meadow",
                      "forest", "scree"][i]},
                      "geometry": {"type": "Polygon", "coordinates": [coords + [coords[0]]]}})
    drawn.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    truth.save(folder / "truth_camera.json")
    return DemoScene(folder, dem, texture, photo, gcps, drawn, truth, terrain)


def render_photo(lut, truth: Camera, terrain: Terrain, texture, haze_m: float = 12000.0):
    """A "photo" (H, W, 3) uint8 of ``texture`` draped on the terrain as ``truth`` sees it.

    lut : the true camera's exact LUT; texture : a georeferenced RGB raster (path).
    Colours are shaded by the DEM's hillshade and fade into an aerial haze with distance
    (``dist / haze_m``, at most 0.6); pixels that see no terrain get the sky gradient.
    """
    from .render import hillshade, read_drape, sample_grid, sky

    H, W = lut.data.shape[:2]
    colours = read_drape(texture, lut, terrain.crs_wkt())
    img = sky(H, W)
    hit = lut.hit & np.all(np.isfinite(colours), axis=-1)
    dist = np.linalg.norm(lut.xyz - truth.center, axis=-1)
    haze = np.clip(dist / haze_m, 0.0, 0.6)[..., None]
    shaded = colours * (0.85 + 0.15 * sample_grid(hillshade(terrain), terrain.x0, terrain.y0,
                                                   terrain.dx, terrain.dy, lut.x,
                                                   lut.y))[..., None]
    blend = shaded * (1 - haze) + np.array([200, 215, 235.0]) * haze
    img[hit] = blend[hit]
    return np.clip(img, 0.0, 255.0).astype(np.uint8)  # float bounds: numpy's fast clip


def _grow(mask: np.ndarray, n: int) -> np.ndarray:
    from scipy.ndimage import binary_dilation

    return binary_dilation(mask, iterations=n)


def _write_raster(path: Path, bands: np.ndarray, transform, crs) -> None:
    import rasterio

    with rasterio.open(path, "w", driver="GTiff", width=bands.shape[2],
                       height=bands.shape[1], count=bands.shape[0], dtype=bands.dtype,
                       crs=crs.to_wkt(), transform=transform, tiled=True,
                       compress="deflate") as dst:
        dst.write(bands)


def run_workflow(scene: DemoScene, run_command, echo=print) -> dict:
    """Run every step on the demo scene; returns a report dict (also printed via echo).

    Each product is made by the glmono command a user would type: ``run_command(args)``
    runs one (``glmono demo`` passes glmono.cli.demo.run_cli, which runs it in this
    process; it raises GlmonoError when the command fails). The checks against the truth
    use the library directly (the true camera, the same DEM).
    """
    from .camera import PARAMETER_NAMES
    from .lookup import compute_lut, read_lut
    from .monoplot import monoplot
    from .vectorio import read_vectors
    from .viewshed import viewshed

    f = scene.folder
    truth = scene.truth
    report: dict = {}
    timings: dict = {}

    def step(name, args):
        t = time.perf_counter()
        run_command(args + ["--overwrite", "-q"])
        timings[name] = round(time.perf_counter() - t, 2)

    echo(f"demo scene in {f}: DEM {scene.terrain.shape[1]}x{scene.terrain.shape[0]} cells "
         f"of {scene.terrain.dx:.0f} m (EPSG:{DEMO_EPSG}), photo "
         f"{truth.width}x{truth.height}, {_count_rows(scene.gcps)} GCPs with 0.5 px noise")

    # 1) calibrate from the GCPs alone (no initial values)
    step("calibrate", ["calibrate", scene.gcps, "--photo", scene.photo, "--dem", scene.dem,
                       "--report", f / "calibration.png", "-o", f / "camera.json"])
    cam = Camera.load(f / "camera.json")
    cal = cam.calibration or {}
    sigma = cal.get("sigma", {})
    est, tru = cam.to_vector(), truth.to_vector()
    zscores = {}
    for i, name in enumerate(PARAMETER_NAMES):
        if name in sigma and sigma[name] > 0:
            zscores[name] = abs(est[i] - tru[i]) / sigma[name]
    pos_err = float(np.linalg.norm(cam.center - truth.center))
    report["calibration"] = {"rmse_px": cal.get("rmse_px"),
                             "check_rmse_px": cal.get("check_rmse_px"),
                             "position_error_m": pos_err,
                             "f_error_px": float(cam.f - truth.f),
                             "max_error_in_sigma": max(zscores.values()) if zscores else None,
                             "free": cal.get("free")}
    worst = max(zscores, key=zscores.get) if zscores else "-"
    echo(f"calibrate: RMSE {cal.get('rmse_px', float('nan')):.2f} px, check points "
         f"{cal.get('check_rmse_px') or float('nan'):.2f} px; position off by {pos_err:.2f} m, "
         f"f by {cam.f - truth.f:+.1f} px; every free or held parameter within "
         f"{report['calibration']['max_error_in_sigma'] or float('nan'):.1f} sigma of the "
         f"truth (worst: {worst}) ({timings['calibrate']:.1f} s)")

    # 2) alignment check: synthetic view blended with the photo, GCPs marked
    step("render", ["render", f / "camera.json", "--dem", scene.dem, "--photo", scene.photo,
                    "--gcps", scene.gcps, "-o", f / "overlay.png"])
    echo(f"render: alignment check overlay.png ({timings['render']:.1f} s)")

    # 3) look-up table, against the LUT of the true camera
    step("lut", ["lut", f / "camera.json", "--dem", scene.dem, "-o", f / "lut.tif"])
    lut = read_lut(f / "lut.tif")
    true_lut = compute_lut(truth, scene.terrain)
    both = np.isfinite(lut.x) & true_lut.hit
    gap = np.linalg.norm(lut.xyz[both] - true_lut.xyz[both], axis=1)
    dist = np.linalg.norm(true_lut.xyz[both] - truth.center, axis=1)
    near = dist < np.percentile(dist, 80)
    report["lut"] = {"seen_fraction": float(np.isfinite(lut.x).mean()),
                     "ground_error_median_m": float(np.median(gap)),
                     "ground_error_p90_m": float(np.percentile(gap, 90)),
                     "ground_error_p90_nearest80pct_m": float(np.percentile(gap[near], 90))}
    echo(f"lut: {100 * np.isfinite(lut.x).mean():.1f} % of pixels see terrain; ground "
         f"position vs the true camera's: median {np.median(gap):.2f} m, 90th pct "
         f"{np.percentile(gap, 90):.2f} m at {dist.min():.0f}-{dist.max():.0f} m "
         f"({timings['lut']:.1f} s)")

    # 4) orthophoto at 5 m with quality bands
    step("ortho", ["ortho", scene.photo, f / "camera.json", "--dem", scene.dem, "--res", "5",
                   "--quality", f / "ortho_quality.tif", "-o", f / "ortho.tif"])
    import rasterio

    with rasterio.open(f / "ortho.tif") as src:
        alpha = src.read(src.count)
        report["ortho"] = {"size": [src.width, src.height], "crs": str(src.crs),
                           "seen_cells": int((alpha > 0).sum()),
                           "seen_km2": float((alpha > 0).sum() * 25.0 / 1e6)}
    echo(f"ortho: {report['ortho']['size'][0]}x{report['ortho']['size'][1]} cells of 5 m in "
         f"{report['ortho']['crs']}, {report['ortho']['seen_km2']:.2f} km² seen "
         f"({timings['ortho']:.1f} s)")

    # 5) viewshed, against the true camera's
    step("viewshed", ["viewshed", f / "camera.json", "--dem", scene.dem, "-o",
                      f / "viewshed.tif"])
    with rasterio.open(f / "viewshed.tif") as src:
        vs = src.read(1)
    vs_true = viewshed(truth, scene.terrain)
    valid = vs != 255
    agree = float(np.mean((vs[valid] == 1) == (np.asarray(vs_true)[valid] == 1)))
    report["viewshed"] = {"seen_cells": int((vs == 1).sum()), "agreement_with_truth": agree}
    echo(f"viewshed: {(vs == 1).sum()} DEM cells seen; {100 * agree:.2f} % of cells agree "
         f"with the true camera's viewshed ({timings['viewshed']:.1f} s)")

    # 6) monoplot the polygons drawn on the photo; 7) their areas inside the viewshed
    step("monoplot", ["monoplot", f / "camera.json", scene.drawn, "--dem", scene.dem,
                      "-o", f / "drawn_on_map.gpkg"])
    mapped = read_vectors(f / "drawn_on_map.gpkg")
    drawn = read_vectors(scene.drawn)
    ref = monoplot(truth, scene.terrain, drawn.geometry)
    import shapely

    est_area = shapely.area(mapped.geometry)
    ref_area = shapely.area(ref.geometry)
    rel = np.abs(est_area - ref_area) / ref_area
    report["monoplot"] = {"features": len(mapped), "crs": mapped.crs,
                          "area_rel_error_max": float(np.max(rel))}
    echo(f"monoplot: {len(mapped)} polygons drawn on the photo mapped to drawn_on_map.gpkg; "
         f"planimetric areas within {100 * np.max(rel):.2f} % of the true camera's "
         f"({timings['monoplot']:.1f} s)")
    step("area", ["area", f / "drawn_on_map.gpkg", "--dem", scene.dem, "--mask",
                  f / "viewshed.tif", "--by", "class", "-o", f / "areas.csv"])
    report["area"] = _read_csv(f / "areas.csv")
    echo(f"area: planimetric and surface areas per class in areas.csv "
         f"({timings['area']:.1f} s)")
    _error_step(scene, step, report, timings, echo)
    _register_step(scene, step, report, timings, echo, true_lut)
    summary_figure(f / "summary.png", scene.photo, f / "overlay.png", f / "ortho.tif",
                   f / "drawn_on_map.gpkg", drawn=scene.drawn)
    echo("summary: photo, alignment check and ortho side by side in summary.png")
    report["timings_s"] = timings
    return report


def summary_figure(path: Path, photo: Path, overlay: Path, ortho: Path,
                   vectors: Path | None, *, drawn: Path | None = None) -> None:
    """Photo (with the vectors drawn on it), synthetic overlay and orthophoto (with the
    monoplotted vectors) side by side, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import rasterio
    from PIL import Image

    with rasterio.open(ortho) as src:
        bands = src.read()
        b = src.bounds
    rgb = np.moveaxis(bands[:3], 0, -1)
    rgba = np.dstack([rgb, bands[-1]])
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2), gridspec_kw={"width_ratios": [1, 1, 0.8]})
    axes[0].imshow(Image.open(photo))
    axes[0].set_title("photo, with polygons drawn on it")
    axes[1].imshow(Image.open(overlay))
    axes[1].set_title("calibrated camera's view of the DEM")
    if drawn is not None:
        from .vectorio import read_vectors

        for geom in read_vectors(drawn).geometry:
            x, y = np.asarray(geom.exterior.coords if hasattr(geom, "exterior")
                              else geom.coords)[:, :2].T
            axes[0].plot(x, y, color="yellow", lw=1.2)
    for ax in axes[:2]:
        ax.set_axis_off()
    ax = axes[2]
    ax.imshow(rgba, extent=(b.left, b.right, b.bottom, b.top))
    if vectors is not None and Path(vectors).exists():
        from .vectorio import read_vectors

        layer = read_vectors(vectors)
        import shapely

        for geom in layer.geometry:
            for poly in getattr(geom, "geoms", [geom]):
                if isinstance(poly, shapely.Polygon):
                    x, y = poly.exterior.xy
                    ax.plot(x, y, color="yellow", lw=1.2)
                else:
                    x, y = np.asarray(poly.coords)[:, :2].T
                    ax.plot(x, y, color="yellow", lw=1.2)
    ax.set_title("orthophoto and the polygons on the map")
    ax.ticklabel_format(style="plain", useOffset=False)
    ax.tick_params(labelsize=7)
    ax.set_xlabel("easting (m)")
    ax.set_ylabel("northing (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _error_step(scene, step, report, timings, echo) -> None:
    """8) the per-pixel error map."""
    f = scene.folder
    step("error", ["error", f / "camera.json", "--dem", scene.dem, "--preview",
                   f / "error.png", "-o", f / "error.tif"])
    import warnings

    import rasterio
    from rasterio.errors import NotGeoreferencedWarning

    with warnings.catch_warnings():  # photo geometry: no geotransform, on purpose
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        with rasterio.open(f / "error.tif") as src:
            band = src.read(1)
    ok = np.isfinite(band)
    report["error"] = {"horizontal_sigma_median_m": float(np.median(band[ok])),
                       "horizontal_sigma_p90_m": float(np.percentile(band[ok], 90))}
    echo(f"error: per-pixel 1-sigma ground error map error.tif: median "
         f"{np.median(band[ok]):.2f} m, 90th pct {np.percentile(band[ok], 90):.2f} m "
         f"({timings['error']:.1f} s)")


def _register_step(scene, step, report, timings, echo, true_lut) -> None:
    """8) the camera from the position alone: ``glmono register`` given where the camera
    stands (to 0.1 m, σ 10 m) and the land cover as the orthophoto, no GCPs; scored by
    where it puts the terrain the true camera sees (every 10th pixel of the true
    camera's lookup ``true_lut``), against the true camera and the GCP calibration."""
    import logging

    f = scene.folder
    truth = scene.truth
    position = [f"{v:.1f}" for v in truth.center]
    # its warnings (correlations, the GCPs' hull) are in camera_registered.json; the
    # demo prints one line a step, as calibrate's does with -q
    quiet = _DropWarnings()
    logging.getLogger("glmono").addFilter(quiet)
    try:
        step("register", ["register", scene.photo, "--dem", scene.dem, "--position",
                          *position, "--ortho", scene.texture, "--report",
                          f / "register.png", "-o", f / "camera_registered.json"])
    finally:
        logging.getLogger("glmono").removeFilter(quiet)
    found = Camera.load(f / "camera_registered.json")
    calibrated = Camera.load(f / "camera.json")
    vv, uu = np.nonzero(true_lut.hit)
    pick = slice(None, None, 10)
    xyz = true_lut.xyz[vv[pick], uu[pick]]
    uv = np.column_stack([uu[pick], vv[pick]]).astype(float)
    off = np.hypot(*(found.project(xyz) - uv).T)
    off_gcps = np.hypot(*(calibrated.project(xyz) - uv).T)
    record = found.calibration or {}
    report["register"] = {"terrain_px_median": float(np.median(off)),
                          "terrain_px_p90": float(np.percentile(off, 90)),
                          "calibrated_terrain_px_median": float(np.median(off_gcps)),
                          "position_error_m": float(np.linalg.norm(found.center
                                                                   - truth.center)),
                          "auto_gcps": len(record.get("auto_gcps") or []),
                          "ambiguity": record.get("ambiguity")}
    echo(f"register: the camera from its position alone (no GCPs) puts the terrain "
         f"{np.median(off):.2f} px (median; 90th pct {np.percentile(off, 90):.2f} px) from "
         f"where the true camera does (the GCP calibration: {np.median(off_gcps):.2f} px); "
         f"{report['register']['auto_gcps']} automatic GCPs; register.png "
         f"({timings['register']:.1f} s)")


class _DropWarnings:
    """A logging filter that lets no warning through (see _register_step)."""

    @staticmethod
    def filter(record) -> bool:
        import logging

        return record.levelno < logging.WARNING or record.levelno >= logging.ERROR


def _count_rows(path: Path) -> int:
    with open(path) as fh:
        return sum(1 for _ in fh) - 1


def _read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


