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
from conftest import assert_clean_failure, run_cli, write_dem
from PIL import Image
from scenes import hills, hills_camera

#: commands that take a DEM and a camera, with the output extension each writes
DEM_COMMANDS = ["lut", "render", "ortho", "viewshed", "monoplot", "error", "calibrate"]
CAMERA_COMMANDS = ["lut", "render", "ortho", "viewshed", "monoplot", "error"]
OUT_EXT = {"lut": ".tif", "render": ".png", "ortho": ".tif", "viewshed": ".tif",
           "monoplot": ".gpkg", "error": ".tif", "calibrate": ".json"}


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
    assert_clean_failure(run_cli(*command_args(cmd, inputs, out, dem=dem)), out, dem.name,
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


def write_bad_camera(inputs, tmp_path, case):
    """(path, expected words) of tmp_path/badcam.json made bad as ``case`` says (a key of
    CAMERA_CASES, "not_json", or "missing_file": not written)."""
    cam = tmp_path / "badcam.json"
    if case == "not_json":
        cam.write_text("{'pan': 3")
        return cam, "JSON"
    if case == "missing_file":
        return cam, "not found"
    edit, expect = CAMERA_CASES[case]
    doc = _camera_doc(inputs)
    edit(doc)
    cam.write_text(json.dumps(doc))  # NaN is written as the JSON extension NaN
    return cam, expect


@pytest.mark.parametrize("case", sorted(CAMERA_CASES) + ["not_json", "missing_file"])
@pytest.mark.parametrize("cmd", CAMERA_COMMANDS)
def test_bad_camera(inputs, tmp_path, cmd, case):
    cam, expect = write_bad_camera(inputs, tmp_path, case)
    out = out_path(tmp_path, cmd)
    assert_clean_failure(run_cli(*command_args(cmd, inputs, out, camera=cam)), out,
                         "badcam.json", expect)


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
    assert_clean_failure(run_cli(*command_args(cmd, inputs, out, photo=photo)), out, "badphoto.png",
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
    assert_clean_failure(run_cli(*command_args("calibrate", inputs, out, gcps=gcps)), out,
                         "badgcps.csv", expect)


def test_missing_gcp_file(inputs, tmp_path):
    out = out_path(tmp_path, "calibrate")
    gcps = tmp_path / "nogcps.csv"
    assert_clean_failure(run_cli(*command_args("calibrate", inputs, out, gcps=gcps)), out,
                         "nogcps.csv", "not found")


# ------------------------------------------------------------------------- bad options
@pytest.mark.parametrize("cmd", ["lut", "render", "ortho", "viewshed", "monoplot", "error"])
def test_negative_max_distance(inputs, tmp_path, cmd):
    out = out_path(tmp_path, cmd)
    assert_clean_failure(run_cli(*command_args(cmd, inputs, out, extra=["--max-distance", "-5"])),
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
    assert_clean_failure(run_cli(*command_args("ortho", inputs, out, extra=extra)), out, expect)


def test_bad_lut_memory_limit(inputs, tmp_path):
    out = out_path(tmp_path, "lut")
    assert_clean_failure(run_cli(*command_args("lut", inputs, out, extra=["--memory-limit", "0"])),
                         out, "--memory-limit")


# ------------------------------------------------------------------------- outputs
@pytest.mark.parametrize("cmd", DEM_COMMANDS)
def test_output_folder_missing(inputs, tmp_path, cmd):
    out = tmp_path / "nodir" / f"out{OUT_EXT[cmd]}"
    assert_clean_failure(run_cli(*command_args(cmd, inputs, out)), out, "does not exist")


@pytest.mark.parametrize("cmd", DEM_COMMANDS)
def test_existing_output_without_overwrite(inputs, tmp_path, cmd):
    out = out_path(tmp_path, cmd)
    out.write_bytes(b"old")
    result = run_cli(*command_args(cmd, inputs, out))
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
    result = run_cli(*command_args(cmd, inputs, out, camera=sky))
    assert result.exit_code == 0, result.output
    assert "Warning" in result.output
    assert out.exists()


# ------------------------------------------------------------------------- vector commands
#: project, transfer and area, each with the output extension it writes
VECTOR_COMMANDS = ["project", "transfer", "area"]
VEC_EXT = {"project": ".gpkg", "transfer": ".gpkg", "area": ".csv"}


@pytest.fixture(scope="module")
def world(inputs):
    """World-space vectors in the DEM's CRS: a line and a polygon over seen ground, with a
    ``cls`` field; plus the same layer without a CRS, and a viewshed mask."""
    import shapely

    from glmono.vectorio import Layer, write_vectors
    from glmono.viewshed import viewshed

    d = inputs["dir"]
    pts = [tuple(float(c) for c in r.split(",")[3:5]) for r in inputs["gcp_rows"]]
    line = shapely.LineString(pts[:4])
    poly = shapely.MultiPoint(pts).convex_hull
    geoms = np.array([line, poly], dtype=object)
    cols = [np.array(["a", "b"], dtype=object)]
    crs = rasterio.crs.CRS.from_epsg(32632).to_wkt()
    files = {"lines": d / "world.gpkg", "polys": d / "world_poly.gpkg",
             "nocrs": d / "world_nocrs.gpkg",
             "utm_geojson": d / "world_utm.geojson", "mask": d / "mask.tif"}
    write_vectors(files["lines"], Layer(geoms, ["cls"], cols, crs, "Unknown"))
    write_vectors(files["polys"], Layer(geoms[1:], ["cls"], [cols[0][1:]], crs, "Polygon"))
    write_vectors(files["nocrs"], Layer(geoms, ["cls"], cols, None, "Unknown"))
    write_vectors(files["utm_geojson"], Layer(geoms, ["cls"], cols, None, "Unknown"))
    try:
        vs = viewshed(inputs["cam"], inputs["terrain"])
        seen = np.asarray(getattr(vs, "seen", vs), dtype="uint8")
    except Exception:  # noqa: BLE001 - any mask will do; its content is not tested
        seen = np.ones(inputs["terrain"].shape, dtype="uint8")
    t = inputs["terrain"]
    with rasterio.open(files["mask"], "w", driver="GTiff", width=t.shape[1],
                       height=t.shape[0], count=1, dtype="uint8", crs="EPSG:32632",
                       transform=rasterio.transform.from_origin(t.x0, t.y0, t.dx,
                                                                t.dy)) as dst:
        dst.write(seen.reshape(t.shape), 1)
    return files


def vector_args(cmd, f, w, out, vectors=None, dem=None, camera=None, extra=()):
    dem = dem or f["dem"]
    camera = camera or f["camera"]
    base = {
        "project": ["project", camera, vectors or w["lines"], "--dem", dem],
        "transfer": ["transfer", camera, camera, vectors or f["vectors"], "--dem", dem],
        "area": ["area", vectors or w["polys"], "--dem", dem],
    }[cmd]
    return [*base, "-o", out, *extra]


def vec_out(tmp_path, cmd):
    return tmp_path / f"out{VEC_EXT[cmd]}"


@pytest.mark.parametrize("cmd", VECTOR_COMMANDS)
def test_vector_commands_good_inputs_succeed(inputs, world, tmp_path, cmd):
    out = vec_out(tmp_path, cmd)
    result = run_cli(*vector_args(cmd, inputs, world, out))
    assert result.exit_code == 0, result.output
    assert out.exists()


@pytest.mark.parametrize("case", ["not_a_vector", "empty", "missing"])
@pytest.mark.parametrize("cmd", VECTOR_COMMANDS)
def test_bad_vector_file(inputs, world, tmp_path, cmd, case):
    bad = tmp_path / "badvec.geojson"
    expect = "not"
    if case == "not_a_vector":
        bad.write_text("this is not a vector file\n")
    elif case == "empty":
        bad.write_bytes(b"")
    elif case == "missing":
        expect = "not found"
    out = vec_out(tmp_path, cmd)
    result = run_cli(*vector_args(cmd, inputs, world, out, vectors=bad))
    assert_clean_failure(result, out, "badvec.geojson", expect)


def test_project_vectors_without_crs_assume_the_dems(inputs, world, tmp_path):
    """Documented (to_crs): a world layer with no CRS is taken to be in the DEM's CRS,
    with a warning; the result is the same as with the CRS given."""
    from glmono.vectorio import read_vectors

    out = tmp_path / "nocrs.gpkg"
    result = run_cli(*vector_args("project", inputs, world, out, vectors=world["nocrs"]))
    assert result.exit_code == 0, result.output
    assert "Warning: " in result.output and "no CRS" in result.output
    ref = tmp_path / "ref.gpkg"
    assert run_cli(*vector_args("project", inputs, world, ref)).exit_code == 0
    a, b = read_vectors(out), read_vectors(ref)
    assert len(a) == len(b) > 0
    for ga, gb in zip(a.geometry, b.geometry, strict=True):
        assert ga.equals_exact(gb, 1e-6)


@pytest.mark.parametrize("cmd", ["project", "area"])
def test_geojson_of_projected_coordinates_without_crs(inputs, world, tmp_path, cmd):
    """A GeoJSON without a 'crs' member is WGS 84 by its rules; UTM coordinates in it are
    refused in one line (not transformed into garbage)."""
    out = vec_out(tmp_path, cmd)
    result = run_cli(*vector_args(cmd, inputs, world, out, vectors=world["utm_geojson"]))
    assert_clean_failure(result, out, "world_utm.geojson", "WGS 84", "CRS")


@pytest.mark.parametrize("cmd", VECTOR_COMMANDS)
def test_vector_output_folder_missing(inputs, world, tmp_path, cmd):
    out = tmp_path / "nodir" / f"out{VEC_EXT[cmd]}"
    assert_clean_failure(run_cli(*vector_args(cmd, inputs, world, out)), out, "does not exist")


@pytest.mark.parametrize("cmd", VECTOR_COMMANDS)
def test_vector_existing_output_without_overwrite(inputs, world, tmp_path, cmd):
    out = vec_out(tmp_path, cmd)
    out.write_bytes(b"old")
    result = run_cli(*vector_args(cmd, inputs, world, out))
    assert result.exit_code != 0
    lines = [x for x in result.output.strip().splitlines() if x.strip()]
    assert len(lines) == 1 and "--overwrite" in lines[0], result.output
    assert out.read_bytes() == b"old"
    assert not list(tmp_path.glob(".out.tmp-*"))


@pytest.mark.parametrize("cmd", ["project", "transfer"])
def test_vector_output_bad_extension(inputs, world, tmp_path, cmd):
    out = tmp_path / "out.txt"
    assert_clean_failure(run_cli(*vector_args(cmd, inputs, world, out)), out, "out.txt")


def test_area_unknown_by_field(inputs, world, tmp_path):
    out = vec_out(tmp_path, "area")
    result = run_cli(*vector_args("area", inputs, world, out, extra=["--by", "nope"]))
    assert_clean_failure(result, out, "nope", "cls")


def test_project_unknown_by_field(inputs, world, tmp_path):
    out = vec_out(tmp_path, "project")
    result = run_cli(*vector_args("project", inputs, world, out,
                             extra=["--overlay", inputs["photo"], "--by", "nope"]))
    assert_clean_failure(result, out, "nope")
    assert not (tmp_path / "out.png").exists()


@pytest.mark.parametrize("case", ["missing", "not_a_raster", "empty", "truncated"])
def test_area_bad_mask(inputs, world, tmp_path, case):
    mask = tmp_path / "badmask.tif"
    expect = "not found" if case == "missing" else "badmask.tif"
    if case == "not_a_raster":
        mask.write_text("hello\n")
    elif case == "empty":
        mask.write_bytes(b"")
    elif case == "truncated":
        data = world["mask"].read_bytes()
        mask.write_bytes(data[: len(data) // 2])
    out = vec_out(tmp_path, "area")
    result = run_cli(*vector_args("area", inputs, world, out, extra=["--mask", mask]))
    assert_clean_failure(result, out, "badmask.tif", expect)


@pytest.mark.parametrize("kind", ["missing", "not_a_raster", "no_crs"])
@pytest.mark.parametrize("cmd", VECTOR_COMMANDS)
def test_vector_bad_dem(inputs, world, tmp_path, cmd, kind):
    dem = _bad_dem(kind, inputs, tmp_path)
    out = vec_out(tmp_path, cmd)
    assert_clean_failure(run_cli(*vector_args(cmd, inputs, world, out, dem=dem)), out, dem.name,
                         DEM_CASES[kind])


@pytest.mark.parametrize("case", ["missing_key", "not_json", "missing_file"])
@pytest.mark.parametrize("cmd", ["project", "transfer"])
def test_vector_bad_camera(inputs, world, tmp_path, cmd, case):
    cam, expect = write_bad_camera(inputs, tmp_path, case)
    out = vec_out(tmp_path, cmd)
    assert_clean_failure(run_cli(*vector_args(cmd, inputs, world, out, camera=cam)), out,
                         "badcam.json", expect)
