"""Monte Carlo check of the σ that glmono register reports for its free parameters.

Each draw is a synthetic scene (tests/register_scenes.py) with its own terrain (seed),
heading, tilt, roll, field of view and barrel distortion, registered with the true
position (σ 10 m) and the land cover as ``--ortho``; the true principal point and k2 are
drawn from the priors the σ considers for them when a registration holds them
(glmono.register_sigma.held_priors: each principal-point coordinate N(centre, 1.5 % of
the width), k2 N(0, 0.03 or k1² when larger); ``--held-at-defaults`` puts them at the
centre and 0, where a σ conditional on them is the right one); with ``--noise DN`` every photo also
gets Gaussian pixel noise of that standard deviation (a different realisation per draw),
and ``--repeat K`` registers K noise realisations of each scene (the spread of one scene's
cameras: precision only, no scene-to-scene bias). ``--dem-factor K`` renders the photo from
the scene's 25 m terrain and gives register that terrain averaged over K x K cells (a DEM
coarser than the terrain the photo shows); ``--save DIR`` pickles each registration's
result with its scene's truth and terrains (to re-evaluate a σ without registering again).

For every free parameter of every registered draw: z = (found − true) / reported σ (the
σ as written: glmono.register_sigma, the distance-band jackknife with its floor plus the
held terms' consider covariance), z_cond with the held terms taken as known
(``registration_sigma(..., consider={})``), and z_raw with the calibration's own σ
conditional on them (each match taken as independent).
Were the σ right, z would be standard normal: RMS(z) ≈ 1 and 95 % of |z| < 1.96. Prints
per draw the z of each parameter and, at the end, per parameter and pooled: RMS(z), the
share with |z| < 1.96 and the factor the σ would need (RMS(z)); refusals and cameras off
by more than 10 × the issue's bound are counted apart (they are not a σ question).

    python benchmarks/bench_register_sigma.py --draws 6 --size 400 300 --seed 301

Measured: README, "What σ means" (2-core dev box under load from other jobs, 20-80 s a
draw).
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

from glmono.camera import PARAMETER_NAMES  # noqa: E402
from glmono.errors import RegistrationError  # noqa: E402
from glmono.gl.context import renderer_name  # noqa: E402
from glmono.register import register_photo  # noqa: E402
from glmono.register_sigma import held_priors, registration_sigma  # noqa: E402


def z_scores(found, truth, sigma: dict, names) -> dict:
    """(found − true) / σ per free parameter in ``names`` (pan wrapped to ±180°); the
    held ones are left out (their σ, from the calibration's model average, is not the
    question, and they sit at the synthetic truth)."""
    a, b = found.to_vector(), truth.to_vector()
    out = {}
    for name in names:
        s = sigma.get(name)
        if name not in PARAMETER_NAMES or not (s and s > 0):
            continue
        i = PARAMETER_NAMES.index(name)
        d = a[i] - b[i]
        if name == "pan":
            d = (d + 180.0) % 360.0 - 180.0
        out[name] = float(d / s)
    return out


def summary(zs: list[dict]) -> dict:
    """{name: (count, RMS(z), share |z| < 1.96)} per parameter and 'all' pooled."""
    names = sorted({n for z in zs for n in z})
    out = {}
    for n in names + ["all"]:
        v = np.array([x for z in zs for k, x in z.items() if n in ("all", k)])
        if len(v):
            out[n] = (len(v), float(np.sqrt(np.mean(v * v))),
                      float(np.mean(np.abs(v) < 1.96)))
    return out


def _save(path: Path, result, scene) -> None:
    """Pickle a registration's result with its scene's truth and terrains."""
    import pickle

    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        pickle.dump({"result": result, "truth": scene.truth, "terrain": scene.terrain,
                     "dem_terrain": scene.dem_terrain}, fh)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=12, help="scenes")
    ap.add_argument("--repeat", type=int, default=1, help="noise realisations per scene")
    ap.add_argument("--size", type=int, nargs=2, default=(400, 300))
    ap.add_argument("--noise", type=float, default=0.0, help="pixel noise σ (DN)")
    ap.add_argument("--seed", type=int, default=300)
    ap.add_argument("--held-at-defaults", action="store_true",
                    help="true principal point at the centre and k2 0")
    ap.add_argument("--dem-factor", type=int, default=1,
                    help="register gets the terrain averaged over K x K cells")
    ap.add_argument("--save", type=Path, help="pickle each registration into this folder")
    args = ap.parse_args(argv)
    from PIL import Image

    rng = np.random.default_rng(args.seed)
    held_rng = np.random.default_rng([args.seed, 1])  # the other draws stay as they were
    W, H = args.size
    bound = 1.5 * W / 1600
    print(f"{platform.node()} {platform.machine()}, {renderer_name()}; photos {W}x{H}; "
          f"noise {args.noise} DN; {args.draws} scenes x {args.repeat}")
    zs, olds, raws, refused, off = [], [], [], 0, 0
    t_all = time.perf_counter()
    for k in range(args.draws):
        p = random_scene_parameters(rng, tilt=(-5, 2), roll=(-2, 2), hfov=(45, 70))
        pp = held_rng.normal(0.0, 1.0, 3)
        if not args.held_at_defaults:
            s = held_priors(W, (), p["k1"])
            p.update(principal_offset=(pp[0] * s["cx"], pp[1] * s["cy"]), k2=pp[2] * s["k2"])
        with tempfile.TemporaryDirectory() as tmp:
            sc = make_register_scene(Path(tmp), image_size=(W, H),
                                     dem_factor=args.dem_factor, **p)
            clean = np.asarray(Image.open(sc.photo).convert("RGB"), dtype=float)
            for _ in range(args.repeat):
                rgb = clean + rng.normal(0.0, args.noise, clean.shape) if args.noise \
                    else clean
                rgb = np.clip(np.round(rgb), 0, 255).astype(np.uint8)
                t0 = time.perf_counter()
                try:
                    reg = register_photo(rgb, sc.dem_terrain, sc.truth.position,
                                         position_sigma=10.0, fov=(30, 90),
                                         drape_path=sc.texture, crs=sc.truth.crs)
                except RegistrationError as exc:
                    refused += 1
                    print(f"scene {k}: refused ({exc})")
                    continue
                dt = time.perf_counter() - t0
                cam = reg.result.camera
                med = float(np.median(terrain_point_errors(cam, sc.truth, sc.terrain,
                                                           step=20)))
                if args.save:
                    _save(args.save / f"draw_{args.seed}_{args.dem_factor}_{k}.pkl",
                          reg.result, sc)
                if med > 10 * bound:
                    off += 1
                    print(f"scene {k}: off by {med:.1f} px median (not counted)")
                    continue
                res = reg.result
                z = z_scores(cam, sc.truth, res.sigma, res.free)
                kw = dict(prior=(*sc.truth.position, 10.0), terrain=sc.dem_terrain,
                          consider={})
                cond = registration_sigma(res, **kw)
                raw = registration_sigma(res, blocks=0, effective=10 ** 9, **kw)
                zs.append(z)
                raws.append(z_scores(cam, sc.truth, raw.sigma, res.free))
                olds.append(z_scores(cam, sc.truth, cond.sigma, res.free))
                print(f"scene {k} (pan {p['pan']:.0f}, hfov {p['hfov']:.0f}): {med:.2f} px, "
                      f"{res.gcps.n_used} GCPs, free {','.join(res.free)}, {dt:.1f} s; z "
                      + " ".join(f"{n} {v:+.2f}" for n, v in z.items()) + "; z_cond "
                      + " ".join(f"{n} {v:+.2f}" for n, v in olds[-1].items()))
    print(f"{len(zs)} registered, {refused} refused, {off} off; "
          f"{time.perf_counter() - t_all:.0f} s in all")
    raw, old = summary(raws), summary(olds)
    for n, (count, rms, share) in summary(zs).items():
        print(f"  {n:>5}: {count:3d} values, RMS(z) {rms:.2f}, |z| < 1.96 in "
              f"{100 * share:.0f} %; held terms as known: RMS(z_cond) {old[n][1]:.2f}, "
              f"{100 * old[n][2]:.0f} %; and each match independent: RMS(z_raw) "
              f"{raw[n][1]:.2f}, {100 * raw[n][2]:.0f} %")


if __name__ == "__main__":
    main()
