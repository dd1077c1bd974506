"""Synthetic photos for automatic registration: alpine relief, texture, haze, sky.

A fractal terrain with sharp ridges (ridged noise) rising in a ring around a valley,
a land-cover texture draped on it (glmono.demo.land_cover), a camera a few metres above
the valley floor, and the "photo" rendered by glmono's exact LUT with hillshade, aerial
haze and a sky gradient (glmono.demo.render_photo). The true camera is known, so tests
compare what ``glmono.register`` finds with it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pyproj import CRS

from glmono.camera import Camera
from glmono.demo import _write_raster, land_cover, render_photo
from glmono.terrain import Terrain

EPSG = 32632
ORIGIN = (400000.0, 6700000.0)  # top-left corner of the DEM


@dataclass
class RegisterScene:
    folder: Path
    dem: Path
    texture: Path
    photo: Path
    truth: Camera
    terrain: Terrain


def alpine_heights(rows: int, cols: int, seed: int, symmetric: bool = False,
                   knoll: float = 0.0) -> np.ndarray:
    """Heights (rows, cols), metres, about 950-1900: ridged fractal noise in a ring of
    mountains round a valley at the grid's centre. ``symmetric``: the same under a 180°
    turn about the centre (two headings then see the same skyline). ``knoll``: height
    (m) of a rounded summit at the centre, the viewpoint."""
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(seed)
    z = np.zeros((rows, cols))
    for octave in range(6):
        sigma = max(rows, cols) / (6.0 * 2 ** octave)
        n = gaussian_filter(rng.standard_normal((rows, cols)), sigma, mode="wrap")
        n /= n.std() + 1e-12
        ridged = (1.0 - np.abs(np.tanh(n))) ** 3  # sharp crests where the noise crosses 0
        z += ridged * 500.0 / 2.0 ** octave
    yy, xx = np.mgrid[0:rows, 0:cols]
    r = np.hypot((xx - cols / 2) / cols, (yy - rows / 2) / rows) * 2.0  # 0 centre, 1 edge
    z = z * np.clip(r / 0.3, 0.1, 1.0) + 700.0 * np.clip(r - 0.15, 0, 1.0)
    if knoll:  # the viewpoint: a rounded summit at the centre
        z += knoll * np.exp(-(np.hypot(xx - cols / 2, yy - rows / 2) / (0.07 * cols)) ** 2)
    if symmetric:
        z = 0.5 * (z + z[::-1, ::-1])
    z -= z.min()
    return 950.0 + z * (950.0 / z.max())


def make_register_scene(folder: Path, seed: int = 1, image_size=(1600, 1200), pan=40.0,
                        tilt=-2.0, roll=1.5, hfov=60.0, k1=-0.05, height=3.0,
                        symmetric=False, knoll=250.0, rows=360, cols=360,
                        cell=25.0) -> RegisterScene:
    """Write dem.tif, landcover.tif and photo.png into ``folder``; the true camera."""
    import rasterio
    from PIL import Image

    from glmono.lookup import compute_lut

    folder.mkdir(parents=True, exist_ok=True)
    crs = CRS.from_epsg(EPSG)
    heights = alpine_heights(rows, cols, seed, symmetric, knoll)
    terrain = Terrain(heights, ORIGIN[0], ORIGIN[1], cell, cell, crs, "alpine DEM")
    dem = folder / "dem.tif"
    _write_raster(dem, heights[None].astype("float32"), terrain.transform, crs)
    rgb, x0, y0, tcell = land_cover(terrain, cell / 4)
    texture = folder / "landcover.tif"
    _write_raster(texture, np.moveaxis(rgb, -1, 0),
                  rasterio.transform.from_origin(x0, y0, tcell, tcell), crs)
    # the camera stands at the grid's centre (the centre of symmetry)
    x = ORIGIN[0] + cols / 2 * cell
    y = ORIGIN[1] - rows / 2 * cell
    ground = float(terrain.height_at(np.array([x]), np.array([y]))[0])
    W, H = image_size
    f = (W / 2.0) / np.tan(np.radians(hfov) / 2.0)
    truth = Camera(image_size=(W, H), position=(x, y, ground + height), pan=pan, tilt=tilt,
                   roll=roll, f=float(f), k1=k1, crs=f"EPSG:{EPSG}")
    lut = compute_lut(truth, terrain)
    photo = folder / "photo.png"
    Image.fromarray(render_photo(lut, truth, terrain, texture, haze_m=9000.0)).save(photo)
    return RegisterScene(folder, dem, texture, photo, truth, terrain)


def random_scene_parameters(rng, tilt=(-8.0, 4.0), roll=(-3.0, 3.0), hfov=(35.0, 75.0),
                            k1=(-0.08, -0.02)) -> dict:
    """Keyword arguments of :func:`make_register_scene` drawn by ``rng`` (a numpy
    Generator): a uniform heading, tilt, roll, horizontal field of view (deg) and k1 in
    the given ranges, and a terrain seed."""
    return dict(pan=float(rng.uniform(0, 360)), tilt=float(rng.uniform(*tilt)),
                roll=float(rng.uniform(*roll)), hfov=float(rng.uniform(*hfov)),
                k1=float(rng.uniform(*k1)), seed=int(rng.integers(1, 1000)))


def terrain_point_errors(found: Camera, truth: Camera, terrain: Terrain,
                         step: int = 20, min_distance: float = 0.0) -> np.ndarray:
    """Pixel distances (n,) between where ``found`` and ``truth`` put the terrain points
    the true camera sees on a grid of every ``step``-th pixel (those farther than
    ``min_distance`` metres from it)."""
    from glmono.lookup import pixel_to_world

    W, H = truth.image_size
    uu, vv = np.meshgrid(np.arange(step // 2, W, step), np.arange(step // 2, H, step))
    uv = np.column_stack([uu.ravel(), vv.ravel()]).astype(float)
    xyz = pixel_to_world(truth, terrain, uv)[:, :3]
    ok = np.all(np.isfinite(xyz), axis=1)
    ok[ok] = np.linalg.norm(xyz[ok] - truth.center, axis=1) > min_distance
    return np.linalg.norm(found.project(xyz[ok]) - truth.project(xyz[ok]), axis=1)
