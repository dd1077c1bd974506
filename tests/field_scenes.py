"""Synthetic stand-ins for the kinds of real photo the calibration is held to but that
are not in the repository (issue 17's hidden sets).

Each builder returns a :class:`FieldScene`: the true camera, the GCP table a user would
have (measured pixels with noise; world points with their survey/DEM errors), the DEM
(a Terrain, or None where such a photo has none) and the start a scientist would give a
plain scipy fit (tests/peer_calibration.py: the true pose and f, generous to the peer).
GCPs are placed on rays of the true camera through chosen pixels at chosen ranges (the
curvature drop added back, as tests/synthetic.py does), so the truth is exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scenes import X0, Y0, grid

from glmono.camera import Camera
from glmono.gcps import GcpTable


@dataclass(frozen=True)
class FieldScene:
    name: str
    truth: Camera
    gcps: GcpTable
    terrain: object | None
    start: tuple  # x, y, z, pan, tilt, roll, f for the peer


def _points(cam: Camera, uv, ranges) -> np.ndarray:
    """World points (n, 3) seen at pixels uv (n, 2) at ranges (n,) metres."""
    app = cam.center + np.asarray(ranges)[:, None] * cam.rays(np.asarray(uv, float))
    xyz = app.copy()
    xyz[:, 2] += cam.curvature_coefficient * np.sum((app[:, :2] - cam.center[:2]) ** 2, 1)
    return xyz


def _table(cam, xyz, rng, noise_px, name) -> GcpTable:
    uv = cam.project(xyz) + rng.normal(0.0, noise_px, (len(xyz), 2))
    return GcpTable.from_arrays(uv, xyz, ids=[f"g{i + 1}" for i in range(len(xyz))],
                                source=name)


def _start(cam: Camera) -> tuple:
    return (*cam.position, cam.pan, cam.tilt, cam.roll, cam.f)


def photochrom_summit(seed=0) -> FieldScene:
    """A historical photo from a sharp summit: 11 GCPs at 1-10 km spread over the lower
    two thirds of a 1600x1200 scan (f 1400 px, k1 -0.05), 2 px picking noise; a 25 m
    DEM whose summit cell stands 45 m above the viewpoint; the GCP heights read from
    that coarse DEM, 3-28 m under the true ground."""
    rng = np.random.default_rng(seed)
    n, cell, top = 41, 25.0, 3000.0
    cx, cy = X0 + (n // 2 + 0.5) * cell, Y0 - (n // 2 + 0.5) * cell
    dem = grid(n, n, cell, lambda x, y: top - 0.8 * np.hypot(x - cx, y - cy))
    cam = Camera(image_size=(1600, 1200), position=(cx, cy, top - 45.0), pan=140.0,
                 tilt=-4.0, roll=0.8, f=1400.0, k1=-0.05, crs="EPSG:32632")
    uv = np.column_stack([rng.uniform(60, 1540, 11), rng.uniform(450, 1150, 11)])
    xyz = _points(cam, uv, np.exp(rng.uniform(np.log(1000), np.log(10000), 11)))
    table = _table(cam, xyz, rng, 2.0, "photochrom")
    xyz_user = xyz - np.column_stack([np.zeros((11, 2)), rng.uniform(3.0, 28.0, 11)])
    gcps = GcpTable.from_arrays(table.uv, xyz_user, ids=table.ids, source="photochrom")
    return FieldScene("photochrom from a summit", cam, gcps, dem, _start(cam))


def arctic_timelapse(seed=1) -> FieldScene:
    """A time-lapse camera 15 m above the moraine: 8 GCPs clustered on a glacier 3-6 km
    away, all in one patch of the frame (a quarter of its width, a fifth of its
    height), 1 px noise; 2000x1500, f 1800 px, k1 -0.1; no DEM."""
    rng = np.random.default_rng(seed)
    cam = Camera(image_size=(2000, 1500), position=(X0, Y0, 215.0), pan=30.0, tilt=-2.0,
                 roll=-0.5, f=1800.0, k1=-0.1, crs="EPSG:32632")
    uv = np.column_stack([rng.uniform(1000, 1500, 8), rng.uniform(800, 1100, 8)])
    xyz = _points(cam, uv, rng.uniform(3000.0, 6000.0, 8))
    return FieldScene("arctic time-lapse", cam, _table(cam, xyz, rng, 1.0, "arctic"), None,
                      _start(cam))


def glaciology_high(seed=2) -> FieldScene:
    """A camera on a cliff 600 m above a glacier, looking down at 35°, every GCP below
    it at 0.8-3 km, 14 GCPs, 1 px noise; 3000x2000, f 2600 px, k1 -0.08, k2 0.02; a
    DEM of the valley (the camera on its rim)."""
    rng = np.random.default_rng(seed)
    dem = grid(300, 300, 20.0, lambda x, y: 1000.0 + 600.0 / (1.0 + np.exp((x - X0 - 500.0)
                                                                           / 60.0)))
    x, y = X0 + 300.0, Y0 - 3000.0
    ground = float(dem.height_at(np.array([x]), np.array([y]))[0])
    cam = Camera(image_size=(3000, 2000), position=(x, y, ground + 5.0), pan=90.0,
                 tilt=-35.0, roll=1.0, f=2600.0, k1=-0.08, k2=0.02, crs="EPSG:32632")
    uv = np.column_stack([rng.uniform(100, 2900, 14), rng.uniform(100, 1900, 14)])
    xyz = _points(cam, uv, rng.uniform(800.0, 3000.0, 14))
    return FieldScene("glaciology camera high above", cam,
                      _table(cam, xyz, rng, 1.0, "glaciology"), dem, _start(cam))


def tidewater(seed=3) -> FieldScene:
    """A near-horizontal view (tilt -1°) from 80 m above the fjord: 12 GCPs at 1-20 km
    in a band of the frame around the horizon, 1.5 px noise; 4000x3000, f 3500 px,
    k1 -0.03; no DEM."""
    rng = np.random.default_rng(seed)
    cam = Camera(image_size=(4000, 3000), position=(X0, Y0, 80.0), pan=200.0, tilt=-1.0,
                 roll=0.3, f=3500.0, k1=-0.03, crs="EPSG:32632")
    t = np.exp(rng.uniform(np.log(1000.0), np.log(20000.0), 12))
    u = rng.uniform(150, 3850, 12)
    v = cam.cy + 3500.0 * (np.radians(1.0) + 80.0 / t)  # the sea surface's pixels, ~
    v = np.clip(v + rng.uniform(-80.0, 0.0, 12), 0, 2999)  # ... and the ice above it
    xyz = _points(cam, np.column_stack([u, v]), t)
    return FieldScene("tidewater glacier", cam, _table(cam, xyz, rng, 1.5, "tidewater"),
                      None, _start(cam))


ALL = (photochrom_summit, arctic_timelapse, glaciology_high, tidewater)
