"""Monoplot 1,000 polygons drawn on a 6000x4000 photo (synthetic hills scene).

Prints the time of glmono's monoplot (LUT + polygons) and, on a sample of the same
polygons, the plain approach a script would take: a per-vertex numpy ray-march along each
densified boundary vertex's ray (1 m steps then bisection), scaled to the whole layer.
Also the peak memory (ru_maxrss). Run: python benchmarks/bench_vectors.py
"""

from __future__ import annotations

import resource
import sys
import time
from pathlib import Path

import numpy as np
import shapely

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from scenes import hills, hills_camera  # noqa: E402

from glmono.lookup import compute_lut  # noqa: E402
from glmono.monoplot import densify, monoplot  # noqa: E402


def polygons(n, W, H, seed=1):
    rng = np.random.default_rng(seed)
    c = rng.uniform([200, 1700], [W - 200, H - 200], size=(n, 2))
    r = rng.uniform(20, 80, n)
    return shapely.buffer(shapely.points(c), r, quad_segs=4)


def ray_march(camera, terrain, uv, step=1.0, max_t=4000.0):
    """Per-vertex Python loop: march each ray until it goes below the surface."""
    out = np.full((len(uv), 3), np.nan)
    d = camera.rays(uv)
    C = camera.center
    ts = np.arange(step, max_t, step)
    for i in range(len(uv)):
        p = C + ts[:, None] * d[i]
        z = terrain.height_at(p[:, 0], p[:, 1]) - camera.curvature_coefficient * (
            (p[:, 0] - C[0]) ** 2 + (p[:, 1] - C[1]) ** 2)
        below = np.flatnonzero(p[:, 2] <= z)
        if below.size:
            lo, hi = ts[below[0]] - step, ts[below[0]]
            for _ in range(30):
                m = 0.5 * (lo + hi)
                q = C + m * d[i]
                zq = terrain.height_at(q[0], q[1]) - camera.curvature_coefficient * (
                    (q[0] - C[0]) ** 2 + (q[1] - C[1]) ** 2)
                lo, hi = (m, hi) if q[2] > zq else (lo, m)
            out[i] = C + hi * d[i]
    return out


def main():
    terrain = hills()
    cam = hills_camera(image_size=(6000, 4000), f=4750.0)
    polys = polygons(1000, 6000, 4000)
    t0 = time.perf_counter()
    lut = compute_lut(cam, terrain)
    t1 = time.perf_counter()
    res = monoplot(cam, terrain, polys, lut=lut)
    t2 = time.perf_counter()
    ok = sum(g is not None for g in res.geometry)
    nverts = len(shapely.get_coordinates(densify(polys, 1.0)))
    print(f"glmono monoplot: {len(polys)} polygons on 6000x4000, {nverts:,} boundary "
          f"vertices at 1 px, {ok} mapped")
    print(f"  LUT {t1 - t0:.2f} s + polygons {t2 - t1:.2f} s = {t2 - t0:.2f} s")
    sample = densify(polys[:5], 1.0)
    uv = shapely.get_coordinates(sample)
    t3 = time.perf_counter()
    ray_march(cam, terrain, uv)
    t4 = time.perf_counter()
    plain = (t4 - t3) / len(uv) * nverts
    print(f"plain per-vertex numpy ray-march: {len(uv)} vertices in {t4 - t3:.2f} s -> "
          f"{plain:.1f} s for the layer (estimated)")
    print(f"ratio plain / glmono: {plain / (t2 - t0):.1f}x (with the LUT), "
          f"{plain / (t2 - t1):.1f}x (polygons only, LUT reused)")
    print(f"peak memory: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
