"""Bad input everywhere: every command fails with one line naming the problem, exit != 0,
no traceback, and no output (nor temporary) file left behind.

One small synthetic scene (a 150x150 DEM, a 160x120 camera, a photo, GCPs and a photo-space
vector file) is built once per module; each case breaks one input of one command.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import rasterio
from click.testing import CliRunner
from PIL import Image
from scenes import hills, hills_camera
from test_cli_core import write_dem

from glmono.cli.main import cli

#: commands that take a DEM and a camera, with the output extension each writes
DEM_COMMANDS = ["lut", "render", "ortho", "viewshed", "monoplot", "error", "calibrate"]
CAMERA_COMMANDS = ["lut", "render", "ortho", "viewshed", "monoplot", "error"]
OUT_EXT = {"lut": ".tif", "render": ".png", "ortho": ".tif", "viewshed": ".tif",
           "monoplot": ".gpkg", "error": ".tif", "calibrate": ".json"}


def run(args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def assert_clean_failure(result, out_path, *words):
    """Exit != 0, no traceback, ONE error line holding ``words`` (warnings printed before
    it allowed), and neither the output nor a temporary file of it left behind."""
    assert result.exit_code != 0, result.output
    text = result.output.strip()
    assert "Traceback" not in text
    lines = [x for x in text.splitlines() if x.strip() and not x.startswith("Warning: ")]
    assert len(lines) == 1, text
    assert lines[0].startswith("Error: "), text
    for w in words:
        assert w in lines[0], lines[0]
    assert not out_path.exists()
    assert not list(out_path.parent.glob(f".{out_path.stem}.tmp-*"))


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Good inputs: dem, camera, photo, gcps, vectors (paths in a dict)."""
    from glmono.lookup import compute_lut

    d = tmp_path_factory.mktemp("inputs")
    terrain = hills(150, 150, 10.0)
    cam = hills_camera(image_size=(160, 120), f=130.0)
    files = {"dir": d, "terrain": terrain, "cam": cam}
    files["dem"] = d / "dem.tif"
    write_dem(files["dem"], terrain)
    files["camera"] = d / "camera.json"
    cam.save(files["camera"])
    rng = np.random.default_rng(0)
    files["photo"] = d / "photo.png"
    Image.fromarray(rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)).save(files["photo"])
    lut = compute_lut(cam, terrain)
    rows = []
    for i, (v, u) in enumerate([(r, c) for r in (40, 60, 80, 100) for c in (20, 60, 100, 140)]):
        if lut.hit[v, u]:
            x, y, z = lut.xyz[v, u]
            rows.append(f"p{i},{u},{v},{x:.3f},{y:.3f},{z:.3f}")
    assert len(rows) >= 8
    files["gcp_rows"] = rows
    files["gcps"] = d / "gcps.csv"
    files["gcps"].write_text("id,u,v,x,y,z\n" + "\n".join(rows) + "\n")
    files["vectors"] = d / "lines.geojson"
    files["vectors"].write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": "a"},
         "geometry": {"type": "LineString", "coordinates": [[30, 80], [130, 90]]}}]}))
    return files


def command_args(cmd, f, out, dem=None, camera=None, photo=None, gcps=None, extra=()):
    dem = dem or f["dem"]
    camera = camera or f["camera"]
    photo = photo or f["photo"]
    gcps = gcps or f["gcps"]
    base = {
        "lut": ["lut", camera, "--dem", dem],
        "render": ["render", camera, "--dem", dem, "--photo", photo],
        "ortho": ["ortho", photo, camera, "--dem", dem],
        "viewshed": ["viewshed", camera, "--dem", dem],
        "monoplot": ["monoplot", camera, f["vectors"], "--dem", dem],
        "error": ["error", camera, "--dem", dem],
        "calibrate": ["calibrate", gcps, "--photo", photo, "--dem", dem, "--no-loo"],
    }[cmd]
    return [*base, "-o", out, *extra]


def out_path(tmp_path, cmd):
    return tmp_path / f"out{OUT_EXT[cmd]}"


# ------------------------------------------------------------------------- bad DEMs
def _bad_dem(kind, f, d):
    terrain = f["terrain"]
    if kind == "missing":
        return d / "missing_dem.tif"
    p = d / f"{kind}.tif"
    if kind == "empty":
        p.write_bytes(b"")
    elif kind == "not_a_raster":
        p.write_text("x,y,z\n1,2,3\n")
    elif kind == "truncated":
        full = d / "full.tif"
        rows, cols = terrain.shape
        with rasterio.open(full, "w", driver="GTiff", width=cols, height=rows, count=1,
                           dtype="float32", crs="EPSG:32632", compress="deflate",
                           transform=rasterio.transform.from_origin(
                               terrain.x0, terrain.y0, terrain.dx, terrain.dy)) as dst:
            dst.write(terrain.heights.astype("float32"), 1)
        data = full.read_bytes()
        p.write_bytes(data[: len(data) // 2])
    elif kind == "all_nodata":
        write_dem(p, type(terrain)(np.full(terrain.shape, -9999.0), terrain.x0, terrain.y0,
                                   terrain.dx, terrain.dy, terrain.crs), nodata=-9999)
    elif kind == "no_crs":
        write_dem(p, terrain, crs=False)
    return p


DEM_CASES = {"missing": "not found", "empty": "DEM", "not_a_raster": "DEM",
             "truncated": "DEM", "all_nodata": "nodata", "no_crs": "--dem-crs"}


@pytest.mark.parametrize("kind", sorted(DEM_CASES))
@pytest.mark.parametrize("cmd", DEM_COMMANDS)
def test_bad_dem(inputs, tmp_path, cmd, kind):
    dem = _bad_dem(kind, inputs, tmp_path)
    out = out_path(tmp_path, cmd)
    assert_clean_failure(run(command_args(cmd, inputs, out, dem=dem)), out, dem.name,
                         DEM_CASES[kind])


# ------------------------------------------------------------------------- bad cameras
def _camera_doc(f):
    doc = json.loads(f["camera"].read_text())
    doc.pop("opencv", None)
    return doc


CAMERA_CASES = {
    "missing_key": (lambda doc: doc.pop("pan"), "pan"),
    "invalid_value": (lambda doc: doc.__setitem__("f", "long"), "'f'"),
    "nan_value": (lambda doc: doc.__setitem__("tilt", math.nan), "tilt"),
    "negative_focal": (lambda doc: doc.__setitem__("f", -10.0), "focal"),
    "bad_image_size": (lambda doc: doc.__setitem__("image_size", [160]), "image_size"),
    "under_terrain": (lambda doc: doc["position"].__setitem__(2, 500.0), "under the terrain"),
}


@pytest.mark.parametrize("case", sorted(CAMERA_CASES) + ["not_json", "missing_file"])
@pytest.mark.parametrize("cmd", CAMERA_COMMANDS)
def test_bad_camera(inputs, tmp_path, cmd, case):
    cam = tmp_path / "badcam.json"
    word = "badcam.json"
    if case == "not_json":
        cam.write_text("{'pan': 3")
        expect = "JSON"
    elif case == "missing_file":
        expect = "not found"
    else:
        edit, expect = CAMERA_CASES[case]
        doc = _camera_doc(inputs)
        edit(doc)
        cam.write_text(json.dumps(doc))  # NaN is written as the JSON extension NaN
    out = out_path(tmp_path, cmd)
    assert_clean_failure(run(command_args(cmd, inputs, out, camera=cam)), out, word, expect)


# ------------------------------------------------------------------------- bad photos
@pytest.mark.parametrize("case", ["not_an_image", "wrong_size", "missing"])
@pytest.mark.parametrize("cmd", ["ortho", "render", "calibrate"])
def test_bad_photo(inputs, tmp_path, cmd, case):
    photo = tmp_path / "badphoto.png"
    expect = {"not_an_image": "not", "wrong_size": "image_size", "missing": "not found"}[case]
    if case == "not_an_image":
        photo.write_text("hello")
    elif case == "wrong_size":
        if cmd == "calibrate":
            pytest.skip("calibrate takes the image size from the photo")
        Image.fromarray(np.zeros((100, 160, 3), np.uint8)).save(photo)
    out = out_path(tmp_path, cmd)
    assert_clean_failure(run(command_args(cmd, inputs, out, photo=photo)), out, "badphoto.png",
                         expect)


# ------------------------------------------------------------------------- bad GCPs
def _gcp_case(case, rows):
    header = "id,u,v,x,y,z"
    if case == "missing_columns":
        # no v column (z may be missing: it is then taken from the DEM)
        cut = [",".join(c for i, c in enumerate(r.split(",")) if i != 2) for r in rows]
        return "id,u,x,y,z\n" + "\n".join(cut), "missing column"
    if case == "non_numeric":
        # a decimal comma typed by hand (quoted, so the row keeps its cell count)
        bad = rows[:2] + ['p9,"12,5",' + ",".join(rows[2].split(",")[2:])] + rows[3:]
        return header + "\n" + "\n".join(bad), "number"
    if case == "duplicate_ids":
        dup = [rows[0], rows[1].replace(rows[1].split(",")[0], rows[0].split(",")[0], 1)]
        return header + "\n" + "\n".join(dup + rows[2:]), "duplicate"
    if case == "too_few":
        return header + "\n" + "\n".join(rows[:3]), "GCP"
    if case == "collinear":
        pts = []
        for i, r in enumerate(rows[:8]):
            _, _, _, x, y, z = r.split(",")
            pts.append(f"c{i},{10 + 15 * i},{20 + 10 * i},{x},{y},{z}")
        return header + "\n" + "\n".join(pts), "line"
    if case == "outside_image":
        first = rows[0].split(",")
        first[1] = "900"
        return header + "\n" + "\n".join([",".join(first)] + rows[1:]), "outside"
    if case == "empty":
        return "", "GCP"
    raise AssertionError(case)


GCP_CASES = ["missing_columns", "non_numeric", "duplicate_ids", "too_few", "collinear",
             "outside_image", "empty"]


@pytest.mark.parametrize("case", GCP_CASES)
def test_bad_gcps(inputs, tmp_path, case):
    text, expect = _gcp_case(case, inputs["gcp_rows"])
    gcps = tmp_path / "badgcps.csv"
    gcps.write_text(text)
    out = out_path(tmp_path, "calibrate")
    assert_clean_failure(run(command_args("calibrate", inputs, out, gcps=gcps)), out,
                         "badgcps.csv", expect)


def test_missing_gcp_file(inputs, tmp_path):
    out = out_path(tmp_path, "calibrate")
    gcps = tmp_path / "nogcps.csv"
    assert_clean_failure(run(command_args("calibrate", inputs, out, gcps=gcps)), out,
                         "nogcps.csv", "not found")


# ------------------------------------------------------------------------- bad options
@pytest.mark.parametrize("cmd", ["lut", "render", "ortho", "viewshed", "monoplot", "error"])
def test_negative_max_distance(inputs, tmp_path, cmd):
    out = out_path(tmp_path, cmd)
    assert_clean_failure(run(command_args(cmd, inputs, out, extra=["--max-distance", "-5"])),
                         out, "--max-distance")


@pytest.mark.parametrize("extra, expect", [
    (["--res", "-2"], "--res"),
    (["--res", "0"], "--res"),
    (["--bounds", "0", "0", "10", "10"], "outside"),
    (["--bounds", "419500", "6718000", "419000", "6718500"], "--bounds"),
    (["--memory-limit", "-1"], "--memory-limit"),
])
def test_bad_ortho_options(inputs, tmp_path, extra, expect):
    out = out_path(tmp_path, "ortho")
    assert_clean_failure(run(command_args("ortho", inputs, out, extra=extra)), out, expect)


def test_bad_lut_memory_limit(inputs, tmp_path):
    out = out_path(tmp_path, "lut")
    assert_clean_failure(run(command_args("lut", inputs, out, extra=["--memory-limit", "0"])),
                         out, "--memory-limit")


# ------------------------------------------------------------------------- outputs
@pytest.mark.parametrize("cmd", DEM_COMMANDS)
def test_output_folder_missing(inputs, tmp_path, cmd):
    out = tmp_path / "nodir" / f"out{OUT_EXT[cmd]}"
    assert_clean_failure(run(command_args(cmd, inputs, out)), out, "does not exist")


@pytest.mark.parametrize("cmd", DEM_COMMANDS)
def test_existing_output_without_overwrite(inputs, tmp_path, cmd):
    out = out_path(tmp_path, cmd)
    out.write_bytes(b"old")
    result = run(command_args(cmd, inputs, out))
    assert result.exit_code != 0
    lines = [x for x in result.output.strip().splitlines() if x.strip()]
    assert len(lines) == 1 and "--overwrite" in lines[0], result.output
    assert out.read_bytes() == b"old"
    assert not list(tmp_path.glob(".out.tmp-*"))


# ------------------------------------------------------------------------- empty but valid
@pytest.mark.parametrize("cmd", ["lut", "render", "ortho", "viewshed", "error"])
def test_camera_looking_at_the_sky_succeeds_with_a_warning(inputs, tmp_path, cmd):
    sky = tmp_path / "sky.json"
    inputs["cam"].replace(tilt=60.0).save(sky)
    out = out_path(tmp_path, cmd)
    result = run(command_args(cmd, inputs, out, camera=sky))
    assert result.exit_code == 0, result.output
    assert "Warning" in result.output
    assert out.exists()
