"""Benchmark: `glmono lut` end to end against the Embree pipeline a careful user would write.

Both run as separate processes on the same files (a synthetic DEM GeoTIFF and camera), from
process start to the LUT GeoTIFF written, and their peak memory is measured the same way
(ru_maxrss of the child). The peer: read the DEM with rasterio, triangulate it (the same
triangles as glmono), rays from OpenCV's undistortPoints, Embree BVH build + trace
(embreex), float64 refinement on the hit triangle, the same 3-band float64 TIFF written.

    .venv/bin/python benchmarks/bench_lut.py            # 6000x4000 photo, 2000x2000 DEM
    .venv/bin/python benchmarks/bench_lut.py --small    # 1500x1000 photo, 500x500 DEM

Prints times and ratios; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))


def make_inputs(folder: Path, photo: tuple[int, int], cells: int):
    import rasterio
    from rasterio.transform import from_origin
    from scenes import UTM32, X0, Y0, hills, hills_camera

    cell = 3000.0 / cells * 2.5
    terrain = hills(cells, cells, cell)
    dem = folder / "dem.tif"
    with rasterio.open(dem, "w", driver="GTiff", width=cells, height=cells, count=1,
                       dtype="float32", crs=UTM32.to_wkt(),
                       transform=from_origin(terrain.x0, terrain.y0, cell, cell)) as dst:
        dst.write(terrain.heights.astype("float32"), 1)
    W, H = photo
    span = cells * cell
    cam = hills_camera(image_size=(W, H), f=0.8 * W,
                       position=(X0 + 0.5 * span, Y0 - 0.05 * span, 1300.0))
    cam_path = folder / "camera.json"
    cam.save(cam_path)
    return dem, cam_path


_MEASURE = ("import resource, subprocess, sys, time; t = time.perf_counter(); "
            "r = subprocess.run(sys.argv[1:]); w = time.perf_counter() - t; "
            "m = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss; "
            "print('MEASURE', w, m, file=sys.stderr); sys.exit(r.returncode)")


def run_child(args) -> tuple[float, float, str]:
    """Run a command in a fresh wrapper; (wall s, peak RSS MB of that command, stdout)."""
    res = subprocess.run([sys.executable, "-c", _MEASURE, *args], capture_output=True,
                         text=True)
    if res.returncode != 0:
        raise SystemExit(f"{args[0]} failed:\n{res.stdout}\n{res.stderr}")
    line = [x for x in res.stderr.splitlines() if x.startswith("MEASURE")][-1].split()
    return float(line[1]), float(line[2]) / 1024.0, res.stdout


def peer(dem_path: str, cam_path: str, out_path: str) -> None:
    """The Embree + OpenCV + numpy pipeline (run in its own process)."""
    import cv2
    import rasterio
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh

    stages = {}
    t = time.perf_counter()
    from glmono.camera import Camera  # only for reading the JSON and R
    from glmono.dem import load_dem

    cam = Camera.load(cam_path)
    terrain = load_dem(dem_path)
    verts, faces, _ = terrain.mesh()
    C = cam.center
    app = verts.copy()
    app[:, 2] = cam.apparent_height(verts)
    rel = (app - C).astype(np.float32)
    stages["read+mesh"] = time.perf_counter() - t
    t = time.perf_counter()
    W, H = cam.image_size
    v, u = np.mgrid[0:H, 0:W].astype(np.float32)
    pts = np.stack([u.ravel(), v.ravel()], 1).reshape(-1, 1, 2)
    dist = np.array([cam.k1, cam.k2, cam.p1, cam.p2, cam.k3])
    und = cv2.undistortPoints(pts, cam.K, dist, None, None, None,
                                  (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-12))
    und = und.reshape(-1, 2).astype(np.float64)
    d = np.column_stack([und, np.ones(len(und))]) @ cam.R
    stages["rays"] = time.perf_counter() - t
    t = time.perf_counter()
    scene = rtcs.EmbreeScene()
    TriangleMesh(scene, rel, faces.astype(np.int32))
    prim = scene.run(np.zeros((len(d), 3), np.float32), d.astype(np.float32))
    stages["build+trace"] = time.perf_counter() - t
    t = time.perf_counter()
    hit = prim >= 0
    tri = rel[faces[prim[hit]]].astype(np.float64)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    tt = np.einsum("ij,ij->i", n, tri[:, 0]) / np.einsum("ij,ij->i", n, d[hit])
    p = tt[:, None] * d[hit] + C
    p[:, 2] += cam.curvature_coefficient * ((p[:, 0] - C[0]) ** 2 + (p[:, 1] - C[1]) ** 2)
    out = np.full((H * W, 3), np.nan)
    out[hit] = p
    stages["refine"] = time.perf_counter() - t
    t = time.perf_counter()
    with rasterio.open(out_path, "w", driver="GTiff", width=W, height=H, count=3,
                       dtype="float64", tiled=True, compress="deflate", predictor=3,
                       BIGTIFF="IF_SAFER") as dst:
        dst.write(np.ascontiguousarray(out.reshape(H, W, 3).transpose(2, 0, 1)))
    stages["write"] = time.perf_counter() - t
    print(json.dumps(stages))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--small", action="store_true")
    ap.add_argument("--peer", nargs=3, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.peer:
        peer(*a.peer)
        return
    photo, cells = ((1500, 1000), 500) if a.small else ((6000, 4000), 2000)
    py = sys.executable
    glmono = str(Path(py).with_name("glmono"))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        dem, cam = make_inputs(tmp, photo, cells)
        print(f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.system()}; "
              f"photo {photo[0]}x{photo[1]}, DEM {cells}x{cells} "
              f"({2 * (cells - 1) ** 2 / 1e6:.1f} M triangles)")
        t_gl, mem_gl, _ = run_child([glmono, "lut", str(cam), "--dem", str(dem), "-o",
                                     str(tmp / "gl.tif"), "-q"])
        t_peer, mem_peer, out = run_child([py, __file__, "--peer", str(dem), str(cam),
                                           str(tmp / "peer.tif")])
        stages = json.loads(out.strip().splitlines()[-1])
        import rasterio

        with rasterio.open(tmp / "gl.tif") as a_, rasterio.open(tmp / "peer.tif") as b_:
            ga, pb = a_.read(), b_.read()
        both = np.isfinite(ga[0]) & np.isfinite(pb[0])
        err = np.linalg.norm((ga - pb)[:, both], axis=0)
        agree = np.mean(np.isfinite(ga[0]) == np.isfinite(pb[0]))
        lut_mb = photo[0] * photo[1] * 24 / 2 ** 20
    print(f"glmono lut end to end: {t_gl:.2f} s, peak RSS {mem_gl:.0f} MB "
          f"(float64 XYZ LUT itself {lut_mb:.0f} MB)")
    print(f"Embree pipeline end to end: {t_peer:.2f} s "
          + ", ".join(f"{k} {v:.2f} s" for k, v in stages.items()))
    print(f"ratio glmono / Embree pipeline: {t_gl / t_peer:.3f}  (goal <= 0.25)")
    print(f"ratio glmono / Embree build+trace alone: {t_gl / stages['build+trace']:.3f}")
    print(f"agreement: hit/no-hit {100 * agree:.3f} %, |dXYZ| median {np.median(err):.2e} m, "
          f"99th pct {np.percentile(err, 99):.2e} m")
    print(f"peak RSS: glmono {mem_gl:.0f} MB, Embree pipeline {mem_peer:.0f} MB")


if __name__ == "__main__":
    main()
