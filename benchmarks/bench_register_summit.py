"""glmono register on a photo from a sharp summit of a world finer than the user's DEM.

The stand-in of a historical photochrom of a glacier taken from a summit
(tests/register_scenes.make_summit_scene): a fine "world" (5 m cells: the register
tests' ridged fractal with its knoll, plus 10-100 m relief of a few metres and a sharp
ridge 60 m high whose flanks fall at 45°), the camera 2 m above its crest 10 m beyond the
highest point, looking along it (tilt -4°, roll 1°, hfov 55°, k1 -0.04, 1200 x 900). The
photo is rendered from the WORLD; register is given the world averaged to 25 m (and 10 m)
cells, as a national DEM is, through the command's own reading path
(glmono.workflow.register_from_files). By default the photo is made an old print
(register_scenes.old_print_colours: grey-brown, low contrast, grain; make_print: a white
border with a caption in its bottom margin; two people on the summit rising above the
skyline), with no orthophoto (a photo of 1899 matches no orthophoto of today).

Cases: "z": the true position and height (σ 10 m); "noz": Z left out (the coarse DEM's
ground + 1.7 m, σ 10 m); "off": x, y 15 m off in a random direction, the true Z, σ 20 m;
"draw": x, y, z drawn about the truth with σ 5 m, given with that σ (the error / σ
columns then test the σ register reports).
Score: the median pixel distance between where the found and the true camera put the
world's terrain points beyond 500 m (the near ground of the world and the DEM differ, so
the far field is judged), the pan/tilt/roll/f errors (and each over the σ register
reports), the position error and the height
σ register reports. A refusal is printed with its message.

    python benchmarks/bench_register_summit.py --seeds 1 2 --dems 25 10 --cases z noz off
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
    make_summit_scene,
    old_print_colours,
    terrain_point_errors,
)

from glmono.errors import GlmonoError  # noqa: E402
from glmono.gl.context import renderer_name  # noqa: E402
from glmono.register import dem_skyline  # noqa: E402
from glmono.workflow import register_from_files  # noqa: E402

CASES = ("z", "noz", "off", "draw")
OFFSET_M = 15.0
#: the "draw" case: the position drawn about the truth, N(0, DRAW_SIGMA_M²) on each
#: axis, given with that σ (what the reported σ must then cover)
DRAW_SIGMA_M = 5.0
FAR_M = 500.0


#: the print's frame: a white border of this share of the width, the bottom margin
#: (with the caption) of BOTTOM
BORDER, BOTTOM = 0.04, 0.09


def picture_offset(size) -> tuple[float, float]:
    """(du, dv) px of the centre of the print's picture (inside its margins) from the
    frame's centre: where the true principal point is put (the print's margin is paper
    round the picture on a real print; make_print paints it over the photo)."""
    W, H = size
    b, bb = round(BORDER * W), round(BOTTOM * W)
    return 0.0, (b - bb) / 2.0


def old_print(photo: np.ndarray, sc) -> np.ndarray:
    """The photochrom stand-in: an old print's colours, a white border with a caption in
    its bottom margin, two people on the summit against the sky."""
    out, _ = make_print(old_print_colours(photo), border=(250, 250, 248), width=BORDER,
                        bottom=BOTTOM, margin_text=True, noise=2.0, jpeg=85)
    out = out.copy()
    add_people_against_the_sky(out, dem_skyline(sc.truth, sc.world)[0])
    return out


def angle_error(a: float, b: float) -> float:
    return float((a - b + 180.0) % 360.0 - 180.0)


def run_case(sc, photo_path: Path, cell: float, case: str, rng, ortho) -> dict:
    """One registration; a dict of what the table prints."""
    truth = sc.truth
    x, y, z = truth.position
    sigma = 10.0
    if case == "noz":
        position = [x, y]
    elif case == "off":
        a = rng.uniform(0, 2 * np.pi)
        position, sigma = [x + OFFSET_M * np.cos(a), y + OFFSET_M * np.sin(a), z], 20.0
    elif case == "draw":
        position = list(np.array([x, y, z]) + rng.normal(0.0, DRAW_SIGMA_M, 3))
        sigma = DRAW_SIGMA_M
    else:
        position = [x, y, z]
    t = time.perf_counter()
    try:
        reg, _ = register_from_files(photo_path, sc.dems[cell], position=position,
                                     position_sigma=sigma, fov=(15.0, 110.0), ortho=ortho)
    except GlmonoError as exc:
        return dict(refused=str(exc), seconds=time.perf_counter() - t)
    cam = reg.result.camera
    far = terrain_point_errors(cam, truth, sc.world, step=20, min_distance=FAR_M)
    allp = terrain_point_errors(cam, truth, sc.world, step=20)
    allp = allp[np.isfinite(allp)]
    s = reg.result.sigma
    return dict(far=float(np.median(far)), all=float(np.median(allp)),
                pan=angle_error(cam.pan, truth.pan), tilt=cam.tilt - truth.tilt,
                roll=cam.roll - truth.roll, f=cam.f - truth.f,
                dxy=float(np.hypot(*(cam.center[:2] - truth.center[:2]))),
                dz=float(cam.center[2] - truth.center[2]), sz=s.get("z"),
                zs=[e / s[n] if s.get(n) else np.nan for n, e in (
                    ("pan", angle_error(cam.pan, truth.pan)), ("tilt", cam.tilt - truth.tilt),
                    ("roll", cam.roll - truth.roll), ("f", cam.f - truth.f))],
                gcps=0 if reg.auto_gcps is None else int(reg.auto_gcps.n_used),
                amb=reg.ambiguity, seconds=time.perf_counter() - t)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--dems", type=float, nargs="+", default=[25.0, 10.0])
    ap.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES))
    ap.add_argument("--size", type=int, nargs=2, default=(1200, 900))
    ap.add_argument("--plain", action="store_true",
                    help="the photo as rendered (no print colours, frame, caption, people)")
    ap.add_argument("--ortho", action="store_true",
                    help="give register the world's land cover as --ortho")
    args = ap.parse_args(argv)
    from PIL import Image

    W, H = args.size
    print(f"{platform.node()} {platform.machine()}, {renderer_name()}; photos {W}x{H}, "
          f"{'plain' if args.plain else 'old print + people'}, "
          f"{'ortho' if args.ortho else 'no ortho'}; world 5 m; far field > {FAR_M:g} m")
    print(f"{'seed':>4} {'DEM':>4} {'case':>4} | {'far px':>7} {'all px':>7} | "
          f"{'pan':>6} {'tilt':>6} {'roll':>6} {'f px':>6} | {'dxy m':>6} {'dz m':>6} "
          f"{'σz m':>5} | {'GCPs':>4} {'amb':>4} {'s':>5} | error/σ pan tilt roll f")
    for seed in args.seeds:
        rng = np.random.default_rng(seed + 99)
        with tempfile.TemporaryDirectory() as tmp:
            sc = make_summit_scene(Path(tmp), seed=seed, image_size=(W, H),
                                   dem_cells=tuple(args.dems),
                                   principal_offset=(0.0, 0.0) if args.plain
                                   else picture_offset((W, H)))
            ground = {c: float(t.height_at(np.array([sc.truth.position[0]]),
                                           np.array([sc.truth.position[1]]))[0])
                      for c, t in sc.coarse.items()}
            print(f"# seed {seed}: true camera z {sc.truth.position[2]:.1f} m (world ground "
                  f"+2 m), pan {sc.truth.pan:.1f}; coarse ground under it: "
                  + ", ".join(f"{c:g} m DEM {g - sc.truth.position[2] + 2:+.1f} m"
                              for c, g in ground.items()), flush=True)
            photo_path = sc.photo
            if not args.plain:
                photo_path = Path(tmp) / "print.png"
                rgb = np.asarray(Image.open(sc.photo).convert("RGB"))
                Image.fromarray(old_print(rgb, sc)).save(photo_path)
            for cell in args.dems:
                for case in args.cases:
                    r = run_case(sc, photo_path, cell, case, rng,
                                 sc.drape if args.ortho else None)
                    head = f"{seed:>4} {cell:>4g} {case:>4} |"
                    if "refused" in r:
                        print(f"{head} refused in {r['seconds']:.0f} s: {r['refused']}",
                              flush=True)
                        continue
                    sz = "-" if r["sz"] is None else f"{r['sz']:.2f}"
                    print(f"{head} {r['far']:7.2f} {r['all']:7.2f} | {r['pan']:+6.2f} "
                          f"{r['tilt']:+6.2f} {r['roll']:+6.2f} {r['f']:+6.1f} | "
                          f"{r['dxy']:6.2f} {r['dz']:+6.2f} {sz:>5} | {r['gcps']:4d} "
                          f"{r['amb']:4.2f} {r['seconds']:5.0f} | "
                          + " ".join(f"{z:+5.2f}" for z in r["zs"]), flush=True)


if __name__ == "__main__":
    main()
