"""The position scan alone (glmono/register_position.py) on the register bench's scenes.

The scenes of bench_register.py (same --seed: the same terrains, cameras and offset
directions; tests/register_scenes.py), but instead of the whole registration only the
position scan runs, from the true camera's far field with the position --offset metres
off horizontally (what register hands the scan when the skyline and the far matches
got the orientation right). Prints, per scene, the median pixel distance over all
terrain (every 10th pixel) between where the scanned and the true camera put it, how
far the scanned position is from the truth, the scan's score at the start, at what it
found and at the truth (a miss that scores below the truth is the search's fault, one
above it the score's), the synthetic views rendered and the time; then the share
within the issue's bound (12 px at 1600 wide, scaled to the photo's width).

    python benchmarks/bench_position_scan.py --seed 100 101 102 --scenes 3 --offset 5
    python benchmarks/bench_position_scan.py --seed 100 --offset 0   # must not move
    python benchmarks/bench_position_scan.py --cache /tmp/scan_scenes   # reuse scenes
"""

from __future__ import annotations

import argparse
import pickle
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from register_scenes import (  # noqa: E402
    make_register_scene,
    random_scene_parameters,
    terrain_point_errors,
)

from glmono.gl.passes import Scene  # noqa: E402
from glmono.register_position import scan_position  # noqa: E402


def scenes(seed: int, n: int, offset: float, size, cache: Path):
    """(name, scene, prior position) of bench_register.py's scenes for ``seed``."""
    rng = np.random.default_rng(seed)
    for k in range(n):
        p = random_scene_parameters(rng)
        a = rng.uniform(0, 2 * np.pi)
        folder = cache / f"scene_{seed}_{k}_{size[0]}x{size[1]}"
        saved = folder / "scene.pkl"
        if saved.exists():
            sc = pickle.loads(saved.read_bytes())
        else:
            sc = make_register_scene(folder, image_size=tuple(size), **p)
            saved.write_bytes(pickle.dumps(sc))
        C = np.array(sc.truth.position) + offset * np.array([np.cos(a), np.sin(a), 0.0])
        yield f"{seed}/{k} (terrain {p['seed']})", sc, C


def main(argv=None) -> None:
    from PIL import Image

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, nargs="+", default=[100],
                    help="bench_register.py's seeds (several: one after the other)")
    ap.add_argument("--scenes", type=int, default=3)
    ap.add_argument("--only", type=int, nargs="*", help="scene numbers to run")
    ap.add_argument("--size", type=int, nargs=2, default=(800, 600))
    ap.add_argument("--offset", type=float, default=5.0,
                    help="horizontal position error the scan starts from (m)")
    ap.add_argument("--cache", type=Path, help="folder keeping the scenes between runs")
    args = ap.parse_args(argv)
    bound = 12.0 * args.size[0] / 1600
    ok = ran = 0
    with tempfile.TemporaryDirectory() as tmp:
        cache = args.cache or Path(tmp)
        runs = [(k, one) for seed in args.seed
                for k, one in enumerate(scenes(seed, args.scenes, args.offset, args.size,
                                               cache))]
        for k, (name, sc, C) in runs:
            if args.only and k not in args.only:
                continue
            rgb = np.asarray(Image.open(sc.photo).convert("RGB"))
            t = time.perf_counter()
            scene = Scene.create(sc.terrain, origin=C)
            try:
                s = scan_position(sc.truth, sc.terrain, rgb, sigma_m=10.0, scene=scene,
                                  drape_path=sc.drape, settled_m=1.0, start=C,
                                  probe=[sc.truth.center])
            finally:
                scene.release()
            dt = time.perf_counter() - t
            err = np.median(terrain_point_errors(s.camera, sc.truth, sc.terrain, step=10))
            d = np.array(s.camera.center) - np.array(sc.truth.center)
            ran += 1
            ok += err < bound
            print(f"{name}: median {err:.2f} px, position {np.linalg.norm(d):.2f} m off "
                  f"({d[0]:+.2f} {d[1]:+.2f} {d[2]:+.2f}); score start {s.start_score:.5f}, "
                  f"found {s.score:.5f}, truth {s.probe_scores[0]:.5f}; moved "
                  f"{s.moved_m:.2f} m, {s.evaluations} views, {dt:.0f} s", flush=True)
    print(f"within {bound:.1f} px: {ok} of {ran}")


if __name__ == "__main__":
    main()
