"""`glmono demo` end to end: every product opens with rasterio / pyogrio with a CRS, and
the recovered camera is within its reported uncertainty of the truth."""

import json

import numpy as np
import pyogrio
import pytest
import rasterio
from conftest import run_cli

from glmono.camera import PARAMETER_NAMES, Camera


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    result = run_cli("demo", str(out))
    assert result.exit_code == 0, result.output
    return out


def test_demo_products_open_with_crs(demo_dir):
    for name in ("ortho.tif", "viewshed.tif", "dem.tif", "landcover.tif"):
        with rasterio.open(demo_dir / name) as src:
            assert src.crs is not None and src.crs.to_epsg() == 32632, name
    with rasterio.open(demo_dir / "ortho.tif") as src:
        assert src.count == 4 and (src.read(4) > 0).mean() > 0.2
    with rasterio.open(demo_dir / "lut.tif") as src:
        assert "UTM zone 32N" in src.tags()["GLMONO_CRS"]
    info = pyogrio.read_info(demo_dir / "drawn_on_map.gpkg")
    assert "32632" in info["crs"] and info["features"] == 3
    for name in ("overlay.png", "calibration.png", "areas.csv", "report.json"):
        assert (demo_dir / name).stat().st_size > 0


def test_demo_camera_within_reported_uncertainty(demo_dir):
    truth = Camera.load(demo_dir / "truth_camera.json")
    cam = Camera.load(demo_dir / "camera.json")
    sigma = cam.calibration["sigma"]
    est, tru = cam.to_vector(), truth.to_vector()
    z = [abs(est[i] - tru[i]) / sigma[n] for i, n in enumerate(PARAMETER_NAMES)
         if n in sigma and sigma[n] > 0]
    assert len(z) >= 7
    assert max(z) < 3.5  # every free (and held) parameter within 3.5 sigma of the truth
    report = json.loads((demo_dir / "report.json").read_text())
    assert report["calibration"]["rmse_px"] < 1.0  # 0.5 px noise in x and y
    assert report["viewshed"]["agreement_with_truth"] > 0.98
    assert report["monoplot"]["area_rel_error_max"] < 0.02
    assert np.isfinite(report["lut"]["ground_error_median_m"])
    # the camera from its position alone: the bound (1.5 px median at 1600 x 1200)
    # at the demo's 1200 px width
    assert report["register"]["terrain_px_median"] < 1.5 * 1200 / 1600
    assert report["register"]["auto_gcps"] >= 30
    # given to 0.1 m, the position stays (the position scan, whose near view lies 223 m
    # and more away here, had moved it 2.5 m: glmono.register_position.NEAR_MEDIAN_MAX_M)
    assert report["register"]["position_error_m"] < 0.5
    assert (demo_dir / "register.png").stat().st_size > 0
    assert Camera.load(demo_dir / "camera_registered.json").calibration["method"] == "register"
