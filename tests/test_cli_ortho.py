"""glmono ortho / viewshed on the command line: outputs and one-line errors."""

from __future__ import annotations

import numpy as np
import pytest
import rasterio
from conftest import run_cli as run
from ortho_truth import camera, render_photo, ridge_valley
from PIL import Image


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    ter, cam = ridge_valley(), camera()
    photo = render_photo(cam, ter)
    Image.fromarray(photo.array[..., 0]).save(d / "photo.png")
    Image.fromarray(photo.array[:100, :100, 0]).save(d / "small.png")
    (d / "notimage.png").write_text("hello")
    cam.save(d / "cam.json")
    cam.replace(tilt=60.0).save(d / "sky.json")
    prof = dict(driver="GTiff", width=ter.shape[1], height=ter.shape[0], count=1,
                dtype="float64", crs="EPSG:32632", transform=ter.transform)
    with rasterio.open(d / "dem.tif", "w", **prof) as dst:
        dst.write(ter.heights, 1)
    return d




def test_ortho_writes_a_georeferenced_rgba_like_tiff(files):
    d = files
    r = run("ortho", d / "photo.png", d / "cam.json", "--dem", d / "dem.tif", "-o",
            d / "o.tif", "--quality", d / "q.tif", "--cog", "--resampling", "area")
    assert r.exit_code == 0, r.output
    with rasterio.open(d / "o.tif") as src:
        assert src.count == 2 and src.dtypes[0] == "uint8" and src.crs.to_epsg() == 32632
        assert src.colorinterp[1].name == "alpha" and src.profile["tiled"]
        assert src.transform.a == 5.0 and (src.transform.c - 419000.0) % 5.0 == 0
        assert 0 < (src.read(2) > 0).mean() < 1
    with rasterio.open(d / "q.tif") as src:
        assert src.count == 3 and src.dtypes[0] == "float32"


def test_viewshed_and_intersect(files):
    d = files
    r = run("viewshed", d / "cam.json", "--dem", d / "dem.tif", "-o", d / "vs.tif",
            "--intersect", d / "cam.json")
    assert r.exit_code == 0, r.output
    with rasterio.open(d / "vs.tif") as src:
        v = src.read(1)
        assert src.nodata == 255 and set(np.unique(v)) <= {0, 1, 255} and (v == 1).any()


def test_sky_camera_gives_an_empty_ortho_with_a_warning(files):
    d = files
    r = run("ortho", d / "photo.png", d / "sky.json", "--dem", d / "dem.tif", "-o",
            d / "sky.tif")
    assert r.exit_code == 0, r.output
    assert "Warning" in r.output
    with rasterio.open(d / "sky.tif") as src:
        assert not src.read(src.count).any()


@pytest.mark.parametrize("case", ["res0", "resneg", "bounds", "size", "notimage", "exists",
                                  "folder"])
def test_bad_input_is_one_line_and_writes_nothing(files, case):
    d = files
    out = d / f"bad-{case}.tif"
    photo, extra = d / "photo.png", []
    if case == "res0":
        extra = ["--res", "0"]
    elif case == "resneg":
        extra = ["--res", "-2"]
    elif case == "bounds":
        extra = ["--bounds", "0", "0", "10", "10"]
    elif case == "size":
        photo = d / "small.png"
    elif case == "notimage":
        photo = d / "notimage.png"
    elif case == "exists":
        out.write_text("old")
    elif case == "folder":
        out = d / "missing" / "o.tif"
    r = run("ortho", photo, d / "cam.json", "--dem", d / "dem.tif", "-o", out, *extra)
    assert r.exit_code != 0
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: "), r.output
    assert "Traceback" not in r.output
    if case == "exists":
        assert out.read_text() == "old"
    else:
        assert not out.exists()
    assert not list(d.glob(".bad-*"))
