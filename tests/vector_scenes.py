"""Scenes for the vector tests: a flat plane, a tilted plane, and a ridge hiding a gully."""

from __future__ import annotations

import numpy as np
from scenes import X0, Y0, grid

from glmono.camera import Camera

CAM_Y = Y0 - 100.0  # the ridge camera's northing


def flat_plane(z=100.0):
    return grid(250, 300, 4.0, lambda x, y: np.full_like(x, z))


def flat_camera(**kw):
    base = dict(image_size=(400, 300), position=(X0 + 600.0, Y0 - 900.0, 180.0), pan=20.0,
                tilt=-25.0, roll=3.0, f=330.0, curvature=False)
    base.update(kw)
    return Camera(**base)


def ridge_height(x, y):
    """A ridge 400 m south of the camera hiding a gully, a far slope rising behind it."""
    dist = CAM_Y - y
    return (1000.0 + 100.0 * np.exp(-((dist - 400.0) / 30.0) ** 2)
            + 0.8 * np.maximum(0.0, dist - 700.0) + 5.0 * np.sin((x - X0) / 90.0))


def ridge():
    return grid(300, 300, 5.0, ridge_height)


def ridge_camera(**kw):
    base = dict(image_size=(360, 240), position=(X0 + 750.0, CAM_Y, 1150.0), pan=180.0,
                tilt=-6.0, roll=0.0, f=300.0, k1=-0.1, k2=0.02, curvature=True)
    base.update(kw)
    return Camera(**base)


def pixel_ground_area(lut, depth_jump=0.05):
    """(H, W) ground footprint area (m², planimetric) of each pixel from the LUT's x, y:
    |det J| by central differences; NaN at depth edges (an independent estimate)."""
    x, y, d = lut.x, lut.y, lut.depth
    H, W = x.shape
    area = np.full((H, W), np.nan)
    xu = (x[1:-1, 2:] - x[1:-1, :-2]) / 2
    yu = (y[1:-1, 2:] - y[1:-1, :-2]) / 2
    xv = (x[2:, 1:-1] - x[:-2, 1:-1]) / 2
    yv = (y[2:, 1:-1] - y[:-2, 1:-1]) / 2
    a = np.abs(xu * yv - xv * yu)
    c = d[1:-1, 1:-1]
    nb = np.stack([d[1:-1, 2:], d[1:-1, :-2], d[2:, 1:-1], d[:-2, 1:-1]])
    smooth = np.all(np.abs(nb - c) <= depth_jump * np.fmin(nb, c), axis=0)
    area[1:-1, 1:-1] = np.where(smooth, a, np.nan)
    return area
