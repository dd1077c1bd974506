"""The DEM's level of detail: the decimation factor that moves no surface point by more
than a bound in the photo (pixels, by reprojection), and reading a window at it."""

from __future__ import annotations

import contextlib
import logging
import math

import numpy as np

from .errors import DemError
from .terrain import Terrain

log = logging.getLogger("glmono")


#: default LOD error bound: a decimated DEM moves no surface point by more than this in
#: the photo (pixels, by reprojection)
LOD_BOUND_PX = 0.25
#: a level of detail keeps at least this many cells a side
LOD_MIN_CELLS = 16
#: decimation factors tried (powers of two)
LOD_FACTORS = (1, 2, 4, 8, 16, 32, 64)
#: bytes per DEM cell on the way to the GL side (float64 heights, float32 pair, texture)
DEM_BYTES_PER_CELL = 32


def lod_errors(z: np.ndarray, x0: float, y0: float, dx: float, dy: float, cameras,
               factors=LOD_FACTORS) -> dict[int, float]:
    """Upper bound (pixels) of how far decimating the heights ``z`` (a chunk of rows whose
    top-left corner is x0, y0) by each factor k moves a surface point in any camera.

    The decimated mesh takes every k-th centre; its triangles' diagonals run along the
    fine diagonals, so the two meshes differ most at fine vertices: dz = the largest
    |fine height - coarse mesh height| over the fine vertices of each coarse cell (exact).
    Seen at depth z_cam, a vertical move dz shifts a point in the photo by at most
    f * dz * sqrt(1 + r^2) / z_cam times the slope of the distortion (r = normalized
    radius; z_cam taken at the near corner of the cell). Cells outside every camera's
    frame (with their projected size as margin) do not count; a cell reaching the
    camera's own plane rejects k. Returns {k: px}; consecutive chunks must overlap by one
    row (the coarse cells of a chunk end at its last row).
    """
    out = {}
    rows, cols = z.shape
    for k in factors:
        rc, cc = (rows - 1) // k, (cols - 1) // k
        if k == 1 or rc < 1 or cc < 1:
            out[k] = 0.0
            continue
        Z = z[:rc * k + 1, :cc * k + 1]
        Zc = Z[::k, ::k]
        z00, z01 = Zc[:-1, :-1, None, None], Zc[:-1, 1:, None, None]
        z10, z11 = Zc[1:, :-1, None, None], Zc[1:, 1:, None, None]
        t = np.arange(k) / k
        b = t[None, :, None, None].transpose(0, 2, 1, 3)  # (1, 1, k, 1) down, per row
        a = t[None, None, None, :]                         # (1, 1, 1, k) east, per col
        lower = z00 + b * (z10 - z00) + a * (z11 - z10)
        upper = z00 + a * (z01 - z00) + b * (z11 - z01)
        coarse = np.where(b >= a, lower, upper)            # (rc, cc, k, k)
        fine = Z[:rc * k, :cc * k].reshape(rc, k, cc, k).transpose(0, 2, 1, 3)
        with np.errstate(all="ignore"), _quiet_nan():
            dz = np.nanmax(np.abs(fine - coarse), axis=(2, 3))
            top = np.nanmax(fine, axis=(2, 3))
            bot = np.nanmin(fine, axis=(2, 3))
        del lower, upper, coarse
        ok = np.isfinite(dz) & (dz > 0)
        if not ok.any():
            out[k] = 0.0
            continue
        rr, cc_ = np.nonzero(ok)
        xs = x0 + (cc_ * k + 0.5 * k + 0.5) * dx
        ys = y0 - (rr * k + 0.5 * k + 0.5) * dy
        zc = 0.5 * (top[ok] + bot[ok])
        d = dz[ok]
        half = k * max(dx, dy) + 0.5 * (top[ok] - bot[ok]) + d
        worst = 0.0
        for cam in cameras:
            W, H = cam.image_size
            uv, depth = cam.project(np.stack([xs, ys, zc], 1), return_depth=True)
            zmin = depth - half
            fmax = max(cam.f, cam.focal_y)
            with np.errstate(all="ignore"):
                margin = fmax * half / np.maximum(zmin, 1e-9)
                inside = (uv[:, 0] >= -0.5 - margin) & (uv[:, 0] <= W - 0.5 + margin) \
                    & (uv[:, 1] >= -0.5 - margin) & (uv[:, 1] <= H - 0.5 + margin)
            near = depth + half > 0  # not wholly behind the camera
            if np.any(near & (zmin <= 0)):
                worst = math.inf
                break
            sel = inside & (zmin > 0)
            if not sel.any():
                continue
            xn = (np.clip(uv[sel, 0], -0.5, W - 0.5) - cam.cx) / cam.f
            yn = (np.clip(uv[sel, 1], -0.5, H - 0.5) - cam.cy) / cam.focal_y
            r2 = xn * xn + yn * yn
            slope = 1.0 + 3 * abs(cam.k1) * r2 + 5 * abs(cam.k2) * r2 ** 2 \
                + 7 * abs(cam.k3) * r2 ** 3 + 6 * (abs(cam.p1) + abs(cam.p2)) * np.sqrt(r2)
            px = fmax * d[sel] * np.sqrt(1.0 + r2) * slope / zmin[sel]
            worst = max(worst, float(px.max()))
        out[k] = worst
    return out


@contextlib.contextmanager
def _quiet_nan():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


def choose_lod(errors: dict[int, float], shape, bound_px: float | None,
               budget_cells: int | None) -> tuple[int, float]:
    """The decimation factor: the largest whose error bound is <= bound_px (None = no LOD
    by error), but at least the smallest that fits budget_cells and the GL size limit.
    Returns (k, its error bound in pixels)."""
    from .gl.passes import MAX_TILE

    rows, cols = shape
    need = 1
    for k in LOD_FACTORS:
        need = k
        cells = (-(-rows // k)) * (-(-cols // k))
        fits = (budget_cells is None or cells <= budget_cells) and \
            -(-rows // k) <= MAX_TILE and -(-cols // k) <= MAX_TILE
        if fits:
            break
    k = need
    if bound_px is not None:
        for f in LOD_FACTORS:
            if f > k and errors.get(f, math.inf) <= bound_px:
                k = f
    return k, errors.get(k, math.inf)


def _read_lod(src, name, window, crs, cameras, bound_px, budget_cells, forced,
              nodata=None) -> Terrain:
    """Read ``window`` decimated by the LOD factor (forced, or chosen by choose_lod)."""
    from .dem import _read_chunks

    t = src.window_transform(window)
    x0, y0, dx, dy = t.c, t.f, t.a, -t.e
    rows, cols = int(window.height), int(window.width)
    chunk = max(64, (1 << 22) // max(1, cols) // 64 * 64)  # ~4 M cells a chunk
    cams = list(cameras) if isinstance(cameras, (list, tuple)) else \
        ([cameras] if cameras is not None else [])
    if forced is not None:
        k, err = int(forced), math.nan
        if cams:
            errors = {}
            for r, z in _read_chunks(src, window, chunk, overlap=1, nodata=nodata):
                e = lod_errors(z, x0, y0 - r * dy, dx, dy, cams, (k,))
                errors[k] = max(errors.get(k, 0.0), e[k])
            err = errors[k]
    else:
        errors = dict.fromkeys(LOD_FACTORS, 0.0)
        cand = LOD_FACTORS if bound_px is not None else ()
        if cand and rows * cols > 4:
            valid = False
            for r, z in _read_chunks(src, window, chunk, overlap=1, nodata=nodata):
                valid = valid or bool(np.isfinite(z).any())
                e = lod_errors(z, x0, y0 - r * dy, dx, dy, cams, cand)
                for f in cand:
                    errors[f] = max(errors[f], e[f])
            if not valid:
                raise DemError(f"{name}: the DEM holds no valid heights (all nodata)")
            # keep at least LOD_MIN_CELLS coarse cells a side
            for f in cand:
                if -(-min(rows, cols) // f) < LOD_MIN_CELLS:
                    errors[f] = math.inf
        k, err = choose_lod(errors, (rows, cols), bound_px, budget_cells)
    if k == 1:
        heights = np.full((rows, cols), np.nan)
        for r, z in _read_chunks(src, window, chunk, nodata=nodata):
            heights[r:r + z.shape[0]] = z
        return Terrain(heights, x0, y0, dx, dy, crs, name)
    # every k-th centre, from the window's first: coarse centre i = fine centre i * k
    R, C = -(-rows // k), -(-cols // k)
    heights = np.full((R, C), np.nan)
    step = chunk // k * k or k
    for r, z in _read_chunks(src, window, step, nodata=nodata):
        sub = z[::k, ::k]
        heights[r // k:r // k + sub.shape[0]] = sub
    if bound_px is not None and err > bound_px:
        log.warning("%s: DEM window of %dx%d cells decimated by %d to fit the memory budget "
                    "and the GL limit; surface points move by up to %.2g px in the photo "
                    "(more than the %.2g px bound)", name, cols, rows, k, err, bound_px)
    else:
        log.info("%s: DEM window of %dx%d cells read at level of detail 1/%d (%dx%d cells; "
                 "surface moves <= %.3g px in the photo)", name, cols, rows, k, C, R, err)
    return Terrain(heights, x0 + 0.5 * dx - 0.5 * k * dx, y0 - 0.5 * dy + 0.5 * k * dy,
                   k * dx, k * dy, crs, name, k, (x0, y0, dx, dy), float(err))
