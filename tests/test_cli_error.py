"""glmono error: bands, NaN where no terrain, the ortho grid, the preview, bad input."""

import json
import warnings

import numpy as np
import pytest
import rasterio
from conftest import run_cli as run
from pyproj import CRS
from rasterio.errors import NotGeoreferencedWarning
from scenes import hills, hills_camera

from glmono.errormap import error_map
from glmono.lookup import compute_lut
from glmono.uncertainty import BANDS

FREE = ("x", "y", "z", "pan", "tilt", "roll", "f", "k1", "k2")
SIGMA = np.diag([0.5, 0.5, 0.3, 0.02, 0.02, 0.02, 1.0, 1e-3, 1e-3]) ** 2


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("err")
    terrain = hills(rows=200, cols=200, cell=7.5)
    dem = d / "dem.tif"
    with rasterio.open(dem, "w", driver="GTiff", width=200, height=200, count=1,
                       dtype="float64", crs=terrain.crs_wkt(),
                       transform=terrain.transform) as dst:
        dst.write(terrain.heights, 1)
    cam = hills_camera(calibration={"covariance": SIGMA.tolist(),
                                    "covariance_params": list(FREE)})
    cam_path = d / "camera.json"
    cam_path.write_text(cam.to_json())
    bare = d / "bare.json"
    bare.write_text(hills_camera().to_json())
    return d, dem, cam_path, bare, cam, terrain


def read(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        with rasterio.open(path) as src:
            return src.read(), src.descriptions, src.tags(), src.crs, src.transform




def test_photo_geometry_bands_and_nan(files):
    d, dem, cam_path, _, cam, terrain = files
    out = d / "err.tif"
    png = d / "err.png"
    r = run("error", cam_path, "--dem", dem, "-o", out, "--components", "--preview", png,
            "-q")
    assert r.exit_code == 0, r.output
    data, desc, tags, crs, _ = read(out)
    assert desc[:5] == BANDS and len(desc) == 12 and "sigma_h_camera" in desc
    assert desc[-1] == "linear_ok"
    assert data.shape == (12, 320, 480) and data.dtype == np.float32
    assert CRS.from_wkt(tags["GLMONO_CRS"]).to_epsg() == 32632 and crs is None
    lut = compute_lut(cam, terrain)
    finite = np.isfinite(data[0])
    assert not finite[~lut.hit].any()  # NaN where no terrain
    assert finite[lut.hit].mean() > 0.99
    assert (~lut.hit).mean() > 0.2  # the scene has sky
    # the file holds the library's map
    ref = error_map(cam, terrain, stride=4, components=True).band("sigma_h")
    np.testing.assert_allclose(data[0][finite], ref[finite], rtol=1e-6)
    assert np.all(data[0][finite] >= data[1][finite] * (1 - 1e-6))  # sqrt(trace) >= major
    assert png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_ortho_grid_geotiff(files):
    d, dem, cam_path, _, cam, terrain = files
    out = d / "ortho.tif"
    r = run("error", cam_path, "--dem", dem, "-o", out, "--ortho-grid", "-q")
    assert r.exit_code == 0, r.output
    data, desc, _, crs, transform = read(out)
    assert crs.to_epsg() == 32632
    assert desc == BANDS + ("linear_ok",)
    seen = np.isfinite(data[0])
    assert 0.02 < seen.mean() < 0.9
    # a seen cell's distance band is the camera-to-cell distance (to a stride's worth)
    r_, c_ = np.argwhere(seen)[len(np.argwhere(seen)) // 2]
    x, y = transform * (c_ + 0.5, r_ + 0.5)
    with rasterio.open(dem) as src:
        row, col = src.index(x, y)
        z = src.read(1)[row, col]
    dist = np.linalg.norm(np.array([x, y, z]) - cam.center)
    assert abs(data[4, r_, c_] - dist) < 0.02 * dist


def test_no_covariance(files):
    d, dem, _, bare, _, _ = files
    out = d / "bare.tif"
    r = run("error", bare, "--dem", dem, "-o", out, "--components", "camera")
    assert r.exit_code == 1 and "Error:" in r.output and "covariance" in r.output
    assert not out.exists()
    r = run("error", bare, "--dem", dem, "-o", out, "--components")
    assert r.exit_code == 0, r.output
    data, desc, *_ = read(out)
    assert np.nanmax(data[desc.index("sigma_h_camera")]) == 0.0


@pytest.mark.parametrize("extra, message", [
    (["--stride", "0"], "stride"),
    (["--pixel-sigma", "-1"], "sigma"),
    (["--components", "bogus"], "bogus"),
    (["--preview", "x.jpg"], "png"),
])
def test_bad_options(files, extra, message):
    d, dem, cam_path, *_ = files
    out = d / "bad.tif"
    r = run("error", cam_path, "--dem", dem, "-o", out, *extra)
    assert r.exit_code != 0
    line = r.output.strip().splitlines()[-1]
    assert line.startswith("Error:") and message in line.lower()
    assert not out.exists()


def test_bad_files(files, tmp_path):
    d, dem, cam_path, *_ = files
    out = tmp_path / "e.tif"
    r = run("error", tmp_path / "missing.json", "--dem", dem, "-o", out)
    assert r.exit_code == 1 and "camera file not found" in r.output and not out.exists()
    broken = tmp_path / "broken.json"
    broken.write_text(json.dumps({"glmono_camera": 1, "image_size": [10, 10]}))
    r = run("error", broken, "--dem", dem, "-o", out)
    assert r.exit_code == 1 and r.output.startswith("Error:") and not out.exists()
    r = run("error", cam_path, "--dem", tmp_path / "nodem.tif", "-o", out)
    assert r.exit_code == 1 and "DEM file not found" in r.output and not out.exists()
    r = run("error", cam_path, "--dem", dem, "-o", tmp_path / "e.png")
    assert r.exit_code == 1 and ".tif" in r.output
    out.write_text("old")
    r = run("error", cam_path, "--dem", dem, "-o", out)
    assert r.exit_code == 1 and "--overwrite" in r.output and out.read_text() == "old"
