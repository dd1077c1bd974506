"""Synthetic views: the DEM as the camera sees it, to check an alignment by eye.

Everything is drawn in photo geometry from the exact LUT: each pixel takes the value of a
map (the DEM's hillshade, or any georeferenced raster draped on the terrain) at the
world point it sees, so the view has the photo's size, distortion and occlusion.
"""

from __future__ import annotations

import os

import numpy as np

from .errors import InputError
from .lookup import Lut
from .terrain import Terrain

SKY_TOP = np.array([120, 160, 215], dtype=float)
SKY_BOTTOM = np.array([200, 220, 240], dtype=float)
EDGE_COLOUR = np.array([255, 40, 40], dtype=np.uint8)


def hillshade(terrain: Terrain, azimuth: float = 315.0, altitude: float = 45.0) -> np.ndarray:
    """Lambertian hillshade (rows, cols) in [0, 1] of the DEM grid; NaN in holes.

    azimuth: direction the light comes from, degrees clockwise from north; altitude:
    degrees above the horizon.
    """
    z = terrain.heights
    gy, gx = np.gradient(z, terrain.dy, terrain.dx)  # rows run south: gy = -dz/dnorth
    dzdx, dzdy = gx, -gy
    n = np.stack([-dzdx, -dzdy, np.ones_like(z)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    a, h = np.radians(azimuth), np.radians(altitude)
    light = np.array([np.sin(a) * np.cos(h), np.cos(a) * np.cos(h), np.sin(h)])
    return np.clip(n @ light, 0.0, 1.0)


def sample_grid(values: np.ndarray, x0: float, y0: float, dx: float, dy: float, x, y,
                order: int = 1) -> np.ndarray:
    """Bilinear (order 1) or nearest (0) sample of a north-up grid at world x, y.

    values (rows, cols) or (rows, cols, bands); cell centres at x0 + (c + 0.5) dx,
    y0 - (r + 0.5) dy. NaN outside the grid.
    """
    from scipy.ndimage import map_coordinates

    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    col = (x - x0) / dx - 0.5
    row = (y0 - y) / dy - 0.5
    rows, cols = values.shape[:2]
    ok = np.isfinite(col) & np.isfinite(row) & (col >= -0.5) & (col <= cols - 0.5) \
        & (row >= -0.5) & (row <= rows - 0.5)
    coords = np.stack([np.where(ok, row, 0), np.where(ok, col, 0)])
    bands = values[..., None] if values.ndim == 2 else values
    out = np.empty(x.shape + (bands.shape[2],))
    for b in range(bands.shape[2]):
        out[..., b] = map_coordinates(bands[..., b].astype(float), coords, order=order,
                                      mode="nearest")
    out[~ok] = np.nan
    return out[..., 0] if values.ndim == 2 else out


def sky(height: int, width: int) -> np.ndarray:
    """A vertical sky gradient (H, W, 3) float in 0..255."""
    t = np.linspace(0.0, 1.0, height)[:, None, None]
    return np.broadcast_to(SKY_TOP * (1 - t) + SKY_BOTTOM * t, (height, width, 3)).copy()


def depth_edges(lut: Lut, rel: float = 0.03) -> np.ndarray:
    """(H, W) bool: silhouettes and the skyline.

    A depth discontinuity between two neighbouring pixels is a jump of more than ``rel``
    of the depth that is also 4x larger than the steps on either side of it (so terrain
    seen at a grazing angle, whose depth grows fast but smoothly, is not an edge). Pixels
    that see terrain next to pixels that do not are edges too.
    """
    d = np.where(lut.hit, lut.depth, np.nan)
    edges = np.zeros(d.shape, dtype=bool)
    for axis in (0, 1):
        lo = [slice(None), slice(None)]
        hi = [slice(None), slice(None)]
        lo[axis] = slice(0, -1)
        hi[axis] = slice(1, None)
        lo, hi = tuple(lo), tuple(hi)
        a, b = d[lo], d[hi]  # each pixel and its next neighbour along the axis
        step = np.abs(b - a)
        pad = [(0, 0), (0, 0)]
        pad[axis] = (1, 1)
        padded = np.pad(step, pad, constant_values=0.0)
        sl = [slice(None), slice(None)]
        sl[axis] = slice(0, -2)
        before = padded[tuple(sl)]
        sl[axis] = slice(2, None)
        after = padded[tuple(sl)]
        with np.errstate(invalid="ignore"):
            jump = (step > rel * np.fmin(a, b)) & (step > 4 * np.fmax(before, after))
        jump |= np.isnan(step) & ~(np.isnan(a) & np.isnan(b))
        edges[lo] |= jump
        edges[hi] |= jump
    return edges & lut.hit


def read_drape(path, lut: Lut, dem_crs_wkt: str) -> np.ndarray:
    """Sample a georeferenced raster at each LUT point: (H, W, 3) float 0..255, NaN off it.

    The raster may be in any CRS (transformed with pyproj); 1 band → grey, ≥ 3 → RGB.
    ``path`` may be a list of rasters: the first that covers a point colours it (a fine
    orthophoto of the foreground over a coarse one of the whole view).
    """
    if isinstance(path, (list, tuple)):
        out = np.full(lut.hit.shape + (3,), np.nan)
        for one in path:
            todo = ~np.all(np.isfinite(out), axis=-1)
            if not todo.any():
                break
            out[todo] = read_drape(one, lut, dem_crs_wkt)[todo]
        return out
    from pyproj import CRS, Transformer

    from .io import open_raster

    name = os.fspath(path)
    with open_raster(name) as src:
        if src.crs is None:
            raise InputError(f"{name}: the drape raster has no CRS")
        t = src.transform
        if t.b != 0 or t.d != 0:
            raise InputError(f"{name}: rotated rasters are not supported")
        x, y = lut.x, lut.y
        hit = lut.hit
        src_crs = CRS.from_wkt(src.crs.to_wkt())
        if dem_crs_wkt and not src_crs.equals(CRS.from_wkt(dem_crs_wkt)):
            tr = Transformer.from_crs(CRS.from_wkt(dem_crs_wkt), src_crs, always_xy=True)
            xh, yh = tr.transform(x[hit], y[hit])
            x = np.full(x.shape, np.nan)
            y = np.full(y.shape, np.nan)
            x[hit], y[hit] = xh, yh
        # read only the window that the view needs
        from .dem import _cell_window

        ok = np.isfinite(x) & np.isfinite(y)
        b = (np.min(x[ok]), np.min(y[ok]), np.max(x[ok]), np.max(y[ok])) if ok.any() else None
        win = _cell_window(b, t, src.width, src.height) if b else None
        if win is None:
            return np.full(x.shape + (3,), np.nan)
        bands = [1, 1, 1] if src.count < 3 else [1, 2, 3]
        data = src.read(bands, window=win, masked=True).astype(float).filled(np.nan)
        if src.dtypes[0] == "uint16":
            data = data / 257.0
        wt = src.window_transform(win)
    grid = np.moveaxis(data, 0, -1)
    return sample_grid(grid, wt.c, wt.f, wt.a, -wt.e, x, y)


def synthetic_view(lut: Lut, terrain: Terrain, *, drape: np.ndarray | None = None,
                   photo: np.ndarray | None = None, blend: float = 0.5,
                   edges: bool = True) -> np.ndarray:
    """The synthetic view (H, W, 3) uint8.

    lut : the camera's LUT. drape : optional (H, W, 3) colours per pixel (read_drape);
    otherwise the DEM's hillshade. photo : optional (H, W, 3) uint8 photo to blend with
    (weight ``blend`` for the synthetic layer). edges : draw silhouettes and the skyline.
    """
    H, W = lut.data.shape[:2]
    img = sky(H, W)
    hit = lut.hit
    if drape is None:
        shade = sample_grid(hillshade(terrain), terrain.x0, terrain.y0, terrain.dx,
                            terrain.dy, lut.x[hit], lut.y[hit])
        grey = 40.0 + 200.0 * np.nan_to_num(shade, nan=0.5)
        # tint by distance so depth reads at a glance: near = warm, far = cool
        img[hit] = np.stack([grey * 1.0, grey * 0.95, grey * 0.85], -1)
    else:
        d = drape[hit]
        ok = np.all(np.isfinite(d), axis=1)
        vals = img[hit]
        vals[ok] = d[ok]
        vals[~ok] = [90, 90, 90]
        img[hit] = vals
    if photo is not None:
        p = photo.astype(float)
        if p.ndim == 2:
            p = np.repeat(p[..., None], 3, axis=2)
        img = blend * img + (1 - blend) * p[..., :3]
    out = np.clip(img, 0, 255).astype(np.uint8)
    if edges:
        out[depth_edges(lut)] = EDGE_COLOUR
    return out


def draw_gcps(image: np.ndarray, observed: np.ndarray, projected: np.ndarray | None,
              labels=None) -> np.ndarray:
    """Mark GCPs: observed pixel (yellow ring), projected position (cyan cross), a line."""
    from PIL import Image, ImageDraw

    im = Image.fromarray(image)
    draw = ImageDraw.Draw(im)
    r = max(4, image.shape[1] // 300)
    for i, (u, v) in enumerate(observed):
        if not np.isfinite([u, v]).all():
            continue
        draw.ellipse([u - r, v - r, u + r, v + r], outline=(255, 230, 0), width=2)
        if projected is not None and np.isfinite(projected[i]).all():
            pu, pv = projected[i]
            draw.line([u, v, pu, pv], fill=(0, 255, 255), width=1)
            draw.line([pu - r, pv, pu + r, pv], fill=(0, 255, 255), width=2)
            draw.line([pu, pv - r, pu, pv + r], fill=(0, 255, 255), width=2)
        if labels is not None:
            draw.text((u + r + 2, v - r - 2), str(labels[i]), fill=(255, 230, 0))
    return np.asarray(im)


def save_metadata(path, tags: dict) -> dict:
    """Keyword arguments for PIL's Image.save that store ``tags`` ({name: text}) in the
    picture: PNG text chunks, the TIFF ImageDescription, the JPEG comment."""
    ext = os.path.splitext(os.fspath(path))[1].lower()
    text = " ".join(f"{k}={v}" for k, v in tags.items())
    if ext == ".png":
        from PIL.PngImagePlugin import PngInfo

        info = PngInfo()
        for k, v in tags.items():
            info.add_text(k, str(v))
        return {"pnginfo": info}
    if ext in (".tif", ".tiff"):
        return {"description": text}
    if ext in (".jpg", ".jpeg"):
        return {"comment": text}
    return {}
