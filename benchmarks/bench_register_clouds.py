"""glmono register on photos with clouds painted in (tests/cloud_scenes.py).

Synthetic scenes (tests/register_scenes.py; the first the default scene, the others drawn
as in bench_register.py from --seed) and, with --finse, the Finse webcam
(../shared/data/finse; never copied into the repository), each with clouds of the kinds
given (--kinds; "none" = the photo as it is): cumulus above the skyline, a cloud hiding
~20 % of the skyline's columns just in front of the peak it sits on, a low cloud bank
across the flanks (the nearer ridges in front of it), an overcast grey sky, valley fog.
The clouds are placed from the true camera's depth (Finse: the camera glmono calibrate
fits to the 45 surveyed GCPs; its sky differs from the photo's by a few px along the
skyline, so Finse's overcast leaves a seam of the original sky in places).

Per case: the share of the skyline's columns the clouds hide, the detected skyline's
coverage and the share of its trusted columns more than 3 px off the true DEM skyline
(wrong skyline), then registered (synthetic: median pixel distance of the terrain points
from where the true camera puts them, bound 1.5 px at 1600 px wide scaled to the
photo; Finse: RMS on the 45 surveyed GCPs, which register never sees, bound 10.8 px) or
the refusal's line; the ambiguity and the time.

    python benchmarks/bench_register_clouds.py --scenes 1 --kinds none peak bank
    python benchmarks/bench_register_clouds.py --scenes 0 --finse --kinds peak overcast
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from cloud_scenes import KINDS, add_clouds, depth_map  # noqa: E402
from register_scenes import (  # noqa: E402
    make_register_scene,
    random_scene_parameters,
    terrain_point_errors,
)

from glmono.errors import RegistrationError  # noqa: E402
from glmono.print_mask import detect_print_mask  # noqa: E402
from glmono.register import dem_skyline, register_photo  # noqa: E402
from glmono.skyline import detect_skyline  # noqa: E402

FINSE = ROOT / ".." / "shared" / "data" / "finse"
FINSE_POSITION = (419169.2, 6718421.3, 1212.47)
FINSE_COLUMNS = "name=id,x_img=u,y_img=v,x_world=x,y_world=y,z_world=z,lstsq_IO=use"
FINSE_BOUND_PX = 10.8


def skyline_check(photo, truth_uv, covered) -> str:
    """How much of the true skyline the clouds hide, and how the detected one fares."""
    H, W = photo.shape[:2]
    r = np.clip(np.round(truth_uv[:, 1] + 1).astype(int), 0, H - 1)
    c = np.clip(np.round(truth_uv[:, 0]).astype(int), 0, W - 1)
    hidden = float(np.mean(covered[np.clip(r - 2, 0, H - 1), c]))
    sky = detect_skyline(photo, detect_print_mask(photo).mask)  # as register sees it
    d = sky.row_at(truth_uv[:, 0]) - truth_uv[:, 1]
    ok = np.isfinite(d)
    wrong = float(np.mean(np.abs(d[ok]) > 3.0)) if ok.any() else 0.0
    return (f"clouds hide {100 * hidden:.0f} % of the skyline; detected over "
            f"{100 * sky.coverage:.0f} % of the columns, {100 * wrong:.0f} % of them "
            f"> 3 px off")


def run(photo, terrain, position, sigma, crs, drape, score) -> str:
    t = time.perf_counter()
    try:
        reg = register_photo(photo, terrain, position, position_sigma=sigma,
                             drape_path=drape, crs=crs)
    except RegistrationError as exc:
        return f"refused in {time.perf_counter() - t:.0f} s: {exc}"
    dt = time.perf_counter() - t
    return f"{score(reg.result.camera)}, ambiguity {reg.ambiguity:.2f}, {dt:.0f} s"


def synthetic(args, rng) -> None:
    from PIL import Image

    W, H = args.size
    bound = 1.5 * W / 1600
    for k in range(args.scenes):
        p = {} if k == 0 else random_scene_parameters(rng)
        with tempfile.TemporaryDirectory() as tmp:
            sc = make_register_scene(Path(tmp), image_size=(W, H), **p)
            photo0 = np.asarray(Image.open(sc.photo).convert("RGB"))
            depth = depth_map(sc.truth, sc.terrain)
            uv, _ = dem_skyline(sc.truth, sc.terrain)

            def score(cam, sc=sc):
                e = np.median(terrain_point_errors(cam, sc.truth, sc.terrain, step=10))
                return f"median {e:.2f} px {'ok' if e < bound else 'OFF'}"

            for kind in args.kinds:
                photo, covered = (photo0, np.zeros((H, W), bool)) if kind == "none" else \
                    add_clouds(photo0, depth, uv, kind, seed=args.seed + k)
                res = run(photo, sc.terrain, sc.truth.position, 10.0, sc.truth.crs,
                          sc.texture, score)
                print(f"scene {k} {p or 'default'} {kind}: "
                      f"{skyline_check(photo, uv, covered)}; {res}", flush=True)


def finse(args) -> None:
    from PIL import Image

    from glmono.dem import load_dem
    from glmono.gcps import read_gcps
    from glmono.workflow import calibrate_from_files

    photo_path = FINSE / "2019-05-24_12-00_ori.jpg"
    gcps_path = FINSE / "GCPs_pointagev4.csv"
    terrain = load_dem(FINSE / "time_lapse_finse_DSM_midfilled.tif", dem_crs="EPSG:32632")
    rgb = np.asarray(Image.open(photo_path).convert("RGB"))
    H, W = rgb.shape[:2]
    cam = calibrate_from_files(gcps_path, size=(W, H), columns=FINSE_COLUMNS, loo=False,
                               ground_checks=False).result.camera
    depth = depth_map(cam, terrain)
    uv, _ = dem_skyline(cam, terrain)
    g = read_gcps(gcps_path, columns=FINSE_COLUMNS)

    def score(c):
        d = np.hypot(*(c.project(g.xyz) - g.uv).T)
        rms = float(np.sqrt(np.mean(d * d)))
        return (f"RMS {rms:.2f} px on the 45 GCPs (median {np.median(d):.2f}) "
                f"{'ok' if rms < FINSE_BOUND_PX else 'OFF'}")

    for kind in args.kinds:
        photo, covered = (rgb, np.zeros((H, W), bool)) if kind == "none" else \
            add_clouds(rgb, depth, uv, kind, seed=args.seed)
        if args.save:
            Image.fromarray(photo).save(Path(args.save) / f"finse_{kind}.png")
        print(f"finse {kind}: {skyline_check(photo, uv, covered)}; "
              f"{run(photo, terrain, FINSE_POSITION, 2.0, 'EPSG:32632', None, score)}",
              flush=True)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=1)
    ap.add_argument("--size", type=int, nargs=2, default=(800, 600))
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--kinds", nargs="+", default=list(KINDS),
                    help=f"none, or any of {', '.join(KINDS)} (several joined by +)")
    ap.add_argument("--finse", action="store_true")
    ap.add_argument("--save", help="folder to write the Finse photos with clouds into")
    args = ap.parse_args(argv)
    print(f"{platform.node()} {platform.machine()}; kinds {args.kinds}")
    synthetic(args, np.random.default_rng(args.seed))
    if args.finse:
        if not (FINSE / "2019-05-24_12-00_ori.jpg").exists():
            sys.exit(f"Finse data not found: {FINSE}")
        finse(args)


if __name__ == "__main__":
    main()
