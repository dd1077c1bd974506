"""Scale benchmark: a 20000x15000 16-bit grayscale scan and a 10000x10000-cell DEM.

Runs ``glmono lut`` and ``glmono ortho`` as subprocesses (progress on, peak RSS of each
child from wait4), then a tiled reference of each in-process at smaller tiles (LUT photo
blocks of 2048 px; ortho output tiles of 1024 cells and photo tiles of 6656 px) on the same
DEM level of detail, and compares them (the view pass's own tiles depend on the photo size
alone, so both must agree bit for bit but for bilinear rounding of at most 1 DN).
Prints times, peak RSS and the machine.

    python benchmarks/bench_scale.py [--scale 1.0] [--workdir DIR] [--memory-limit 4096]

--scale shrinks both sizes (0.1: 2000x1500 photo, 1000x1000 DEM) for a quick check.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rasterio
from rasterio.transform import from_origin

X0, Y0 = 419000.0, 6719000.0


def write_dem(path, n, cell):
    """A smooth synthetic mountain range (sums of sines), written in strips."""
    prof = dict(driver="GTiff", width=n, height=n, count=1, dtype="float32",
                crs="EPSG:32632", transform=from_origin(X0, Y0, cell, cell), tiled=True,
                blockxsize=512, blockysize=512, compress="deflate", BIGTIFF="IF_SAFER")
    xs = (np.arange(n) + 0.5) / n
    with rasterio.open(path, "w", **prof) as dst:
        for r0 in range(0, n, 512):
            ys = (np.arange(r0, min(n, r0 + 512)) + 0.5) / n
            X, Y = np.meshgrid(xs, ys)
            z = 1200 + 300 * np.sin(5 * X) * np.cos(4 * Y) + 80 * np.sin(23 * X + 7 * Y) \
                + 15 * np.sin(97 * X) * np.sin(89 * Y)
            dst.write(z.astype("float32"), 1, window=rasterio.windows.Window(0, r0, n, len(ys)))


def write_photo(path, W, H):
    prof = dict(driver="GTiff", width=W, height=H, count=1, dtype="uint16", tiled=True,
                blockxsize=512, blockysize=512, compress="deflate", BIGTIFF="IF_SAFER")
    import warnings

    from rasterio.errors import NotGeoreferencedWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        with rasterio.open(path, "w", **prof) as dst:
            us = np.arange(W)
            for v0 in range(0, H, 512):
                vs = np.arange(v0, min(H, v0 + 512))
                U, V = np.meshgrid(us, vs)
                a = 30000 + 20000 * np.sin(U / 37.0) * np.cos(V / 23.0) + (U * 7 + V * 13) % 997
                dst.write(a.astype("uint16"), 1,
                          window=rasterio.windows.Window(0, v0, W, len(vs)))


def run(cmd):
    t0 = time.perf_counter()
    proc = subprocess.Popen([str(c) for c in cmd])
    _, status, ru = os.wait4(proc.pid, 0)
    dt = time.perf_counter() - t0
    rc = os.waitstatus_to_exitcode(status)
    return rc, dt, ru.ru_maxrss / 2 ** 20  # GiB (ru_maxrss is KiB on Linux)


def peak_rss_gib():
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20


def compare_tiffs(a, b, bands, tol=0.0):
    """(max |a - b| where both are valid, cells differing by more than tol or in NaN-ness,
    cells)."""
    worst, bad, total = 0.0, 0, 0
    with rasterio.open(a) as A, rasterio.open(b) as B:
        assert A.shape == B.shape, (A.shape, B.shape)
        for _, win in A.block_windows(1):
            x = A.read(bands, window=win).astype(float)
            y = B.read(bands, window=win).astype(float)
            total += x[0].size
            nan = np.isnan(x) != np.isnan(y)
            d = np.where(np.isnan(x) | np.isnan(y), 0.0, np.abs(x - y))
            bad += int(np.any(nan | (d > tol), axis=0).sum())
            worst = max(worst, float(d.max()) if d.size else 0.0)
    return worst, bad, total


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--workdir", default=None)
    ap.add_argument("--memory-limit", type=float, default=4096.0)
    args = ap.parse_args()
    W, H = int(20000 * args.scale), int(15000 * args.scale)
    n = int(10000 * args.scale)
    cell = 2.0 / args.scale
    work = Path(args.workdir or tempfile.mkdtemp(prefix="glmono-scale-"))
    work.mkdir(parents=True, exist_ok=True)
    from glmono.camera import Camera
    from glmono.gl.context import renderer_name

    ram = os.sysconf('SC_PHYS_PAGES') * os.sysconf('SC_PAGE_SIZE') / 2 ** 30
    print(f"machine: {platform.node()}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, {ram:.0f} GiB; "
          f"GL: {renderer_name()}")
    print(f"photo {W}x{H} uint16 gray, DEM {n}x{n} cells of {cell:g} m, --memory-limit "
          f"{args.memory_limit:g} MiB, workdir {work}")
    dem, photo, cam_path = work / "dem.tif", work / "scan.tif", work / "camera.json"
    t0 = time.perf_counter()
    if not dem.exists():
        write_dem(dem, n, cell)
    if not photo.exists():
        write_photo(photo, W, H)
    side = n * cell
    cam = Camera(image_size=(W, H), position=(X0 + 0.5 * side, Y0 - 1.05 * side, 2600.0),
                 pan=0.0, tilt=-12.0, roll=0.0, f=0.9 * W, k1=-0.05, curvature=True,
                 crs="EPSG:32632")
    cam.save(cam_path)
    print(f"inputs ready in {time.perf_counter() - t0:.1f} s")
    glmono = [sys.executable, "-m", "glmono.cli.main"]
    mem = ["--memory-limit", str(args.memory_limit)]
    lut = work / "lut.tif"
    rc, dt, rss = run([*glmono, "lut", cam_path, "--dem", dem, "-o", lut, "--overwrite", *mem])
    print(f"lut:   rc {rc}, {dt:.1f} s, peak RSS {rss:.2f} GiB")
    ortho = work / "ortho.tif"
    rc2, dt2, rss2 = run([*glmono, "ortho", photo, cam_path, "--dem", dem, "-o", ortho,
                          "--overwrite", *mem])
    print(f"ortho: rc {rc2}, {dt2:.1f} s, peak RSS {rss2:.2f} GiB")

    # tiled references in-process, same DEM level of detail
    from glmono.lookup import write_lut_blocks
    from glmono.ortho import write_ortho
    from glmono.photo import read_photo
    from glmono.workflow import open_terrain

    budget = int(args.memory_limit * 2 ** 20)
    terrain = open_terrain(dem, cam, camera_paths=cam_path, memory_limit=budget)
    print(f"DEM level of detail 1/{terrain.lod} ({terrain.shape[1]}x{terrain.shape[0]} "
          f"cells), stated bound {terrain.lod_error_px:.3g} px")
    t0 = time.perf_counter()
    ref = work / "lut_ref.tif"
    write_lut_blocks(ref, cam, terrain, lut_tile=min(2048, max(256, W // 4 // 256 * 256)))
    d, bad, total = compare_tiffs(lut, ref, [1, 2, 3])
    print(f"lut vs tiled reference: max |diff| {d:.3g} m, {bad} of {total} pixels differ "
          f"({time.perf_counter() - t0:.1f} s)")
    t0 = time.perf_counter()
    oref = work / "ortho_ref.tif"
    write_ortho(oref, cam, terrain, read_photo(photo), overwrite=True, map_tile=1024,
                photo_tile=min(8192, max(64, W // 3)))
    d2, bad2, total2 = compare_tiffs(ortho, oref, [1, 2], tol=1.0)
    print(f"ortho vs tiled reference: {bad2} of {total2} cells differ by more than 1 DN "
          f"(max {d2:.3g} DN; bilinear weights may round by 1 DN with the photo tile) "
          f"({time.perf_counter() - t0:.1f} s)")
    print(f"reference process peak RSS {peak_rss_gib():.2f} GiB")
    ok = rc == 0 and rc2 == 0 and max(rss, rss2) < 6.0 and bad == 0 and bad2 == 0
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
