"""Calibration study: glmono (no initial values) against OpenCV solvePnP (true intrinsics).

Random views of an analytic hilly terrain (tests/synthetic.py: f 800-6000 px, k1 -0.3..0.1,
8-40 GCPs, 0.5 px noise, 5 check points), and wide-angle frames (6000x4000 px, f ~2200 px,
k1 ~-0.14, 39 GCPs over the frame, the 5 check points near the corners). glmono gets only
the GCPs and the image size and must find everything (pose, f, and the lens terms its
default selection frees). OpenCV's ``cv2.solvePnP`` is the peer and gets the TRUE K and
distortion, and points with the true apparent heights (OpenCV knows no Earth curvature),
so it solves the easier problem.

Prints: glmono's success rate (position error < 1 % of the mean camera-GCP distance and
check-point RMSE < 2 px), the check-point RMSE of the wide-angle frames with glmono's own
prediction of it, their statistical limit (the success rate an unbiased fit of the
generator's own terms, the principal point known, can expect on these frames: see
check_limit), the median position error ratio glmono / OpenCV (goal <= 3.5), the median
ratio of glmono's position error to the Cramér-Rao bound of a fit that frees pose, f, k1
and k2 (sqrt of the trace of the position block of 0.5² (JᵀJ)⁻¹ at the truth, 0.5 px the
noise), and the median time ratio. With ``--finse``: every leave-one-out fold of the Finse
photo through the whole default pipeline with the DSM (each fold starts from nothing and
selects its own lens terms) against a plain scipy pinhole + k1, k2 fit
(tests/peer_calibration.py) on the same folds. Nothing is asserted.

    .venv/bin/python benchmarks/bench_calibrate.py [--scenes 300] [--wide 50] [--seed 0]
        [--finse]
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

import peer_calibration  # noqa: E402
from synthetic import random_terrain_scene, wide_angle_scene  # noqa: E402

from glmono.calibrate import calibrate  # noqa: E402

FINSE = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "finse"
NOISE_PX = 0.5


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


def position_bound(cam, gcps) -> float:
    """Cramér-Rao bound (m) of the position for a fit freeing pose, f, k1, k2."""
    from glmono.uncertainty import projection_jacobians

    names = ("x", "y", "z", "pan", "tilt", "roll", "f", "k1", "k2")
    _, Jt = projection_jacobians(cam, gcps.xyz[gcps.use], names)
    J = Jt.reshape(-1, len(names))
    cov = NOISE_PX ** 2 * np.linalg.inv(J.T @ J)
    return float(np.sqrt(np.trace(cov[:3, :3])))


def check_limit(cam, gcps, rng, draws=4000) -> float:
    """The best chance any unbiased fit has of a check RMSE < 2 px on this scene.

    The Cramér-Rao covariance of a fit freeing exactly the generator's own terms (pose,
    f, k1, k2; the principal point and the rest held at their true values, which no
    real fit knows), propagated to the check points (J_c cov J_cᵀ), plus the check
    points' own 0.5 px noise; the share of ``draws`` normal draws of the check residuals
    whose RMS is under 2 px."""
    from glmono.uncertainty import projection_jacobians

    names = ("x", "y", "z", "pan", "tilt", "roll", "f", "k1", "k2")
    _, J = projection_jacobians(cam, gcps.xyz[gcps.use], names)
    J = J.reshape(-1, len(names))
    cov = NOISE_PX ** 2 * np.linalg.inv(J.T @ J)
    _, Jc = projection_jacobians(cam, gcps.xyz[~gcps.use], names)
    Jc = Jc.reshape(-1, len(names))
    C = Jc @ cov @ Jc.T + NOISE_PX ** 2 * np.eye(len(Jc))
    z = rng.standard_normal((draws, len(C))) @ np.linalg.cholesky(C).T
    rms = np.sqrt(np.mean(np.sum(z.reshape(draws, -1, 2) ** 2, axis=2), axis=1))
    return float(np.mean(rms < 2.0))


def scenes(rng, n_random, n_wide):
    """(kind, camera, table): n_random terrain views, then n_wide wide-angle frames."""
    made = 0
    while made < n_random:
        sc = random_terrain_scene(rng, int(rng.integers(8, 41)), n_check=5)
        if sc is None:
            continue
        made += 1
        yield "random", sc[0], sc[2]
    for _ in range(n_wide):
        yield ("wide", *wide_angle_scene(rng))


def finse(step: int = 1) -> None:
    """Leave-one-out folds of Finse: glmono's whole default pipeline with the DSM
    against the plain scipy pinhole + k1, k2 peer."""
    from glmono.dem import DemSampler
    from glmono.gcps import read_gcps

    path = FINSE / "GCPs_pointagev4.csv"
    if not path.exists():
        print(f"Finse data not found at {FINSE}: skipped")
        return
    g = read_gcps(path)
    dem = DemSampler(FINSE / "time_lapse_finse_DSM_midfilled.tif", dem_crs="EPSG:32632")
    size = (1920, 1080)
    idx = np.nonzero(g.use)[0][::step]
    mine, peer, returned, t_mine, t_peer = [], [], 0, 0.0, 0.0
    start = (419169.2, 6718421.3, 1212.47, 62.0, -7.0, 0.0, 1484.0)  # camera_pos, data sheet
    for i in idx:
        use = g.use.copy()
        use[i] = False
        t0 = time.perf_counter()
        try:
            res = calibrate(g.with_use(use), size, terrain=dem, crs="EPSG:32632", loo=False)
            returned += 1
            mine.append(res.camera.project(g.xyz[i:i + 1])[0] - g.uv[i])
        except Exception as exc:  # a fold without a camera counts, with its reason
            print(f"fold {g.ids[i]}: glmono returned no camera: {exc}")
        t1 = time.perf_counter()
        p = peer_calibration.fit(g.uv[use], g.xyz[use], size, start)
        peer.append(peer_calibration.project(p, g.xyz[i:i + 1].copy(), size)[0] - g.uv[i])
        t_mine, t_peer = t_mine + t1 - t0, t_peer + time.perf_counter() - t1

    def rms(r):
        return float(np.sqrt(np.mean(np.sum(np.square(r), axis=1))))

    print(f"Finse leave-one-out, {len(idx)} folds, DSM given, no initial values: glmono "
          f"returned a camera in {returned}/{len(idx)}; LOO RMS glmono {rms(mine):.3f} px, "
          f"plain scipy pinhole + k1, k2 (principal point at the centre, started from the "
          f"measured position) {rms(peer):.3f} px; time {t_mine / len(idx):.1f} s vs "
          f"{t_peer / len(idx):.2f} s per fold")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=300)
    ap.add_argument("--wide", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--finse", action="store_true", help="also the Finse folds")
    ap.add_argument("--finse-step", type=int, default=1, help="every n-th fold only")
    args = ap.parse_args(argv)
    import cv2

    rng = np.random.default_rng(args.seed)
    mc = np.random.default_rng(args.seed + 1)  # the limit's draws (not the scenes')
    rows, kinds = [], []
    for kind, cam, gcps in scenes(rng, args.scenes, args.wide):
        kinds.append(kind)
        dist = np.mean(np.linalg.norm(gcps.xyz[gcps.use] - cam.center, axis=1))
        t0 = time.perf_counter()
        try:
            res = calibrate(gcps, cam.image_size, loo=False)
            err_g = np.linalg.norm(res.camera.center - cam.center)
            check = res.check_rmse_px
            pred = [g.get("predicted_px", np.nan) for g in res.camera.calibration["gcps"]
                    if g["check"]]
            # what the tool expects of the check RMSE: its own prediction + the noise
            told = float(np.sqrt(np.mean(np.square(pred)) + 2 * NOISE_PX ** 2))
        except Exception as exc:  # a failure counts, with its reason
            err_g, check, told = np.inf, np.inf, np.nan
            print(f"scene {len(rows)}: glmono failed: {exc}")
        t1 = time.perf_counter()
        pos = opencv_position(cam, gcps)
        t2 = time.perf_counter()
        err_cv = np.inf if pos is None else np.linalg.norm(pos - cam.center)
        limit = check_limit(cam, gcps, mc) if kind == "wide" else np.nan
        rows.append((err_g / dist, check, err_cv / dist, t1 - t0, t2 - t1, err_g, err_cv,
                     err_g / position_bound(cam, gcps), limit, told))
    if rows:
        report(np.array(rows), np.array(kinds) == "wide", args.seed, cv2.__version__)
    if args.finse:
        finse(args.finse_step)


def report(a, wide, seed, cv_version) -> None:
    """Print the synthetic study's lines (rows of main's table, wide-angle mask)."""
    success = (a[:, 0] < 0.01) & (a[:, 1] < 2.0)
    finite = np.isfinite(a[:, 5]) & np.isfinite(a[:, 6])
    print(f"machine: {platform.machine()} {platform.processor() or ''} "
          f"{os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}, OpenCV {cv_version}")
    print(f"scenes: {len(a)} ({int((~wide).sum())} terrain views, {int(wide.sum())} "
          f"wide-angle; seed {seed})")
    parts = [f"{label} {100 * success[m].mean():.1f} %"
             for label, m in (("terrain views", ~wide), ("wide-angle", wide)) if m.any()]
    print(f"glmono success rate (pos err < 1 % of range, check RMSE < 2 px): "
          f"{100 * success.mean():.1f} % ({', '.join(parts)})")
    if wide.any():
        chk = a[wide, 1]
        told = a[wide, 9]
        print(f"wide-angle check points near the corners: RMS over the frames "
              f"{np.sqrt(np.mean(np.square(chk[np.isfinite(chk)]))):.2f} px, median "
              f"{np.median(chk):.2f} px; glmono's own prediction of it (covariance at the "
              f"check points + their noise): median {np.nanmedian(told):.2f} px")
        print(f"wide-angle statistical limit: an unbiased fit freeing exactly the "
              f"generator's terms (pose, f, k1, k2; principal point known) gets the check "
              f"RMSE < 2 px in {100 * np.mean(a[wide, 8]):.1f} % of these frames (expected; "
              f"Cramér-Rao covariance at the check points + their 0.5 px noise)")
    print(f"median position error / Cramér-Rao bound (pose, f, k1, k2 free): "
          f"{np.median(a[finite, 7]):.2f}")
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
