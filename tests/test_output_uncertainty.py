"""Uncertainty attached to outputs: calibrate's per-GCP ground checks with a DEM and
monoplot --sigma, against the library functions and the geometry they report on."""


import numpy as np
import pytest
import shapely
from conftest import run_cli

from glmono.camera import Camera
from glmono.dem import load_dem
from glmono.demo import make_scene
from glmono.lookup import pixel_to_world
from glmono.uncertainty import ground_sigma_at
from glmono.vectorio import read_vectors


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    folder = tmp_path_factory.mktemp("outputs")
    scene = make_scene(folder, image_size=(600, 400), n_gcps=24)
    out = folder / "camera.json"
    res = run_cli("calibrate", str(scene.gcps), "--photo", str(scene.photo),
                  "--dem", str(scene.dem), "--no-loo", "-o", str(out))
    assert res.exit_code == 0, res.output
    return scene, out, res.output


def test_calibrate_reports_ground_checks_per_gcp(calibrated):
    scene, out, text = calibrated
    assert "on DEM m" in text and "sigma m" in text
    cam = Camera.load(out)
    entries = cam.calibration["gcps"]
    assert all("landing_m" in e and "ground_sigma_m" in e for e in entries)
    # landing: where each measured pixel's ray meets the DEM, against the GCP itself
    import csv

    rows = list(csv.DictReader(open(scene.gcps)))
    uv = np.array([[float(r["u"]), float(r["v"])] for r in rows])
    xyz = np.array([[float(r["x"]), float(r["y"]), float(r["z"])] for r in rows])
    pts = pixel_to_world(cam, load_dem(scene.dem), uv)  # the file's float32 heights
    expect = np.linalg.norm(pts[:, :3] - xyz, axis=1)
    got = np.array([e["landing_m"] for e in entries], dtype=float)
    np.testing.assert_allclose(got, expect, rtol=1e-6, atol=1e-6)
    sig = np.array([e["ground_sigma_m"] for e in entries], dtype=float)
    assert np.all(sig > 0)
    # 0.5 px noise on GCPs that are exact points of the DEM: the landing distances are of
    # the order of the expected error (median within a factor 4 of the median sigma)
    assert 0.25 < np.median(got) / np.median(sig) < 4


def test_monoplot_sigma_fields(calibrated, tmp_path):
    scene, camfile, _ = calibrated
    out = tmp_path / "mapped.gpkg"
    res = run_cli("monoplot", str(camfile), str(scene.drawn), "--dem",
                  str(scene.dem), "--sigma", "-o", str(out))
    assert res.exit_code == 0, res.output
    layer = read_vectors(out)
    med, top = layer.column("sigma_h_med_m"), layer.column("sigma_h_max_m")
    assert np.all(np.isfinite(med)) and np.all(top >= med) and np.all(med > 0)
    drawn = read_vectors(scene.drawn)
    cam = Camera.load(camfile)
    uv = shapely.get_coordinates(drawn.geometry[0])
    ref = ground_sigma_at(cam, load_dem(scene.dem), uv, pixel_sigma=1.0).sigma_h
    assert med[0] == pytest.approx(np.nanmedian(ref), rel=1e-9)
    assert top[0] == pytest.approx(np.nanmax(ref), rel=1e-9)
