"""Calibration sigma with the lens-term selection in the loop (Monte Carlo).

The demo's scene (glmono.demo.make_scene: its DEM, its GCPs' world points, its true
camera with k1 -0.12, k2 0.03, tangential 4e-4 / -3e-4 and the principal point 6 and 4 px
off; ``--plain``: the same camera with k2, p1, p2 = 0 and the principal point centred).
Each draw puts fresh 0.5 px noise on the true pixels and runs the default calibration
(``--dem``, no initial values, its own lens-term selection). For every parameter in the
reported covariance (free and held) it prints the bias, the spread, the RMS of the
reported sigma and the RMS of error / sigma (1 for an honest sigma), and for the free
ones also that RMS with the free set's own covariance sigma0² (JᵀJ)⁻¹ (what was reported
before the held groups joined it). Nothing is asserted.

    .venv/bin/python benchmarks/bench_sigma.py [--draws 100] [--seed 21] [--plain]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

from glmono.calibrate import _Fitter, calibrate
from glmono.camera import PARAMETER_NAMES, Camera
from glmono.dem import DemSampler
from glmono.demo import make_scene
from glmono.gcps import GcpTable, read_gcps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=100)
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--plain", action="store_true",
                    help="k2, p1, p2 = 0 and the principal point at the centre")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        make_scene(folder)
        truth = Camera.load(folder / "truth_camera.json")
        if args.plain:
            truth = truth.replace(k2=0.0, p1=0.0, p2=0.0, cx=None, cy=None)
        table = read_gcps(folder / "gcps.csv")
        dem = DemSampler(folder / "dem.tif")
        run(truth, table, dem, args.draws, np.random.default_rng(args.seed))


def run(truth: Camera, table: GcpTable, dem, draws: int, rng) -> None:
    uv = truth.project(table.xyz)
    err, sig, own = {}, {}, {}
    sets: Counter = Counter()
    t = time.perf_counter()
    for _ in range(draws):
        g = GcpTable.from_arrays(uv + rng.normal(0.0, 0.5, uv.shape), table.xyz,
                                 ids=table.ids, use=table.use, source="monte carlo")
        res = calibrate(g, truth.image_size, terrain=dem, loo=False)
        sets[(" ".join(res.free[6:]), " ".join(res.held))] += 1
        e = dict(zip(PARAMETER_NAMES, res.camera.to_vector() - truth.to_vector(),
                     strict=True))
        fitter = _Fitter(res.gcps, res.camera, res.free, {}, {}, None)
        J, _ = fitter.problem(res.camera, res.gcps.use, res.free).linearised(res.camera)
        s_own = np.sqrt(np.diag(np.linalg.inv(J.T @ J))) * res.sigma0
        for name in res.sigma:
            err.setdefault(name, []).append(e[name])
            sig.setdefault(name, []).append(res.sigma[name])
        for name, s in zip(res.free, s_own, strict=True):
            own.setdefault(name, []).append(e[name] / s)
    print(f"{draws} draws, {(time.perf_counter() - t) / draws:.2f} s each")
    for (free, held), n in sets.most_common():
        print(f"  {n:4d} x free beyond the pose: {free}; held: {held or '-'}")
    print("param     n       bias     spread   rms sigma  rms(err/sigma)  with own cov")
    for name in PARAMETER_NAMES:
        if name not in err:
            continue
        e, s = np.array(err[name]), np.array(sig[name])
        z_own = f"{np.sqrt(np.mean(np.square(own[name]))):.2f}" if name in own else "-"
        print(f"{name:<5} {len(e):5d} {e.mean():+10.4g} {e.std():10.4g} "
              f"{np.sqrt(np.mean(s ** 2)):10.4g} {np.sqrt(np.mean((e / s) ** 2)):14.2f} "
              f"{z_own:>13s}")


if __name__ == "__main__":
    main()
