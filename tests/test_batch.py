"""glmono batch on a LocalCluster of 2 worker processes: outputs equal to the serial CLI,
a corrupt photo fails alone, a killed worker loses nothing, --resume redoes nothing."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import rasterio
from conftest import FINSE, FINSE_DSM, FINSE_GCPS, FINSE_PHOTO, run_cli
from conftest import cli_ok as cli_run
from PIL import Image

from glmono.batch import run_batch
from glmono.batch_manifest import read_manifest
from glmono.camera import Camera
from glmono.errors import ManifestError

distributed = pytest.importorskip("distributed")

FRAMES = 8  # per time-lapse group




def read_tif(path):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with rasterio.open(path) as src:
            return src.read(), src.transform, src.crs


def assert_same_raster(a, b):
    da, ta, ca = read_tif(a)
    db, tb, cb = read_tif(b)
    assert da.shape == db.shape and ta == tb and ca == cb, (a, b)
    assert np.array_equal(da, db, equal_nan=da.dtype.kind == "f"), (a, b)


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=40) as cluster, \
            Client(cluster) as c:
        yield c


def _counting_context():  # runs on each worker: count GL context creations
    from glmono.gl import context

    if not hasattr(context, "_created"):
        original = context.create_context
        context._created = 0

        def counted():
            context._created += 1
            return original()
        context.create_context = counted
    return context._created


def _created():
    from glmono.gl import context

    return context._created


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from glmono.demo import make_scene

    d = tmp_path_factory.mktemp("batch_scene")
    s = make_scene(d, image_size=(400, 272))
    img = np.asarray(Image.open(s.photo)).astype(float)
    rng = np.random.default_rng(1)
    for i in range(FRAMES):  # the time-lapse: brightness and noise change frame to frame
        frame = img * (0.75 + 0.05 * i) + rng.normal(0, 4, img.shape)
        Image.fromarray(np.clip(frame, 0, 255).astype(np.uint8)).save(d / f"frame{i}.png")
    (d / "corrupt.jpg").write_bytes(b"\xff\xd8\xff\xe0 this is not really a JPEG")
    for pan in (94.0, 96.5):  # the demo camera panned a little
        s.truth.replace(pan=pan).save(d / f"pan{pan:g}.json")
    return s


@pytest.fixture(scope="module")
def finse(tmp_path_factory):
    """A calibrated Finse camera and two time-lapse frames (None when the data is absent)."""
    if not FINSE_GCPS.exists():
        return None
    d = tmp_path_factory.mktemp("batch_finse")
    cli_run("calibrate", FINSE_GCPS, "--photo", FINSE_PHOTO, "--dem", FINSE_DSM,
            "--dem-crs", "EPSG:32632", "--no-loo", "-o", d / "camera.json")
    img = np.asarray(Image.open(FINSE_PHOTO)).astype(float)
    for i in range(2):
        Image.fromarray(np.clip(img * (0.9 + 0.2 * i), 0, 255).astype(np.uint8)).save(
            d / f"finse{i}.jpg", quality=95)
    return d


def _manifest(scene, finse, path) -> Path:
    jobs = []
    for group, resampling in (("tln", "nearest"), ("tlb", "bilinear")):
        jobs += [dict(id=f"{group}{i}", photo=f"frame{i}.png", camera="truth_camera.json",
                      products="ortho", res=20, resampling=resampling, timelapse=group)
                 for i in range(FRAMES)]
    jobs.append(dict(id="plain", photo="photo.jpg", camera="truth_camera.json",
                     products=["lut", "ortho", "viewshed", "error", "monoplot"],
                     vectors="drawn_on_photo.geojson"))
    jobs.append(dict(id="cal", photo="photo.jpg", gcps="gcps.csv", products="ortho",
                     res=25, resampling="nearest"))
    jobs += [dict(id=f"pan{p}", photo="photo.jpg", camera=f"pan{p}.json", products="ortho",
                  res=20) for p in ("94", "96.5")]
    jobs.append(dict(id="corrupt", photo="corrupt.jpg", camera="truth_camera.json",
                     products="ortho"))
    if finse is not None:
        jobs.append(dict(id="finse_cal", photo=str(FINSE_PHOTO), gcps=str(FINSE_GCPS),
                         products="ortho;viewshed", dem=str(FINSE_DSM)))
        jobs += [dict(id=f"finse_tl{i}", photo=str(finse / f"finse{i}.jpg"),
                      camera=str(finse / "camera.json"), products="ortho", timelapse="finse",
                      resampling="bilinear", dem=str(FINSE_DSM))
                 for i in range(2)]
    doc = {"defaults": {"dem": "dem.tif", "dem_crs": "EPSG:32632"}, "jobs": jobs}
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture(scope="module")
def batch_run(scene, finse, client, tmp_path_factory):
    manifest = _manifest(scene, finse, scene.folder / "manifest.json")
    jobs = read_manifest(manifest)
    assert len(jobs) >= 20
    client.run(_counting_context)
    out = tmp_path_factory.mktemp("batch_out")
    report = run_batch(jobs, out, client)
    return jobs, out, report


def rows_by(report):
    return {(r["job"], r["product"]): r for r in report.rows}


def test_batch_completes_and_equals_the_serial_cli(scene, finse, batch_run, tmp_path):
    jobs, out, report = batch_run
    rows = rows_by(report)
    failed = {k for k, r in rows.items() if r["status"] != "ok"}
    assert failed == {("corrupt", "ortho")}, [rows[k] for k in failed]
    d = scene.folder
    cam, dem = d / "truth_camera.json", d / "dem.tif"
    for group, resampling in (("tln", "nearest"), ("tlb", "bilinear")):
        for i in (0, FRAMES - 1):
            ref = tmp_path / f"{group}{i}.tif"
            cli_run("ortho", d / f"frame{i}.png", cam, "--dem", dem, "--res", 20,
                    "--resampling", resampling, "-o", ref)
            assert_same_raster(out / f"{group}{i}" / "ortho.tif", ref)  # bitwise
    cli_run("ortho", d / "photo.jpg", cam, "--dem", dem, "-o", tmp_path / "o.tif")
    assert_same_raster(out / "plain" / "ortho.tif", tmp_path / "o.tif")
    cli_run("viewshed", cam, "--dem", dem, "-o", tmp_path / "v.tif")
    assert_same_raster(out / "plain" / "viewshed.tif", tmp_path / "v.tif")
    cli_run("lut", cam, "--dem", dem, "-o", tmp_path / "l.tif")
    assert_same_raster(out / "plain" / "lut.tif", tmp_path / "l.tif")
    cli_run("error", cam, "--dem", dem, "-o", tmp_path / "e.tif")
    assert_same_raster(out / "plain" / "error.tif", tmp_path / "e.tif")
    cli_run("monoplot", cam, d / "drawn_on_photo.geojson", "--dem", dem, "-o",
            tmp_path / "m.gpkg")
    from glmono.vectorio import read_vectors

    a = read_vectors(out / "plain" / "monoplot_drawn_on_photo.gpkg").geometry
    b = read_vectors(tmp_path / "m.gpkg").geometry
    assert len(a) == len(b) == 3
    assert all(x.equals_exact(y, 1e-9) for x, y in zip(a, b, strict=True))
    cli_run("ortho", d / "photo.jpg", d / "pan96.5.json", "--dem", dem, "--res", 20, "-o",
            tmp_path / "p.tif")
    assert_same_raster(out / "pan96.5" / "ortho.tif", tmp_path / "p.tif")
    # calibrated in the batch = glmono calibrate, then glmono ortho
    cli_run("calibrate", d / "gcps.csv", "--photo", d / "photo.jpg", "--dem", dem,
            "--no-loo", "-o", tmp_path / "cal.json")
    ca, cb = Camera.load(out / "cal" / "camera.json"), Camera.load(tmp_path / "cal.json")
    np.testing.assert_array_equal(ca.to_vector(), cb.to_vector())
    cli_run("ortho", d / "photo.jpg", tmp_path / "cal.json", "--dem", dem, "--res", 25,
            "--resampling", "nearest", "-o", tmp_path / "c.tif")
    assert_same_raster(out / "cal" / "ortho.tif", tmp_path / "c.tif")
    if finse is None:
        pytest.skip(f"Finse data not found at {FINSE} (../shared/data/finse): synthetic "
                    "part passed")
    cli_run("ortho", finse / "finse1.jpg", finse / "camera.json", "--dem", FINSE_DSM,
            "--dem-crs", "EPSG:32632", "-o", tmp_path / "f.tif")
    assert_same_raster(out / "finse_tl1" / "ortho.tif", tmp_path / "f.tif")
    cli_run("ortho", FINSE_PHOTO, finse / "camera.json", "--dem", FINSE_DSM,
            "--dem-crs", "EPSG:32632", "-o", tmp_path / "fc.tif")
    assert_same_raster(out / "finse_cal" / "ortho.tif", tmp_path / "fc.tif")
    cli_run("viewshed", out / "finse_cal" / "camera.json", "--dem", FINSE_DSM, "--dem-crs",
            "EPSG:32632", "-o", tmp_path / "fv.tif")
    assert_same_raster(out / "finse_cal" / "viewshed.tif", tmp_path / "fv.tif")


def test_corrupt_photo_fails_alone_with_a_clear_message(batch_run):
    jobs, out, report = batch_run
    import csv

    with open(report.results_path, newline="") as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == len(report.rows) == sum(
        len(j.products) + ("gcps" in j.options) for j in jobs)
    bad = [r for r in table if r["status"] == "failed"]
    assert len(bad) == 1 and bad[0]["job"] == "corrupt"
    assert "corrupt.jpg: not an image" in bad[0]["error"]
    assert not (out / "corrupt" / "ortho.tif").exists()
    assert not list(out.rglob(".*.tmp-*"))
    assert all(float(r["seconds"]) >= 0 for r in table)


def test_one_gl_context_per_worker_and_caches_bounded(client, batch_run):
    from glmono.batch_tasks import cache_info

    created = client.run(_created)
    assert all(n <= 1 for n in created.values()), created  # made once, reused
    info = client.run(cache_info)
    assert all(i["context"] for i in info.values())
    assert all(i["scene"] <= 4 and i["terrain"] <= 4 for i in info.values())


def test_killed_worker_loses_and_corrupts_nothing(scene, client, tmp_path):
    d = scene.folder
    marker = tmp_path / "crash"
    jobs = [dict(id="k_plain", photo=str(d / "photo.jpg"), products="ortho", res=20,
                 _crash_once=str(marker) + "_a"),
            *[dict(id=f"k_tl{i}", photo=str(d / f"frame{i}.png"), products="ortho", res=20,
                   resampling="nearest", timelapse="k",
                   **({"_crash_once": str(marker) + "_b"} if i == 1 else {}))
              for i in range(3)]]
    manifest = tmp_path / "kill.json"
    manifest.write_text(json.dumps({"defaults": {"camera": str(d / "truth_camera.json"),
                                                 "dem": str(d / "dem.tif")}, "jobs": jobs}))
    out = tmp_path / "out"
    report = run_batch(read_manifest(manifest), out, client)
    assert [r["status"] for r in report.rows] == ["ok"] * 4, report.rows
    for suffix, job in (("_a", "k_plain"), ("_b", "k_tl1")):  # the crash happened ...
        pid = Path(str(marker) + suffix + ".crashed").read_text()
        row = rows_by(report)[(job, "ortho")]
        assert not row["worker"].endswith(":" + pid)  # ... and another process redid it
    cli_run("ortho", d / "photo.jpg", d / "truth_camera.json", "--dem", d / "dem.tif",
            "--res", 20, "-o", tmp_path / "ref.tif")
    assert_same_raster(out / "k_plain" / "ortho.tif", tmp_path / "ref.tif")
    cli_run("ortho", d / "frame1.png", d / "truth_camera.json", "--dem", d / "dem.tif",
            "--res", 20, "--resampling", "nearest", "-o", tmp_path / "ref1.tif")
    assert_same_raster(out / "k_tl1" / "ortho.tif", tmp_path / "ref1.tif")
    assert not list(out.rglob(".*.tmp-*"))  # the dead task's temporary file is gone
    client.wait_for_workers(2, timeout=60)


def test_resume_redoes_nothing_complete(scene, client, batch_run):
    jobs, out, _ = batch_run
    files = [p for p in out.rglob("*") if p.is_file() and p.name != "results.csv"]
    before = {p: p.stat().st_mtime_ns for p in files}
    report = run_batch(jobs, out, client, resume=True)
    statuses = {(r["job"], r["product"]): r["status"] for r in report.rows}
    assert statuses.pop(("corrupt", "ortho")) == "failed"  # not complete: tried again
    assert set(statuses.values()) == {"skipped"}
    assert {p: p.stat().st_mtime_ns for p in files} == before
    # a lost product and a stale temporary file: only that product is made again
    (out / "tln3" / "ortho.tif").unlink()
    stale = out / "tln4" / ".ortho.tmp-deadbeef.tif"
    stale.write_bytes(b"half written")
    report = run_batch(jobs, out, client, resume=True)
    made = {(r["job"], r["product"]) for r in report.rows if r["status"] == "ok"}
    assert made == {("tln3", "ortho")}
    assert not stale.exists()
    for p, t in before.items():
        if p.name != "ortho.tif" or p.parent.name != "tln3":
            assert p.stat().st_mtime_ns == t, p


def test_cli_on_an_existing_scheduler(scene, client, tmp_path):
    d = scene.folder
    (tmp_path / "m.csv").write_text(
        "id,photo,camera,dem,products,res\n"
        f"a,{d / 'photo.jpg'},{d / 'truth_camera.json'},{d / 'dem.tif'},viewshed,\n"
        f"b,{d / 'corrupt.jpg'},{d / 'truth_camera.json'},{d / 'dem.tif'},ortho,30\n")
    r = run_cli("batch", str(tmp_path / "m.csv"), "-o", str(tmp_path / "o"),
                "--scheduler", client.scheduler.address, "-q")
    assert r.exit_code == 1
    assert "failed: b ortho:" in r.output and "corrupt.jpg" in r.output
    assert (tmp_path / "o" / "a" / "viewshed.tif").exists()
    assert (tmp_path / "o" / "results.csv").exists()


# --------------------------------------------------------------- manifest validation

@pytest.mark.parametrize("row, message", [
    ({"products": "ortho;mosaic"}, "row 1: unknown product(s) mosaic"),
    ({"camera": "missing.json"}, "row 1: camera"),
    ({"gcps": "gcps.csv"}, "row 1: give either camera or gcps"),
    ({"bounds": "1 2 3"}, "row 1: bounds must be four numbers"),
    ({"res": "-2"}, "row 1: res must be a positive number"),
    ({"resampling": "cubic"}, "row 1: resampling must be"),
    ({"colour": "red"}, "row 1: unknown column(s) colour"),
    ({"products": "monoplot"}, "row 1: monoplot needs vectors"),
    ({"id": "a/b"}, "row 1: job id 'a/b' is not a usable folder name"),
])
def test_manifest_errors_name_the_row(scene, tmp_path, row, message):
    d = scene.folder
    job = {"photo": str(d / "photo.jpg"), "camera": str(d / "truth_camera.json"),
           "dem": str(d / "dem.tif"), "products": "ortho", **row}
    if "gcps" in row:
        job["gcps"] = str(d / "gcps.csv")
    path = tmp_path / "m.json"
    path.write_text(json.dumps([job]))
    with pytest.raises(ManifestError) as err:
        read_manifest(path)
    assert message in str(err.value) and "m.json" in str(err.value)


def test_manifest_csv_defaults_and_timelapse_checks(scene, tmp_path):
    d = scene.folder
    head = "photo,camera,dem,products,timelapse,res\n"
    ok = f"{d / 'frame0.png'},{d / 'truth_camera.json'},{d / 'dem.tif'},ortho viewshed,t,20\n"
    (tmp_path / "m.csv").write_text(head + ok)
    (job,) = read_manifest(tmp_path / "m.csv")
    assert job.id == "frame0" and job.products == ("ortho", "viewshed")
    assert job.get("resampling") == "bilinear" and job.get("res") == 20.0
    other = ok.replace("frame0", "frame1").replace(",20\n", ",10\n")
    (tmp_path / "m.csv").write_text(head + ok + other)
    with pytest.raises(ManifestError, match="row 2: time-lapse group 't': res differs"):
        read_manifest(tmp_path / "m.csv")
    (tmp_path / "m.csv").write_text(head + ok + ok)
    with pytest.raises(ManifestError, match="row 2: job id 'frame0' repeats row 1"):
        read_manifest(tmp_path / "m.csv")
    assert os.path.isabs(job.get("photo"))


def test_cli_bad_manifest_is_one_line_before_any_cluster(tmp_path):
    (tmp_path / "m.csv").write_text("photo,camera,dem,products\nx.jpg,c.json,d.tif,ortho\n")
    r = run_cli("batch", str(tmp_path / "m.csv"), "-o", str(tmp_path / "o"))
    assert r.exit_code == 1
    assert r.output.strip().splitlines() == [
        f"Error: m.csv row 1: photo {tmp_path / 'x.jpg'} not found"]
    r = run_cli("batch", str(tmp_path / "m.csv"), "-o", str(tmp_path / "o"),
                "--workers", "2", "--scheduler", "tcp://127.0.0.1:1")
    assert r.exit_code == 1 and "either --scheduler or --workers" in r.output
