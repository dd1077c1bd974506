"""The data quirks real field sets come with (issue 17's hidden sets: an arctic
time-lapse camera, a tidewater glacier, a glaciology camera with a surveyed position):
a DEM that does not cover the camera, nodata over the sea (declared, 0, or an
undeclared void code), polar CRSs with GCPs in longitude/latitude, and GCP tables as
spreadsheets write them. Each gives the right answer (against the scene's truth) or one
clear error.

The scene: a fjord in a polar CRS, sea as nodata, a glacier on the far shore; the
camera stands on the near shore, 300 m beside a DEM clipped to the far side.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest
from conftest import assert_clean_failure, run_cli, write_dem
from pyproj import CRS, Transformer

from glmono.camera import Camera
from glmono.errors import GcpError, InputError
from glmono.terrain import Terrain

X0, Y0 = -200000.0, -2100000.0  # EPSG:3413 (NSIDC polar stereographic north), Greenland
CELL = 20.0


def fjord(crs="EPSG:3413", rows=150, cols=100) -> Terrain:
    """The far shore: land rising west of x0 + 1 km, sea (NaN) east of it."""
    xs = X0 + (np.arange(cols) + 0.5) * CELL
    ys = Y0 - (np.arange(rows) + 0.5) * CELL
    X, Y = np.meshgrid(xs, ys)
    d = X0 + 1000.0 - X  # metres inland
    z = 40.0 + 0.1 * d + 25.0 * np.sin((Y - Y0) / 400.0) * np.cos((X - X0) / 300.0)
    return Terrain(np.where(d > 0, z, np.nan), X0, Y0, CELL, CELL, CRS.from_user_input(crs),
                   "fjord")


def shore_camera(crs="EPSG:3413") -> Camera:
    """On the near shore, 300 m east of the DEM's edge, looking west across the fjord."""
    return Camera(image_size=(640, 480), position=(X0 + cols_m() + 300.0, Y0 - 1500.0, 12.0),
                  pan=268.0, tilt=-3.0, roll=0.5, f=600.0, k1=-0.04, crs=crs)


def cols_m() -> float:
    return 100 * CELL


def gcps_of(cam: Camera, terrain: Terrain, n=16, seed=0):
    """(ids, uv, xyz): exact GCPs on the far shore's DEM surface (the rays of pixels
    in the lower half of the frame's terrain band, hit by an independent Embree ray
    caster), and three on the waterline at sea level (z 0)."""
    from scenes import reference_lut

    rng = np.random.default_rng(seed)
    W, H = cam.image_size
    uv = np.column_stack([rng.uniform(20, W - 20, 400), rng.uniform(200, 300, 400)])
    hit = reference_lut(cam, terrain, uv)
    ok = np.flatnonzero(np.isfinite(hit[:, 0]))[:n]
    sea = np.column_stack([np.full(3, X0 + 995.0), Y0 - 1500.0 + np.array(
        [-300.0, 0.0, 300.0]), np.zeros(3)])
    xyz = np.vstack([hit[ok, :3], sea])
    ids = [f"g{i + 1}" for i in range(len(ok))] + ["s1", "s2", "s3"]
    return ids, cam.project(xyz), xyz


def write_csv(path, ids, uv, xyz, digits=9):
    with open(path, "w") as fh:
        fh.write("id,u,v,x,y,z\n")
        for i, a, b in zip(ids, uv, xyz, strict=True):
            fh.write(f"{i},{a[0]:.6f},{a[1]:.6f},{b[0]:.{digits}f},{b[1]:.{digits}f},"
                     f"{b[2]:.4f}\n")
    return path


@pytest.fixture(scope="module")
def polar(tmp_path_factory):
    """(folder, truth, dem path): the fjord DEM in EPSG:3413 with sea = nodata -9999,
    the GCPs in EPSG:4326 (lon/lat, 9 decimals: ~1 cm) in gcps_ll.csv."""
    tmp = tmp_path_factory.mktemp("polar")
    terrain, cam = fjord(), shore_camera()
    ids, uv, xyz = gcps_of(cam, terrain)
    dem = tmp / "dem3413.tif"
    write_dem(dem, terrain, crs="EPSG:3413", nodata=-9999.0)
    lon, lat = Transformer.from_crs("EPSG:3413", "EPSG:4326", always_xy=True).transform(
        xyz[:, 0], xyz[:, 1])
    write_csv(tmp / "gcps_ll.csv", ids, uv, np.column_stack([lon, lat, xyz[:, 2]]))
    write_csv(tmp / "gcps_latlon.csv", ids, uv, np.column_stack([lat, lon, xyz[:, 2]]))
    write_csv(tmp / "gcps_3413.csv", ids, uv, xyz, digits=3)
    return tmp, cam, dem


def test_polar_dem_beside_the_camera_and_lonlat_gcps(polar):
    """A DEM in EPSG:3413 that stops 300 m short of the camera, GCPs in EPSG:4326 on
    the far shore and at sea level: the camera comes back at the truth (pan from grid
    north of EPSG:3413, DESIGN.md), the terrain prior off (no DEM under the camera)."""
    from glmono.workflow import calibrate_from_files

    tmp, truth, dem = polar
    done = calibrate_from_files(tmp / "gcps_ll.csv", size=truth.image_size, dem=dem,
                                gcp_crs="EPSG:4326", loo=False, ground_checks=False)
    cam = done.camera
    assert CRS.from_user_input(cam.crs).to_epsg() == 3413
    np.testing.assert_allclose(cam.position, truth.position, atol=0.05)  # exact GCPs
    assert abs(cam.pan - truth.pan) < 1e-3 and abs(cam.tilt - truth.tilt) < 1e-3
    assert abs(cam.f - truth.f) < 0.05
    assert cam.calibration["terrain_prior"]["on_dem"] is False
    # grid north of EPSG:3413 is true north turned by the meridian convergence, the
    # longitude's distance from -45 deg: ~ -5.4 deg here, so a true-north pan would fail
    from pyproj import Proj

    from glmono.report import true_north_offset

    lon, lat = Transformer.from_crs("EPSG:3413", "EPSG:4326", always_xy=True).transform(
        *truth.position[:2])
    assert abs(lon + 45.0) > 4.0
    # the table's true-north azimuth: pan + the convergence pyproj's factors give
    gamma = Proj("EPSG:3413").get_factors(lon, lat).meridian_convergence
    assert abs(true_north_offset(cam) - gamma) < 1e-3 and abs(gamma + 5.3) < 0.3


def test_gcp_crs_mixups_are_one_clear_error(polar):
    """lat/lon order, lon/lat without their CRS, and GCPs in the wrong projected CRS (far
    from the DEM) each get one error naming the GCPs' CRS, before any fit (on the old
    code: "the GCPs lie (nearly) on one line in the world", or a fitted camera and then
    "the camera does not look at this DEM")."""
    from glmono.workflow import calibrate_from_files

    tmp, truth, dem = polar
    size = truth.image_size
    for gcps, kw, words in [
        ("gcps_latlon.csv", dict(gcp_crs="EPSG:4326"), "x must be the longitude"),
        ("gcps_ll.csv", {}, "look like longitude and latitude"),
        ("gcps_3413.csv", dict(gcp_crs="EPSG:32624"), "from the DEM"),
    ]:
        with pytest.raises(GcpError, match=words) as err:
            calibrate_from_files(tmp / gcps, size=size, dem=dem, loo=False,
                                 ground_checks=False, **kw)
        assert err.value.input == "gcp_crs"
    out = tmp / "cam.json"
    r = run_cli("calibrate", tmp / "gcps_latlon.csv", "--gcp-crs", "EPSG:4326", "--dem", dem,
                "--image-size", *size, "-o", out)
    assert_clean_failure(r, out, "--gcp-crs", "longitude")


def test_cli_calibrate_and_ortho_in_a_polar_crs(polar, tmp_path):
    """End to end through the CLI: calibrate (GCPs in lon/lat, --gcp-crs), then an
    orthophoto on the 3413 DEM beside the camera: its CRS is EPSG:3413 and it covers
    the far shore's cells the camera sees (an independent visibility check: the GCP
    cells are opaque)."""
    import rasterio
    from PIL import Image

    tmp, truth, dem = polar
    cam_path = tmp_path / "cam.json"
    r = run_cli("calibrate", tmp / "gcps_ll.csv", "--gcp-crs", "EPSG:4326", "--dem", dem,
                "--image-size", *truth.image_size, "--no-loo", "-q", "-o", cam_path)
    assert r.exit_code == 0, r.output
    assert "terrain: the camera stands off the DEM" in r.output
    assert "pan is from grid north of EPSG:3413; from true north" in r.output
    cam = Camera.load(cam_path)
    np.testing.assert_allclose(cam.position, truth.position, atol=0.05)
    photo = tmp_path / "photo.png"
    Image.fromarray(np.full((480, 640, 3), 180, np.uint8)).save(photo)
    out = tmp_path / "ortho.tif"
    r = run_cli("ortho", photo, cam_path, "--dem", dem, "-q", "-o", out)
    assert r.exit_code == 0, r.output
    with rasterio.open(out) as src:
        assert src.crs.to_epsg() == 3413
        alpha = src.read(src.count)
        xy = np.loadtxt(tmp / "gcps_3413.csv", delimiter=",", skiprows=1,
                        usecols=(3, 4))[:-3]
        rows, cols = rasterio.transform.rowcol(src.transform, xy[:, 0], xy[:, 1])
    assert (alpha[rows, cols] > 0).mean() >= 0.9  # the GCP cells are seen


@pytest.mark.parametrize("code,dtype", [(-9999.0, "float32"), (-32768.0, "int16")])
def test_undeclared_void_codes_are_missing_data(tmp_path, caplog, code, dtype):
    """A DEM whose sea is -9999 (or -32768 in an int16 file) with no nodata declared: the
    same holes as the declared file, in every reader (whole, window sampler, level of
    detail), with one warning naming the value; so too another void code in a file that
    declares one. On the old code the sea was a pit 9,999 m
    deep: the LUT of a shore camera saw it in 60 % of the pixels instead of 5 %."""
    import glmono.dem as dem_mod
    from glmono.dem import DemSampler, load_dem

    terrain = fjord()
    if dtype == "int16":  # whole metres, as SRTM
        terrain = Terrain(np.round(terrain.heights), X0, Y0, CELL, CELL, terrain.crs, "fjord")
    declared, bare = tmp_path / "declared.tif", tmp_path / "bare.tif"
    write_dem(declared, terrain, crs="EPSG:3413", nodata=code, dtype=dtype)
    _write_bare(bare, terrain, code, dtype)
    dem_mod._suspects_warned.clear()
    with caplog.at_level(logging.WARNING, logger="glmono"):
        a, b = load_dem(declared), load_dem(bare)
    np.testing.assert_array_equal(a.heights, b.heights)  # NaN where the sea is
    assert np.isnan(b.heights).sum() == np.isnan(terrain.heights).sum() > 1000
    notes = [r.getMessage() for r in caplog.records if "void code" in r.getMessage()]
    assert len(notes) == 1 and f"{code:g}" in notes[0]
    sea = (np.array([X0 + 1500.0]), np.array([Y0 - 800.0]))
    assert np.isnan(DemSampler(bare).height_at(*sea)).all()
    np.testing.assert_array_equal(load_dem(bare, lod_factor=2).heights,
                                  load_dem(declared, lod_factor=2).heights)
    # a mosaic that declares one void code and holds another in part of the sea
    mixed = terrain.heights.copy()
    mixed[:40][np.isnan(mixed[:40])] = -32768.0 if code != -32768.0 else -9999.0
    path = tmp_path / "mixed.tif"
    write_dem(path, Terrain(mixed, X0, Y0, CELL, CELL, terrain.crs, "m"), crs="EPSG:3413",
              nodata=code, dtype=dtype)
    np.testing.assert_array_equal(load_dem(path).heights, a.heights)


def _write_bare(path, terrain, code, dtype):
    """The DEM with its holes written as ``code`` and no nodata declared."""
    import rasterio
    from rasterio.transform import from_origin

    h = np.where(np.isfinite(terrain.heights), terrain.heights, code).astype(dtype)
    with rasterio.open(path, "w", driver="GTiff", width=h.shape[1], height=h.shape[0],
                       count=1, dtype=dtype, crs=terrain.crs.to_wkt(),
                       transform=from_origin(X0, Y0, CELL, CELL)) as dst:
        dst.write(h, 1)


def test_register_position_beside_the_dem(polar):
    """register's position 300 m beside the DEM: taken when its Z is given (the DEM the
    camera looks at is there; on the old code: "outside the DEM"); without Z one error
    asking for it; far away (a CRS mix-up) the CRS error."""
    from glmono.workflow import register_position

    tmp, truth, dem = polar
    x, y, z = truth.position
    xyz, terrain = register_position(None, dem, position=(x, y, z), photo_size=(640, 480),
                                     memory_limit=None)
    np.testing.assert_allclose(xyz, truth.position)
    assert terrain.bounds[2] < x and np.isfinite(terrain.heights).any()
    with pytest.raises(InputError, match="give Z") as err:
        register_position(None, dem, position=(x, y), photo_size=(640, 480))
    assert err.value.input == "position"
    with pytest.raises(InputError, match="check its CRS"):
        register_position(None, dem, position=(x + 50000.0, y, z), photo_size=(640, 480))


# ------------------------------------------------------------------ GCP tables as written
PLAIN = "id,u,v,x,y,z\ng1,584.5,802.25,500827.5,8694178.125,229.75\ng2,12,30,500900,8694100,0\n"


@pytest.mark.parametrize("variant", ["semicolon_decimal_comma", "bom_crlf_extra", "utf16",
                                     "cp1252", "upper_case", "comment", "tab",
                                     "use_words"])
def test_gcp_tables_as_spreadsheets_write_them(tmp_path, variant):
    """The same two GCPs written as spreadsheets and field loggers do: ';' between cells
    with decimal commas (a European locale), a UTF-8 byte-order mark with CRLF line ends
    and extra columns (a note holding a comma), UTF-16 ("Unicode text"), Windows
    code page 1252 (an id with 'ø'), upper-case names, a comment line above the header,
    tabs, TRUE/False in the use column. Each reads as the plain table (ids aside). The
    old code refused all but the BOM/CRLF/extra-column and tab files."""
    from glmono.gcps import read_gcps

    ref = read_gcps(_write(tmp_path / "plain.csv", PLAIN.encode()))
    text, enc = PLAIN, "utf-8"
    if variant == "semicolon_decimal_comma":
        text = PLAIN.replace(",", ";").replace(".", ",")
    elif variant == "bom_crlf_extra":
        lines = PLAIN.splitlines()
        text = "\r\n".join([lines[0] + ",note,date"] + [ln + ',"front, west",2021-07-01'
                                                        for ln in lines[1:]]) + "\r\n"
        enc = "utf-8-sig"
    elif variant == "utf16":
        enc = "utf-16"
    elif variant == "cp1252":
        text, enc = PLAIN.replace("g2", "Bødalen"), "cp1252"
    elif variant == "upper_case":
        text = PLAIN.replace("id,u,v,x,y,z", "ID,U,V,X,Y,Z")
    elif variant == "comment":
        text = "# GCPs of the fjord camera, EPSG:32633\n" + PLAIN
    elif variant == "tab":
        text = PLAIN.replace(",", "\t")
    elif variant == "use_words":
        text = PLAIN.replace("z\n", "z,use\n").replace(",229.75\n", ",229.75,TRUE\n") \
            .replace(",0\n", ",0,False\n")
    t = read_gcps(_write(tmp_path / f"{variant}.csv", text.encode(enc)))
    np.testing.assert_array_equal(t.uv, ref.uv)
    np.testing.assert_array_equal(t.xyz, ref.xyz)
    assert t.ids[0] == "g1" and (variant != "cp1252" or t.ids[1] == "Bødalen")
    assert list(t.use) == ([True, False] if variant == "use_words" else [True, True])


def _write(path, data: bytes):
    path.write_bytes(data)
    return path


def test_sea_at_zero_beside_a_calving_front(tmp_path, caplog):
    """A tidewater DEM whose sea is 0 m (real heights, no nodata): a window of the
    front (sea beside ice at 15-65 m) is not flagged as suspect nodata (the old code
    told the user to declare 0 as nodata there); GCPs without z take their heights, and
    those on the waterline, between a sea cell and a front cell, are named in one
    warning (their DEM height is tens of metres off), those inland are not."""
    import glmono.dem as dem_mod
    from glmono.dem import DemSampler, suspect_nodata
    from glmono.gcps import GcpTable, fill_heights

    t = fjord()
    sea0 = Terrain(np.nan_to_num(t.heights, nan=0.0), X0, Y0, CELL, CELL, t.crs, "sea0")
    path = tmp_path / "sea0.tif"
    write_dem(path, sea0, crs="EPSG:3413")
    window = sea0.window((X0 + 800.0, Y0 - 1700.0, X0 + 1200.0, Y0 - 1300.0))
    assert suspect_nodata(window.heights) is None
    x = np.array([X0 + 995.0, X0 + 995.0, X0 + 500.0, X0 + 300.0])
    y = Y0 - np.array([1200.0, 628.0, 1500.0, 900.0])
    table = GcpTable.from_arrays(np.full((4, 2), 10.0), np.column_stack([x, y, np.full(4,
                                 np.nan)]), ids=["w1", "w2", "in1", "in2"], source="g")
    dem_mod._suspects_warned.clear()
    with caplog.at_level(logging.WARNING, logger="glmono"):
        filled = fill_heights(table, DemSampler(path))
    np.testing.assert_allclose(filled.xyz[2:, 2], sea0.height_at(x[2:], y[2:]), atol=1e-3)
    text = " ".join(r.getMessage() for r in caplog.records)
    assert "declares no nodata" not in text
    bends = [r.getMessage() for r in caplog.records if "bends sharply" in r.getMessage()]
    assert len(bends) == 1 and "w1 (" in bends[0] and "w2 (" in bends[0]
    assert "in1" not in bends[0] and "in2" not in bends[0]


def test_register_gcps_in_another_crs(polar, tmp_path):
    """register --gcps takes --gcp-crs (GCPs in lon/lat beside a 3413 DEM), and GCPs
    in degrees without it get the one error naming the GCPs' CRS. (The flat grey photo
    then has no sky: refused, which shows the GCPs were read and transformed.)"""
    from PIL import Image

    tmp, truth, dem = polar
    photo = tmp_path / "grey.png"
    Image.fromarray(np.full((480, 640, 3), 128, np.uint8)).save(photo)
    out = tmp_path / "reg.json"
    pos = [f"{v:.3f}" for v in truth.position]
    base = ("register", photo, "--dem", dem, "--position=" + " ".join(pos), "-o", out)
    r = run_cli(*base, "--gcps", tmp / "gcps_ll.csv")
    assert_clean_failure(r, out, "--gcp-crs", "longitude and latitude")
    r = run_cli(*base, "--gcps", tmp / "gcps_ll.csv", "--gcp-crs", "EPSG:4326")
    assert r.exit_code != 0 and "longitude" not in r.output and "Traceback" not in r.output


def test_auto_gcps_of_a_large_frame_are_matched_reduced(tmp_path):
    """A frame wider than register_match.MATCH_MAX_WIDTH is matched reduced by an integer
    factor: a photo that is a 960 x 720 one with every pixel doubled (1920 x 1440 with
    the limit lowered to 1000 px) gives exactly that photo's automatic GCPs, in its own
    pixels (u = 2 u' + 0.5), the same world points, sigma_px doubled."""
    import importlib

    from register_scenes import make_register_scene

    reg = importlib.import_module("glmono.register")
    from PIL import Image

    from glmono.dem import load_dem
    from glmono.register_position import scaled_camera

    sc = make_register_scene(tmp_path, seed=2, image_size=(960, 720))
    small = np.asarray(Image.open(sc.photo).convert("RGB"))
    big = small.repeat(2, axis=0).repeat(2, axis=1)
    truth = sc.truth
    big_cam = truth.replace(image_size=(1920, 1440), f=2 * truth.f, cx=2 * truth.cx + 0.5,
                            cy=2 * truth.cy + 0.5)
    np.testing.assert_allclose(scaled_camera(big_cam, 2).to_vector(), truth.to_vector())
    terrain = load_dem(sc.dem)
    ref = reg.auto_gcps(truth, terrain, small, drape_path=sc.texture)
    import glmono.register_match as match

    old = match.MATCH_MAX_WIDTH
    try:
        match.MATCH_MAX_WIDTH = 1000
        got = reg.auto_gcps(big_cam, terrain, big, drape_path=sc.texture)
        # the height scan's support: the same count as the photo's own
        assert match.relief_support(big[..., 1], big_cam, terrain) == \
            match.relief_support(small[..., 1], truth, terrain)
    finally:
        match.MATCH_MAX_WIDTH = old
    assert ref is not None and len(ref) >= 20
    np.testing.assert_allclose(got.uv, 2 * ref.uv + 0.5)
    np.testing.assert_allclose(got.xyz, ref.xyz)
    np.testing.assert_allclose(got.sigma_px, 2 * ref.sigma_px)
    # and the GCPs sit where the big frame's true camera sees them (to ~2 px of it)
    assert np.median(np.linalg.norm(big_cam.project(got.xyz) - got.uv, axis=1)) < 4.0


def test_a_vector_file_given_as_the_camera_is_named(polar, tmp_path):
    """monoplot's arguments swapped (the GeoJSON where the camera goes): one line saying
    it is not a camera file (the old code: "missing key 'image_size'")."""
    import json

    tmp, truth, dem = polar
    cam = tmp_path / "cam.json"
    truth.save(cam)
    line = tmp_path / "line.geojson"
    line.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {
            "type": "LineString", "coordinates": [[100, 250], [500, 250]]}}]}))
    out = tmp_path / "m.gpkg"
    r = run_cli("monoplot", line, cam, "--dem", dem, "-o", out)
    assert_clean_failure(r, out, "not a camera file", "GeoJSON")


def test_a_wide_geographic_dem_goes_to_its_centres_utm_zone(tmp_path, caplog):
    """A DEM in EPSG:4326 over all Svalbard (10-35 E, 76-81 N): reprojected to the UTM
    zone of its centre, 34N (the old code took the first zone pyproj lists for its
    bounds, 32N, 13.5 deg of longitude from the centre), with the notice; a DemSampler
    over it gives its bounds in that CRS (GCP checks compare them with metres)."""
    import rasterio
    from rasterio.transform import from_origin

    from glmono.dem import DemSampler, load_dem

    z = np.full((100, 125), 300.0, np.float32)
    path = tmp_path / "svalbard4326.tif"
    with rasterio.open(path, "w", driver="GTiff", width=125, height=100, count=1,
                       dtype="float32", crs="EPSG:4326",
                       transform=from_origin(10.0, 81.0, 0.2, 0.05)) as dst:
        dst.write(z, 1)
    with caplog.at_level(logging.WARNING, logger="glmono"):
        t = load_dem(path)
    assert t.crs.to_epsg() == 32634
    assert any("UTM zone 34N" in r.getMessage() for r in caplog.records)
    s = DemSampler(path)
    assert s.crs.to_epsg() == 32634 and s.bounds == t.bounds
    e, n = Transformer.from_crs("EPSG:4326", "EPSG:32634", always_xy=True).transform(22.5,
                                                                                    78.5)
    assert s.bounds[0] < e < s.bounds[2] and s.bounds[1] < n < s.bounds[3]


def test_gcps_picked_on_a_photo_of_another_size(tmp_path):
    """GCPs picked on the full 6000 x 4000 frame, calibrated with the size of a 1500 x 1000
    copy: one line that names a few of them, says how many more, and asks about the
    photo's size (the old line listed all 30 and said nothing of the size)."""
    rng = np.random.default_rng(3)
    path = tmp_path / "g.csv"
    uv = rng.uniform([0, 0], [6000, 4000], (30, 2))
    xyz = np.column_stack([rng.uniform(0, 1000, (30, 2)) + [5e5, 8.7e6], rng.uniform(0, 300,
                                                                                     30)])
    write_csv(path, [f"p{i}" for i in range(30)], uv, xyz)
    out = tmp_path / "c.json"
    r = run_cli("calibrate", path, "--image-size", 1500, 1000, "-o", out)
    assert_clean_failure(r, out, "outside the 1500x1000 image frame", " more",
                         "another size", "--image-size")
    assert r.output.count("(") < 12  # a few named, not all 30


def test_calibrate_a_surveyed_position_in_lonlat(polar, tmp_path):
    """A camera position surveyed by GNSS in EPSG:4326: --prior-position LON LAT Z SIGMA
    with --position-crs. A tight prior 20 m east of the truth holds the camera there (so
    the prior was moved into EPSG:3413, not read as metres), the orientation refitted."""
    tmp, truth, dem = polar
    x, y, z = truth.position
    lon, lat = Transformer.from_crs("EPSG:3413", "EPSG:4326", always_xy=True).transform(
        x + 20.0, y)
    out = tmp_path / "cam.json"
    r = run_cli("calibrate", tmp / "gcps_3413.csv", "--dem", dem, "--image-size",
                *truth.image_size, "--prior-position", f"{lon:.10f}", f"{lat:.10f}", z,
                0.01, "--position-crs", "EPSG:4326", "--no-loo", "-q", "-o", out)
    assert r.exit_code == 0, r.output
    cam = Camera.load(out)
    np.testing.assert_allclose(cam.position, (x + 20.0, y, z), atol=0.05)
    r = run_cli("calibrate", tmp / "gcps_3413.csv", "--dem", dem, "--image-size",
                *truth.image_size, "--prior-position", 1, 2, 3, 1, "--position-crs",
                "nonsense", "-o", tmp_path / "bad.json")
    assert_clean_failure(r, tmp_path / "bad.json", "--position-crs")
