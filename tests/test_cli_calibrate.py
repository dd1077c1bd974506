"""glmono calibrate from the command line: outputs, report, Finse, bad input."""

import json

import numpy as np
import pytest
from conftest import FINSE_CRS, FINSE_DSM, FINSE_GCPS, FINSE_PHOTO, assert_clean_failure, need_finse
from conftest import run_cli as run
from synthetic import scene, true_camera

from glmono.camera import Camera


def write_csv(path, gcps, extra=""):
    lines = ["id,u,v,x,y,z,use" + extra]
    for i, (u, v), (x, y, z), use in zip(gcps.ids, gcps.uv, gcps.xyz, gcps.use, strict=True):
        lines.append(f"{i},{float(u)!r},{float(v)!r},{float(x)!r},{float(y)!r},{float(z)!r},{int(use)}")
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def synthetic_csv(tmp_path):
    truth = true_camera(k3=0.0, p1=0.0, p2=0.0)
    gcps = scene(truth, 30, np.random.default_rng(11), noise_px=0.3)
    gcps = gcps.with_use(np.arange(30) >= 4)  # four check points
    return truth, write_csv(tmp_path / "gcps.csv", gcps)


def test_calibrate_writes_camera_and_report(tmp_path, synthetic_csv):
    truth, csv = synthetic_csv
    out, rep = tmp_path / "camera.json", tmp_path / "report.png"
    r = run("calibrate", csv, "--image-size", 1920, 1080, "--crs", "EPSG:32632",
            "--report", rep, "-o", out)
    assert r.exit_code == 0, r.output
    assert "RMSE" in r.output and "check points" in r.output and "check " in r.output
    cam = Camera.load(out)
    assert np.linalg.norm(cam.center - truth.center) < 1.0
    assert cam.crs == "EPSG:32632"
    doc = json.loads(out.read_text())["calibration"]
    for key in ("rmse_px", "gcps", "free", "sigma", "covariance", "covariance_params",
                "check_rmse_px", "loo_rmse_px"):
        assert key in doc
    assert sum(not g["used"] for g in doc["gcps"]) == 4
    assert rep.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # no overwrite without --overwrite; nothing changes
    before = out.read_bytes()
    r = run("calibrate", csv, "--image-size", 1920, 1080, "-o", out)
    assert r.exit_code != 0 and "--overwrite" in r.output and out.read_bytes() == before


def test_fixed_and_initial_options(tmp_path, synthetic_csv):
    truth, csv = synthetic_csv
    out = tmp_path / "c.json"
    r = run("calibrate", csv, "--image-size", 1920, 1080, "--f", 1430, "--fix", "f",
            "--position", *truth.position, "--no-loo", "-o", out)
    assert r.exit_code == 0, r.output
    cam = Camera.load(out)
    assert cam.f == 1430.0 and "f" not in cam.calibration["covariance_params"]


def test_finse_from_the_command_line(tmp_path):
    need_finse(FINSE_GCPS, FINSE_PHOTO, FINSE_DSM)
    out = tmp_path / "finse.json"
    r = run("calibrate", FINSE_GCPS, "--photo", FINSE_PHOTO, "--dem", FINSE_DSM,
            "--dem-crs", FINSE_CRS,
            "--use-all", "--robust", "--no-loo", "-o", out)
    assert r.exit_code == 0, r.output
    flagged = {line.split()[0] for line in r.output.splitlines() if "OUTLIER" in line}
    assert flagged == {"p11", "s28"}
    cam = Camera.load(out)
    assert cam.image_size == (1920, 1080) and "32632" in cam.crs


BAD = {
    "missing column": ("id,u,x,y,z\na,1,3,4,5\n", "missing column(s) v"),
    "non-numeric": ("id,u,v,x,y,z\na,1,2,3,4,5\nb,1,two,3,4,5\n", "is not a number"),
    "duplicate": ("id,u,v,x,y,z\na,1,2,3,4,5\na,5,6,7,8,9\n", "duplicate GCP id"),
    "outside": ("id,u,v,x,y,z\na,1,2,3,4,5\nb,2000,6,7,8,9\n", "outside the 1920x1080"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_tables(tmp_path, case):
    text, words = BAD[case]
    csv = tmp_path / "bad.csv"
    csv.write_text(text)
    out = tmp_path / "camera.json"
    r = run("calibrate", csv, "--image-size", 1920, 1080, "-o", out)
    assert_clean_failure(r, out, words)
    assert str(csv) in r.output


def test_too_few_and_collinear_gcps(tmp_path, synthetic_csv):
    truth, _ = synthetic_csv
    gcps = scene(truth, 3, np.random.default_rng(2))
    csv = write_csv(tmp_path / "three.csv", gcps)
    out = tmp_path / "camera.json"
    r = run("calibrate", csv, "--image-size", 1920, 1080, "--free", "pose,f", "-o", out)
    assert_clean_failure(r, out, "need at least 4 GCPs")
    rows = "".join(f"p{i},{100 + 50 * i},{200 + 20 * i},{1000 + 10 * i},{2000 + 5 * i},100\n"
                   for i in range(8))
    (tmp_path / "line.csv").write_text("id,u,v,x,y,z\n" + rows)
    r = run("calibrate", tmp_path / "line.csv", "--image-size", 1920, 1080, "-o", out)
    assert_clean_failure(r, out, "one line")


def test_missing_image_size_and_bad_photo(tmp_path, synthetic_csv):
    _, csv = synthetic_csv
    out = tmp_path / "camera.json"
    assert_clean_failure(run("calibrate", csv, "-o", out), out, "--image-size")
    bad = tmp_path / "photo.jpg"
    bad.write_text("not an image")
    assert_clean_failure(run("calibrate", csv, "--photo", bad, "-o", out), out,
                         "not a readable image")


def test_a_camera_under_a_coarse_summit_comes_back_from_the_command_line(tmp_path):
    """The summit case of tests/test_calibrate.py through --dem: a camera, exit 0, the
    warning, the terrain record, and the leave-one-out figure leading the summary."""
    import rasterio
    from rasterio.transform import from_origin
    from test_calibrate import _summit_dem

    dem, (cx, cy) = _summit_dem()
    path = tmp_path / "summit.tif"
    with rasterio.open(path, "w", driver="GTiff", width=41, height=41, count=1,
                       dtype="float64", crs=dem.crs.to_wkt(),
                       transform=from_origin(dem.x0, dem.y0, 25.0, 25.0)) as dst:
        dst.write(dem.heights, 1)
    truth = true_camera(position=(cx, cy, 2960.0), k3=0.0, p1=0.0, p2=0.0, cx=None,
                        cy=None)
    gcps = scene(truth, 20, np.random.default_rng(8), ranges=(400.0, 4000.0))
    csv = write_csv(tmp_path / "gcps.csv", gcps)
    out = tmp_path / "camera.json"
    r = run("calibrate", csv, "--image-size", 1920, 1080, "--dem", path, "-o", out)
    assert r.exit_code == 0, r.output
    assert "m under the DEM's surface" in r.output and "terrain prior acts" in r.output
    summary = next(ln for ln in r.output.splitlines() if "RMSE" in ln)
    assert summary.startswith("leave-one-out ")
    assert "lens terms k1: freed" in r.output
    doc = json.loads(out.read_text())["calibration"]
    assert doc["terrain_prior"]["active"] and abs(doc["terrain_prior"]["under_m"] - 40.0) < 0.5
    assert all(len(g["loo_residual_px"]) == 2 for g in doc["gcps"])
    assert abs(Camera.load(out).center[2] - 2960.0) < 0.05
