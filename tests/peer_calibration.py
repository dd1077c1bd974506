"""A plain scipy calibration, the peer glmono's defaults are held against.

What a scientific script does: a pinhole camera with k1, k2 radial distortion, the
principal point at the image centre, square pixels, fitted by
:func:`scipy.optimize.least_squares` from a start the user supplies. Written from the
equations in DESIGN.md, not with glmono's camera model (Earth curvature and refraction as
there, so both see the same apparent heights).

Parameters: x, y, z (m), omega = (pan, tilt, roll) in degrees, f (px), k1, k2.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

EARTH_RADIUS_M = 6371000.0


def rotation(pan: float, tilt: float, roll: float) -> np.ndarray:
    """World (E, N, U) -> camera (x right, y down, z forward), DESIGN.md's angles."""
    a, b, g = np.radians([pan, tilt, roll])
    d = np.array([np.sin(a) * np.cos(b), np.cos(a) * np.cos(b), np.sin(b)])
    h = np.array([np.cos(a), -np.sin(a), 0.0])
    u = np.cross(h, d)
    return np.array([np.cos(g) * h - np.sin(g) * u, -(np.sin(g) * h + np.cos(g) * u), d])


def project(p, xyz, size, refraction=0.13) -> np.ndarray:
    """(n, 2) pixels of world points xyz (n, 3) for parameters p (9,)."""
    W, H = size
    C = p[:3]
    rel = xyz - C
    rel[:, 2] -= (1.0 - refraction) * (rel[:, 0] ** 2 + rel[:, 1] ** 2) / (2 * EARTH_RADIUS_M)
    pc = rel @ rotation(*p[3:6]).T
    xn, yn = pc[:, 0] / pc[:, 2], pc[:, 1] / pc[:, 2]
    r2 = xn * xn + yn * yn
    s = 1.0 + p[7] * r2 + p[8] * r2 * r2
    return np.column_stack([p[6] * xn * s + (W - 1) / 2.0, p[6] * yn * s + (H - 1) / 2.0])


def fit(uv, xyz, size, start) -> np.ndarray:
    """Least-squares parameters (9,) from ``start`` (position, pan, tilt, roll, f)."""
    p0 = np.array([*start, 0.0, 0.0], float)
    scale = np.array([1.0, 1.0, 1.0, 0.1, 0.1, 0.1, 10.0, 0.01, 0.01])
    sol = least_squares(lambda q: (project(p0 + q * scale, xyz.copy(), size) - uv).ravel(),
                        np.zeros(9), method="lm", xtol=1e-12, ftol=1e-12)
    return p0 + sol.x * scale


def leave_one_out(uv, xyz, size, start) -> np.ndarray:
    """(n, 2) each point's residual when the camera is fitted without it."""
    out = np.empty((len(uv), 2))
    for i in range(len(uv)):
        keep = np.arange(len(uv)) != i
        p = fit(uv[keep], xyz[keep], size, start)
        out[i] = project(p, xyz[i:i + 1].copy(), size)[0] - uv[i]
    return out
