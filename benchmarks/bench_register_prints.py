"""glmono register on stand-ins of old prints: colours, grain, a frame and a caption.

One synthetic scene (tests/register_scenes.py, 800 x 600, the register tests' scene)
registered with the true position (sigma 10 m) as: the plain photo; the photo in an old
print's colours (grey, contrast 0.55, brown cast, grain 6 grey levels:
register_scenes.old_print_colours); that photo as a framed print with a caption in its
bottom margin (register_scenes.make_print), without a mask; each with the DEM's
hillshade as the synthetic view (no orthophoto, as for a historical photo) and with the
scene's land-cover image as ``--ortho``; and the framed print with two people on the
summit whose heads rise above the skyline (register_scenes.add_people_against_the_sky).
Prints, per case, the automatic matches at the TRUE camera (how many, and their
distance from where the true camera puts their points), then the registration: the
median pixel distance between where the found and the true camera put the terrain
points (all, and beyond 300 m), the automatic GCPs kept, the ambiguity, or the refusal.

    python benchmarks/bench_register_prints.py [--cases plain sepia ...]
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
    add_people_against_the_sky,
    make_print,
    make_register_scene,
    old_print_colours,
    terrain_point_errors,
)

from glmono.errors import RegistrationError  # noqa: E402
from glmono.gl.context import renderer_name  # noqa: E402
from glmono.register import auto_gcps, dem_skyline, register_photo  # noqa: E402

CASES = ("plain", "plain+ortho", "sepia", "sepia+ortho", "sepia print", "sepia print+ortho",
         "print+people")


def _photo(case: str, photo: np.ndarray, sc) -> np.ndarray:
    if case.startswith("plain"):
        return photo
    if case == "print+people":
        out, _ = make_print(photo, strip=(30, 25, 20))
        add_people_against_the_sky(out, dem_skyline(sc.truth, sc.terrain)[0])
        return out
    sepia = old_print_colours(photo)
    if "print" in case:
        return make_print(sepia, border=(238, 230, 212), bottom=0.1, margin_text=True,
                          noise=3.0, jpeg=85)[0]
    return sepia


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES))
    ap.add_argument("--size", type=int, nargs=2, default=(800, 600))
    args = ap.parse_args(argv)
    from PIL import Image

    W, H = args.size
    print(f"{platform.node()} {platform.machine()}, {renderer_name()}; photos {W}x{H}; "
          f"bound {1.5 * W / 1600:.2f} px")
    with tempfile.TemporaryDirectory() as tmp:
        sc = make_register_scene(Path(tmp), image_size=(W, H))
        photo = np.asarray(Image.open(sc.photo).convert("RGB"))
        for case in args.cases:
            rgb = _photo(case, photo, sc)
            drape = sc.texture if case.endswith("+ortho") else None
            table = auto_gcps(sc.truth, sc.terrain, rgb, drape_path=drape)
            if table is None:
                at_truth = "no matches at the true camera"
            else:
                r = np.linalg.norm(sc.truth.project(table.xyz) - table.uv, axis=1)
                at_truth = (f"{len(table)} matches at the true camera, {np.median(r):.2f} px "
                            f"median from the truth (90th {np.percentile(r, 90):.2f})")
            t = time.perf_counter()
            try:
                reg = register_photo(rgb, sc.terrain, sc.truth.position, position_sigma=10.0,
                                     fov=(30, 90), drape_path=drape, crs=sc.truth.crs)
            except RegistrationError as exc:
                print(f"{case}: {at_truth}; refused in {time.perf_counter() - t:.1f} s: {exc}")
                continue
            cam = reg.result.camera
            err = terrain_point_errors(cam, sc.truth, sc.terrain, step=10)
            far = terrain_point_errors(cam, sc.truth, sc.terrain, step=10,
                                       min_distance=300.0)
            n = 0 if reg.auto_gcps is None else len(reg.auto_gcps)
            moved = np.linalg.norm(cam.center - sc.truth.center)
            print(f"{case}: {at_truth}; registered in {time.perf_counter() - t:.1f} s: "
                  f"median {np.median(err):.2f} px (beyond 300 m {np.median(far):.2f} px), "
                  f"{n} automatic GCPs, position moved {moved:.2f} m, ambiguity "
                  f"{reg.ambiguity:.2f}", flush=True)


if __name__ == "__main__":
    main()
