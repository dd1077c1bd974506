"""glmono serve: every HTTP endpoint through FastAPI's TestClient, bad input included."""

from __future__ import annotations

import io
import json
import socket
import urllib.request
import zipfile

import numpy as np
import pytest
from conftest import copy_without_crs, run_cli

pytest.importorskip("fastapi", reason="glmono serve needs fastapi (pip install glmono[serve])")
pytest.importorskip("httpx", reason="FastAPI's TestClient needs httpx")

from serve_helpers import TOKEN, app_client, demo_scene, fresh_project, live_server  # noqa: E402

POLY = {"type": "Polygon", "coordinates": [[[100, 600], [400, 560], [420, 700], [120, 720],
                                            [100, 600]]]}


@pytest.fixture(scope="session")
def scene_base(tmp_path_factory):
    base = tmp_path_factory.mktemp("serve")
    demo_scene(base)
    return base


def client_for(folder, raise_errors=True):
    return app_client(folder, raise_server_exceptions=raise_errors)


@pytest.fixture
def project(scene_base, tmp_path):
    return fresh_project(scene_base, tmp_path / "proj")


@pytest.fixture
def client(project):
    with client_for(project) as c:
        yield c


@pytest.fixture(scope="module")
def calibrated(scene_base, tmp_path_factory):
    """One calibrated project shared by the read-only tests of this module."""
    folder = fresh_project(scene_base, tmp_path_factory.mktemp("calibrated") / "proj")
    with client_for(folder) as c:
        r = c.post("/api/calibrate", json={})
        assert r.status_code == 200, r.text
        yield c, folder, r.json()


def err(r, status=400):
    assert r.status_code == status, r.text
    body = r.json()
    assert set(body) == {"error"} and body["error"]
    assert "Traceback" not in body["error"]
    return body["error"]


# ---------------------------------------------------------------------- project + page
def test_page_and_static_assets(client):
    r = client.get("/")
    assert r.status_code == 200 and "<canvas id=\"photo-canvas\"" in r.text
    for name in ("app.js", "viewer.js", "style.css"):
        assert client.get(f"/static/{name}").status_code == 200
    assert client.get("/static/missing.js").status_code == 404


def test_project_state_from_plain_files(client, project):
    p = client.get("/api/project").json()
    assert p["photo"]["width"] == 1200 and p["photo"]["height"] == 800
    assert p["dem"]["crs"] == "EPSG:32632"
    assert len(p["gcps"]) == 30 and p["camera"] is None and p["calibration"] is None
    assert [m["id"] for m in p["map_layers"]] == ["hillshade"]
    assert p["next_gcp_id"] == "p31"


def test_missing_folder_is_created_and_empty_project_explains(tmp_path):
    with client_for(tmp_path / "new") as c:
        p = c.get("/api/project").json()
        assert p["photo"] is None and p["dem"] is None and p["map_layers"] == []
        assert "no photo" in err(c.get("/api/photo/info"))
        assert "no photo" in err(c.get("/api/photo/tiles/0/0/0.jpg"))
        assert "no DEM" in err(c.get("/api/height?x=1&y=2"))
        assert "no GCPs" in err(c.post("/api/calibrate", json={}))


# ---------------------------------------------------------------------- tiles
def test_photo_tiles(client):
    from PIL import Image

    info = client.get("/api/photo/info").json()
    assert info["levels"] == 4 and info["tile"] == 256
    r = client.get("/api/photo/tiles/0/0/0.jpg")
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
    assert Image.open(io.BytesIO(r.content)).size == (256, 256)
    top = Image.open(io.BytesIO(client.get("/api/photo/tiles/3/0/0.jpg").content))
    assert top.size == (150, 100)  # the whole photo at 1/8
    edge = Image.open(io.BytesIO(client.get("/api/photo/tiles/0/4/3.jpg").content))
    assert edge.size == (1200 - 4 * 256, 800 - 3 * 256)
    assert "outside the image" in err(client.get("/api/photo/tiles/0/5/0.jpg"))
    assert "does not exist" in err(client.get("/api/photo/tiles/9/0/0.jpg"))
    err(client.get("/api/photo/tiles/a/0/0.jpg"), 422)


def test_map_tiles_and_height(client):
    from PIL import Image

    layers = client.get("/api/map/layers").json()
    hs = layers[0]
    assert hs["id"] == "hillshade" and hs["transform"] == [10.0, 0.0, 415000.0, 0.0, -10.0,
                                                          6722000.0]
    r = client.get("/api/map/hillshade/tiles/0/1/1.png")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert Image.open(io.BytesIO(r.content)).mode == "RGBA"
    assert "no map layer" in err(client.get("/api/map/nope/tiles/0/0/0.png"))
    assert "calibrate" in err(client.get("/api/map/ortho/tiles/0/0/0.png"))
    h = client.get("/api/height?x=417000&y=6720000").json()
    assert 900 < h["z"] < 1700
    assert client.get("/api/height?x=0&y=0").json()["z"] is None
    err(client.get("/api/height?x=abc&y=0"), 422)


# ---------------------------------------------------------------------- GCPs
def test_gcp_add_edit_move_disable_delete(client, project):
    from glmono.gcps import read_gcps

    g = client.post("/api/gcps", json={"u": 600.0, "v": 500.0, "x": 417589.4,
                                       "y": 6721122.6}).json()
    assert g["id"] == "p31" and g["use"] is True and 900 < g["z"] < 1700
    z0 = g["z"]
    assert len(read_gcps(project / "gcps.csv")) == 31  # saved at once
    g = client.put("/api/gcps/p31", json={"id": "church", "use": False}).json()
    assert g["id"] == "church" and g["use"] is False
    g = client.put("/api/gcps/church", json={"x": 417700.0, "y": 6721000.0}).json()
    assert g["z"] != z0  # moved on the map: height from the DEM again
    g = client.put("/api/gcps/church", json={"u": 610.5, "v": 505.25}).json()
    assert (g["u"], g["v"]) == (610.5, 505.25)
    table = read_gcps(project / "gcps.csv")
    i = list(table.ids).index("church")
    assert not table.use[i] and table.uv[i].tolist() == [610.5, 505.25]
    assert len(client.delete("/api/gcps/church").json()) == 30
    assert "church" not in read_gcps(project / "gcps.csv").ids


def test_gcp_bad_input(client):
    ok = {"u": 600.0, "v": 500.0, "x": 417589.4, "y": 6721122.6}
    assert "outside the 1200x800 image" in err(client.post("/api/gcps", json=dict(ok, u=1500)))
    assert "outside" in err(client.post("/api/gcps", json=dict(ok, v=-3)))
    assert "off the DEM" in err(client.post("/api/gcps", json=dict(ok, x=0.0)))
    assert "already used" in err(client.post("/api/gcps", json=dict(ok, id="g01")))
    assert "must be a number" in err(client.post("/api/gcps", json=dict(ok, u="left")))
    assert "must be a number" in err(client.post("/api/gcps", json={"u": 1}))
    err(client.post("/api/gcps", content=b"not json",
                    headers={"content-type": "application/json"}), 422)
    assert "no GCP named" in err(client.put("/api/gcps/nope", json={"u": 1}))
    assert "no GCP named" in err(client.delete("/api/gcps/nope"))
    assert "already used" in err(client.put("/api/gcps/g01", json={"id": "g02"}))
    assert "outside" in err(client.put("/api/gcps/g01", json={"u": 99999}))
    assert len(client.get("/api/gcps").json()) == 30  # nothing changed


def test_gcp_import_export(client, project):
    csv_text = client.get("/api/gcps/export")
    assert csv_text.headers["content-type"].startswith("text/csv")
    lines = csv_text.text.strip().splitlines()
    assert lines[0] == "id,u,v,x,y,z,use" and len(lines) == 31
    three = "\n".join(lines[:4]) + "\n"
    r = client.post("/api/gcps/import", files={"file": ("few.csv", three, "text/csv")})
    assert r.json()["imported"] == 3 and len(client.get("/api/gcps").json()) == 3
    r = client.post("/api/gcps/import?replace=false",
                    files={"file": ("all.csv", csv_text.text, "text/csv")})
    assert "duplicate" in err(r) or "already used" in err(r)
    assert "not a GCP table" in err(client.post(
        "/api/gcps/import", files={"file": ("photo.png", b"\x89PNG", "image/png")}))
    assert "u" in err(client.post(
        "/api/gcps/import", files={"file": ("bad.csv", "name,a,b\n1,2,3\n", "text/csv")}))
    outside = "id,u,v,x,y,z\nq1,5000,10,417000,6720000,1000\n"
    assert "outside" in err(client.post(
        "/api/gcps/import", files={"file": ("o.csv", outside, "text/csv")}))
    assert len(client.get("/api/gcps").json()) == 3  # a rejected import changes nothing


def test_relief_matches_keep_their_patch_through_the_table(client, project):
    """GCPs with a patch_px (glmono register's relief matches) keep it in the table and
    its export; one moved by hand is a point again; Calibrate counts one per patch
    cell (each of the demo's GCPs twice at its pixel, 8 px patches: as many independent
    ones as the demo fits, one more once a copy is moved)."""
    lines = client.get("/api/gcps/export").text.strip().splitlines()
    rows = lines[1:]
    n = sum(r.endswith(",1") for r in rows)  # the used ones (use is the last column)
    twice = ([lines[0] + ",patch_px"] + [r + ",8" for r in rows]
             + ["b" + r + ",8" for r in rows])
    r = client.post("/api/gcps/import", files={"file": ("relief.csv", "\n".join(twice),
                                                        "text/csv")})
    assert r.json()["imported"] == 60
    exported = client.get("/api/gcps/export").text.splitlines()
    assert exported[0].endswith(",patch_px") and exported[1].endswith(",8")
    done = client.post("/api/calibrate", json={})
    assert done.status_code == 200, done.text
    record = client.get("/api/camera").json()["calibration"]
    assert 20 <= n < 30 and record["independent_gcps"] == n
    assert record["overlap_factor"] == 2.0
    first = next(g for g in client.get("/api/gcps").json()[30:] if g["use"])
    moved = client.put(f"/api/gcps/{first['id']}", json={"u": first["u"] + 0.5}).json()
    assert moved["patch_px"] == 0.0
    client.post("/api/calibrate", json={})
    assert client.get("/api/camera").json()["calibration"]["independent_gcps"] == n + 1


# ---------------------------------------------------------------------- calibration
def test_calibration_with_too_few_points(client):
    for gid in [g["id"] for g in client.get("/api/gcps").json()][2:]:
        client.delete(f"/api/gcps/{gid}")
    msg = err(client.post("/api/calibrate", json={}))
    assert "need at least" in msg
    assert client.get("/api/project").json()["camera"] is None
    assert "free:" in err(client.post("/api/calibrate", json={"free": 3}))
    assert "no camera" in err(client.get("/api/camera"))
    assert "no camera" in err(client.get("/api/readout/photo?u=1&v=1"))
    assert "no camera" in err(client.post("/api/monoplot", json={"geometry": POLY}))
    assert "no camera" in err(client.get("/api/synthetic.png"))
    assert "no camera" in err(client.get("/api/export/ortho.tif"))
    assert "no camera" in err(client.get("/api/export/viewshed.tif"))
    assert "no camera" in err(client.get("/api/export/camera.json"))


def test_calibrate_writes_camera_and_residuals(calibrated):
    c, folder, res = calibrated
    cal = res["calibration"]
    assert cal["rmse_px"] < 1.5 and cal["check_rmse_px"] < 2.5
    assert len(cal["gcps"]) == 30 and sum(g["check"] for g in cal["gcps"]) == 5
    assert all(g["residual_px"] is not None for g in cal["gcps"])
    # leave-one-out: the headline figure and each fitted GCP's own
    assert cal["loo_rmse_px"] >= cal["rmse_px"]
    loo = [g["loo_px"] for g in cal["gcps"] if g["used"]]
    assert all(v is not None for v in loo)
    assert np.sqrt(np.mean(np.square(loo))) == pytest.approx(cal["loo_rmse_px"])
    from glmono.camera import Camera

    cam = Camera.load(folder / "camera.json")
    truth = Camera.load(folder.parent.parent / "demo-scene" / "truth_camera.json") \
        if (folder.parent.parent / "demo-scene").exists() else None
    assert cam.calibration["rmse_px"] == pytest.approx(cal["rmse_px"])
    if truth is not None:
        assert np.linalg.norm(np.subtract(cam.position, truth.position)) < 30
    p = c.get("/api/project").json()
    assert p["camera"]["glmono_camera"] == 1
    assert [m["id"] for m in p["map_layers"]] == ["hillshade", "ortho"]
    assert c.get("/api/map/ortho/tiles/0/0/0.png").status_code == 200
    assert c.get("/api/camera").json()["f"] == pytest.approx(cam.f)


def test_synthetic_view_and_skyline(calibrated):
    from PIL import Image

    c, _, _ = calibrated
    view = Image.open(io.BytesIO(c.get("/api/synthetic.png?mode=view").content))
    assert view.size == (1200, 800) and view.mode == "RGB"
    sky = Image.open(io.BytesIO(c.get("/api/synthetic.png?mode=skyline").content))
    a = np.asarray(sky)
    assert sky.mode == "RGBA" and 0 < (a[..., 3] > 0).mean() < 0.2
    assert "mode" in err(c.get("/api/synthetic.png?mode=bogus"))


def test_readouts(calibrated):
    c, _, _ = calibrated
    r = c.get("/api/readout/photo?u=600&v=500").json()
    assert r["hit"] and 200 < r["distance"] < 20000 and r["sigma_h"] > 0
    back = c.get(f"/api/readout/map?x={r['x']}&y={r['y']}").json()
    assert back["state"] == "visible"
    assert abs(back["u"] - 600) < 1.5 and abs(back["v"] - 500) < 1.5
    sky = c.get("/api/readout/photo?u=600&v=5").json()
    assert sky["hit"] is False
    assert "outside" in err(c.get("/api/readout/photo?u=-5&v=10"))
    far = c.get("/api/readout/map?x=419500&y=6718000").json()  # behind the camera / off view
    assert far["state"] in ("outside the photo", "hidden")
    off = c.get("/api/readout/map?x=0&y=0").json()
    assert off["state"] == "off the DEM"


def test_monoplot_and_project_roundtrip(calibrated):
    import shapely.geometry

    c, _, _ = calibrated
    world = c.post("/api/monoplot", json={"geometry": POLY}).json()["geometry"]
    assert world["type"] in ("Polygon", "MultiPolygon")
    area = shapely.geometry.shape(world).area
    assert 5e4 < area < 1e6
    back = c.post("/api/project", json={"geometry": world}).json()["geometry"]
    g = shapely.geometry.shape(back)
    assert g.intersection(shapely.geometry.shape(POLY)).area > 0.8 * g.area
    pt = c.post("/api/monoplot", json={"geometry": {"type": "Point",
                                                     "coordinates": [600, 500]}}).json()
    assert len(pt["geometry"]["coordinates"]) == 3
    assert c.post("/api/monoplot", json={"geometry": {"type": "Point", "coordinates":
                                                       [600, 3]}}).json()["geometry"] is None
    assert "GeoJSON" in err(c.post("/api/monoplot", json={"geometry": {"type": "Circle"}}))
    assert "malformed" in err(c.post("/api/monoplot", json={"geometry": {
        "type": "Polygon", "coordinates": [[1, 2]]}}))
    assert "GeoJSON" in err(c.post("/api/project", json={}))


def test_features_saved_as_plain_files(calibrated):
    from glmono.vectorio import read_vectors

    c, folder, _ = calibrated
    f = c.post("/api/features/photo", json={"geometry": POLY, "class": "meadow"}).json()
    assert f["space"] == "photo" and f["counterpart"]["type"].endswith("Polygon")
    line = {"type": "LineString", "coordinates": [[416500, 6721300], [417200, 6721100]]}
    m = c.post("/api/features/map", json={"geometry": line, "class": "road"}).json()
    assert m["counterpart"] is not None  # projected into the photo
    photo_layer = read_vectors(folder / "drawn_photo.geojson")
    assert len(photo_layer) == 1  # (GDAL reads any GeoJSON as EPSG:4326)
    assert photo_layer.geometry[0].bounds == (100.0, 560.0, 420.0, 720.0)
    on_map = read_vectors(folder / "drawn_photo_map.gpkg")
    assert "32632" in on_map.crs or "UTM zone 32N" in on_map.crs
    assert list(on_map.column("class")) == ["meadow"]
    assert len(read_vectors(folder / "drawn_map.gpkg")) == 1
    g = c.put(f"/api/features/photo/{f['fid']}", json={"class": "forest"}).json()
    assert g["class"] == "forest"
    assert list(read_vectors(folder / "drawn_photo_map.gpkg").column("class")) == ["forest"]
    assert "outside" in err(c.post("/api/features/photo", json={"geometry": {
        "type": "Point", "coordinates": [5000, 10]}}))
    assert "unknown layer" in err(c.post("/api/features/moon", json={"geometry": POLY}))
    assert "no feature" in err(c.put("/api/features/photo/999", json={"class": "x"}))
    assert "empty" in err(c.post("/api/features/photo", json={"geometry": {
        "type": "LineString", "coordinates": []}}))
    listing = c.get("/api/features").json()
    assert [x["fid"] for x in listing["photo"]] == [f["fid"]]
    # reload from the files alone: closing the browser (or the server) loses nothing
    from glmono.server.project import Project

    again = Project(folder)
    try:
        assert [x["class"] for x in again.features["photo"]] == ["forest"]
        assert len(again.features["map"]) == 1 and len(again.gcps) == 30
        assert again.camera is not None
    finally:
        again.close()
    c.delete(f"/api/features/map/{m['fid']}")
    assert len(read_vectors(folder / "drawn_map.gpkg")) == 0


def test_exports(calibrated, tmp_path):
    """Every export is a download read back from the response (GET writes nothing into
    the project: no exports/ folder)."""
    import pyogrio
    import rasterio

    c, folder, _ = calibrated

    def download(url, name):
        r = c.get(url)
        assert r.status_code == 200, r.text
        assert f'filename="{name}"' in r.headers["content-disposition"]
        (tmp_path / name).write_bytes(r.content)
        return tmp_path / name

    c.post("/api/features/photo", json={"geometry": POLY, "class": "meadow"})
    gpkg = download("/api/export/vectors.gpkg", "features.gpkg")
    df = pyogrio.read_dataframe(gpkg) if _has_geopandas() else None
    info = pyogrio.read_info(gpkg)
    assert info["features"] >= 1 and "32632" in (info["crs"] or "")
    assert "class" in list(info["fields"])
    if df is not None:
        assert "meadow" in set(df["class"])
    z = zipfile.ZipFile(download("/api/export/vectors.shp", "features_shp.zip"))
    assert any(n.endswith(".shp") for n in z.namelist())
    assert any(n.endswith(".prj") for n in z.namelist())
    gj = json.loads(c.get("/api/export/vectors.geojson?space=photo").content)
    assert gj["features"][0]["geometry"]["coordinates"][0][0] == [100.0, 600.0]
    assert "format" in err(c.get("/api/export/vectors.kml"))
    assert "unknown layer" in err(c.get("/api/export/vectors.gpkg?space=moon"))
    areas = c.get("/api/export/areas.csv").text.splitlines()
    assert areas[0].startswith("class,planimetric_m2,surface_m2")
    assert any(line.startswith("meadow,") for line in areas)
    assert "by" in err(c.get("/api/export/areas.csv?by=colour"))
    assert c.get("/api/export/areas.csv?by=feature").status_code == 200
    with rasterio.open(download("/api/export/ortho.tif", "ortho.tif")) as src:
        assert src.count == 4 and src.crs.to_epsg() == 32632
    with rasterio.open(download("/api/export/viewshed.tif", "viewshed.tif")) as src:
        v = src.read(1)
        assert src.nodata == 255 and (v == 1).any() and (v == 0).any()
    cam = c.get("/api/export/camera.json").json()
    assert cam["glmono_camera"] == 1 and "opencv" in cam
    assert not (folder / "exports").exists()


def _has_geopandas():
    try:
        import geopandas  # noqa: F401
    except ImportError:
        return False
    return True


def test_exports_without_features(client):
    assert "no features" in err(client.get("/api/export/vectors.gpkg"))
    assert "no polygons" in err(client.get("/api/export/areas.csv"))


# ---------------------------------------------------------------------- uploads
def test_uploads_reject_wrong_files(client, project):
    assert "not a photo file" in err(client.post(
        "/api/photo", files={"file": ("notes.txt", b"hello", "text/plain")}))
    assert "not an image" in err(client.post(
        "/api/photo", files={"file": ("fake.jpg", b"not a jpeg at all", "image/jpeg")}))
    assert not (project / "fake.jpg").exists()
    assert "empty" in err(client.post(
        "/api/photo", files={"file": ("empty.png", b"", "image/png")}))
    assert "DEM" in err(client.post(
        "/api/dem", files={"file": ("dem.csv", b"1,2", "text/csv")}))
    assert err(client.post("/api/dem", files={"file": ("bad.tif", b"II*\x00junk",
                                                        "image/tiff")}))
    assert not (project / "bad.tif").exists()
    from PIL import Image

    buf = io.BytesIO()
    Image.new("RGB", (20, 20)).save(buf, "PNG")
    assert "not georeferenced" in err(client.post(
        "/api/map/layers", files={"file": ("plain.png", buf.getvalue(), "image/png")}))
    err(client.post("/api/photo"), 422)
    assert client.get("/api/project").json()["photo"]["name"] == "photo.jpg"


def test_upload_base_layer_and_photo(client, project):
    data = (project / "landcover.tif").read_bytes()
    (project / "landcover.tif").unlink()
    r = client.post("/api/map/layers", files={"file": ("landcover.tif", data, "image/tiff")})
    assert r.status_code == 200, r.text
    ids = [m["id"] for m in r.json()["map_layers"]]
    assert ids == ["hillshade", "base:landcover"]
    assert client.get("/api/map/base:landcover/tiles/0/0/0.png").status_code == 200
    conf = json.loads((project / "project.json").read_text())
    assert conf["base_layers"] == [{"name": "landcover", "path": "landcover.tif"}]
    assert client.delete("/api/map/layers/landcover").json()[-1]["id"] == "hillshade"
    assert "no base layer" in err(client.delete("/api/map/layers/landcover"))
    from PIL import Image

    buf = io.BytesIO()
    Image.new("L", (640, 480), 128).save(buf, "PNG")
    p = client.post("/api/photo", files={"file": ("scan.png", buf.getvalue(), "image/png")})
    assert p.json()["photo"]["width"] == 640
    assert json.loads((project / "project.json").read_text())["photo"] == "scan.png"
    # the demo GCPs now fall outside the smaller photo: calibration says so
    assert "outside" in err(client.post("/api/calibrate", json={}))


def test_dem_upload(client, project):
    data = (project / "dem.tif").read_bytes()
    r = client.post("/api/dem", files={"file": ("dem2.tif", data, "image/tiff")})
    assert r.json()["dem"]["path"] == "dem2.tif"


# ---------------------------------------------------------------------- errors
def test_internal_errors_are_one_line_json(project, monkeypatch):
    from glmono.server.project import Project

    def boom(self, x, y):
        raise RuntimeError("something broke\nsecond line")

    monkeypatch.setattr(Project, "height_at", boom)
    with client_for(project, raise_errors=False) as c:
        r = c.get("/api/height?x=1&y=2")
        assert r.status_code == 500
        assert r.json() == {"error": "internal error: RuntimeError: something broke"}


def test_project_json_errors(tmp_path):
    from glmono.errors import InputError
    from glmono.server.app import create_app

    (tmp_path / "project.json").write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        create_app(tmp_path)


# ---------------------------------------------------------------------- network
def _other_addresses():
    out = set()
    try:
        for info in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET):
            out.add(info[4][0])
    except OSError:
        pass
    try:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.connect(("10.255.255.255", 1))  # no packet is sent; picks the outgoing interface
        out.add(s.getsockname()[0])
        s.close()
    except OSError:
        pass
    return sorted(a for a in out if not a.startswith("127."))


def test_server_listens_on_loopback_only(project):
    from glmono.server.serve import HOST, make_server

    assert HOST == "127.0.0.1"
    assert make_server(project, port=0).config.host == "127.0.0.1"
    with live_server(project) as (server, url):
        host, port = server.servers[0].sockets[0].getsockname()[:2]
        assert host == "127.0.0.1"
        for sock in server.servers[0].sockets:
            assert sock.getsockname()[0] == "127.0.0.1"
        req = urllib.request.Request(f"http://127.0.0.1:{port}/api/gcps",
                                     headers={"Authorization": f"token {TOKEN}"})
        with urllib.request.urlopen(req, timeout=10) as r:
            assert len(json.loads(r.read())) == 30
        for addr in _other_addresses():
            with pytest.raises(OSError):
                socket.create_connection((addr, port), timeout=2).close()


def test_cli_serve_is_registered():


    res = run_cli("--help")
    assert "serve" in res.output
    res = run_cli("serve", "--help")
    assert res.exit_code == 0
    assert "--port" in res.output and "--no-browser" in res.output
    assert "127.0.0.1" in res.output
    res = run_cli("serve", "--port", "99999")
    assert res.exit_code != 0


# ---------------------------------------------------------------------- imported map layers
@pytest.fixture
def calibrated_copy(calibrated, scene_base, tmp_path):
    """A fresh project with the shared calibration's camera (no features yet)."""
    import shutil

    _c, folder, _ = calibrated
    dest = fresh_project(scene_base, tmp_path / "proj")
    shutil.copy(folder / "camera.json", dest / "camera.json")
    with client_for(dest) as c:
        yield c, dest


def _write_layer(path, geoms, crs, fields=None, columns=None):
    from glmono.vectorio import Layer, write_vectors

    write_vectors(path, Layer(np.array(geoms, dtype=object), fields or [], columns or [],
                              crs, "Unknown"))
    return path


def _upload_layer(c, path, name=None):
    return c.post("/api/features/map/import",
                  files={"file": (name or path.name, path.read_bytes(),
                                  "application/octet-stream")})


def _gcp_xy(folder, *ids):
    import csv

    rows = {r["id"]: r for r in csv.DictReader(open(folder / "gcps.csv"))}
    return [(float(rows[i]["x"]), float(rows[i]["y"])) for i in ids]


def test_import_geopackage_in_the_dem_crs(calibrated_copy, tmp_path):
    import shapely

    from glmono.vectorio import read_vectors

    c, folder = calibrated_copy
    (a, b, cc) = _gcp_xy(folder, "g01", "g02", "g03")
    line = shapely.LineString([a, b])
    poly = shapely.Polygon([a, b, cc])
    f = _write_layer(tmp_path / "roads.gpkg", [line, poly], "EPSG:32632",
                     ["class", "name", "lanes"],
                     [np.array(["road", "meadow"], object), np.array(["E6", "field"], object),
                      np.array([2, 0], np.int64)])
    r = _upload_layer(c, f)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["imported"] == 2 and body["hidden"] == 0 and not body["skipped"]
    road, meadow = body["features"]
    assert road["class"] == "road" and meadow["class"] == "meadow"
    assert road["attributes"]["name"] == "E6" and road["attributes"]["lanes"] == 2
    assert road["attributes"]["imported_from"] == "roads.gpkg"
    assert road["geometry"]["coordinates"][0][:2] == [pytest.approx(a[0]), pytest.approx(a[1])]
    # in the photo, through the map -> photo projection
    assert road["counterpart"]["type"] in ("LineString", "MultiLineString")
    assert meadow["counterpart"]["type"] in ("Polygon", "MultiPolygon")
    W, H = 1200, 800
    u0, v0, u1, v1 = shapely.geometry.shape(meadow["counterpart"]).bounds
    assert -0.5 <= u0 and u1 <= W and -0.5 <= v0 and v1 <= H
    listing = c.get("/api/features").json()["map"]
    assert [x["class"] for x in listing] == ["road", "meadow"]
    # kept in the project's map layer, attributes too; drawn features still work beside it
    m = c.post("/api/features/map", json={"geometry": {"type": "Point",
                                                       "coordinates": list(cc)}}).json()
    assert m["fid"] == 3 and m["attributes"] == {}
    saved = read_vectors(folder / "drawn_map.gpkg")
    assert list(saved.column("name")) == ["E6", "field", None]
    assert list(saved.column("class")) == ["road", "meadow", ""]
    # the export carries the attributes
    exp = c.get("/api/export/vectors.gpkg")
    assert exp.status_code == 200
    out = tmp_path / "exp.gpkg"
    out.write_bytes(exp.content)
    assert list(read_vectors(out).column("name")) == ["E6", "field", None]


def test_import_geojson_in_wgs84_is_reprojected(calibrated_copy, tmp_path):
    from pyproj import Transformer

    c, folder = calibrated_copy
    to_ll = Transformer.from_crs("EPSG:32632", "EPSG:4326", always_xy=True)
    (a, b) = _gcp_xy(folder, "g04", "g05")
    lon, lat = to_ll.transform([a[0], b[0]], [a[1], b[1]])
    doc = {"type": "FeatureCollection", "features": [{
        "type": "Feature", "properties": {"class": "path", "note": "from a GPS"},
        "geometry": {"type": "LineString", "coordinates": [[lon[0], lat[0]], [lon[1], lat[1]]]}}]}
    r = c.post("/api/features/map/import", files={
        "file": ("track.geojson", json.dumps(doc).encode(), "application/geo+json")})
    assert r.status_code == 200, r.text
    (feat,) = r.json()["features"]
    want = Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True).transform(lon[0], lat[0])
    x, y = feat["geometry"]["coordinates"][0][:2]
    assert abs(x - want[0]) < 0.01 and abs(y - want[1]) < 0.01
    assert abs(x - a[0]) < 0.01 and abs(y - a[1]) < 0.01
    assert feat["class"] == "path" and feat["attributes"]["note"] == "from a GPS"
    assert feat["counterpart"] is not None


def test_import_zipped_shapefile(calibrated_copy, tmp_path):
    import shapely

    c, folder = calibrated_copy
    pts = [shapely.Point(p) for p in _gcp_xy(folder, "g06", "g07", "g08")]
    (tmp_path / "shp").mkdir()
    shp = _write_layer(tmp_path / "shp" / "cairns.shp", pts, "EPSG:32632", ["class", "height"],
                       [np.array(["cairn"] * 3, object), np.array([1.5, 2.0, 0.5])])
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for side in shp.parent.iterdir():
            zf.write(side, "cairns/" + side.name)
    r = c.post("/api/features/map/import",
               files={"file": ("cairns.zip", buf.getvalue(), "application/zip")})
    assert r.status_code == 200, r.text
    feats = r.json()["features"]
    assert len(feats) == 3 and {f["class"] for f in feats} == {"cairn"}
    assert [f["attributes"]["height"] for f in feats] == [1.5, 2.0, 0.5]
    assert all(f["counterpart"]["type"] == "Point" for f in feats)


def test_import_bad_map_layers(calibrated_copy, tmp_path):
    import shapely

    c, folder = calibrated_copy

    def bad(name, data):
        return err(c.post("/api/features/map/import",
                          files={"file": (name, data, "application/octet-stream")}))

    assert "not a vector layer" in bad("notes.txt", b"hello")
    assert "not a readable vector file" in bad("junk.gpkg", b"this is not a geopackage")
    assert "not a readable vector file" in bad("junk.geojson", b"{not json")
    assert "empty" in bad("nothing.gpkg", b"")
    assert "not a zip" in bad("broken.zip", b"PK no zip")
    assert ".zip" in bad("alone.shp", b"\0" * 100)
    # no CRS: a shapefile without its .prj
    pt = shapely.Point(_gcp_xy(folder, "g01")[0])
    (tmp_path / "s").mkdir()
    shp = _write_layer(tmp_path / "s" / "nocrs.shp", [pt], None)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for side in shp.parent.iterdir():
            if side.suffix != ".prj":
                zf.write(side, side.name)
    msg = bad("nocrs.zip", buf.getvalue())
    assert "no CRS" in msg and "/tmp" not in msg
    # a shapefile without its .dbf
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.write(shp, shp.name)
    assert ".dbf" in bad("nodbf.zip", buf.getvalue())
    # empty layer
    empty = _write_layer(tmp_path / "empty.gpkg", [], "EPSG:32632")
    assert "no features" in err(_upload_layer(c, empty))
    # outside the DEM (right CRS, far away), and in a CRS whose area misses the DEM
    far = _write_layer(tmp_path / "far.gpkg", [shapely.Point(200000, 5000000)], "EPSG:32632")
    msg = err(_upload_layer(c, far))
    assert "outside the DEM" in msg and "\n" not in msg
    doc = {"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {},
           "geometry": {"type": "Point", "coordinates": [-70.0, -30.0]}}]}
    assert "outside the DEM" in bad("chile.geojson", json.dumps(doc).encode())
    # nothing was added by the failures
    assert c.get("/api/features").json()["map"] == []


def test_import_needs_a_dem(scene_base, tmp_path):
    import shapely

    folder = fresh_project(scene_base, tmp_path / "p", keep=("photo.jpg",))
    f = _write_layer(tmp_path / "a.gpkg", [shapely.Point(1, 2)], "EPSG:32632")
    with client_for(folder) as c:
        assert "no DEM" in err(_upload_layer(c, f))


def test_dem_upload_with_and_without_crs(client, project, tmp_path):
    raw = copy_without_crs(project / "dem.tif", tmp_path / "nocrs.tif").read_bytes()
    msg = err(client.post("/api/dem", files={"file": ("bare.tif", raw, "image/tiff")}))
    assert "no CRS" in msg and "DEM CRS field" in msg and str(project) not in msg
    assert not (project / "bare.tif").exists()
    assert "CRS" in err(client.post("/api/dem?dem_crs=EPSG:nonsense",
                                    files={"file": ("bare.tif", raw, "image/tiff")}))
    r = client.post("/api/dem?dem_crs=EPSG:32632",
                    files={"file": ("bare.tif", raw, "image/tiff")})
    assert r.status_code == 200, r.text
    assert r.json()["dem"]["crs"] == "EPSG:32632"
    assert json.loads((project / "project.json").read_text())["dem_crs"] == "EPSG:32632"


def test_import_3d_layer_beside_drawn_2d_features(calibrated_copy, tmp_path):
    """A 3-D imported layer keeps its Z; drawn 2-D features beside it are saved draped
    on the DEM (not at Z = 0) and read back so."""
    import shapely

    from glmono.server.project import Project

    c, folder = calibrated_copy
    (a, b) = _gcp_xy(folder, "g01", "g02")
    f = _write_layer(tmp_path / "mast.gpkg", [shapely.Point(a[0], a[1], 2500.0)], "EPSG:32632")
    feat = _upload_layer(c, f).json()["features"][0]
    assert feat["geometry"]["coordinates"][2] == 2500.0
    m = c.post("/api/features/map", json={"geometry": {"type": "Point",
                                                       "coordinates": list(b)}}).json()
    z = c.get(f"/api/height?x={b[0]}&y={b[1]}").json()["z"]
    again = Project(folder)
    try:
        zs = {x["fid"]: shapely.get_coordinates(x["geometry"], include_z=True)[0, 2]
              for x in again.features["map"]}
    finally:
        again.close()
    assert zs[feat["fid"]] == 2500.0 and zs[m["fid"]] == pytest.approx(z, abs=0.01)


def test_project_dem_without_crs_still_shows_the_photo(project, tmp_path):
    """A project whose DEM file carries no CRS (the Finse DSM's case): the page still gets
    the photo, the DEM's problem comes as dem_error in the web app's words (the Project
    dialog's CRS field, no CLI flag); started with dem_crs (glmono serve --dem-crs) the
    same project works and stores the CRS."""
    import rasterio

    with rasterio.open(project / "dem.tif") as src:
        profile, data = src.profile, src.read()
    profile.update(crs=None)
    with rasterio.open(project / "dem.tif", "w", **profile) as dst:
        dst.write(data)
    with client_for(project) as c:
        state = c.get("/api/project").json()
        assert state["photo"]["width"] > 0 and state["dem"] is None
        assert state["map_layers"] == []
        msg = state["dem_error"]
        assert "no CRS" in msg and "Project dialog's DEM CRS field" in msg
        assert "--" not in msg and str(project) not in msg
        assert c.get("/api/photo/tiles/0/0/0.jpg").status_code == 200
    with app_client(project, dem_crs="EPSG:32632") as c:
        state = c.get("/api/project").json()
        assert state["dem_error"] is None and state["dem"]["crs"] == "EPSG:32632"
    assert json.loads((project / "project.json").read_text())["dem_crs"] == "EPSG:32632"


def test_serve_has_dem_crs_option():


    res = run_cli("serve", "--help")
    assert res.exit_code == 0 and "--dem-crs" in res.output


@pytest.mark.slow
def test_import_label_image_maps_its_classes(calibrated_copy, tmp_path):
    """A label image on the photo (palette PNG) → one map feature per class, equal to what
    glmono monoplot makes of it (glmono.labels), its photo counterpart inside the frame."""
    import shapely
    from PIL import Image

    from glmono.camera import Camera
    from glmono.labels import label_map, label_polygons, read_label_image
    from glmono.workflow import open_terrain

    c, folder = calibrated_copy
    cam = Camera.load(folder / "camera.json")
    W, H = cam.image_size
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    lab = np.where(v < H // 2, 0, 1 + (u >= W // 2)).astype(np.uint8)
    img = Image.fromarray(lab, mode="P")
    img.putpalette([0, 0, 0, 20, 160, 20, 200, 200, 200])
    img.save(tmp_path / "labels.png")
    r = c.post("/api/features/labels/import",
               files={"file": ("labels.png", (tmp_path / "labels.png").read_bytes(),
                               "image/png")})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["imported"] == 2 and [f["class"] for f in body["features"]] == ["1", "2"]
    assert body["features"][0]["attributes"]["colour"] == "#14a014"
    terrain = open_terrain(folder / "dem.tif", cam)
    ref = label_polygons(label_map(cam, terrain, read_label_image(tmp_path / "labels.png",
                                                                  cam.image_size)), terrain)
    for f, g, a in zip(body["features"], ref.geometry, ref.column("surface_m2"), strict=True):
        got = shapely.geometry.shape(f["geometry"])
        assert abs(got.area - shapely.area(g)) < 1e-6 * g.area
        assert f["attributes"]["surface_m2"] == pytest.approx(a)
        # back on the photo: inside the frame, in the lower half the classes were painted
        # on (to the few pixels half a map cell spans there)
        u0, v0, u1, v1 = shapely.geometry.shape(f["counterpart"]).bounds
        assert -0.5 <= u0 and u1 <= W - 0.5 + 1e-6 and H // 2 - 6 <= v0 and v1 <= H
    # a label image of another size: one message, nothing added
    Image.fromarray(lab[:, :-1]).save(tmp_path / "small.png")
    r = c.post("/api/features/labels/import",
               files={"file": ("small.png", (tmp_path / "small.png").read_bytes(),
                               "image/png")})
    assert r.status_code == 400 and "image_size" in r.json()["error"]
    assert len(c.get("/api/features").json()["map"]) == 2


def test_dem_nodata_field(client, project):
    """A DEM whose missing data is a frame of zeros (no nodata declared): the state names
    the suspect value for the app to show; the nodata box (dem_nodata) declares it."""
    import rasterio

    with rasterio.open(project / "dem.tif") as src:
        profile, data = src.profile, src.read(1).astype("float32")
    data[:8], data[-8:], data[:, :8], data[:, -8:] = 0.0, 0.0, 0.0, 0.0
    profile.update(dtype="float32", nodata=None)
    framed = project / "framed_src.tif"
    with rasterio.open(framed, "w", **profile) as dst:
        dst.write(data, 1)
    raw = framed.read_bytes()
    r = client.post("/api/dem", files={"file": ("framed.tif", raw, "image/tiff")})
    suspect = r.json()["dem"]["suspect_nodata"]
    assert suspect["value"] == 0.0 and suspect["cells"] == int((data == 0).sum())
    r = client.post("/api/dem?dem_nodata=0", files={"file": ("framed2.tif", raw, "image/tiff")})
    assert r.status_code == 200, r.text
    dem = r.json()["dem"]
    assert dem["suspect_nodata"] is None and dem["nodata"] == 0.0 and dem["z_range"][0] > 0
    assert json.loads((project / "project.json").read_text())["dem_nodata"] == 0.0
    assert 'id="dem-nodata"' in client.get("/").text
