"""Calibration study: glmono (no initial values) against OpenCV solvePnP (true intrinsics).

Random views of an analytic hilly terrain (tests/synthetic.py: f 800-6000 px, k1 -0.3..0.1,
8-40 GCPs, 0.5 px noise, 10 check points). glmono gets only the GCPs and the image size
and must find everything (pose, f, distortion per its default free set). OpenCV's
``cv2.solvePnP`` is the peer and gets the TRUE K and distortion, and points with the true
apparent heights (OpenCV knows no Earth curvature), so it solves the easier problem.

Prints: glmono's success rate (position error < 1 % of the mean camera-GCP distance and
check-point RMSE < 2 px), the median position error ratio glmono / OpenCV (goal <= 3.5),
and the median time ratio. Nothing is asserted.

    .venv/bin/python benchmarks/bench_calibrate.py [--scenes 300] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from synthetic import random_terrain_scene  # noqa: E402

from glmono.calibrate import calibrate  # noqa: E402


def opencv_position(cam, gcps):
    import cv2

    use = gcps.use
    xyz = gcps.xyz[use].copy()
    xyz[:, 2] = cam.apparent_height(xyz)
    origin = xyz.mean(axis=0)  # OpenCV works in float64 but prefers small numbers
    ok, rvec, tvec = cv2.solvePnP((xyz - origin).astype(np.float64),
                                  gcps.uv[use].astype(np.float64), cam.K,
                                  np.array([cam.k1, cam.k2, cam.p1, cam.p2, cam.k3]),
                                  flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return None
    R, _ = cv2.Rodrigues(rvec)
    return origin - R.T @ tvec.ravel()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    import cv2

    rng = np.random.default_rng(args.seed)
    rows = []
    while len(rows) < args.scenes:
        sc = random_terrain_scene(rng, int(rng.integers(8, 41)))
        if sc is None:
            continue
        cam, _, gcps = sc
        dist = np.mean(np.linalg.norm(gcps.xyz[gcps.use] - cam.center, axis=1))
        t0 = time.perf_counter()
        try:
            res = calibrate(gcps, cam.image_size, loo=False)
            err_g = np.linalg.norm(res.camera.center - cam.center)
            check = res.check_rmse_px
        except Exception as exc:  # a failure counts, with its reason
            err_g, check = np.inf, np.inf
            print(f"scene {len(rows)}: glmono failed: {exc}")
        t1 = time.perf_counter()
        pos = opencv_position(cam, gcps)
        t2 = time.perf_counter()
        err_cv = np.inf if pos is None else np.linalg.norm(pos - cam.center)
        rows.append((err_g / dist, check, err_cv / dist, t1 - t0, t2 - t1, err_g, err_cv))
    a = np.array(rows)
    success = (a[:, 0] < 0.01) & (a[:, 1] < 2.0)
    finite = np.isfinite(a[:, 5]) & np.isfinite(a[:, 6])
    print(f"machine: {platform.machine()} {platform.processor() or ''} "
          f"{os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}, OpenCV {cv2.__version__}")
    print(f"scenes: {len(a)} (seed {args.seed})")
    print(f"glmono success rate (pos err < 1 % of range, check RMSE < 2 px): "
          f"{100 * success.mean():.1f} %")
    print(f"median position error: glmono {np.median(a[finite, 5]):.3f} m, "
          f"OpenCV (true intrinsics) {np.median(a[finite, 6]):.3f} m, "
          f"ratio of medians {np.median(a[finite, 5]) / np.median(a[finite, 6]):.2f} "
          f"(goal <= 3.5)")
    print(f"median of per-scene ratios glmono/OpenCV: "
          f"{np.median(a[finite, 5] / a[finite, 6]):.2f}")
    print(f"median time per scene: glmono {1e3 * np.median(a[:, 3]):.1f} ms (full model, "
          f"automatic start), OpenCV {1e3 * np.median(a[:, 4]):.2f} ms (pose only), "
          f"ratio {np.median(a[:, 3]) / np.median(a[:, 4]):.0f}x")


if __name__ == "__main__":
    main()
