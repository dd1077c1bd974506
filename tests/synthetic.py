"""Synthetic calibration scenes built with the camera model itself (no mocks).

GCPs are made by casting rays from a known camera through chosen pixels and placing
points at chosen ranges along them; the true height adds back the curvature drop, so
``camera.project`` returns the chosen pixels exactly (to ~1e-9 px).
"""

from __future__ import annotations

import numpy as np

from glmono.camera import Camera
from glmono.gcps import GcpTable


def true_camera(**kw) -> Camera:
    """A camera with all 14 parameters away from their defaults."""
    base = dict(image_size=(1920, 1080), position=(419169.2, 6718421.3, 1212.5),
                pan=62.3, tilt=-7.2, roll=0.6, f=1428.0, cx=975.0, cy=530.0, k1=-0.21,
                k2=0.05, k3=-0.004, p1=1e-3, p2=-5e-4, crs="EPSG:32632")
    base.update(kw)
    return Camera(**base)


def scene_points(cam: Camera, n: int, rng, ranges=(150.0, 3000.0), margin=0.03):
    """n world points (n, 3) seen at random pixels (n, 2) inside the frame."""
    W, H = cam.image_size
    uv = np.column_stack([rng.uniform(margin * W, (1 - margin) * W - 1, n),
                          rng.uniform(margin * H, (1 - margin) * H - 1, n)])
    t = np.exp(rng.uniform(np.log(ranges[0]), np.log(ranges[1]), n))
    app = cam.center + t[:, None] * cam.rays(uv)
    d2 = np.sum((app[:, :2] - cam.center[:2]) ** 2, axis=1)
    xyz = app.copy()
    xyz[:, 2] += cam.curvature_coefficient * d2
    return xyz, cam.project(xyz)


def scene(cam: Camera, n: int, rng, noise_px=0.0, **kw) -> GcpTable:
    """A GcpTable of n GCPs of ``cam`` with Gaussian pixel noise (px per axis)."""
    xyz, uv = scene_points(cam, n, rng, **kw)
    uv = uv + rng.normal(0.0, noise_px, uv.shape) if noise_px else uv
    return GcpTable.from_arrays(uv, xyz, sigma_px=np.full(n, max(noise_px, 1.0)),
                                source="synthetic")


class HillTerrain:
    """An analytic terrain z = h(x, y) (metres) with ``height_at`` like glmono.terrain's.

    Rolling hills of ~150 m relief on a gentle slope; NaN outside ``extent`` (a square
    of half-width ``extent`` metres around ``origin``).
    """

    def __init__(self, origin=(0.0, 0.0), base=1000.0, extent=20000.0, seed=0):
        rng = np.random.default_rng(seed)
        self.origin = np.asarray(origin, float)
        self.base, self.extent = base, extent
        self.k = rng.uniform(1 / 3000, 1 / 600, (4, 2)) * rng.choice([-1, 1], (4, 2))
        self.a = rng.uniform(20, 60, 4)
        self.phase = rng.uniform(0, 2 * np.pi, 4)
        self.slope = rng.uniform(-0.03, 0.03, 2)

    def height_at(self, x, y):
        x = np.asarray(x, float) - self.origin[0]
        y = np.asarray(y, float) - self.origin[1]
        z = self.base + self.slope[0] * x + self.slope[1] * y
        for (kx, ky), a, p in zip(self.k, self.a, self.phase, strict=True):
            z = z + a * np.sin(kx * x + ky * y + p)
        outside = (np.abs(x) > self.extent) | (np.abs(y) > self.extent)
        return np.where(outside, np.nan, z)

    def intersect(self, cam: Camera, uv, t_max=15000.0, steps=800):
        """First terrain point (n, 3) (true heights) on each pixel's ray; NaN if none."""
        d = cam.rays(uv)
        c = cam.curvature_coefficient
        C = cam.center

        def above(t, dd):  # > 0 while the ray point is above the terrain (apparent space)
            p = C + t[..., None] * dd
            d2 = (p[..., 0] - C[0]) ** 2 + (p[..., 1] - C[1]) ** 2
            return p[..., 2] - (self.height_at(p[..., 0], p[..., 1]) - c * d2)

        ts = np.geomspace(1.0, t_max, steps)
        a = above(ts[None, :] * np.ones((len(uv), 1)), d[:, None, :])
        below = ~(a > 0)
        hit = below.any(axis=1)
        k = np.argmax(below, axis=1)
        lo = ts[np.maximum(k - 1, 0)]
        hi = ts[k]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            up = above(mid, d) > 0
            lo, hi = np.where(up, mid, lo), np.where(up, hi, mid)
        p = C + hi[:, None] * d
        p[:, 2] = self.height_at(p[:, 0], p[:, 1])
        p[~hit | (k == 0)] = np.nan
        return p


def random_terrain_scene(rng, n_gcps: int, n_check: int = 10, noise_px: float = 0.5):
    """A random camera above HillTerrain and GCPs on the terrain, as in the robustness
    study: f 800-6000 px, k1 in [-0.3, 0.1] (redrawn while the lens folds inside the
    frame), pan 0-360, tilt -35..-3, roll -10..10, 20-400 m above the ground.

    Returns (camera, terrain, fitted table, check table); None if the view holds too
    few terrain points (the caller draws again).
    """
    terrain = HillTerrain(seed=int(rng.integers(1 << 30)))
    while True:
        f = float(np.exp(rng.uniform(np.log(800), np.log(6000))))
        k1 = float(rng.uniform(-0.3, 0.1))
        cam = Camera(image_size=(1600, 1200), position=(0.0, 0.0, 0.0), pan=0, tilt=0,
                     roll=0, f=f, k1=k1)
        if cam.is_one_to_one() and cam.frame_radius() < 0.95 * cam.fold_radius:
            break
    ground = float(terrain.height_at(0.0, 0.0))
    cam = cam.replace(position=(0.0, 0.0, ground + float(rng.uniform(20, 400))),
                      pan=float(rng.uniform(0, 360)), tilt=float(rng.uniform(-35, -3)),
                      roll=float(rng.uniform(-10, 10)))
    W, H = cam.image_size
    m = 20 * (n_gcps + n_check)
    uv = np.column_stack([rng.uniform(3, W - 4, m), rng.uniform(3, H - 4, m)])  # noise stays in
    xyz = terrain.intersect(cam, uv)
    ok = np.all(np.isfinite(xyz), axis=1)
    if ok.sum() < n_gcps + n_check:
        return None
    idx = rng.permutation(np.nonzero(ok)[0])[:n_gcps + n_check]
    xyz = xyz[idx]
    uv = cam.project(xyz) + rng.normal(0.0, noise_px, (len(idx), 2))
    use = np.arange(len(idx)) < n_gcps
    table = GcpTable.from_arrays(uv, xyz, use=use, source="synthetic")
    return cam, terrain, table


def wide_angle_scene(rng, n_gcps: int = 39, n_check: int = 5, noise_px: float = 0.5):
    """The wide-angle case: 6000x4000 px, f 2000-2400 px, k1 -0.16..-0.12 with the
    k2 = 0.6 k1² that keeps the lens one-to-one over the frame, GCPs spread over the
    whole frame (3 % margin) and the check points near the corners (within 4 % of the
    frame's size; the fifth near the top edge's middle). Points at 150-3000 m along the
    rays (no terrain needed). Returns (camera, table)."""
    k1 = float(rng.uniform(-0.16, -0.12))
    cam = Camera(image_size=(6000, 4000), position=(0.0, 0.0, 1500.0),
                 pan=float(rng.uniform(0, 360)), tilt=float(rng.uniform(-20, -3)),
                 roll=float(rng.uniform(-5, 5)), f=float(rng.uniform(2000, 2400)), k1=k1,
                 k2=0.6 * k1 * k1)
    W, H = cam.image_size
    uv = np.column_stack([rng.uniform(0.03 * W, 0.97 * W, n_gcps),
                          rng.uniform(0.03 * H, 0.97 * H, n_gcps)])
    spots = np.array([[0.02, 0.02], [0.98, 0.02], [0.02, 0.98], [0.98, 0.98], [0.5, 0.02]])
    spots = np.resize(spots, (n_check, 2))
    near = (spots + rng.uniform(-0.02, 0.02, spots.shape)).clip(0.005, 0.995) * [W, H]
    uv = np.vstack([uv, near])
    t = np.exp(rng.uniform(np.log(150.0), np.log(3000.0), len(uv)))
    app = cam.center + t[:, None] * cam.rays(uv)
    xyz = app.copy()
    xyz[:, 2] += cam.curvature_coefficient * np.sum((app[:, :2] - cam.center[:2]) ** 2, 1)
    uv = cam.project(xyz) + rng.normal(0.0, noise_px, uv.shape)
    use = np.arange(len(uv)) < n_gcps
    return cam, GcpTable.from_arrays(uv, xyz, use=use, source="wide-angle")
