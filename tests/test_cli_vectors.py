"""The vector commands end to end: outputs, notices and one-line errors."""

import numpy as np
import pytest
import rasterio
import shapely
from conftest import run_cli as run
from rasterio.transform import from_origin
from vector_scenes import ridge, ridge_camera

from glmono.vectorio import Layer, read_vectors, write_vectors


@pytest.fixture
def files(tmp_path):
    t = ridge()
    dem = tmp_path / "dem.tif"
    with rasterio.open(dem, "w", driver="GTiff", width=t.shape[1], height=t.shape[0],
                       count=1, dtype="float64", transform=from_origin(t.x0, t.y0, t.dx, t.dy)
                       ) as dst:  # no CRS, as the Finse file
        dst.write(t.heights, 1)
    cam = tmp_path / "cam.json"
    ridge_camera(crs="EPSG:32632").save(cam)
    photo = tmp_path / "photo.gpkg"
    write_vectors(photo, Layer(np.array([shapely.box(60.5, 150.5, 300.5, 220.5),
                                         shapely.LineString([(180.3, 60.2), (181.7, 200.5)])],
                                        dtype=object),
                               ["cls"], [np.array(["meadow", "path"], dtype=object)]))
    return tmp_path, dem, cam, photo




def test_monoplot_project_transfer_area(files):
    tmp, dem, cam, photo = files
    out = tmp / "ground.gpkg"
    r = run("monoplot", cam, photo, "--dem", dem, "--dem-crs", "EPSG:32632", "-o", out)
    assert r.exit_code == 0, r.output
    assert "split" in r.output  # the line crosses the ridge
    g = read_vectors(out)
    assert "32632" in g.crs and all(shapely.has_z(g.geometry))
    assert list(g.column("cls")) == ["meadow", "path"]
    back = tmp / "back.geojson"
    r = run("project", cam, out, "--dem", dem, "--dem-crs", "EPSG:32632", "-o", back)
    assert r.exit_code == 0, r.output
    assert len(read_vectors(back)) == 2
    r = run("transfer", cam, cam, photo, "--dem", dem, "--dem-crs", "EPSG:32632",
            "-o", tmp / "b.geojson")
    assert r.exit_code == 0, r.output
    r = run("transfer", cam, cam, photo, "--dem", dem, "--dem-crs", "EPSG:32632",
            "-o", tmp / "b.shp")  # mixed lines and polygons: a clear error
    assert r.exit_code == 1 and "shapefile" in r.output and not (tmp / "b.shp").exists()
    r = run("area", out, "--dem", dem, "--dem-crs", "EPSG:32632", "--by", "cls",
            "-o", tmp / "a.csv")
    assert r.exit_code == 0, r.output
    assert "meadow" in (tmp / "a.csv").read_text()


@pytest.fixture
def photo_png(files):
    from PIL import Image

    tmp = files[0]
    Image.fromarray(np.zeros((240, 360, 3), dtype=np.uint8)).save(tmp / "photo.png")
    return tmp / "photo.png"


def test_project_overlay(files, photo_png):
    tmp, dem, cam, photo = files
    r = run("monoplot", cam, photo, "--dem", dem, "--dem-crs", "EPSG:32632", "-o",
            tmp / "g.gpkg")
    r = run("project", cam, tmp / "g.gpkg", "--dem", dem, "--dem-crs", "EPSG:32632",
            "-o", tmp / "p.gpkg", "--overlay", photo_png, "--by", "cls")
    assert r.exit_code == 0, r.output
    assert (tmp / "p.png").stat().st_size > 1000


@pytest.mark.parametrize("case", ["unreadable", "field", "exists", "folder"])
def test_bad_input_is_one_line(files, case):
    tmp, dem, cam, photo = files
    args = ["monoplot", cam, photo, "--dem", dem, "--dem-crs", "EPSG:32632", "-o",
            tmp / "o.gpkg"]
    if case == "unreadable":
        bad = tmp / "bad.gpkg"
        bad.write_text("not a vector file")
        args[2] = bad
    elif case == "field":
        args = ["area", photo, "--dem", dem, "--dem-crs", "EPSG:32632", "--by", "nope",
                "-o", tmp / "o.csv"]
    elif case == "exists":
        (tmp / "o.gpkg").write_text("old")
    else:
        args[-1] = tmp / "missing" / "o.gpkg"
    r = run(*args)
    assert r.exit_code == 1
    lines = [x for x in r.output.splitlines() if x.startswith("Error:")]
    assert len(lines) == 1 and "Traceback" not in r.output
    if case == "exists":
        assert (tmp / "o.gpkg").read_text() == "old"
    else:
        assert not (tmp / "o.gpkg").exists() and not (tmp / "o.csv").exists()


def test_empty_input_gives_empty_output_and_notice(files):
    tmp, dem, cam, _ = files
    empty = tmp / "empty.geojson"
    write_vectors(empty, Layer(np.array([], dtype=object), geometry_type="Polygon"))
    r = run("monoplot", cam, empty, "--dem", dem, "--dem-crs", "EPSG:32632",
            "-o", tmp / "e.gpkg")
    assert r.exit_code == 0, r.output
    assert "empty" in r.output and len(read_vectors(tmp / "e.gpkg")) == 0

