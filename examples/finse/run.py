"""The glmono workflow on the real Finse webcam data (Norway, 24 May 2019).

    .venv/bin/python examples/finse/run.py [DATA_FOLDER] [OUTPUT_FOLDER]

DATA_FOLDER defaults to ../shared/data/finse (the photo, the DSM without CRS, 45 GCPs,
the measured camera position and the original tool's orthophoto; see its README for the
source and licence). OUTPUT_FOLDER defaults to ./finse-out. Every step is the glmono
command a user would type (printed as it runs); the figures quoted in glmono's README
come from this script.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DEFAULT_DATA = HERE.parents[1] / ".." / "shared" / "data" / "finse"


def main(data: Path, out: Path) -> dict:
    import rasterio

    from glmono.camera import Camera
    from glmono.cli.demo import run_cli

    out.mkdir(parents=True, exist_ok=True)
    photo = data / "2019-05-24_12-00_ori.jpg"
    dsm = data / "time_lapse_finse_DSM_midfilled.tif"
    gcps = data / "GCPs_pointagev4.csv"
    measured = np.array(_numbers((data / "camera_pos").read_text())[:3])
    dem = ["--dem", dsm, "--dem-crs", "EPSG:32632"]
    summary: dict = {}

    def step(*args):
        print("glmono", " ".join(str(a) for a in args), flush=True)
        t = time.perf_counter()
        run_cli([*args, "--overwrite", "-q"])
        return time.perf_counter() - t

    # 1) calibration with the default settings and no initial values (42 points, 3 checks)
    t = step("calibrate", gcps, "--photo", photo, *dem, "--report", out / "calibration.png",
             "-o", out / "camera.json")
    cam = Camera.load(out / "camera.json")
    cal = cam.calibration
    checks = {g["id"]: float(np.hypot(*g["residual_px"])) for g in cal["gcps"] if g["check"]}
    d = cam.center - measured
    summary["calibration"] = {
        "rmse_px": cal["rmse_px"], "loo_rmse_px": cal.get("loo_rmse_px"),
        "check_residuals_px": checks, "f_px": cam.f, "k1": cam.k1, "k2": cam.k2,
        "position_error_m": float(np.linalg.norm(d)), "height_error_m": float(d[2]),
        "seconds": round(t, 2)}
    # 2) all 45 points with --robust: the outliers are named
    step("calibrate", gcps, "--photo", photo, *dem, "--use-all", "--robust", "--no-loo",
         "-o", out / "camera_robust.json")
    robust = Camera.load(out / "camera_robust.json").calibration
    summary["robust_outliers"] = [g["id"] for g in robust["gcps"] if g.get("outlier")]
    # 3) alignment check, LUT, 1 m ortho, ortho on the DSM grid, viewshed, vectors
    step("render", out / "camera.json", *dem, "--photo", photo, "--gcps", gcps,
         "-o", out / "overlay.png")
    step("lut", out / "camera.json", *dem, "-o", out / "lut.npz")
    summary["ortho_1m_seconds"] = round(step("ortho", photo, out / "camera.json", *dem,
                                             "--res", "1", "-o", out / "ortho_1m.tif"), 2)
    step("ortho", photo, out / "camera.json", *dem, "-o", out / "ortho_4m.tif")
    step("viewshed", out / "camera.json", *dem, "-o", out / "viewshed.tif")
    step("monoplot", out / "camera.json", HERE / "drawn_on_photo.geojson", *dem,
         "-o", out / "drawn_on_map.gpkg")
    # 4) against the original tool's orthophoto on the same 4 m grid
    summary["vs_original_tool"] = compare_with_peer(out / "ortho_4m.tif",
                                                    data / "FinseRoof_2019-05-24_12-00.tif",
                                                    cam.center)
    with rasterio.open(out / "ortho_1m.tif") as src:
        summary["ortho_1m_size"] = [src.width, src.height]
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    return summary


def _numbers(text: str) -> list[float]:
    """The numbers in a text, in order (camera_pos has a label before them)."""
    import re

    return [float(m) for m in re.findall(r"[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?", text)]


def compare_with_peer(ours: Path, peer: Path, camera_xyz) -> dict:
    """Cells both orthos cover and their colour difference, on the peer's grid, overall
    and by horizontal distance from the camera."""
    import rasterio
    from rasterio.warp import Resampling, reproject

    with rasterio.open(peer) as p:
        pb = p.read().astype(float)
        p_transform, p_crs = p.transform, p.crs
        shape = (p.height, p.width)
    with rasterio.open(ours) as o:
        mine = np.zeros((o.count, *shape))
        for b in range(o.count):
            reproject(o.read(b + 1), mine[b], src_transform=o.transform, src_crs=o.crs,
                      dst_transform=p_transform, dst_crs=p_crs, dst_nodata=0,
                      resampling=Resampling.nearest)
    ours_seen = mine[-1] > 0
    peer_seen = np.any(pb[:3] > 0, axis=0)
    both = ours_seen & peer_seen
    diff = np.abs(mine[:3] - pb[:3]).mean(axis=0)
    rows, cols = np.mgrid[0:shape[0], 0:shape[1]]
    x = p_transform.c + (cols + 0.5) * p_transform.a
    y = p_transform.f + (rows + 0.5) * p_transform.e
    dist = np.hypot(x - camera_xyz[0], y - camera_xyz[1])
    by_distance = {}
    for lo, hi in ((0, 250), (250, 1000), (1000, 1e9)):
        sel = both & (dist >= lo) & (dist < hi)
        key = f"{lo}-{hi:.0f} m" if hi < 1e9 else f"> {lo} m"
        by_distance[key] = {"cells": int(sel.sum()),
                            "mean_abs_dn": float(diff[sel].mean()) if sel.any() else None}
    hidden = peer_seen & ~ours_seen
    return {"cells_ours": int(ours_seen.sum()), "cells_peer": int(peer_seen.sum()),
            "cells_both": int(both.sum()),
            "peer_cells_we_call_hidden": int(hidden.sum()),
            "median_distance_of_those_m": float(np.median(dist[hidden])) if hidden.any()
            else None,
            "mean_abs_colour_difference_dn": float(diff[both].mean()) if both.any()
            else None,
            "by_distance": by_distance}


if __name__ == "__main__":
    data = Path(sys.argv[1]) if len(sys.argv) > 1 else DEFAULT_DATA
    out = Path(sys.argv[2]) if len(sys.argv) > 2 else Path("finse-out")
    if not (data / "GCPs_pointagev4.csv").exists():
        sys.exit(f"Finse data not found in {data} (give its folder as the first argument)")
    main(data, out)
