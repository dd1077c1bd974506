"""calibrate and monoplot at three sizes: time and peak memory, against the plain peer.

Each (command, size, tool) runs in its own child process, started by a small ``python -c``
wrapper that reads the child's peak RSS (``RUSAGE_CHILDREN.ru_maxrss``), as in
bench_lut.py, so the sizes do not share a heap and glmono and its peer are measured alike.

calibrate: 10 / 45 / 200 GCPs (+ 10 check points, 0.5 px noise) on random views of the
analytic hills (tests/synthetic.py). glmono gets only the GCPs and the image size (model
as in bench_calibrate.py: its default free set for that many GCPs, automatic start, no
leave-one-out); the peer, OpenCV ``cv2.solvePnP``, is given the TRUE intrinsics and
distortion (pose only). Median over ``--scenes`` scenes per size, after one untimed
warm-up fit; the scenes are built by the parent and read by the children from a pickle,
so their peak RSS is the fit's (plus the interpreter and imports).

monoplot: 10 / 100 / 1,000 polygons on 1200x800 / 3000x2000 / 6000x4000 photos of the
synthetic hills (as bench_vectors.py): glmono's LUT + polygons, against the per-vertex
numpy ray-march of bench_vectors.py, timed on a sample of the polygons and scaled to the
layer (its peak memory is that of the sample run).

    .venv/bin/python benchmarks/bench_sizes.py             # all sizes
    .venv/bin/python benchmarks/bench_sizes.py --quick     # small and medium only

Prints a table; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
sys.path.insert(0, str(HERE))

SIZES = ("small", "medium", "large")
CAL_GCPS = {"small": 10, "medium": 45, "large": 200}
MONO = {"small": (10, 1200, 800), "medium": (100, 3000, 2000), "large": (1000, 6000, 4000)}
#: polygons whose boundary the ray-march peer walks (the rest is scaled by vertex count)
PEER_SAMPLE = 3

def run_child(args) -> tuple[float, float, dict]:
    """(wall s of the process, its peak RSS MB, the JSON it printed)."""
    from bench_lut import run_child as measured  # the one child-process wrapper

    wall, peak, out = measured(args)
    doc = json.loads([x for x in out.splitlines() if x.startswith("{")][-1])
    return wall, peak, doc


# ----------------------------------------------------------------------- calibrate
def _cal_scenes(n_gcps, n_scenes, seed):
    from synthetic import random_terrain_scene

    rng = np.random.default_rng(seed + n_gcps)
    out = []
    while len(out) < n_scenes:
        sc = random_terrain_scene(rng, n_gcps)
        if sc is not None:
            out.append(sc)
    return out


def child_calibrate(tool, path):
    import pickle

    with open(path, "rb") as fh:
        scenes = pickle.load(fh)  # [(camera, gcps)], built by the parent
    times, errs, checks = [], [], []
    if tool == "glmono":
        from glmono.calibrate import calibrate

        calibrate(scenes[0][1], scenes[0][0].image_size, loo=False)  # warm-up, untimed
        for cam, gcps in scenes:
            t = time.perf_counter()
            res = calibrate(gcps, cam.image_size, loo=False)
            times.append(time.perf_counter() - t)
            errs.append(float(np.linalg.norm(res.camera.center - cam.center)))
            checks.append(float(res.check_rmse_px))
    else:
        from bench_calibrate import opencv_position

        opencv_position(scenes[0][0], scenes[0][1])  # warm-up, untimed
        for cam, gcps in scenes:
            t = time.perf_counter()
            pos = opencv_position(cam, gcps)
            times.append(time.perf_counter() - t)
            errs.append(np.inf if pos is None else float(np.linalg.norm(pos - cam.center)))
    print(json.dumps({"time": float(np.median(times)), "err": float(np.median(errs)),
                      "check": float(np.median(checks)) if checks else None,
                      "n": len(scenes)}))


# ----------------------------------------------------------------------- monoplot
def _polygons(n, W, H, seed=1):
    """bench_vectors.polygons scaled to a W x H photo (below the horizon, 20-80 px radii
    at 6000 px wide)."""
    import shapely

    s = W / 6000.0
    rng = np.random.default_rng(seed)
    c = rng.uniform([200 * s, 0.425 * H], [W - 200 * s, H - 200 * s], size=(n, 2))
    r = rng.uniform(20 * s, 80 * s, n)
    return shapely.buffer(shapely.points(c), r, quad_segs=4)


def child_monoplot(tool, size):
    import shapely
    from scenes import hills, hills_camera

    from glmono.monoplot import densify

    n, W, H = MONO[size]
    terrain = hills()
    cam = hills_camera(image_size=(W, H), f=4750.0 * W / 6000.0)
    polys = _polygons(n, W, H)
    nverts = len(shapely.get_coordinates(densify(polys, 1.0)))
    if tool == "glmono":
        from glmono.lookup import compute_lut
        from glmono.monoplot import monoplot

        t0 = time.perf_counter()
        lut = compute_lut(cam, terrain)
        t1 = time.perf_counter()
        res = monoplot(cam, terrain, polys, lut=lut)
        t2 = time.perf_counter()
        print(json.dumps({"time": t2 - t0, "lut": t1 - t0, "polys": t2 - t1,
                          "mapped": int(sum(g is not None for g in res.geometry)),
                          "verts": nverts}))
    else:
        from bench_vectors import ray_march

        uv = shapely.get_coordinates(densify(polys[:PEER_SAMPLE], 1.0))
        t = time.perf_counter()
        ray_march(cam, terrain, uv)
        dt = time.perf_counter() - t
        print(json.dumps({"time": dt / len(uv) * nverts, "sample_verts": len(uv),
                          "sample_time": dt, "verts": nverts}))


# ----------------------------------------------------------------------- driver
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small and medium sizes only")
    ap.add_argument("--scenes", type=int, default=5, help="calibrate scenes per size")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", choices=("calibrate", "monoplot"), default=None)
    ap.add_argument("--child", nargs=2, metavar=("CASE", "TOOL"), help=argparse.SUPPRESS)
    ap.add_argument("--size", choices=SIZES, help=argparse.SUPPRESS)
    ap.add_argument("--scene-file", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        case, tool = args.child
        if case == "calibrate":
            child_calibrate(tool, args.scene_file)
        else:
            child_monoplot(tool, args.size)
        return

    import cv2

    print(f"machine: {platform.machine()} {platform.processor() or ''} "
          f"{os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}, OpenCV {cv2.__version__}")
    sizes = SIZES[:2] if args.quick else SIZES
    me = [sys.executable, str(Path(__file__).resolve())]
    if args.only in (None, "calibrate"):
        print(f"\ncalibrate (median of {args.scenes} scenes; glmono: default free set, "
              "automatic start, no LOO; OpenCV solvePnP: true intrinsics, pose only)")
        print(f"{'size':7} {'GCPs':>5} {'glmono ms':>10} {'RSS MB':>7} {'pos err m':>9} "
              f"{'chk px':>6} | {'OpenCV ms':>9} {'RSS MB':>7} {'pos err m':>9} | "
              f"{'time ratio':>10}")
        import pickle
        import tempfile

        for size in sizes:
            with tempfile.TemporaryDirectory() as tmp:
                path = os.path.join(tmp, "scenes.pkl")
                with open(path, "wb") as fh:
                    pickle.dump([(c, g) for c, _, g, *_ in
                                 _cal_scenes(CAL_GCPS[size], args.scenes, args.seed)], fh)
                _, mg, g = run_child([*me, "--child", "calibrate", "glmono",
                                      "--scene-file", path])
                _, mp, p = run_child([*me, "--child", "calibrate", "opencv",
                                      "--scene-file", path])
            print(f"{size:7} {CAL_GCPS[size]:5d} {1e3 * g['time']:10.1f} {mg:7.0f} "
                  f"{g['err']:9.3f} {g['check']:6.2f} | {1e3 * p['time']:9.2f} {mp:7.0f} "
                  f"{p['err']:9.3f} | {g['time'] / p['time']:9.0f}x")
    if args.only in (None, "monoplot"):
        print("\nmonoplot (glmono: LUT + polygons, one process; peer: per-vertex numpy "
              f"ray-march on {PEER_SAMPLE} polygons, scaled by boundary vertices at 1 px)")
        print(f"{'size':7} {'polys':>5} {'photo':>9} {'vertices':>9} {'LUT s':>6} "
              f"{'polys s':>7} {'total s':>7} {'RSS MB':>7} | {'peer s (est)':>12} "
              f"{'RSS MB':>7} | {'ratio':>6}")
        for size in sizes:
            n, W, H = MONO[size]
            _, mg, g = run_child([*me, "--child", "monoplot", "glmono", "--size", size])
            _, mp, p = run_child([*me, "--child", "monoplot", "peer", "--size", size])
            print(f"{size:7} {n:5d} {f'{W}x{H}':>9} {g['verts']:9,d} {g['lut']:6.2f} "
                  f"{g['polys']:7.2f} {g['time']:7.2f} {mg:7.0f} | {p['time']:12.1f} "
                  f"{mp:7.0f} | {p['time'] / g['time']:5.1f}x")


if __name__ == "__main__":
    main()
