"""Error map speed: a 6000×4000 photo at stride 4 against a plain Monte Carlo.

Synthetic hills scene (tests/scenes.py, 300×300 cells of 5 m), the hills camera scaled to
6000×4000 px, a 9-parameter camera covariance. Prints the time of ``error_map`` (with and
without per-source bands), the time of a Monte Carlo of N draws of ``pixel_to_world`` on
the same sample pixels (the camera perturbed each draw: what one would script without an
analytic propagation), their ratio, and peak memory (numpy allocations via tracemalloc;
process peak RSS).

    python benchmarks/bench_error.py [--draws 50] [--stride 4]
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from scenes import hills, hills_camera  # noqa: E402

from glmono.camera import PARAMETER_NAMES  # noqa: E402
from glmono.errormap import error_map, sample_camera  # noqa: E402
from glmono.gl.passes import Scene  # noqa: E402
from glmono.lookup import pixel_to_world  # noqa: E402

FREE = ("x", "y", "z", "pan", "tilt", "roll", "f", "k1", "k2")
SIGMA = np.diag([0.5, 0.5, 0.3, 0.02, 0.02, 0.02, 12.0, 1e-3, 1e-3]) ** 2


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--draws", type=int, default=50)
    ap.add_argument("--stride", type=int, default=4)
    args = ap.parse_args()
    s = 12.5
    cam = hills_camera(image_size=(6000, 4000), f=380.0 * s,
                       calibration={"covariance": SIGMA.tolist(),
                                    "covariance_params": list(FREE)})
    terrain = hills()
    scene = Scene.create(terrain, origin=cam.center)
    error_map(cam, terrain, stride=16, scene=scene)  # warm up (shader compile)
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        m = error_map(cam, terrain, stride=args.stride, scene=scene)
        times.append(time.perf_counter() - t0)
    t_map = float(np.median(times))
    tracemalloc.start()  # a separate run: tracing slows numpy down
    error_map(cam, terrain, stride=args.stride, scene=scene)
    peak_map = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    t0 = time.perf_counter()
    error_map(cam, terrain, stride=args.stride, scene=scene, components=True)
    t_comp = time.perf_counter() - t0
    t0 = time.perf_counter()
    for r0 in range(0, 4000, 512):
        full = m.rows(r0, min(4000, r0 + 512))
    t_interp = time.perf_counter() - t0
    n_samples = int(np.isfinite(m.samples[0]).sum())
    print(f"photo 6000x4000, stride {args.stride}: {m.samples.shape[2]}x{m.samples.shape[1]} "
          f"samples, {n_samples:,} on terrain; {100 * m.hit.mean():.1f} % of pixels see terrain")
    print(f"error_map (5 bands), median of 3: {t_map:6.2f} s   "
          f"numpy peak {peak_map / 2**20:.0f} MiB")
    print(f"error_map --components (11):   {t_comp:6.2f} s")
    print(f"full-resolution interpolation: {t_interp:6.2f} s for {full.shape[0]} bands "
          "(in 512-row blocks, as the CLI writes them)")
    del full
    # plain Monte Carlo on the same sample pixels
    small = sample_camera(cam, args.stride)
    nv, nu = m.samples.shape[1:]
    jj, ii = np.nonzero(np.isfinite(m.samples[0]))
    uv = np.stack([ii * args.stride, jj * args.stride], 1).astype(float)
    uv = uv[cam.in_frame(uv)]
    rng = np.random.default_rng(0)
    idx = [PARAMETER_NAMES.index(n) for n in FREE]
    L = np.linalg.cholesky(SIGMA)
    theta0 = cam.to_vector()
    t0 = time.perf_counter()
    acc = np.zeros((len(uv), 3))
    acc2 = np.zeros((len(uv), 3))
    for _ in range(args.draws):
        th = theta0.copy()
        th[idx] += L @ rng.standard_normal(len(FREE))
        p = pixel_to_world(cam.with_vector(th), terrain,
                           uv + rng.standard_normal(uv.shape), scene=scene)[:, :3]
        acc += np.nan_to_num(p - p[0])
        acc2 += np.nan_to_num(p - p[0]) ** 2
    t_mc = time.perf_counter() - t0
    print(f"Monte Carlo, {args.draws} draws of pixel_to_world on {len(uv):,} pixels: "
          f"{t_mc:6.1f} s  ({t_mc / args.draws:.2f} s a draw)")
    print(f"ratio Monte Carlo / error_map: {t_mc / t_map:.1f}x")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"process peak RSS: {rss:.0f} MiB")
    del small, nv, nu
    scene.release()


if __name__ == "__main__":
    main()
