"""Synthetic truth for orthophotos and viewsheds, computed without glmono's renderer.

* a DEM with a slope, an east-west ridge and a valley floor hidden behind it;
* a georeferenced texture T(x, y) (sinusoids, full contrast);
* a "photo" rendered from it by Embree ray casting (scenes.reference_lut): each pixel
  takes T at the exact first hit of its ray (distortion and curvature through the
  camera model's own equations);
* exact visibility of points: an Embree ray from the camera to each point, occluded
  when the first hit lies more than the tolerance before the point;
* phase correlation by FFT cross-power with a sub-cell parabolic peak fit.
"""

from __future__ import annotations

import numpy as np
from scenes import X0, Y0, embree_mesh, grid, reference_lut

from glmono.camera import Camera
from glmono.photo import Photo
from glmono.visibility import VISIBILITY

CELL = 5.0
ROWS, COLS = 160, 160   # 800 m x 800 m
LAMBDA_X, LAMBDA_Y = 97.0, 131.0


def ridge_valley():
    """Slope rising north, a 45 m ridge at 40 % of the way north, a valley behind it."""
    def f(x, y):
        b = (Y0 - y) / (ROWS * CELL)          # 0 at the north edge, 1 at the south edge
        n = 1.0 - b                           # 0 south, 1 north
        a = (x - X0) / (COLS * CELL)
        z = 1000.0 + 60.0 * n + 8.0 * np.sin(5 * a)
        z += 45.0 * np.exp(-((n - 0.40) / 0.035) ** 2)   # the ridge
        z -= 25.0 * np.exp(-((n - 0.52) / 0.05) ** 2)    # the valley floor behind it
        return z
    return grid(ROWS, COLS, CELL, f)


def camera(**kw) -> Camera:
    base = dict(image_size=(640, 480), position=(X0 + 400.0, Y0 - 860.0, 1090.0),
                pan=3.0, tilt=-9.0, roll=1.5, f=520.0, k1=-0.12, k2=0.02, p1=3e-4,
                p2=-2e-4, curvature=True, crs="EPSG:32632")
    base.update(kw)
    return Camera(**base)


def texture(x, y) -> np.ndarray:
    """The ground texture in [0, 1]: a function of world x, y (metres)."""
    return 0.5 + 0.45 * np.sin(2 * np.pi * (x - X0) / LAMBDA_X) * np.cos(
        2 * np.pi * (Y0 - y) / LAMBDA_Y + 0.7)


def render_photo(cam: Camera, terrain, dtype=np.uint8) -> Photo:
    """The photo: T at each pixel's exact ray hit (sky = 0), 1 band."""
    lut = reference_lut(cam, terrain)
    val = np.where(np.isfinite(lut[..., 0]), texture(lut[..., 0], lut[..., 1]), 0.0)
    top = np.iinfo(dtype).max
    arr = np.rint(np.nan_to_num(val) * top).astype(dtype)[..., None]
    return Photo(arr, ("gray",), "synthetic")


def exact_visibility(cam: Camera, terrain, xyz: np.ndarray, cell: float) -> np.ndarray:
    """(n,) bool: point in front of the camera, inside the frame and not occluded.

    Occluded: the first hit of the ray camera -> point (in apparent space, the same mesh)
    lies more than VISIBILITY.tolerance(cell, z_cam) before the point.
    """
    xyz = np.asarray(xyz, float)
    uv, zc = cam.project(xyz, return_depth=True)
    ok = np.all(np.isfinite(xyz), 1) & np.isfinite(zc) & (zc > 0) & cam.in_frame(uv)
    scene, _, _ = embree_mesh(cam, terrain)
    C = cam.center
    p = xyz.copy()
    p[:, 2] = cam.apparent_height(np.nan_to_num(xyz))
    d = np.nan_to_num(p - C)
    dist = np.linalg.norm(d, axis=1)
    dirs = d / np.maximum(dist, 1e-9)[:, None]
    res = scene.run(np.zeros_like(dirs, np.float32), dirs.astype(np.float32), output=1)
    t = np.where(res["geomID"] >= 0, res["tfar"], np.inf)
    tol = VISIBILITY.tolerance(cell, np.nan_to_num(zc)) * dist / np.maximum(
        np.nan_to_num(zc), 1e-9)
    return ok & (t >= dist - tol)


def cell_points(terrain, grid_):
    """(rows*cols, 3) world points of an OutputGrid's cell centres on the mesh."""
    xs = grid_.left + (np.arange(grid_.width) + 0.5) * grid_.res_x
    ys = grid_.top - (np.arange(grid_.height) + 0.5) * grid_.res_y
    X, Y = np.meshgrid(xs, ys)
    return np.column_stack([X.ravel(), Y.ravel(), terrain.height_at(X, Y).ravel()])


def phase_shift(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Sub-cell shift (drow, dcol) of image a relative to b by phase correlation."""
    h, w = a.shape
    win = np.outer(np.hanning(h), np.hanning(w))
    A = np.fft.fft2((a - a.mean()) * win)
    B = np.fft.fft2((b - b.mean()) * win)
    R = A * np.conj(B)
    # whitened cross-power, regularised where a smooth image has no energy
    r = np.real(np.fft.ifft2(R / (np.abs(R) + 1e-3 * np.abs(R).max())))
    i, j = np.unravel_index(np.argmax(r), r.shape)
    i0 = (i + h // 2) % h - h // 2
    j0 = (j + w // 2) % w - w // 2
    # sub-cell: weighted least squares on the cross-power phase, phase = -2 pi f . s
    fy = np.fft.fftfreq(h)[:, None] * np.ones((1, w))
    fx = np.ones((h, 1)) * np.fft.fftfreq(w)[None, :]
    R0 = R * np.exp(2j * np.pi * (fy * i0 + fx * j0))
    sel = (np.abs(fy) < 0.15) & (np.abs(fx) < 0.15) & ((fy != 0) | (fx != 0))
    wgt = np.sqrt(np.abs(R0[sel]))
    M = -2 * np.pi * np.column_stack([fy[sel], fx[sel]]) * wgt[:, None]
    sol = np.linalg.lstsq(M, np.angle(R0[sel]) * wgt, rcond=None)[0]
    return float(i0 + sol[0]), float(j0 + sol[1])
