"""Re-oriented time-lapse: frames per second of ``glmono reorient`` and of the whole
re-oriented time-lapse ortho, against rendering every frame, in one run.

Frames: the Finse photo (1920x1080, DSM of 4 m; the camera of the data's README: f 1428
px, k1 -0.27) turned through the camera model (each frame pixel's bearing turned back
into the reference and projected there, cv2.remap) with other exposure, gamma, colour
cast and noise. Half the frames are still (appearance changes only), half turned by up to
±1° pan, ±0.5° tilt, ±0.3° roll, as in a season where the mast moves now and then.

Timed in one process through the batch code path (glmono.batch.run_product, no Dask
scheduler; the per-process caches as on a worker), ortho at --res metres, bilinear:

1. re-orientation alone (the ``camera`` product of a re-oriented group), frames/s;
2. the re-oriented time-lapse: re-orientation + the ortho (still frames by the shared
   lookup, turned frames rendered with their own camera), frames/s;
3. rendering every frame (plain ortho jobs, one camera each), frames/s;
4. today's fixed-camera time-lapse (lookup for every frame, wrong for turned frames).

The first frame of each mode pays the one-off costs (DEM, scene, sampling map) and is
included. Nothing is asserted.

    .venv/bin/python benchmarks/bench_reorient.py [--frames 6] [--res 2]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image

FINSE = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "finse"


def turn_photo(img, ref, frame):
    """The reference photo as the turned camera ``frame`` sees it (cv2.remap)."""
    import cv2

    from glmono.reorient import bearings, pixels

    W, H = frame.image_size
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float64)
    b = bearings(frame, np.column_stack([uu.ravel(), vv.ravel()]))
    src = pixels(ref, b @ (frame.R @ ref.R.T)).reshape(H, W, 2).astype(np.float32)
    return cv2.remap(img, src[..., 0], src[..., 1], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--res", type=float, default=2.0)
    args = ap.parse_args()
    if not (FINSE / "2019-05-24_12-00_ori.jpg").exists():
        raise SystemExit(f"needs the Finse data at {FINSE}")

    from glmono.batch_manifest import read_manifest
    from glmono.batch_tasks import run_product
    from glmono.camera import Camera

    print(f"machine: {platform.node()}, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.1f} at the start")
    work = Path(tempfile.mkdtemp(prefix="glmono-bench-reorient-"))
    ref = Camera(image_size=(1920, 1080), position=(419169.2, 6718421.3, 1212.47),
                 pan=62.3, tilt=-7.2, roll=0.6, f=1428.0, k1=-0.27, crs="EPSG:32632")
    ref.save(work / "ref.json")
    photo = np.asarray(Image.open(FINSE / "2019-05-24_12-00_ori.jpg"))
    Image.fromarray(photo).save(work / "ref.png")
    rng = np.random.default_rng(0)
    truth = []
    for i in range(args.frames):
        turn = (0.0, 0.0, 0.0) if i % 2 == 0 else (rng.uniform(-1, 1), rng.uniform(-.5, .5),
                                                  rng.uniform(-.3, .3))
        cam = ref.replace(pan=ref.pan + turn[0], tilt=ref.tilt + turn[1],
                          roll=ref.roll + turn[2])
        img = photo if i % 2 == 0 else turn_photo(photo, ref, cam)
        look = img.astype(np.float32) / 255.0
        look = (look ** rng.uniform(0.8, 1.25)) * rng.uniform(0.75, 1.15) * 255.0
        look *= rng.uniform(0.9, 1.1, 3)
        look += rng.normal(0, 3, look.shape)
        Image.fromarray(np.clip(look, 0, 255).astype(np.uint8)).save(work / f"f{i}.jpg",
                                                                     quality=92)
        cam.save(work / f"true{i}.json")
        truth.append(turn)
    dem = str(FINSE / "time_lapse_finse_DSM_midfilled.tif")
    common = dict(dem=dem, dem_crs="EPSG:32632", products="ortho", res=args.res,
                  resampling="bilinear")
    jobs = ([dict(id=f"re{i}", photo=f"f{i}.jpg", timelapse="re", reorient=True,
                  reference="ref.png", camera="ref.json") for i in range(args.frames)]
            + [dict(id=f"own{i}", photo=f"f{i}.jpg", camera=f"true{i}.json")
               for i in range(args.frames)]
            + [dict(id=f"fixed{i}", photo=f"f{i}.jpg", timelapse="fixed", camera="ref.json")
               for i in range(args.frames)])
    (work / "m.json").write_text(json.dumps({"defaults": common, "jobs": jobs}))
    by_id = {j.id: j for j in read_manifest(work / "m.json")}
    out = work / "out"
    out.mkdir()

    cpu = {}

    def timed(job_id, product, camera=None):
        t0, c0 = time.perf_counter(), time.process_time()
        row = run_product(by_id[job_id], product, str(out), camera)
        assert row["status"] == "ok", row
        cpu[job_id, product] = time.process_time() - c0
        return row, time.perf_counter() - t0

    def cpu_of(prefix, products=("camera", "ortho")):
        return sum(v for (j, p), v in cpu.items() if j.startswith(prefix) and p in products)

    t_re, t_re_ortho, errors, lookups = [], [], [], 0
    for i in range(args.frames):
        row, dt = timed(f"re{i}", "camera")
        t_re.append(dt)
        errors.append(max(abs(float(row[f"rotation_{k}"]) - t)
                          for k, t in zip(("pan", "tilt", "roll"), truth[i], strict=True)))
        orow, dt2 = timed(f"re{i}", "ortho", row)
        t_re_ortho.append(dt + dt2)
        lookups += orow["ortho_from"] == "lookup"
    t_own = [timed(f"own{i}", "ortho")[1] for i in range(args.frames)]
    t_fixed = [timed(f"fixed{i}", "ortho")[1] for i in range(args.frames)]

    n = args.frames
    print(f"{n} Finse frames 1920x1080 ({n - n // 2} still, {n // 2} turned), ortho at "
          f"{args.res:g} m, bilinear; seconds summed over the frames:")
    print("  (wall clock; CPU seconds of this process in brackets: the machine may be shared)")
    print(f"  re-orientation alone:          {sum(t_re):7.2f} s  {n / sum(t_re):6.2f} frames/s"
          f"  [{cpu_of('re', ('camera',)):.2f} s]  (largest angle error {max(errors):.4f} deg)")
    print(f"  re-oriented time-lapse ortho:  {sum(t_re_ortho):7.2f} s  "
          f"{n / sum(t_re_ortho):6.2f} frames/s  [{cpu_of('re'):.2f} s]  ({lookups} by the "
          "shared lookup)")
    print(f"  render every frame:            {sum(t_own):7.2f} s  {n / sum(t_own):6.2f} "
          f"frames/s  [{cpu_of('own'):.2f} s]")
    print(f"  fixed-camera lookup (today):   {sum(t_fixed):7.2f} s  {n / sum(t_fixed):6.2f} "
          f"frames/s  [{cpu_of('fixed'):.2f} s]  (misaligned for turned frames)")
    print(f"  ratio re-oriented / render every frame: {sum(t_own) / sum(t_re_ortho):.2f}x "
          f"the frame rate (CPU: {cpu_of('own') / cpu_of('re'):.2f}x)")
    print(f"load average {os.getloadavg()[0]:.1f} at the end; outputs in {work}")


if __name__ == "__main__":
    main()
