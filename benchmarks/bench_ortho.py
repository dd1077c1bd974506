"""Orthophoto speed: glmono's top-down pass vs numpy per-cell projection (the peer way).

Peer: every output cell centre's height from the DEM (Terrain.height_at), projected with
Camera.project, visibility by comparing z_cam with the exact LUT depth (compute_lut) at
the nearest pixel, nearest sampling. Prints ratios, timings (glmono: the median of RUNS
runs; the large case with bilinear, the default, and nearest, the peer's sampling, half
of the runs before the peer and half after) and peak memory in one run.
Run: .venv/bin/python benchmarks/bench_ortho.py
"""

from __future__ import annotations

import platform
import resource
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from glmono.camera import Camera  # noqa: E402
from glmono.dem import load_dem_for_cameras  # noqa: E402
from glmono.gl.context import get_context, renderer_name  # noqa: E402
from glmono.lookup import compute_lut  # noqa: E402
from glmono.ortho import ortho_grid, orthorectify, write_ortho  # noqa: E402
from glmono.photo import Photo, read_photo  # noqa: E402
from glmono.terrain import Terrain  # noqa: E402
from glmono.visibility import VISIBILITY  # noqa: E402

FINSE = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "finse"
#: glmono's timings are the median of this many runs (the peer runs once: ~30 s)
RUNS = 5


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def peer(photo, cam, ter, grid, rows=None, chunk=2_000_000):
    t0 = time.perf_counter()
    depth = compute_lut(cam, ter).depth
    t_lut = time.perf_counter() - t0
    H, W = depth.shape
    n_rows = grid.height if rows is None else min(rows, grid.height)
    out = np.zeros((n_rows * grid.width, photo.array.shape[2]), photo.dtype)
    xs = grid.left + (np.arange(grid.width) + 0.5) * grid.res_x
    ys = grid.top - (np.arange(n_rows) + 0.5) * grid.res_y
    X, Y = (a.ravel() for a in np.meshgrid(xs, ys))
    for s in range(0, X.size, chunk):
        x, y = X[s:s + chunk], Y[s:s + chunk]
        xyz = np.column_stack([x, y, ter.height_at(x, y)])
        uv, zc = cam.project(xyz, return_depth=True)
        ok = np.isfinite(uv).all(1) & cam.in_frame(uv) & (zc > 0)
        ui = np.clip(np.rint(np.nan_to_num(uv[:, 0])), 0, W - 1).astype(int)
        vi = np.clip(np.rint(np.nan_to_num(uv[:, 1])), 0, H - 1).astype(int)
        ref = depth[vi, ui]
        ok &= ~(zc > ref + VISIBILITY.tolerance(ter.dx, zc))
        out[s:s + chunk][ok] = photo.array[vi[ok], ui[ok]]
    return time.perf_counter() - t0, t_lut, n_rows / grid.height


def median_time(fn, runs):
    """(median seconds of ``runs`` calls of fn(), fn's last result)."""
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def case(name, photo, cam, ter, res, write=True, peer_rows=None):
    grid = ortho_grid(cam, ter, res=res)
    t_gl, o = median_time(lambda: orthorectify(cam, ter, photo, res=res), RUNS)
    t_w = None
    if write:
        t0 = time.perf_counter()
        write_ortho("/tmp/bench_ortho.tif", cam, ter, photo, res=res, overwrite=True)
        t_w = time.perf_counter() - t0
    t_p, t_lut, frac = peer(photo, cam, ter, grid, peer_rows)
    t_p_full = t_lut + (t_p - t_lut) / frac
    note = "" if frac == 1 else f" (peer per-cell part measured on {frac:.0%} of rows, scaled)"
    print(f"{name}: {grid.width}x{grid.height} cells, photo {photo.size[0]}x{photo.size[1]}, "
          f"seen {o.alpha.mean():.1%}\n  glmono in memory {t_gl:.2f} s"
          + (f", with GeoTIFF write {t_w:.2f} s" if t_w else "")
          + f"; peer {t_p_full:.2f} s (LUT {t_lut:.2f} s){note}; ratio "
            f"{t_p_full / t_gl:.1f}x; peak RSS so far {peak_mb():.0f} MB", flush=True)


def main():
    get_context()
    print(f"machine: {platform.machine()}, {__import__('os').cpu_count()} cores, "
          f"{renderer_name()}")
    if FINSE.exists():
        cam = Camera(image_size=(1920, 1080), position=(419169.2, 6718421.3, 1214.5),
                     pan=62.3, tilt=-7.2, roll=0.6, f=1428, k1=-0.27, k2=0.06,
                     crs="EPSG:32632")
        t0 = time.perf_counter()
        photo = read_photo(FINSE / "2019-05-24_12-00_ori.jpg", cam.image_size)
        ter = load_dem_for_cameras(FINSE / "time_lapse_finse_DSM_midfilled.tif", cam,
                                  dem_crs="EPSG:32632")
        print(f"Finse photo + DEM read: {time.perf_counter() - t0:.2f} s")
        case("Finse 4 m", photo, cam, ter, 4.0)
        case("Finse 1 m", photo, cam, ter, 1.0)
    # large synthetic: 2000x2000-cell DEM, 6000x4000 photo, 8000x8000 ortho
    n, cell = 2000, 2.0
    x0, y0 = 500000.0, 7000000.0
    xs = x0 + (np.arange(n) + 0.5) * cell
    ys = y0 - (np.arange(n) + 0.5) * cell
    X, Y = np.meshgrid(xs, ys)
    h = 1000 + 40 * np.sin((X - x0) / 300) * np.cos((y0 - Y) / 400) + 0.05 * (y0 - Y)
    ter = Terrain(h, x0, y0, cell, cell, __import__("pyproj").CRS.from_epsg(32632), "synth")
    cam = Camera(image_size=(6000, 4000), position=(x0 + 2000, y0 - 4300, 1400), pan=0,
                 tilt=-25, roll=0, f=3300, k1=-0.05, curvature=False)
    rng = np.random.default_rng(0)
    photo = Photo(rng.integers(0, 255, (4000, 6000, 3), dtype=np.uint8),
                  ("red", "green", "blue"))
    grid = ortho_grid(cam, ter, res=0.5, bounds=(x0, y0 - 4000, x0 + 4000, y0))
    assert (grid.width, grid.height) == (8000, 8000), grid
    case_large(photo, cam, ter, grid)


def case_large(photo, cam, ter, grid):
    # glmono before and after the peer (the machine's speed drifts over a run)
    times = {"bilinear": [], "nearest": []}

    def glmono_runs():
        for resampling, ts in times.items():
            for _ in range(RUNS // 2 + 1):
                t0 = time.perf_counter()
                orthorectify(cam, ter, photo, res=0.5, bounds=grid.bounds,
                             resampling=resampling)
                ts.append(time.perf_counter() - t0)

    glmono_runs()
    t_p, t_lut, frac = peer(photo, cam, ter, grid)
    glmono_runs()
    print(f"large: 8000x8000 ortho, 6000x4000 photo, 2000x2000 DEM\n  peer {t_p:.1f} s "
          f"(LUT {t_lut:.1f} s)", flush=True)
    for resampling, ts in times.items():
        t_gl = statistics.median(ts)
        print(f"  glmono in memory, {resampling}: median {t_gl:.2f} s of {len(ts)} runs "
              f"(min {min(ts):.2f}, max {max(ts):.2f}); ratio {t_p / t_gl:.1f}x", flush=True)
    print(f"  peak RSS {peak_mb():.0f} MB", flush=True)


if __name__ == "__main__":
    main()
