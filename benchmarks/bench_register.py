"""Success rate and accuracy of glmono register over random synthetic scenes.

Each scene (tests/register_scenes.py): a ridged fractal terrain with land cover, haze and
a sky gradient; a camera 3 m (--height) above a 250 m summit (--knoll) with a random
heading, tilt in -8..4°, roll in ±3°, horizontal field of view 35–75° and mild barrel
distortion (k1 in -0.08..-0.02).
Registered with the true position (σ 10 m) and, with --offset, with the position that
many metres off (horizontally, in a random direction). With --foreground M the ground
within M metres of the camera gets a fine texture (grass, rocks: what a photo of real
ground shows and the 6 m land cover does not), drawn over the land cover in the photo and
in the orthophoto register is given. Prints, per scene, the median pixel distance between
where the found and the true camera put the terrain points (all of them, and those
beyond 300 m), how far the found position is from the true one, the ambiguity and the
time; then the share of scenes registered within the issue's bound (1.5 px at 1600 ×
1200 with the true position, 12 px with an offset, scaled to the photo's width). A
refusal counts as not registered (never as wrong).

    python benchmarks/bench_register.py --scenes 4 --size 800 600
    python benchmarks/bench_register.py --scenes 3 --offset 5 --foreground 200
    python benchmarks/bench_register.py --scenes 3 --seed 420 --knoll 0 --height 10
"""

from __future__ import annotations

import argparse
import platform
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

from glmono.errors import RegistrationError  # noqa: E402
from glmono.gl.context import renderer_name  # noqa: E402
from glmono.register import register_photo  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--size", type=int, nargs=2, default=(800, 600))
    ap.add_argument("--offset", type=float, default=0.0,
                    help="horizontal position error given to register (m)")
    ap.add_argument("--foreground", type=float, default=0.0,
                    help="fine ground texture within this many metres of the camera")
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--knoll", type=float, default=250.0,
                    help="height (m) of the rounded summit the camera stands on (0: the "
                         "valley floor, the ring of mountains all round)")
    ap.add_argument("--height", type=float, default=3.0,
                    help="camera height above the ground (m)")
    ap.add_argument("--no-ortho", action="store_true",
                    help="give register no orthophoto (its synthetic view is the DEM's "
                         "hillshade, as for `glmono register` without --ortho)")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    W, H = args.size
    bound = (12.0 if args.offset else 1.5) * W / 1600
    print(f"{platform.node()} {platform.machine()}, {renderer_name()}; photos {W}x{H}; "
          f"position offset {args.offset} m (sigma 10 m); foreground "
          f"{args.foreground} m; knoll {args.knoll} m, camera {args.height} m above "
          f"the ground; {'no orthophoto' if args.no_ortho else 'orthophoto given'}; "
          f"bound {bound:.2f} px")
    ok = 0
    for k in range(args.scenes):
        p = random_scene_parameters(rng)
        with tempfile.TemporaryDirectory() as tmp:
            sc = make_register_scene(Path(tmp), image_size=(W, H),
                                     foreground_m=args.foreground, knoll=args.knoll,
                                     height=args.height, **p)
            a = rng.uniform(0, 2 * np.pi)
            C = np.array(sc.truth.position) + args.offset * np.array([np.cos(a), np.sin(a),
                                                                       0.0])
            from PIL import Image

            rgb = np.asarray(Image.open(sc.photo).convert("RGB"))
            t = time.perf_counter()
            try:
                reg = register_photo(rgb, sc.terrain, C, position_sigma=10.0,
                                     drape_path=None if args.no_ortho else sc.drape,
                                     crs=sc.truth.crs)
            except RegistrationError as exc:
                print(f"scene {k}: {p} refused in {time.perf_counter() - t:.1f} s: {exc}")
                continue
            dt = time.perf_counter() - t
            err = terrain_point_errors(reg.result.camera, sc.truth, sc.terrain, step=10)
            far = terrain_point_errors(reg.result.camera, sc.truth, sc.terrain, step=10,
                                       min_distance=300.0)
            good = np.median(err) < bound
            ok += good
            moved = np.linalg.norm(reg.result.camera.center - sc.truth.center)
            gcps = 0 if reg.auto_gcps is None else reg.auto_gcps.n_used
            print(f"scene {k}: {p}: median {np.median(err):.2f} px (beyond 300 m "
                  f"{np.median(far):.2f} px), position {moved:.2f} m off, ambiguity "
                  f"{reg.ambiguity:.2f}, {gcps} automatic GCPs, {dt:.1f} s "
                  f"{'ok' if good else 'OFF'}")
    print(f"registered within {bound:.2f} px: {ok} of {args.scenes}")


if __name__ == "__main__":
    main()
