"""Label images through the commands: monoplot, ortho, area, render --drape-labels."""

import numpy as np
import pytest
import rasterio
import shapely
from conftest import run_cli as run
from PIL import Image
from rasterio.transform import from_origin
from vector_scenes import ridge, ridge_camera

from glmono.labels import label_map, label_polygons, read_label_image
from glmono.vectorio import read_vectors


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("labels")
    t = ridge()
    dem = tmp / "dem.tif"
    with rasterio.open(dem, "w", driver="GTiff", width=t.shape[1], height=t.shape[0],
                       count=1, dtype="float64", transform=from_origin(t.x0, t.y0, t.dx, t.dy),
                       crs="EPSG:32632") as dst:
        dst.write(t.heights, 1)
    cam = tmp / "cam.json"
    c = ridge_camera(crs="EPSG:32632")
    c.save(cam)
    W, H = c.image_size
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    lab = np.where(v < 40, 0, 1 + (u >= 180) + 2 * (v >= 180)).astype(np.uint8)
    img = Image.fromarray(lab, mode="P")
    img.putpalette([0, 0, 0, 255, 255, 255, 0, 140, 0, 120, 120, 120, 40, 40, 220])
    img.save(tmp / "labels.png")
    (tmp / "classes.csv").write_text("value,name\n1,snow\n2,forest\n3,scree\n4,water\n")
    return tmp, dem, cam, c, t




def test_monoplot_label_image_to_class_polygons(files):
    tmp, dem, cam, c, t = files
    out = tmp / "classes.gpkg"
    r = run("monoplot", cam, tmp / "labels.png", "--dem", dem, "--classes",
            tmp / "classes.csv", "-o", out, "--overwrite")
    assert r.exit_code == 0, r.output
    g = read_vectors(out)
    assert "32632" in g.crs and all(shapely.has_z(g.geometry))
    assert list(g.column("class")) == [1, 2, 3, 4]
    assert list(g.column("name")) == ["snow", "forest", "scree", "water"]
    assert list(g.column("colour")) == ["#ffffff", "#008c00", "#787878", "#2828dc"]
    # the same polygons and areas as the library gives
    lab = read_label_image(tmp / "labels.png", c.image_size, classes=tmp / "classes.csv")
    ref = label_polygons(label_map(c, t, lab), t)
    np.testing.assert_allclose(g.column("surface_m2"), ref.column("surface_m2"), rtol=1e-9)
    assert all(shapely.equals(a, b) for a, b in zip(g.geometry, ref.geometry, strict=True))


def test_label_ortho_keeps_classes_and_palette_and_area_agrees(files):
    tmp, dem, cam, c, t = files
    ortho = tmp / "labels_ortho.tif"
    r = run("ortho", tmp / "labels.png", cam, "--dem", dem, "-o", ortho, "--overwrite")
    assert r.exit_code == 0, r.output
    with rasterio.open(ortho) as src:
        assert src.count == 1 and src.dtypes[0] == "uint8" and src.crs.to_epsg() == 32632
        assert src.colormap(1)[2][:3] == (0, 140, 0)
        data = src.read(1, masked=True)
    lab = read_label_image(tmp / "labels.png", c.image_size, unlabelled_zero=False)
    lmap = label_map(c, t, lab)
    want = np.ma.masked_array(lab.values(lmap.codes), mask=lmap.codes == 0)
    assert data.shape == want.shape
    np.testing.assert_array_equal(data.mask, want.mask)
    np.testing.assert_array_equal(data.compressed(), want.compressed())
    assert set(np.unique(data.compressed())) == {0, 1, 2, 3, 4}  # no interpolated values
    # glmono area from the label ortho and from the class polygons
    r = run("area", ortho, "--dem", dem, "-o", tmp / "a_ortho.csv", "--overwrite")
    assert r.exit_code == 0, r.output
    r = run("area", tmp / "classes.gpkg", "--dem", dem, "--by", "class",
            "-o", tmp / "a_poly.csv", "--overwrite")
    assert r.exit_code == 0, r.output
    import csv

    a = {row["class"]: float(row["surface_m2"]) for row in
         csv.DictReader(open(tmp / "a_ortho.csv"))}
    b = {row["class"]: float(row["surface_m2"]) for row in
         csv.DictReader(open(tmp / "a_poly.csv"))}
    assert set(b) <= set(a)
    for k in b:  # the ortho counts index 0 as a class too; the polygons leave it out
        assert abs(a[k] / b[k] - 1) < 1e-9, k


def test_render_drape_labels(files):
    import shutil

    tmp, dem, cam, c, t = files
    out = tmp / "on_photo.png"
    r = run("render", cam, "--dem", dem, "--drape-labels", tmp / "labels_ortho.tif",
            "-o", out, "--overwrite")  # index 0 is a class of that ortho
    assert r.exit_code == 1 and "uses 0 as a class" in r.output and not out.exists()
    shutil.copy(tmp / "labels_ortho.tif", tmp / "map.tif")
    with rasterio.open(tmp / "map.tif", "r+") as dst:
        dst.nodata = 0
    r = run("render", cam, "--dem", dem, "--drape-labels", tmp / "map.tif", "-o", out)
    assert r.exit_code == 0, r.output
    img = Image.open(out)
    assert img.mode == "P" and img.size == c.image_size
    back = np.asarray(img)
    lab = np.asarray(Image.open(tmp / "labels.png"))
    # the ortho's classes come back where the photo labelled them
    m = (lab > 0) & (back > 0)
    assert m.sum() > 0.7 * (lab > 0).sum() and (back[m] == lab[m]).mean() > 0.97


def test_bad_label_input(files):
    tmp, dem, cam, c, t = files
    W, H = c.image_size
    Image.fromarray(np.zeros((H, W + 1), np.uint8)).save(tmp / "wide.png")
    rng = np.random.default_rng(1)
    Image.fromarray(rng.integers(0, 255, (H, W, 3), dtype=np.uint8)).save(tmp / "photo.png")
    (tmp / "bad.csv").write_text("value,name\n1,snow\n")
    for src, extra, msg in ((tmp / "wide.png", [], "361x240 pixels"),
                            (tmp / "photo.png", [], "looks like a photo"),
                            (tmp / "labels.png", ["--classes", tmp / "bad.csv"],
                             "does not match")):
        out = tmp / "bad.gpkg"
        r = run("monoplot", cam, src, "--dem", dem, "-o", out, *extra)
        assert r.exit_code == 1 and msg in r.output, r.output
        assert len(r.output.strip().splitlines()) == 1 and not out.exists()
    r = run("ortho", tmp / "labels.png", cam, "--dem", dem, "--resampling", "bilinear",
            "-o", tmp / "bad.tif")
    assert r.exit_code == 1 and "nearest" in r.output and not (tmp / "bad.tif").exists()


def test_batch_monoplots_a_label_image_like_the_cli(files):
    """A manifest row with a label image in ``vectors`` (and ``classes``): the same file
    as glmono monoplot writes (run in this process, no cluster)."""
    from glmono.batch_manifest import read_manifest
    from glmono.batch_tasks import run_product

    tmp, dem, cam, c, t = files
    (tmp / "jobs.csv").write_text("id,camera,dem,products,vectors,classes\n"
                                  f"j1,{cam},{dem},monoplot,{tmp / 'labels.png'},"
                                  f"{tmp / 'classes.csv'}\n")
    (job,) = read_manifest(tmp / "jobs.csv")
    row = run_product(job, "monoplot", str(tmp / "out"))
    assert row["status"] == "ok", row
    got = read_vectors(tmp / "out" / row["output"])
    cli_out = tmp / "cli_classes.gpkg"
    r = run("monoplot", cam, tmp / "labels.png", "--dem", dem, "--classes",
            tmp / "classes.csv", "-o", cli_out, "--overwrite")
    assert r.exit_code == 0, r.output
    want = read_vectors(cli_out)
    assert list(got.column("name")) == list(want.column("name"))
    assert all(shapely.equals(a, b) for a, b in zip(got.geometry, want.geometry, strict=True))
    np.testing.assert_allclose(got.column("surface_m2"), want.column("surface_m2"))
