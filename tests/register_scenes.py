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
    """What make_register_scene wrote. ``drape`` is what colours the photo (and what to
    give register as the orthophoto): the land cover, or [foreground, land cover]."""

    folder: Path
    dem: Path
    texture: Path
    photo: Path
    truth: Camera
    terrain: Terrain
    drape: object = None
    #: the DEM register is given (dem.tif): ``terrain`` itself, or with ``dem_factor``
    #: its average over blocks of that many cells (a DEM coarser than what the photo shows)
    dem_terrain: Terrain | None = None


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
                        cell=25.0, foreground_m: float = 0.0, principal_offset=(0.0, 0.0),
                        k2=0.0, dem_factor: int = 1) -> RegisterScene:
    """Write dem.tif, landcover.tif and photo.png into ``folder``; the true camera
    (``principal_offset`` (px) its principal point from the frame's centre, ``k1``, ``k2``
    its radial distortion).

    ``foreground_m`` > 0: the ground within that many metres of the camera gets the fine
    texture of :func:`foreground_texture` (foreground.tif, drawn over the land cover):
    what a photo of real ground shows and a 6 m land cover does not (grass, rocks), and
    what a position error must be corrected from.

    ``dem_factor`` > 1: the photo shows the terrain of ``cell`` m cells, and dem.tif
    (``dem_terrain``) holds its mean over blocks of ``dem_factor`` x ``dem_factor`` cells
    (:func:`block_mean`): a DEM coarser than the terrain the photo shows."""
    import rasterio
    from PIL import Image

    from glmono.lookup import compute_lut

    folder.mkdir(parents=True, exist_ok=True)
    crs = CRS.from_epsg(EPSG)
    heights = alpine_heights(rows, cols, seed, symmetric, knoll)
    terrain = Terrain(heights, ORIGIN[0], ORIGIN[1], cell, cell, crs, "alpine DEM")
    given = terrain if dem_factor == 1 else block_mean(terrain, dem_factor)
    dem = folder / "dem.tif"
    _write_raster(dem, given.heights[None].astype("float32"), given.transform, crs)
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
                   roll=roll, f=float(f), k1=k1, k2=k2, crs=f"EPSG:{EPSG}",
                   cx=(W - 1) / 2.0 + principal_offset[0],
                   cy=(H - 1) / 2.0 + principal_offset[1])
    drape = texture
    if foreground_m > 0:
        fg = folder / "foreground.tif"
        fine, fx0, fy0, fcell = foreground_texture(rgb, x0, y0, tcell, (x, y), foreground_m,
                                                   seed=seed)
        _write_raster(fg, np.moveaxis(fine, -1, 0),
                      rasterio.transform.from_origin(fx0, fy0, fcell, fcell), crs)
        drape = [fg, texture]
    lut = compute_lut(truth, terrain)
    photo = folder / "photo.png"
    Image.fromarray(render_photo(lut, truth, terrain, drape, haze_m=9000.0)).save(photo)
    return RegisterScene(folder, dem, texture, photo, truth, terrain, drape, given)


def block_mean(terrain: Terrain, k: int) -> Terrain:
    """``terrain`` averaged over blocks of ``k`` x ``k`` cells (cells k times as large,
    the same top-left corner; rows and columns past the last whole block dropped), as a
    DEM resampled by averaging (rasterio's ``Resampling.average``) is."""
    rows, cols = (n // k * k for n in terrain.shape)
    h = terrain.heights[:rows, :cols].reshape(rows // k, k, cols // k, k).mean(axis=(1, 3))
    return Terrain(h, terrain.x0, terrain.y0, terrain.dx * k, terrain.dy * k, terrain.crs,
                   f"{terrain.source} averaged over {k} x {k} cells")


def foreground_texture(rgb, x0, y0, cell, centre, half_m, fine=0.1, seed=1):
    """The land cover ``rgb`` (rows, cols, 3) uint8 of cells ``cell`` (m) from its top
    left corner (x0, y0), resampled to ``fine`` m cells over the square of half side
    ``half_m`` about ``centre`` (x, y), with detail of 0.2-2 m added (noise of three
    octaves, grey stones) that fades out towards ``half_m``: the photo samples the
    texture at one point per pixel, and detail finer than the pixels at a distance
    would alias into noise there (a real lens averages it out). Returns (rgb uint8, x0,
    y0, fine) of the square."""
    from scipy.ndimage import gaussian_filter

    from glmono.render import sample_grid

    n = int(round(2 * half_m / fine))
    fx0, fy0 = centre[0] - half_m, centre[1] + half_m
    c = fx0 + (np.arange(n) + 0.5) * fine
    r = fy0 - (np.arange(n) + 0.5) * fine
    xx, yy = np.meshgrid(c, r)
    base = sample_grid(rgb.astype(float), x0, y0, cell, cell, xx, yy)
    rng = np.random.default_rng(seed + 7)
    detail = np.zeros((n, n))
    for sigma_m, amp in ((0.2, 0.4), (0.6, 0.35), (2.0, 0.25)):
        g = gaussian_filter(rng.standard_normal((n, n)), sigma_m / fine)
        detail += amp * g / (g.std() + 1e-12)
    stones = gaussian_filter(rng.standard_normal((n, n)), 0.3 / fine)
    stones = np.clip((stones / stones.std() - 1.8) * 3.0, 0, 1)[..., None]
    dist = np.hypot(xx - centre[0], yy - centre[1])
    fade = np.clip(2.0 - 2.0 * dist / half_m, 0, 1)[..., None]  # 1 to half way, 0 at the edge
    out = base * (1.0 + 0.35 * fade * detail[..., None])
    out = out * (1 - fade * stones) + fade * stones * np.array([150, 145, 140.0])
    return np.clip(out, 0, 255).astype(np.uint8), fx0, fy0, fine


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


def old_print_colours(photo: np.ndarray, seed: int = 0, contrast: float = 0.55,
                      grain: float = 6.0) -> np.ndarray:
    """The photo (H, W, 3) uint8 in an old print's colours: grey, its contrast times
    ``contrast`` about mid-grey, brown toned (a sepia/photochrom cast), with grain
    (Gaussian, ``grain`` grey levels). Returns (H, W, 3) uint8."""
    rng = np.random.default_rng(seed)
    g = 128.0 + contrast * (photo.astype(float).mean(axis=2) - 128.0)
    out = g[..., None] * np.array([1.08, 0.95, 0.75]) + rng.normal(0, grain, g.shape)[..., None]
    return np.clip(out, 0, 255).astype(np.uint8)


#: the caption of the printed stand-ins
CAPTION = "Glacier from the summit, 1899"


def make_print(photo: np.ndarray, *, border=(255, 255, 255), width: float = 0.04,
               bottom: float | None = None, strip=None, strip_top: bool = False,
               margin_text: bool = False, noise: float = 0.0, skew_deg: float = 0.0,
               bed=None, jpeg: int | None = None, seed: int = 0):
    """The photo (H, W, 3) uint8 as a historical print of the same size: a flat frame of
    colour ``border`` ``width`` x W wide on every side (``bottom`` x W at the bottom),
    optionally a caption strip of colour ``strip`` 8 % of H high with white text inside
    it at the bottom (or the top: ``strip_top``), dark text in the bottom margin
    (``margin_text``), paper grain (``noise``, grey levels), the print turned by
    ``skew_deg`` on a scanner bed of colour ``bed`` (default the border's), JPEG at
    ``jpeg`` quality. Returns (print, printed): printed (H, W) bool = the frame and the
    strip (True = not landscape)."""
    import io

    import cv2
    from PIL import Image

    rng = np.random.default_rng(seed)
    out = photo.copy()
    H, W = out.shape[:2]
    b = round(width * W)
    bb = round((bottom if bottom is not None else width) * W)
    printed = np.zeros((H, W), bool)
    printed[:b], printed[H - bb:], printed[:, :b], printed[:, W - b:] = True, True, True, True
    out[printed] = border
    scale = W / 800.0
    if strip is not None:
        hs = round(0.08 * H)
        top = b if strip_top else H - bb - hs
        out[top:top + hs, b:W - b] = strip
        printed[top:top + hs, b:W - b] = True
        cv2.putText(out, CAPTION, (b + round(20 * scale), top + hs - round(12 * scale)),
                    cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 2, cv2.LINE_AA)
    if margin_text:
        cv2.putText(out, "P.Z. 1234  " + CAPTION, (b + round(30 * scale), H - bb // 2 + 8),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.7 * scale, (60, 50, 40), 2, cv2.LINE_AA)
    if noise:
        out = np.clip(out + rng.normal(0.0, noise, out.shape), 0, 255).astype(np.uint8)
    if skew_deg:
        M = cv2.getRotationMatrix2D(((W - 1) / 2, (H - 1) / 2), skew_deg, 1.0)
        fill = tuple(int(c) for c in (bed if bed is not None else border))
        out = cv2.warpAffine(out, M, (W, H), flags=cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=fill)
        printed = cv2.warpAffine(printed.astype(np.uint8), M, (W, H),
                                 flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                                 borderValue=1) > 0
    if jpeg:
        buf = io.BytesIO()
        Image.fromarray(out).save(buf, "JPEG", quality=jpeg)
        out = np.asarray(Image.open(buf).convert("RGB"))
    return out, printed


def add_people(out: np.ndarray, mask: np.ndarray) -> None:
    """Four dark people standing in the foreground of ``out`` (H, W, 3), in place; their
    boxes are set in ``mask`` (H, W) bool."""
    import cv2

    H, W = out.shape[:2]
    rx, ry = round(0.025 * W), round(0.09 * H)
    for fu, fv in ((0.2, 0.80), (0.27, 0.78), (0.6, 0.82), (0.75, 0.79)):
        u, v = round(fu * W), round(fv * H)
        cv2.ellipse(out, (u, v), (rx, ry), 0, 0, 360, (35, 30, 28), -1)  # body
        cv2.circle(out, (u, v - ry - round(0.6 * rx)), round(0.7 * rx), (35, 30, 28), -1)
        mask[v - ry - 2 * rx:v + ry + 2, u - rx - 2:u + rx + 3] = True


def add_people_against_the_sky(out: np.ndarray, skyline_uv: np.ndarray) -> list:
    """Two people on the summit in the foreground of ``out`` (H, W, 3), in place, their
    heads and shoulders rising 25-30 % of H / 2 above the skyline ``skyline_uv`` (m, 2;
    the true DEM skyline). Returns the (first, last) columns of their bodies."""
    import cv2

    H, W = out.shape[:2]
    cols = []
    for fu, rise in ((0.3, 0.3), (0.36, 0.25)):
        u = round(fu * W)
        top = round(np.interp(u, skyline_uv[:, 0], skyline_uv[:, 1]) - rise * H / 2)
        bottom, rx = round(0.85 * H), round(0.03 * W)
        cv2.ellipse(out, (u, (top + bottom) // 2 + 10), (rx, (bottom - top) // 2 - 10), 0,
                    0, 360, (40, 35, 30), -1)
        cv2.circle(out, (u, top + 10 - round(0.6 * rx)), round(0.8 * rx), (40, 35, 30), -1)
        cols.append((u - rx, u + rx))
    return cols


TIMESTAMP = "2019-05-24 12:00:01  STATION FINSE"


def add_timestamp(photo: np.ndarray, *, corner: str = "top-left", colour=(255, 255, 255),
                  box=None, outline=None, height: float = 0.035,
                  text: str = TIMESTAMP) -> tuple[np.ndarray, np.ndarray]:
    """The photo (H, W, 3) uint8 with a webcam's overlay burnt into a corner: one line
    of ``text`` in ``colour``, its capitals ``height`` x H high, ~1.5 % of H from the
    ``corner`` ("top-left", "top-right", "bottom-left", "bottom-right"), optionally on a
    filled box of colour ``box`` (a margin of 0.4 letter heights round the text) and
    with an ``outline`` colour round the strokes (a halo). Returns (out, printed):
    printed (H, W) bool = the box, or the text's strokes and outline when there is no
    box (True = not landscape)."""
    import cv2

    out = photo.copy()
    H, W = out.shape[:2]
    font = cv2.FONT_HERSHEY_SIMPLEX
    scale = height * H / cv2.getTextSize("H", font, 1.0, 1)[0][1]
    thick = max(1, round(2.0 * scale))
    (tw, th), base = cv2.getTextSize(text, font, scale, thick)
    gap, pad = round(0.015 * H), round(0.4 * height * H)
    x = gap + pad if corner.endswith("left") else W - gap - pad - tw
    y = gap + pad + th if corner.startswith("top") else H - gap - pad - base
    printed = np.zeros((H, W), np.uint8)
    if box is not None:
        x0, y0, x1, y1 = x - pad, y - th - pad, x + tw + pad, y + base + pad
        out[y0:y1, x0:x1] = box
        printed[y0:y1, x0:x1] = 1
    ink = np.zeros((H, W), np.uint8)
    cv2.putText(ink, text, (x, y), font, scale, 255, thick, cv2.LINE_AA)
    if outline is not None:
        halo = cv2.dilate(ink, np.ones((2 * thick + 1, 2 * thick + 1), np.uint8))
        _blend(out, halo, outline)
    _blend(out, ink, colour)
    inked = cv2.dilate((ink > 0).astype(np.uint8),
                       np.ones((2 * thick + 3 if outline is not None else 3,) * 2, np.uint8))
    return out, (printed | inked) > 0


def _blend(out: np.ndarray, alpha: np.ndarray, colour) -> None:
    """Paint ``colour`` into ``out`` (H, W, 3) uint8 in place with coverage ``alpha``
    (H, W) uint8 (0..255, an anti-aliased text mask)."""
    a = alpha[..., None].astype(np.float32) / 255.0
    out[:] = np.round(out * (1.0 - a) + np.asarray(colour, np.float32) * a).astype(np.uint8)


@dataclass
class SummitScene:
    """What make_summit_scene wrote: the photo rendered from the fine ``world`` at the
    true camera, and the coarse DEMs (``dems``: cell (m) -> path, ``coarse``: cell ->
    Terrain) register is given; ``drape`` the land cover that coloured the photo."""

    folder: Path
    photo: Path
    truth: Camera
    world: Terrain
    dems: dict
    coarse: dict
    drape: Path
    ridge_azimuth: float


def summit_heights(seed: int, rows: int = 240, cols: int = 240, cell: float = 25.0,
                   fine: float = 5.0, ridge_m: float = 60.0, ridge_half=(300.0, 60.0),
                   azimuth: float = 0.0, relief_m=(1.5, 3.0, 6.0)) -> np.ndarray:
    """A fine "world" (rows x cell / fine, cols x cell / fine) heights, metres: the
    ridged fractal of :func:`alpine_heights` (with its 250 m knoll) at ``cell`` m,
    interpolated (cubic) to ``fine`` m cells, plus fine relief (Gaussian noise of about
    10, 30 and 100 m wavelength, standard deviations ``relief_m``) and a sharp ridge at
    the centre: ``ridge_m`` high, ``ridge_half`` (along, across) m half-sizes, its crest
    along ``azimuth`` (deg clockwise from north) with a kink (a crest, not a rounded
    top) whose flanks fall at atan(ridge_m / across) (45° by default)."""
    from scipy.ndimage import gaussian_filter, zoom

    k = cell / fine
    z = zoom(alpine_heights(rows, cols, seed, knoll=250.0), k, order=3)
    n_r, n_c = z.shape
    rng = np.random.default_rng(seed + 1000)
    for sigma_m, amp in zip((2.0 * fine, 6.0 * fine, 20.0 * fine), relief_m, strict=True):
        g = gaussian_filter(rng.standard_normal(z.shape), sigma_m / fine, mode="wrap")
        z += amp * g / (g.std() + 1e-12)
    yy, xx = np.mgrid[0:n_r, 0:n_c]
    east = (xx + 0.5 - n_c / 2) * fine
    north = (n_r / 2 - yy - 0.5) * fine
    a = np.radians(azimuth)
    along = east * np.sin(a) + north * np.cos(a)
    across = east * np.cos(a) - north * np.sin(a)
    z += ridge_m * np.clip(1.0 - np.hypot(along / ridge_half[0], across / ridge_half[1]),
                           0.0, None)
    return z


def make_summit_scene(folder: Path, seed: int = 1, image_size=(1200, 900), pan=None,
                      tilt=-4.0, roll=1.0, hfov=55.0, k1=-0.04, height=2.0,
                      ahead_m: float = 10.0, fine: float = 5.0, dem_cells=(25.0, 10.0),
                      rows: int = 240, cols: int = 240,
                      principal_offset=(0.0, 0.0)) -> SummitScene:
    """A photo from a sharp summit of a world finer than the DEMs a user has.

    The world (:func:`summit_heights`, ``fine`` m cells, 6 km square by default) has its
    ridge crest along a heading drawn by ``seed``; the camera stands ``height`` m above
    the crest ``ahead_m`` m beyond its highest point, looking on along it (``pan``, default
    the ridge's heading ± up to 30°) so that the crest falls away in the foreground. The
    photo (photo.png) is rendered from the world with its land cover (landcover.tif,
    fine / 2 m cells), haze and sky; the DEMs (dem25.tif, dem10.tif, ...) are the world
    averaged to each of ``dem_cells`` (m, multiples of ``fine``). ``principal_offset``
    (px): the true principal point from the frame's centre (a print's picture inside
    uneven margins has its own centre)."""
    import rasterio
    from PIL import Image

    from glmono.lookup import compute_lut

    folder.mkdir(parents=True, exist_ok=True)
    crs = CRS.from_epsg(EPSG)
    rng = np.random.default_rng(seed + 2000)
    azimuth = float(rng.uniform(0, 360))
    heights = summit_heights(seed, rows, cols, fine=fine, azimuth=azimuth)
    world = Terrain(heights, ORIGIN[0], ORIGIN[1], fine, fine, crs, "world (fine)")
    rgb, x0, y0, tcell = land_cover(world, fine / 2)
    drape = folder / "landcover.tif"
    _write_raster(drape, np.moveaxis(rgb, -1, 0),
                  rasterio.transform.from_origin(x0, y0, tcell, tcell), crs)
    dems, coarse = {}, {}
    for c in dem_cells:
        coarse[c] = block_mean(world, int(round(c / fine)))
        dems[c] = folder / f"dem{c:g}.tif"
        _write_raster(dems[c], coarse[c].heights[None].astype("float32"),
                      coarse[c].transform, crs)
    a = np.radians(azimuth)
    cx = ORIGIN[0] + heights.shape[1] * fine / 2 + ahead_m * np.sin(a)
    cy = ORIGIN[1] - heights.shape[0] * fine / 2 + ahead_m * np.cos(a)
    ground = float(world.height_at(np.array([cx]), np.array([cy]))[0])
    if pan is None:
        pan = azimuth + float(rng.uniform(-30, 30))
    W, H = image_size
    f = (W / 2.0) / np.tan(np.radians(hfov) / 2.0)
    truth = Camera(image_size=(W, H), position=(cx, cy, ground + height), pan=pan % 360.0,
                   tilt=tilt, roll=roll, f=float(f), k1=k1, crs=f"EPSG:{EPSG}",
                   cx=(W - 1) / 2.0 + principal_offset[0],
                   cy=(H - 1) / 2.0 + principal_offset[1])
    lut = compute_lut(truth, world)
    photo = folder / "photo.png"
    Image.fromarray(render_photo(lut, truth, world, drape, haze_m=9000.0)).save(photo)
    return SummitScene(folder, photo, truth, world, dems, coarse, drape, azimuth)
