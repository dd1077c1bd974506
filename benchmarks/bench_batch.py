"""Time-lapse throughput of glmono batch, and its scaling from 1 to 2 Dask workers.

On Finse-sized frames (the real Finse camera, 1920x1080, DSM of 4 m, ortho at --res 1 m
unless told otherwise; the synthetic demo scene at 1920x1080 when the Finse data is
absent). Prints, in one run on this machine:

1. in one process: the one-off top-down render of the sampling map, then per frame the
   lookup alone (numpy gather), reading the JPEG, and writing the GeoTIFF; against the
   per-frame render path (``glmono ortho``'s write_ortho) as the ratio;
2. photos per second of ``run_batch`` over N frames of one time-lapse group on a
   LocalCluster of 1 and of 2 worker processes (threads_per_worker=1), and the ratio.

Nothing is asserted.

    .venv/bin/python benchmarks/bench_batch.py [--frames 24] [--res 1] [--resampling bilinear]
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


def machine() -> str:
    cpu = platform.processor() or ""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    from glmono.gl.context import renderer_name

    return (f"{platform.node()}: {cpu}, {os.cpu_count()} cores, Python "
            f"{platform.python_version()}, GL {renderer_name()}")


def inputs(work: Path):
    """(camera path, dem, dem_crs, base photo array) for Finse or the demo scene."""
    if (FINSE / "GCPs_pointagev4.csv").exists():
        from click.testing import CliRunner

        from glmono.cli.main import cli

        cam = work / "finse_camera.json"
        r = CliRunner().invoke(cli, ["calibrate", str(FINSE / "GCPs_pointagev4.csv"),
                                     "--photo", str(FINSE / "2019-05-24_12-00_ori.jpg"),
                                     "--dem", str(FINSE / "time_lapse_finse_DSM_midfilled.tif"),
                                     "--dem-crs", "EPSG:32632", "--no-loo", "-q", "-o",
                                     str(cam)])
        assert r.exit_code == 0, r.output
        img = np.asarray(Image.open(FINSE / "2019-05-24_12-00_ori.jpg"))
        return "Finse", cam, FINSE / "time_lapse_finse_DSM_midfilled.tif", "EPSG:32632", img
    from glmono.demo import make_scene

    s = make_scene(work / "demo", image_size=(1920, 1080))
    return ("demo (Finse data absent)", s.folder / "truth_camera.json", s.dem, None,
            np.asarray(Image.open(s.photo)))


def best(f, repeat=3):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--res", type=float, default=1.0)
    ap.add_argument("--resampling", default="bilinear", choices=["nearest", "bilinear"])
    args = ap.parse_args()

    from glmono import batch
    from glmono.batch_manifest import read_manifest
    from glmono.batch_tasks import _scene, clear_caches
    from glmono.batch_timelapse import SamplingMap
    from glmono.ortho import ortho_grid, write_ortho
    from glmono.photo import read_photo
    from glmono.workflow import load_camera, open_terrain

    print(machine())
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        name, cam_path, dem, dem_crs, img = inputs(work)
        rng = np.random.default_rng(0)
        frames = []
        for i in range(args.frames):
            f = work / f"frame{i:03d}.jpg"
            gain = 0.8 + 0.4 * rng.random()
            Image.fromarray(np.clip(img * gain, 0, 255).astype(np.uint8)).save(f, quality=90)
            frames.append(f)
        cam = load_camera(cam_path)
        terrain = open_terrain(dem, cam, camera_paths=cam_path, dem_crs=dem_crs)
        print(f"scene: {name}, photo {cam.image_size[0]}x{cam.image_size[1]}, DEM window "
              f"{terrain.shape[1]}x{terrain.shape[0]} cells of {terrain.dx:g} m, ortho "
              f"--res {args.res:g} --resampling {args.resampling}")

        # 1. one process
        scene = _scene(terrain, cam)
        t0 = time.perf_counter()
        grid = ortho_grid(cam, terrain, res=args.res, scene=scene)
        t_grid = time.perf_counter() - t0
        t0 = time.perf_counter()
        smap = SamplingMap.render(cam, scene, grid, args.resampling)
        t_map = time.perf_counter() - t0
        photo = read_photo(frames[0])
        print(f"grid {grid.width}x{grid.height} cells, {smap.cells.size:,} seen "
              f"(sampling map {smap.nbytes / 2**20:.0f} MiB)")
        print(f"once per worker: output grid {t_grid:.2f} s, sampling map render "
              f"{t_map:.2f} s")
        t_read = best(lambda: read_photo(frames[1]))
        t_lookup = best(lambda: [None for _ in smap.tiles(photo)])
        out = work / "o.tif"
        t_write = best(lambda: write_ortho(out, cam, terrain, photo, res=args.res,
                                           resampling=args.resampling, overwrite=True,
                                           grid=grid, source=lambda g, q, p:
                                           smap.tiles(photo)))
        t_render = best(lambda: write_ortho(out, cam, terrain, photo, res=args.res,
                                            resampling=args.resampling, overwrite=True,
                                            grid=grid, scene=scene), repeat=2)
        print(f"per frame: lookup {1000 * t_lookup:.0f} ms, read JPEG {1000 * t_read:.0f} "
              f"ms, lookup + write GeoTIFF {1000 * t_write:.0f} ms; rendered per frame "
              f"(write_ortho) {1000 * t_render:.0f} ms -> ratio render / lookup+write "
              f"{t_render / t_write:.1f}x")
        clear_caches()

        # 2. Dask: 1 and 2 worker processes
        jobs = [dict(id=f.stem, photo=str(f), products="ortho", timelapse="tl")
                for f in frames]
        manifest = work / "manifest.json"
        manifest.write_text(json.dumps({"defaults": dict(
            camera=str(cam_path), dem=str(dem), res=args.res, resampling=args.resampling,
            **({"dem_crs": dem_crs} if dem_crs else {})), "jobs": jobs}))
        jobs = read_manifest(manifest)
        rates = {}
        for n in (1, 2):
            with batch.dask_client(workers=n) as client:
                client.submit(lambda: 0).result()  # the cluster is up
                warm = batch.run_batch(jobs[:n], work / f"warm{n}", client)  # maps
                assert warm.count("ok") == n
                report = batch.run_batch(jobs, work / f"out{n}", client)
                assert report.count("ok") == len(jobs), report.rows
                rates[n] = len(jobs) / report.seconds
                print(f"{n} worker(s): {len(jobs)} frames in {report.seconds:.2f} s = "
                      f"{rates[n]:.2f} photos/s (warm: sampling map already rendered)")
        print(f"scaling 1 -> 2 workers: {rates[2] / rates[1]:.2f}x")


if __name__ == "__main__":
    main()
