"""glmono serve: Find camera (POST /api/register) on synthetic scenes with a known camera.

The scene is tests/register_scenes.py's (a ridged fractal terrain, textured, with haze and
a sky gradient), 640x480 px; the photo is registered through the web app's route, which
calls the same workflow function as ``glmono register``. The camera found is compared with
the true one by where they put the terrain the true camera sees (the issue's 1.5 px
median at 1600x1200, scaled to 640 px wide: 0.6 px).
"""

from __future__ import annotations

import hashlib
import json
import shutil

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="glmono serve needs fastapi (pip install glmono[serve])")
pytest.importorskip("httpx", reason="FastAPI's TestClient needs httpx")

from register_scenes import make_register_scene, terrain_point_errors  # noqa: E402
from serve_helpers import app_client  # noqa: E402

from glmono.camera import Camera  # noqa: E402
from glmono.gcps import read_gcps  # noqa: E402

SIZE = (640, 480)
TRUE_POSITION_MEDIAN_PX = 1.5 * SIZE[0] / 1600


def _project(sc, dest, files=("dem.tif", "photo.png")):
    dest.mkdir(parents=True)
    for name in files:
        shutil.copy(sc.folder / name, dest / name)
    return dest


def find_camera(client, body, timeout_s: float = 240.0) -> dict:
    """Find camera as the page runs it: POST /api/register starts the job (202), GET
    /api/register is polled until it ends; returns its last status (a field the POST
    refused at once: {"state": "refused", "error": ...})."""
    import time

    r = client.post("/api/register", json=body)
    if r.status_code == 400:
        return {"state": "refused", "error": r.json()["error"]}
    assert r.status_code == 202, r.text
    job = r.json()
    t0 = time.monotonic()
    while job["state"] == "running":
        assert time.monotonic() - t0 < timeout_s, job
        time.sleep(0.2)
        r = client.get("/api/register")
        assert r.status_code == 200, r.text
        job = r.json()
    return job


def _digest(folder) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and ".glmono-cache" not in p.parts}


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return make_register_scene(tmp_path_factory.mktemp("find-camera"), image_size=SIZE)


def test_find_camera_registers_and_fills_the_gcp_table(scene, tmp_path):
    folder = _project(scene, tmp_path / "proj")
    truth = scene.truth
    # one hand-picked GCP (a terrain point the true camera sees) is kept and fitted too
    from glmono.lookup import pixel_to_world

    xyz = pixel_to_world(truth, scene.terrain, np.array([[320.0, 400.0]]))[0, :3]
    with app_client(folder) as c:
        r = c.post("/api/gcps", json={"id": "h1", "u": 320.0, "v": 400.0, "x": xyz[0],
                                      "y": xyz[1], "z": xyz[2]})
        assert r.status_code == 200, r.text
        with (scene.folder / "landcover.tif").open("rb") as fh:  # the ortho to match with
            r = c.post("/api/map/layers", files={"file": ("landcover.tif", fh, "image/tiff")})
        assert r.status_code == 200, r.text
        x, y, z = truth.position
        out = find_camera(c, {"x": x, "y": y, "z": z, "fov": [30, 90],
                              "position_sigma": 10, "ortho": "landcover"})
        assert out["state"] == "done", out
        assert out["done"] == out["total"] == 7 and out["error"] is None
        reg = out["registration"]
        cam = Camera.from_dict(out["camera"])
        # the camera found puts the terrain where the true camera does
        err = terrain_point_errors(cam, truth, scene.terrain, step=10)
        assert np.median(err) < TRUE_POSITION_MEDIAN_PX, np.median(err)
        assert np.percentile(err, 90) < 3 * TRUE_POSITION_MEDIAN_PX
        assert cam.calibration["method"] == "register"
        assert Camera.load(folder / "camera.json").to_dict() == out["camera"]
        # the skylines drawn over the photo: the photo's across the frame, the DEM's at
        # the solution on it (within the skyline RMS the registration reports)
        photo_sky = np.vstack([np.array(line) for line in reg["photo_skyline"]])
        dem_sky = np.vstack([np.array(line) for line in reg["dem_skyline"]])
        assert np.ptp(photo_sky[:, 0]) > 0.9 * SIZE[0]
        rows = np.interp(dem_sky[:, 0], photo_sky[:, 0], photo_sky[:, 1])
        assert np.median(np.abs(rows - dem_sky[:, 1])) < 1.5
        assert reg["skyline_rmse_px"] < 1.5 and reg["ambiguity"] < 0.9
        # an unframed photo: nothing left out as printed, no mask given
        assert not (reg["auto_mask"] or {}).get("bands") and not reg["masked"]
        # the GCP table: the hand-picked one first, then the automatic ones
        gcps = out["gcps"]
        assert gcps[0]["id"] == "h1" and gcps[0]["u"] == 320.0
        auto = json.loads((folder / "project.json").read_text())["auto_gcps"]
        assert reg["auto_gcps"] == len(auto) == len(gcps) - 1 >= 20
        assert [g["id"] for g in gcps[1:]] == auto and "h1" not in auto
        table = read_gcps(folder / "gcps.csv")
        assert list(table.ids) == [g["id"] for g in gcps]
        # each automatic GCP is a true correspondence: the true camera projects its
        # world point onto its photo pixel (matching error only)
        a = table.xyz[1:][table.use[1:]]
        dev = np.linalg.norm(truth.project(a) - table.uv[1:][table.use[1:]], axis=1)
        assert np.median(dev) < 1.0, np.median(dev)
        assert out["calibration"]["gcps"][0]["id"] == "h1"
        # σ (glmono.register_sigma): each free parameter's the larger of the distance-band
        # jackknife's and the floor (the automatic GCPs counted as at most
        # SIGMA_EFFECTIVE_COUNT independent ones, the hand-picked one in full): the floor
        # from the table, every factor at least that, and the truth within 3 σ of each
        # free parameter (benchmarks/bench_register_sigma.py is the Monte Carlo check of
        # σ over many scenes)
        from glmono.register_sigma import (
            JACKKNIFE_BLOCKS,
            MIN_BLOCK_GCPS,
            MIN_BLOCKS,
            SIGMA_EFFECTIVE_COUNT,
        )

        used = [g["use"] for g in gcps]
        n_auto = sum(used[1:])
        floor = np.sqrt((used[0] + n_auto) / (used[0] + min(n_auto, SIGMA_EFFECTIVE_COUNT)))
        # factors on the free parameters; the held lens terms' prior σ (the consider
        # covariance) after them
        factors = cam.calibration["sigma_factors"]
        held = cam.calibration["sigma_held_prior"]
        assert list(factors) + list(held) == cam.calibration["covariance_params"]
        assert not set(factors) & set(held)
        assert all(cam.calibration["sigma"][n] == pytest.approx(s, rel=1e-12)
                   for n, s in held.items())
        assert min(factors.values()) >= floor * (1 - 1e-12)
        assert cam.calibration["sigma_inflation"] == pytest.approx(max(factors.values()))
        bands = min(JACKKNIFE_BLOCKS, n_auto // MIN_BLOCK_GCPS)
        assert cam.calibration["sigma_jackknife_blocks"] == (bands if bands >= MIN_BLOCKS
                                                             else 0)
        from glmono.camera import PARAMETER_NAMES

        sigma = out["calibration"]["sigma"]
        assert sigma == pytest.approx(cam.calibration["sigma"], rel=1e-12)
        found, true = cam.to_vector(), truth.to_vector()
        for name in cam.calibration["covariance_params"]:
            i = PARAMETER_NAMES.index(name)
            assert abs(found[i] - true[i]) < 3 * sigma[name], (name, found[i], true[i])
        # the user edits them and calibrates again from the table: the position keeps
        # Find camera's prior as the registration does (freed, the automatic GCPs, all on
        # distant terrain, let it drift by 1.3 m and put the terrain 34 px off, median;
        # held, 0.07 px): the terrain beyond 300 m and all of it where the true camera
        # puts it
        assert json.loads((folder / "project.json").read_text())["register_position"] == \
            pytest.approx([x, y, z, 10.0])
        first = auto[0]
        r = c.put(f"/api/gcps/{first}", json={"use": False})
        assert r.status_code == 200 and r.json()["use"] is False
        r = c.post("/api/calibrate", json={})
        assert r.status_code == 200, r.text
        again = Camera.from_dict(r.json()["camera"])
        assert "position held at Find camera's" in r.json()["calibration"]["position_note"]
        assert np.linalg.norm(again.center - cam.center) < 1e-6
        far = terrain_point_errors(again, truth, scene.terrain, step=20, min_distance=300.0)
        assert np.median(far) < TRUE_POSITION_MEDIAN_PX, np.median(far)
        err = terrain_point_errors(again, truth, scene.terrain, step=10)
        assert np.median(err) < TRUE_POSITION_MEDIAN_PX, np.median(err)
        # a manual calibration drops the registration's skylines from the page's state
        assert c.get("/api/project").json()["registration"] is None


def test_find_camera_refusal_changes_nothing(tmp_path):
    sc = make_register_scene(tmp_path / "symmetric", image_size=(400, 300), symmetric=True,
                             hfov=60.0)
    folder = _project(sc, tmp_path / "proj")
    with app_client(folder) as c:
        c.get("/api/project")
        before = _digest(folder)
        x, y, z = sc.truth.position
        job = find_camera(c, {"x": x, "y": y, "z": z, "fov": [45, 75]})
        assert job["state"] == "failed", job
        msg = job["error"]
        assert "two headings" in msg and "pick a few GCPs by hand" in msg
        assert "glmono" not in msg
        assert "\n" not in msg and "Traceback" not in msg
        assert _digest(folder) == before
        assert not (folder / "camera.json").exists()
        state = c.get("/api/project").json()
        assert state["camera"] is None and state["registration"] is None


def test_find_camera_bad_input(scene, tmp_path):
    folder = _project(scene, tmp_path / "proj")
    x, y, _ = scene.truth.position
    with app_client(folder) as c:
        before = _digest(folder)
        for body, message in [
            ({"x": "east", "y": y}, "x must be a number"),
            ({"x": x}, "y is missing"),
            ({"x": x, "y": y, "fov": [30]}, "two numbers"),
            ({"x": x, "y": y, "position_sigma": -1, "fov": [30, 90]}, "sigma must be "
             "positive"),
            ({"x": x, "y": y, "fov": [90, 30]}, "field of view range"),
            ({"x": 1.0, "y": 2.0}, "outside the DEM"),
            ({"x": x, "y": y, "ortho": "nothing"}, "no base layer"),
        ]:
            job = find_camera(c, body)
            assert job["state"] in ("refused", "failed"), (body, job)
            assert message in job["error"], (body, job)
        assert "Find camera: click the camera's position" in \
            find_camera(c, {"x": 1.0, "y": 2.0})["error"]
        r = c.post("/api/register", json={"x": x, "y": y, "hold_position": "yes"})
        assert r.status_code == 400 and "hold_position" in r.json()["error"]
        r = c.delete("/api/register")
        assert r.status_code == 400 and "not running" in r.json()["error"]
        assert _digest(folder) == before
    empty = _project(scene, tmp_path / "no-dem", files=("photo.png",))
    with app_client(empty) as c:
        r = c.post("/api/register", json={"x": x, "y": y})
        assert r.status_code == 400 and "no DEM" in r.json()["error"]


def test_find_camera_job_holds_the_position_uses_the_mask_and_blocks_nothing(scene,
                                                                             tmp_path):
    """Over real HTTP (uvicorn in a thread, httpx): a mask uploaded like every other
    file (a junk one refused and not kept), then Find camera with the position held 2 m
    off the truth, as a job whose progress is polled while read-outs (the GL thread)
    and photo tiles go on answering; then Calibrate keeps the position, and a second
    job stopped at once changes nothing."""
    import time

    from PIL import Image
    from serve_helpers import TOKEN, live_server

    from glmono.register import STAGES
    from glmono.server.registration import HELD_POSITION_SIGMA_M

    folder = _project(scene, tmp_path / "proj")
    truth = scene.truth
    truth.save(folder / "camera.json")  # a camera to read out while Find camera runs
    W, H = SIZE
    mask = np.zeros((H, W), np.uint8)
    mask[:, : W // 4] = 255  # the left quarter ignored
    Image.fromarray(mask).save(tmp_path / "mask.png")
    with live_server(folder) as (_server, url), httpx_client(url, TOKEN) as c:
        r = c.post("/api/register/mask", files={"file": ("junk.png", b"\x89PNGjunk")})
        assert r.status_code == 400 and "cannot read the mask" in r.json()["error"]
        assert not (folder / "junk.png").exists()
        with (tmp_path / "mask.png").open("rb") as fh:
            r = c.post("/api/register/mask", files={"file": ("mask.png", fh, "image/png")})
        assert r.status_code == 200, r.text
        assert c.get("/api/project").json()["register_mask"] == {"name": "mask.png"}
        with (scene.folder / "landcover.tif").open("rb") as fh:  # the ortho to match with
            assert c.post("/api/map/layers", files={"file": ("landcover.tif", fh)}) \
                .status_code == 200
        x, y, z = truth.position
        given = np.array([x + 2.0, y, z])
        body = {"x": given[0], "y": y, "z": z, "fov": [30, 90], "position_sigma": 10,
                "hold_position": True, "ortho": "landcover"}
        r = c.post("/api/register", json=body)
        assert r.status_code == 202, r.text
        job = r.json()
        r = c.post("/api/register", json=body)
        assert r.status_code == 400 and "already running" in r.json()["error"]
        answered, progress = 0, []
        line = {"type": "LineString", "coordinates": [[300.0, 400.0], [340.0, 380.0]]}
        while job["state"] == "running":
            # live monoplotting runs on the GL thread at every request, read-outs and
            # tiles beside it (the first of each computes the work LUT, the tiles)
            r = c.post("/api/monoplot", json={"geometry": line})
            assert r.status_code == 200 and r.json()["geometry"]["type"] == "LineString"
            ro = c.get("/api/readout/photo", params={"u": 320.0, "v": 400.0})
            assert ro.status_code == 200 and ro.json()["hit"], ro.text
            assert c.get("/api/photo/tiles/0/0/0.jpg").status_code == 200
            job = c.get("/api/register").json()
            if job["state"] == "running":  # answered while the registration ran
                answered += 1
                progress.append((job["done"], job["total"]))
            time.sleep(0.5)
        assert job["state"] == "done", job
        assert answered >= 3, answered
        done = [d for d, total in progress if total is not None]
        assert done == sorted(done) and len(set(done)) >= 3, progress
        assert {total for _, total in progress} <= {None, len(STAGES)}
        # the position held where it was given
        cam = Camera.from_dict(job["camera"])
        assert np.linalg.norm(cam.center - given) < 0.02, cam.center - given
        assert job["registration"]["position_prior"] == pytest.approx(
            [*given, HELD_POSITION_SIGMA_M])
        # the mask reached the registration: no skyline and no automatic GCP in it
        reg = job["registration"]
        assert reg["masked"] and reg["auto_gcps"] >= 10
        photo_sky = np.vstack([np.array(line) for line in reg["photo_skyline"]])
        assert photo_sky[:, 0].min() > W // 4 - 1 and np.ptp(photo_sky[:, 0]) > 0.6 * W
        assert min(g["u"] for g in job["gcps"]) > W // 4 - 1
        # 2 m off, the distant terrain (800-1150 m) still lands where the true camera
        # puts it: a 2 m parallax is at most 2 / 800 rad there (1.4 px at f = 554 px),
        # and the orientation takes up most of it
        far = terrain_point_errors(cam, truth, scene.terrain, step=10, min_distance=700.0)
        assert np.median(far) < 2 * TRUE_POSITION_MEDIAN_PX, np.median(far)
        # Calibrate keeps the held position
        r = c.post("/api/calibrate", json={})
        assert r.status_code == 200, r.text
        again = Camera.from_dict(r.json()["camera"])
        assert np.linalg.norm(again.center - given) < 0.02
        # a job stopped at once ends cancelled and changes nothing
        before = _digest(folder)
        assert c.post("/api/register", json=body).status_code == 202
        assert c.delete("/api/register").json()["state"] == "running"
        t0 = time.monotonic()
        while (job := c.get("/api/register").json())["state"] == "running":
            assert time.monotonic() - t0 < 120
            time.sleep(0.1)
        assert job["state"] == "cancelled" and "nothing changed" in job["error"]
        assert _digest(folder) == before
        # without the mask again (the file stays in the folder)
        assert c.delete("/api/register/mask").status_code == 200
        assert c.get("/api/project").json()["register_mask"] is None
        assert (folder / "mask.png").exists()


def test_calibrate_frees_the_kept_position_when_the_gcps_say_where_it_is(tmp_path):
    """The other side of keeping Find camera's position prior (held in the test above,
    where the automatic GCPs lie far off): GCPs all over the frame (the demo's 30, near
    and far, here standing in for automatic ones) and a prior 5 m off: Calibrate frees
    the position (the χ² test passes) and the GCPs bring it back to the true camera.
    Its lens selection frees a group only on a leave-one-out gain beyond one standard
    error (automatic GCPs' errors are not independent): the principal point, whose gain
    here is 0.088 +- 0.106 (sigma units²), stays at the centre."""
    from serve_helpers import demo_scene, fresh_project

    folder = fresh_project(tmp_path, tmp_path / "proj")
    truth = Camera.load(demo_scene(tmp_path) / "truth_camera.json")
    ids = [str(i) for i in read_gcps(folder / "gcps.csv").ids]
    prior = [truth.center[0] + 5.0, truth.center[1], truth.center[2], 10.0]
    (folder / "project.json").write_text(json.dumps({
        "glmono_project": 1, "photo": "photo.jpg", "dem": "dem.tif", "base_layers": [],
        "auto_gcps": ids, "register_position": prior}))
    with app_client(folder) as c:
        r = c.post("/api/calibrate", json={})
        assert r.status_code == 200, r.text
        assert "the GCPs move the position" in r.json()["calibration"]["position_note"]
        cam = Camera.from_dict(r.json()["camera"])
    selection = {s["group"]: s for s in cam.calibration["selection"]}
    for s in selection.values():
        gain = s["loo_before"] ** 2 - s["loo_after"] ** 2  # the mean paired change, negated
        assert s["freed"] == (gain > s["se"]), s
    assert selection["k1"]["freed"] and not selection["principal_point"]["freed"]
    assert "cx" not in cam.calibration["free"]
    # within about the 0.51 m of a calibration without any prior (the demo's figure),
    # not at the prior 5 m off
    assert np.linalg.norm(cam.center - truth.center) < 1.0, cam.center - truth.center


@pytest.mark.finse
@pytest.mark.slow
def test_calibrate_after_find_camera_keeps_the_camera_on_finse(finse, tmp_path):
    """On the Finse webcam (the measured position, σ 2 m) Find camera moves the camera
    2.7 m up from the measured position (its relief matches' height scan and GCPs): a
    Calibrate of the same table right after keeps the position there, not at the prior
    (held at the prior it put the 45 surveyed GCPs 40.8 px off, RMS), and chooses the
    same lens terms on the relief matches' independent subset, so the 45 surveyed GCPs,
    which neither sees, land as Find camera's camera puts them."""
    from conftest import FINSE_CRS, FINSE_DSM, FINSE_GCPS, FINSE_PHOTO

    folder = tmp_path / "finse"
    folder.mkdir()
    shutil.copy(FINSE_PHOTO, folder / "photo.jpg")
    shutil.copy(FINSE_DSM, folder / "dem.tif")
    surveyed = read_gcps(FINSE_GCPS)

    def rms(cam):
        return float(np.sqrt(np.mean(np.sum((cam.project(surveyed.xyz) - surveyed.uv) ** 2,
                                            axis=1))))

    with app_client(folder, dem_crs=FINSE_CRS) as c:
        out = find_camera(c, {"x": 419169.2, "y": 6718421.3, "z": 1212.47,
                              "position_sigma": 2}, timeout_s=900)
        assert out["state"] == "done", out
        found = Camera.from_dict(out["camera"])
        r = c.post("/api/calibrate", json={})
        assert r.status_code == 200, r.text
        again = Camera.from_dict(r.json()["camera"])
    assert found.center[2] - 1212.47 > 1.5  # Find camera moved it up
    assert np.linalg.norm(again.center - found.center) < 1e-6
    record = again.calibration
    assert record["overlap_factor"] > 2 and record["independent_gcps"] < 100
    assert [n for n in record["free"] if n in ("cx", "cy", "k3", "p1", "p2")] == \
        [n for n in found.calibration["free"] if n in ("cx", "cy", "k3", "p1", "p2")]
    assert rms(found) < 10.8  # the 3 x calibrate's 3.6 px
    assert abs(rms(again) - rms(found)) < 0.5, (rms(again), rms(found))


def httpx_client(url: str, token: str):
    """An httpx client of a live server with the token in the header, as a script."""
    import httpx

    return httpx.Client(base_url=url.split("?")[0].rstrip("/"),
                        headers={"Authorization": f"token {token}"}, timeout=120)


@pytest.mark.slow
def test_find_camera_in_the_browser(scene, tmp_path):
    """The page: Find camera, one click on the map at the camera, the fields, the run;
    the skylines drawn over the photo, the automatic GCPs in the table; a position typed
    off the DEM ends in the banner."""
    import os

    playwright = pytest.importorskip("playwright.sync_api",
                                     reason="browser tests need the playwright package")
    from serve_helpers import ARTIFACTS, CHROMIUM, CHROMIUM_ARGS, live_server

    if not os.access(CHROMIUM, os.X_OK):
        pytest.skip(f"browser tests need Debian's chromium at {CHROMIUM}")
    folder = _project(scene, tmp_path / "proj")
    shots = ARTIFACTS / "serve"
    shots.mkdir(parents=True, exist_ok=True)
    truth = scene.truth
    errors = []
    with live_server(folder) as (_server, url), playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1600, "height": 900})
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(url)
            page.wait_for_function("window.glmono && window.glmono.loaded")
            page.wait_for_function("[...window.glmonoViews.map.tiles.values()]"
                                   ".some(t => t.ok)")
            # the land cover as a base layer: it colours the synthetic view to match
            page.set_input_files("#upload-layer", str(scene.folder / "landcover.tif"))
            page.wait_for_function("window.glmonoViews.map.layers"
                                   ".some(l => l.id === 'base:landcover')")
            page.click("#find-camera")
            page.wait_for_selector("#register-form:not(.hidden)")
            page.select_option("#reg-ortho", "landcover")
            x, y, z = truth.position
            sx, sy = page.evaluate(f"window.glmonoViews.map.toScreen({x}, {y})")
            box = page.locator("#map-canvas").bounding_box()
            page.mouse.click(box["x"] + sx, box["y"] + sy)
            # the click lands within a screen pixel of the position (the map's scale)
            cell = page.evaluate("(() => { const v = window.glmonoViews.map; "
                                 "const [a] = v.toScreen(0, 0), [b] = v.toScreen(100, 0); "
                                 "return 100 / Math.abs(b - a); })()")
            assert abs(float(page.input_value("#reg-x")) - x) < 1.5 * cell + 0.01
            assert abs(float(page.input_value("#reg-y")) - y) < 1.5 * cell + 0.01
            # the exact position (as a user would type the measured one), the FOV range
            page.fill("#reg-x", f"{x:.2f}")
            page.fill("#reg-y", f"{y:.2f}")
            page.fill("#reg-z", f"{z:.2f}")
            page.fill("#reg-fov-min", "30")
            page.fill("#reg-fov-max", "90")
            page.check("#reg-hold")  # a measured position: held
            assert page.is_disabled("#reg-sigma")
            page.click("#reg-run")
            # the job's progress shows while it runs
            page.wait_for_selector("#reg-progress:not(.hidden)")
            page.wait_for_function("document.querySelector('#reg-stage').textContent"
                                   ".includes('stage ')", timeout=60000)
            page.wait_for_function("window.glmono.registration !== null && "
                                   "window.glmono.registration !== undefined",
                                   timeout=240000)
            assert page.is_hidden("#reg-progress")
            page.wait_for_timeout(500)
            page.screenshot(path=str(shots / "find-camera.png"))
            reg = page.evaluate("window.glmono.registration")
            assert page.input_value("#overlay") == "registration"
            rows = page.locator("#gcp-table tbody tr").count()
            assert rows == reg["auto_gcps"] >= 20
            assert "Find camera" in page.text_content("#calib-summary")
            cam = Camera.load(folder / "camera.json")
            err = terrain_point_errors(cam, truth, scene.terrain, step=20)
            assert np.median(err) < TRUE_POSITION_MEDIAN_PX, np.median(err)
            assert cam.calibration["position_prior"][3] == 0.01  # held
            # a mask through the Find camera panel's Mask… button
            from PIL import Image

            Image.fromarray(np.zeros((SIZE[1], SIZE[0]), np.uint8)).save(
                tmp_path / "mask.png")
            page.click("#find-camera")
            page.set_input_files("#reg-mask-file", str(tmp_path / "mask.png"))
            page.wait_for_function("document.querySelector('#reg-mask-name').textContent"
                                   " === 'mask: mask.png'")
            assert json.loads((folder / "project.json").read_text())["register_mask"] == \
                "mask.png"
            # a refusal (here: a position off the DEM) ends in the banner, camera kept
            page.click("#find-camera")
            page.fill("#reg-x", "1")
            page.fill("#reg-y", "2")
            page.click("#reg-run")
            page.wait_for_function("document.querySelector('#banner-text').textContent"
                                   ".includes('outside the DEM')")
            assert "Find camera: click the camera's position" in \
                page.text_content("#banner-text")
            assert page.evaluate("document.querySelector('#banner').className") == "banner"
            assert Camera.load(folder / "camera.json").to_dict() == cam.to_dict()
        finally:
            browser.close()
    assert errors == []
