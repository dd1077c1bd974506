"""How stable glmono register is on the Finse webcam under perturbations that should not
matter.

Registers the Finse webcam photo (../shared/data/finse) as tests/test_register.py's Finse
test does (the measured position, sigma 2 m, the DSM) and scores the camera on the 45
surveyed GCPs, which register never sees: RMS, median and max of their pixel residuals.
With --perturb it does so for ten priors that differ by what should not matter (the
position moved by 1 mm or 1 cm in x or y, its sigma 2.001 or 1.999 m), each in its own
process (at most --jobs at a time), and prints per run the GCP residuals, the camera's
position minus the prior, whether calibrate's camera (from the 45 GCPs) lies within 3 of
the difference's sigma in x, y, z, pan, tilt, roll and f (register's and calibrate's in
quadrature: the Finse test's check; the difference over register's own sigma is printed
too), and
what each calibration round decided (the position test's gain against its threshold,
the relief support at the free position against the prior's); then the spread.

    python benchmarks/bench_register_finse.py                  # the unperturbed prior
    python benchmarks/bench_register_finse.py --perturb --jobs 2
"""

from __future__ import annotations

import argparse
import json
import logging
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FINSE = ROOT / ".." / "shared" / "data" / "finse"
PHOTO = FINSE / "2019-05-24_12-00_ori.jpg"
DSM = FINSE / "time_lapse_finse_DSM_midfilled.tif"
GCPS = FINSE / "GCPs_pointagev4.csv"
CRS = "EPSG:32632"
POSITION = (419169.2, 6718421.3, 1212.47)
SIGMA = 2.0
#: name: (dx, dy, sigma) of the prior
PERTURBATIONS = {
    "base": (0.0, 0.0, SIGMA),
    "x+1mm": (0.001, 0.0, SIGMA), "x-1mm": (-0.001, 0.0, SIGMA),
    "x+1cm": (0.01, 0.0, SIGMA), "x-1cm": (-0.01, 0.0, SIGMA),
    "y+1mm": (0.0, 0.001, SIGMA), "y+1cm": (0.0, 0.01, SIGMA),
    "y-1cm": (0.0, -0.01, SIGMA),
    "s2.001": (0.0, 0.0, 2.001), "s1.999": (0.0, 0.0, 1.999),
}
#: the Finse test's bound on the RMS over the 45 GCPs (px)
TEST_BOUND_PX = 10.8
CHECKED = ("x", "y", "z", "pan", "tilt", "roll", "f")
ROUND_LINES = (r"a free position lowers the sum of squares by ([\d.]+) \(threshold ([\d.]+)\)",
               r"relief matches at the free position: (\d+), at the prior: (\d+)",
               r"calibration round (\d+): the free fit's position (\[.*\]) m from the "
               r"prior \((.*)\)")


class _Rounds(logging.Handler):
    """Collects the calibration rounds' decisions from glmono's log."""

    def __init__(self):
        super().__init__(logging.INFO)
        self.lines: list[str] = []

    def emit(self, record):
        msg = record.getMessage()
        for pattern in ROUND_LINES:
            m = re.search(pattern, msg)
            if m:
                g = m.groups()
                self.lines.append(f"chi2 {g[0]}/{g[1]}" if "sum" in pattern else
                                  f"relief {g[0]}/{g[1]}" if "relief" in pattern else
                                  f"R{g[0]} free {g[1]} {g[2].split()[0]}")


def run_one(name: str) -> dict:
    """Register with the perturbation ``name``; a dict of what it found."""
    from PIL import Image

    from glmono.camera import PARAMETER_NAMES
    from glmono.dem import load_dem
    from glmono.gcps import read_gcps
    from glmono.register import register_photo
    from glmono.workflow import calibrate_from_files

    dx, dy, sigma = PERTURBATIONS[name]
    prior = np.array(POSITION) + [dx, dy, 0.0]
    handler = _Rounds()
    log = logging.getLogger("glmono")
    log.setLevel(logging.INFO)
    log.addHandler(handler)
    terrain = load_dem(DSM, dem_crs=CRS)
    photo = np.asarray(Image.open(PHOTO).convert("RGB"))
    gcps = read_gcps(GCPS, columns="name=id,x_img=u,y_img=v,x_world=x,y_world=y,"
                     "z_world=z,lstsq_IO=use")
    t = time.perf_counter()
    reg = register_photo(photo, terrain, prior, position_sigma=sigma, crs=CRS)
    wall = time.perf_counter() - t
    cam = reg.result.camera
    err = np.hypot(*(cam.project(gcps.xyz) - gcps.uv).T)
    ref_result = calibrate_from_files(GCPS, size=cam.image_size, dem=DSM, dem_crs=CRS,
                                      loo=False, ground_checks=False).result
    ref = ref_result.camera
    # (register's - calibrate's) / register's sigma, and / the difference's sigma (both
    # in quadrature: calibrate's camera is an estimate too), the Finse test's check;
    # None: held, no sigma
    within, combined = {}, {}
    for p in CHECKED:
        i = PARAMETER_NAMES.index(p)
        s = reg.result.sigma.get(p)
        d = float(cam.to_vector()[i] - ref.to_vector()[i])
        within[p] = None if not s else round(d / s, 2)
        combined[p] = None if not s else round(d / float(np.hypot(s, ref_result.sigma[p])), 2)
    return {"name": name, "rms": float(np.sqrt(np.mean(err ** 2))),
            "median": float(np.median(err)), "max": float(err.max()),
            "d_prior": [float(v) for v in cam.center - prior],
            "d_calibrate": [float(v) for v in cam.center - ref.center],
            "sigma": [float(reg.result.sigma.get(p, 0.0)) for p in ("x", "y", "z")],
            "z_sigmas": within, "z_combined": combined, "free": list(reg.result.free),
            "auto": 0 if reg.auto_gcps is None else len(reg.auto_gcps),
            "rounds": handler.lines, "wall_s": wall}


def _print(r: dict) -> None:
    bad = [p for p, z in r["z_combined"].items() if z is None or abs(z) >= 3]
    print(f"{r['name']:>7}: RMS {r['rms']:6.2f} median {r['median']:5.2f} max "
          f"{r['max']:5.1f} px; from the prior x {r['d_prior'][0]:+.2f} y "
          f"{r['d_prior'][1]:+.2f} z {r['d_prior'][2]:+.2f} m; from calibrate's "
          f"{np.hypot(*r['d_calibrate'][:2]):.2f} m horizontally, z "
          f"{r['d_calibrate'][2]:+.2f} m; sigma x y z "
          f"{' '.join(f'{s:.2f}' for s in r['sigma'])}; "
          f"{'3-sigma check ok' if not bad else 'outside 3 sigma: ' + ','.join(bad)} ("
          f"{' '.join(f'{p} {z:+.1f}' for p, z in r['z_combined'].items() if z is not None)}"
          f" of the difference's sigma; of register's own: "
          f"{' '.join(f'{p} {z:+.1f}' for p, z in r['z_sigmas'].items() if z is not None)}"
          f"); "
          f"{r['auto']} GCPs; {r['wall_s']:.0f} s", flush=True)
    print(f"         rounds: {'; '.join(r['rounds'])}", flush=True)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--perturb", action="store_true",
                    help="the ten perturbed priors, each in its own process")
    ap.add_argument("--only", nargs="+", choices=sorted(PERTURBATIONS),
                    help="these perturbations only")
    ap.add_argument("--jobs", type=int, default=2, help="processes at a time")
    ap.add_argument("--set", nargs="+", default=[], metavar="NAME=VALUE",
                    help="glmono.register constants for the runs (a Python literal each, "
                         "e.g. RELIEF_FREES='(\"z\",)')")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if not PHOTO.exists():
        sys.exit(f"Finse data not found: {FINSE}")
    names = args.only or (list(PERTURBATIONS) if args.perturb else ["base"])
    if args.json:  # a worker: one perturbation, its result as one JSON line
        import ast
        import importlib

        module = importlib.import_module("glmono.register")  # glmono.register: a function
        for item in args.set:
            key, value = item.split("=", 1)
            if not hasattr(module, key):
                sys.exit(f"glmono.register has no {key}")
            setattr(module, key, ast.literal_eval(value))
        print(json.dumps(run_one(names[0])), flush=True)
        return
    print(f"{platform.node()}, {len(names)} runs, {args.jobs} at a time"
          f"{', ' + ' '.join(args.set) if args.set else ''}", flush=True)
    results, pending, running = [], list(names), []
    while pending or running:
        while pending and len(running) < args.jobs:
            name = pending.pop(0)
            err = tempfile.TemporaryFile("w+")
            running.append(subprocess.Popen(
                [sys.executable, __file__, "--json", "--only", name,
                 *(["--set", *args.set] if args.set else [])],
                stdout=subprocess.PIPE, stderr=err, text=True))
            running[-1].errors = err
        time.sleep(1.0)
        for proc in [p for p in running if p.poll() is not None]:
            running.remove(proc)
            lines = proc.stdout.read().strip().splitlines()
            if proc.returncode != 0 or not lines:
                proc.errors.seek(0)
                tail = proc.errors.read().strip().splitlines()[-1:]
                print(f"a run failed (exit {proc.returncode}): {' '.join(tail)}",
                      flush=True)
                continue
            results.append(json.loads(lines[-1]))
            _print(results[-1])
    rms = np.array([r["rms"] for r in results])
    if len(rms):
        xy = np.array([r["d_prior"][:2] for r in results])
        print(f"RMS over {len(rms)} runs: {rms.min():.2f}-{rms.max():.2f} px, median "
              f"{np.median(rms):.2f}; {int(np.sum(rms < TEST_BOUND_PX))} under "
              f"{TEST_BOUND_PX} px; x, y from the prior sd {xy[:, 0].std():.2f}, "
              f"{xy[:, 1].std():.2f} m")


if __name__ == "__main__":
    main()
