"""glmono lut / render from the command line: outputs, Finse DSM, bad input."""

import json

import numpy as np
import pytest
import rasterio
from conftest import FINSE_CRS, FINSE_DSM, assert_clean_failure, need_finse, write_dem
from conftest import run_cli as run
from scenes import hills, hills_camera

from glmono.lookup import compute_lut, read_lut


@pytest.fixture
def scene(tmp_path):
    terrain = hills(150, 150, 10.0)
    cam = hills_camera(image_size=(160, 120), f=130.0)
    dem = tmp_path / "dem.tif"
    write_dem(dem, terrain)
    campath = tmp_path / "camera.json"
    cam.save(campath)
    return tmp_path, dem, campath, cam, terrain


@pytest.mark.parametrize("ext", ["tif", "npz"])
def test_lut_command_writes_exact_lut(scene, ext):
    tmp, dem, campath, cam, terrain = scene
    out = tmp / f"lut.{ext}"
    result = run("lut", campath, "--dem", dem, "-o", out, "-q")
    assert result.exit_code == 0, result.output
    lut = read_lut(out)
    # the DEM was stored as float32: compare with the LUT over the same rounded heights
    terrain32 = type(terrain)(terrain.heights.astype("float32").astype(float), terrain.x0,
                              terrain.y0, terrain.dx, terrain.dy, terrain.crs)
    ref = compute_lut(cam, terrain32)
    np.testing.assert_array_equal(np.isnan(lut.x), np.isnan(ref.x))
    ok = lut.hit if ext == "npz" else np.isfinite(lut.x)
    assert np.abs(lut.xyz[ok] - ref.xyz[ok]).max() < 1e-6
    with rasterio.open(out) if ext == "tif" else np.load(out) as f:
        crs = f.tags()["GLMONO_CRS"] if ext == "tif" else str(f["crs"])
    assert "UTM zone 32N" in crs


def test_render_command(scene):
    tmp, dem, campath, cam, terrain = scene
    out = tmp / "view.png"
    result = run("render", campath, "--dem", dem, "-o", out, "-q")
    assert result.exit_code == 0, result.output
    from PIL import Image

    img = np.asarray(Image.open(out))
    assert img.shape == (120, 160, 3)
    lut = compute_lut(cam, terrain)
    # terrain pixels are shaded grey-ish, sky pixels are the blue sky gradient
    sky = ~lut.hit
    assert (img[sky][:, 2] > img[sky][:, 0]).all()


def test_existing_output_needs_overwrite(scene):
    tmp, dem, campath, cam, terrain = scene
    out = tmp / "lut.npz"
    out.write_text("old")
    result = run("lut", campath, "--dem", dem, "-o", out)
    assert result.exit_code != 0 and "--overwrite" in result.output
    assert out.read_text() == "old"
    result = run("lut", campath, "--dem", dem, "-o", out, "--overwrite", "-q")
    assert result.exit_code == 0


def test_bad_inputs(scene):
    tmp, dem, campath, cam, terrain = scene
    out = tmp / "lut.tif"
    assert_clean_failure(run("lut", campath, "--dem", tmp / "missing.tif", "-o", out),
                         out, "missing.tif", "not found")
    junk = tmp / "junk.tif"
    junk.write_bytes(b"this is not a raster")
    assert_clean_failure(run("lut", campath, "--dem", junk, "-o", out), out, "junk.tif")
    nocrs = tmp / "nocrs.tif"
    write_dem(nocrs, terrain, crs=False)
    assert_clean_failure(run("lut", campath, "--dem", nocrs, "-o", out), out, "--dem-crs")
    allnd = tmp / "allnodata.tif"
    write_dem(allnd, type(terrain)(np.full(terrain.shape, -9999.0), terrain.x0, terrain.y0,
                                   terrain.dx, terrain.dy, terrain.crs), nodata=-9999)
    assert_clean_failure(run("lut", campath, "--dem", allnd, "-o", out), out, "nodata")
    doc = json.loads(campath.read_text())
    del doc["pan"], doc["opencv"]
    badcam = tmp / "badcam.json"
    badcam.write_text(json.dumps(doc))
    assert_clean_failure(run("lut", badcam, "--dem", dem, "-o", out), out, "badcam.json",
                         "pan")
    doc = json.loads(campath.read_text())
    doc["position"][2] = 500.0
    del doc["opencv"]
    under = tmp / "under.json"
    under.write_text(json.dumps(doc))
    assert_clean_failure(run("lut", under, "--dem", dem, "-o", out), out, "under the terrain")
    assert_clean_failure(run("lut", campath, "--dem", dem, "-o", tmp / "nodir" / "x.tif"),
                         tmp / "nodir" / "x.tif", "does not exist")
    assert_clean_failure(run("lut", campath, "--dem", dem, "-o", tmp / "x.png"),
                         tmp / "x.png", ".npz")


def test_camera_looking_at_the_sky_succeeds_with_a_warning(scene):
    tmp, dem, campath, cam, terrain = scene
    sky = tmp / "sky.json"
    cam.replace(tilt=60.0).save(sky)
    out = tmp / "sky.npz"
    result = run("lut", sky, "--dem", dem, "-o", out)
    assert result.exit_code == 0, result.output
    assert "no pixel" in result.output
    assert not read_lut(out).hit.any()


@pytest.mark.finse
def test_finse_dsm_loads_with_dem_crs():
    dsm = FINSE_DSM
    need_finse(dsm)
    from glmono.dem import load_dem
    from glmono.errors import DemError

    with pytest.raises(DemError, match="has no CRS") as err:
        load_dem(dsm)
    assert err.value.input == "dem_crs" and "--" not in str(err.value)
    terrain = load_dem(dsm, dem_crs=FINSE_CRS)
    assert terrain.shape == (686, 595)
    assert terrain.dx == pytest.approx(4.0) and terrain.crs.to_epsg() == 32632
    # the camera's roof cell: the DSM holds the building (1214.23 m, DESIGN/issue facts)
    z = terrain.height_at(np.array([419169.2]), np.array([6718421.3]))[0]
    assert 1205 < z < 1220
