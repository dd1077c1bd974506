"""glmono serve in headless Chromium (Debian's, driven by Playwright): the main workflow.

Load the demo project, add a GCP by clicking both views, calibrate, draw a polygon on the
photo and see it on the map, read-outs on hover, an error in the banner, export a
GeoPackage and read it back with pyogrio. Screenshots go to tests/artifacts/serve/.
Every page opens the URL glmono serve prints (with its token); one opens it the way the
command does (a private redirect file), one is a hostile page (DNS rebinding, cross-site
POSTs) in a browser that holds the app's cookie.
"""

from __future__ import annotations

import os

import pytest
from conftest import copy_without_crs

pytest.importorskip("fastapi", reason="glmono serve needs fastapi (pip install glmono[serve])")
playwright = pytest.importorskip("playwright.sync_api",
                                 reason="browser tests need the playwright Python package")

from serve_helpers import (  # noqa: E402
    ARTIFACTS,
    CHROMIUM,
    CHROMIUM_ARGS,
    demo_scene,
    fresh_project,
    live_server,
)

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not os.access(CHROMIUM, os.X_OK),
                       reason=f"browser tests need Debian's chromium at {CHROMIUM} "
                              "(apt-get install chromium)"),
]


@pytest.fixture(scope="module")
def browser():
    with playwright.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


def screen_point(page, view, x, y):
    """Page coordinates of content point (x, y) of the 'photo' or 'map' view."""
    sx, sy = page.evaluate(f"window.glmonoViews.{view}.toScreen({x}, {y})")
    box = page.locator(f"#{view}-canvas").bounding_box()
    return box["x"] + sx, box["y"] + sy


def open_app(browser, url, errors):
    """A 1600x900 page of the app at url (a browser or a browser context), loaded and
    showing photo tiles; page errors are appended to ``errors``."""
    page = browser.new_page() if isinstance(browser, playwright.BrowserContext) else \
        browser.new_page(viewport={"width": 1600, "height": 900})
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url)  # the URL glmono serve prints, with its token
    page.wait_for_function("window.glmono && window.glmono.loaded")
    cookies = page.context.cookies()
    assert [c["httpOnly"] and c["sameSite"] == "Strict" for c in cookies] == [True]
    page.wait_for_function("[...window.glmonoViews.photo.tiles.values()].some(t => t.ok)")
    return page


def test_main_workflow(browser, tmp_path_factory, tmp_path):
    import pyogrio

    shots = ARTIFACTS / "serve"
    shots.mkdir(parents=True, exist_ok=True)
    base = tmp_path_factory.mktemp("browser")
    demo_scene(base)
    folder = fresh_project(base, tmp_path / "proj")
    errors = []
    with live_server(folder) as (_server, url):
        page = open_app(browser, url, errors)
        page.wait_for_function("[...window.glmonoViews.map.tiles.values()].some(t => t.ok)")
        page.wait_for_timeout(300)
        page.screenshot(path=str(shots / "01-loaded.png"))
        assert page.locator("#gcp-table tbody tr").count() == 30

        # --- a GCP by clicking the photo, then the map, then naming it
        g = page.evaluate("window.glmono.gcps.find(g => g.id === 'g03')")
        page.click("#modes button[data-mode=gcp]")
        page.mouse.click(*screen_point(page, "photo", g["u"] + 0.3, g["v"] - 0.2))
        page.mouse.click(*screen_point(page, "map", g["x"] + 1.0, g["y"] - 1.0))
        page.wait_for_selector("#gcp-form:not(.hidden)")
        page.fill("#gcp-name", "clicked")
        page.press("#gcp-name", "Enter")
        page.wait_for_function("window.glmono.gcps.some(g => g.id === 'clicked')")
        new = page.evaluate("window.glmono.gcps.find(g => g.id === 'clicked')")
        assert abs(new["u"] - g["u"]) < 1.5 and abs(new["v"] - g["v"]) < 1.5
        assert abs(new["x"] - g["x"]) < 15 and abs(new["y"] - g["y"]) < 15
        assert new["z"] is not None
        assert "clicked" in (folder / "gcps.csv").read_text()

        # --- calibrate
        page.click("#modes button[data-mode=navigate]")
        page.click("#calibrate")
        page.wait_for_function("document.querySelector('#calib-summary').textContent"
                               ".includes('RMSE')", timeout=60000)
        assert (folder / "camera.json").exists()
        page.wait_for_function("window.glmonoViews.map.layers.some(l => l.id === 'ortho')")
        page.wait_for_timeout(800)
        page.screenshot(path=str(shots / "02-calibrated.png"))
        res = page.locator("#gcp-table tbody tr td.res").first.text_content()
        assert res and float(res) < 5

        # --- read-outs on hover
        page.mouse.move(*screen_point(page, "photo", 600, 500))
        page.wait_for_function("document.querySelector('#readout').textContent"
                               ".includes('distance')")
        assert "error ±" in page.text_content("#readout")
        page.mouse.move(*screen_point(page, "map", g["x"], g["y"]))
        page.wait_for_function("document.querySelector('#readout').textContent"
                               ".includes('→ photo') || document.querySelector('#readout')"
                               ".textContent.includes('hidden')")

        # --- draw a polygon on the photo; it appears on the map
        page.click("#modes button[data-mode=polygon]")
        page.fill("#feature-class", "meadow")
        for u, v in [(150, 600), (420, 570), (440, 700), (170, 730)]:
            page.mouse.click(*screen_point(page, "photo", u, v))
        page.wait_for_function("window.glmono.preview && window.glmono.preview.geometry")
        page.screenshot(path=str(shots / "03-drawing.png"))
        page.keyboard.press("Enter")
        page.wait_for_function("window.glmono.features.photo.length === 1")
        feat = page.evaluate("window.glmono.features.photo[0]")
        assert feat["class"] == "meadow"
        assert feat["counterpart"]["type"] in ("Polygon", "MultiPolygon")
        ring = feat["counterpart"]["coordinates"]
        ring = ring[0][0] if feat["counterpart"]["type"] == "MultiPolygon" else ring[0]
        box = page.locator("#map-canvas").bounding_box()
        inside = [box["x"] <= sx <= box["x"] + box["width"] and
                  box["y"] <= sy <= box["y"] + box["height"]
                  for sx, sy in (screen_point(page, "map", x, y) for x, y, *_ in ring)]
        assert all(inside)  # drawn within the visible map
        page.wait_for_timeout(300)
        page.screenshot(path=str(shots / "04-polygon-on-map.png"))
        assert (folder / "drawn_photo_map.gpkg").exists()

        # --- skyline overlay
        page.click("#modes button[data-mode=navigate]")
        page.select_option("#overlay", "skyline")
        page.wait_for_function("window.glmono.overlayImg !== null")
        page.wait_for_timeout(300)
        page.screenshot(path=str(shots / "05-skyline.png"))

        # --- export a GeoPackage through the menu and read it back
        page.click("#export-menu summary")
        with page.expect_download() as dl:
            page.click("#export-gpkg")
        path = tmp_path / "download.gpkg"
        dl.value.save_as(path)
        info = pyogrio.read_info(path)
        assert info["features"] == 1 and "32632" in info["crs"]
        meta, _fids, wkb, data = pyogrio.raw.read(path)
        assert list(data[list(meta["fields"]).index("class")]) == ["meadow"]

        # --- an error the library raises shows in the banner, without a traceback
        page.click("#modes button[data-mode=gcp]")
        page.mouse.click(*screen_point(page, "photo", 600, 500))
        top = page.evaluate("window.glmono.project.dem.bounds")[3]
        box = page.locator("#map-canvas").bounding_box()
        x, y = page.evaluate(f"window.glmonoViews.map.toContent({box['width'] / 2}, 12)")
        assert y > top  # north of the DEM, inside the map view
        page.mouse.click(box["x"] + box["width"] / 2, box["y"] + 12)
        page.wait_for_selector("#gcp-form:not(.hidden)")
        page.click("#gcp-save")
        page.wait_for_selector("#banner:not(.hidden)")
        text = page.text_content("#banner-text")
        assert "off the DEM" in text and "Traceback" not in text
        page.screenshot(path=str(shots / "06-error-banner.png"))
        page.close()
    assert not errors, errors


def test_import_map_layer_and_dem_crs(browser, tmp_path_factory, tmp_path):
    """Import a GeoJSON map layer (EPSG:4326) and see it in the photo; a DEM without a
    CRS is refused in the banner until the CRS field is filled in."""
    import csv
    import json

    from pyproj import Transformer

    from glmono.server.project import Project

    shots = ARTIFACTS / "serve"
    shots.mkdir(parents=True, exist_ok=True)
    base = tmp_path_factory.mktemp("browser-import")
    demo_scene(base)
    folder = fresh_project(base, tmp_path / "proj")
    p = Project(folder)
    try:
        p.calibrate()
    finally:
        p.close()
    rows = {r["id"]: r for r in csv.DictReader(open(folder / "gcps.csv"))}
    to_ll = Transformer.from_crs("EPSG:32632", "EPSG:4326", always_xy=True)

    def ll(*ids):
        return [list(to_ll.transform(float(rows[i]["x"]), float(rows[i]["y"]))) for i in ids]

    ring = ll("g01", "g02", "g03")
    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"class": "pasture", "owner": "Nils"},
         "geometry": {"type": "Polygon", "coordinates": [ring + ring[:1]]}},
        {"type": "Feature", "properties": {"class": "trail"},
         "geometry": {"type": "LineString", "coordinates": ll("g04", "g05", "g06")}}]}
    layer = tmp_path / "farm.geojson"
    layer.write_text(json.dumps(doc))
    bare = copy_without_crs(folder / "dem.tif", tmp_path / "bare-dem.tif")

    errors = []
    with live_server(folder) as (_server, url):
        page = open_app(browser, url, errors)

        # --- Project > Import map layer…
        page.click("#project-menu summary")
        assert page.locator("label:has(#import-map-layer)").is_visible()
        assert page.locator("#dem-crs").is_visible()
        page.screenshot(path=str(shots / "07-project-menu.png"), clip={
            "x": 500, "y": 0, "width": 1100, "height": 220})
        page.set_input_files("#import-map-layer", str(layer))
        page.wait_for_function("window.glmono.features.map.length === 2")
        page.wait_for_selector("#banner:not(.hidden)")
        assert "2 features imported from farm.geojson" in page.text_content("#banner-text")
        feats = page.evaluate("window.glmono.features.map")
        assert [f["class"] for f in feats] == ["pasture", "trail"]
        assert feats[0]["attributes"]["owner"] == "Nils"
        assert feats[0]["geometry"]["coordinates"][0][0][0] == \
            pytest.approx(float(rows["g01"]["x"]), abs=0.01)
        # seen in the photo: the projection is inside the photo, near the GCPs' pixels
        poly = feats[0]["counterpart"]
        assert poly["type"] in ("Polygon", "MultiPolygon")
        pts = poly["coordinates"][0] if poly["type"] == "Polygon" else poly["coordinates"][0][0]
        for gid in ("g01", "g02", "g03"):
            u, v = float(rows[gid]["u"]), float(rows[gid]["v"])
            assert min(abs(x - u) + abs(y - v) for x, y in pts) < 8
        assert feats[1]["counterpart"]["type"] in ("LineString", "MultiLineString")
        assert page.locator("#feature-table tbody tr", has_text="map (imported)").count() == 2
        page.wait_for_timeout(300)
        page.screenshot(path=str(shots / "08-imported-map-layer.png"))

        # --- a DEM without a CRS: the library's message in the banner; with the CRS field, fine
        page.click("#banner-close")
        page.click("#project-menu summary")
        page.set_input_files("#upload-dem", str(bare))
        page.wait_for_selector("#banner:not(.hidden)")
        text = page.text_content("#banner-text")
        assert "no CRS" in text and "DEM CRS field" in text and "Traceback" not in text
        page.screenshot(path=str(shots / "09-dem-without-crs.png"))
        page.click("#banner-close")
        page.click("#project-menu summary")
        page.fill("#dem-crs", "EPSG:32632")
        page.set_input_files("#upload-dem", str(bare))
        page.wait_for_function("window.glmono.project.dem.path === 'bare-dem.tif'")
        assert page.evaluate("window.glmono.project.dem.crs") == "EPSG:32632"
        page.close()
    assert not errors, errors


EVIL_PAGE = """<!doctype html><body>
<form id="f" method="post" enctype="multipart/form-data" action="{app}api/gcps/import">
<input type="file" name="file" id="file"></form>
<script>
window.results = {{}};
(async () => {{
  // DNS rebinding: evil.example:PORT now resolves to 127.0.0.1; a same-origin read
  const r = await fetch("/api/export/camera.json");
  window.results.rebinding = [r.status, await r.text()];
  const fd = new FormData();
  fd.append("file", new Blob(["id,u,v,x,y,z,use\\n"], {{type: "text/csv"}}), "gcps.csv");
  const w = await fetch("/api/gcps/import", {{method: "POST", body: fd}});
  window.results.rebinding_write = w.status;
  // a cross-site multipart POST (no pre-flight), cookies asked for
  await fetch("{app}api/gcps/import", {{method: "POST", body: fd, mode: "no-cors",
                                        credentials: "include"}});
  window.results.posted = true;
}})().catch((e) => {{ window.results.error = String(e); window.results.posted = true; }});
</script>"""


def test_opened_like_glmono_serve_then_attacked(browser, tmp_path_factory, tmp_path):
    """The app opened the way `glmono serve` opens it: a private file:// page that
    redirects to the tokened URL (a cross-site navigation); the cookie is set, the page's
    API requests carry it, a reload works, a browser without it gets 403. Then that
    browser, holding the cookie, visits a hostile page: its DNS-rebinding read and write
    (the page's own host name now resolving to 127.0.0.1) get 403, its cross-site
    multipart POST and form submission change no file of the project."""
    import hashlib

    from serve_helpers import TOKEN

    from glmono.server.serve import redirect_file

    base = tmp_path_factory.mktemp("browser-attack")
    demo_scene(base)
    folder = fresh_project(base, tmp_path / "proj")
    (folder / "camera.json").write_bytes((demo_scene(base) / "truth_camera.json").read_bytes())

    def digest():
        return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
                for p in sorted(folder.iterdir()) if p.is_file()}

    errors = []
    with live_server(folder) as (_server, url):
        port = int(url.split(":")[2].split("/")[0])
        app = url.split("?")[0]
        b = browser.browser_type.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS + [
            "--host-resolver-rules=MAP evil.example 127.0.0.1",
            # Chromium's own guard against public pages reaching loopback, off: the
            # app must hold without it (other browsers lack it)
            "--disable-features=BlockInsecurePrivateNetworkRequests,"
            "PrivateNetworkAccessSendPreflights,PrivateNetworkAccessRespectPreflightResults,"
            "LocalNetworkAccessChecks"])
        opener = redirect_file(url)
        try:
            assert oct(opener.stat().st_mode & 0o777) == "0o600"
            assert oct(opener.parent.stat().st_mode & 0o777) == "0o700"
            ctx = b.new_context(viewport={"width": 1600, "height": 900})
            user = open_app(ctx, opener.as_uri(), errors)
            assert user.url == url
            assert user.locator("#gcp-table tbody tr").count() == 30
            user.reload()
            user.wait_for_function("window.glmono && window.glmono.loaded")
            assert user.locator("#gcp-table tbody tr").count() == 30
            other = b.new_page()  # another profile: no cookie, no token
            assert other.goto(app).status == 403
            other.close()

            before = digest()
            evil = f"http://evil.example:{port}/attack.html"
            ctx.route(evil, lambda route: route.fulfill(
                content_type="text/html", body=EVIL_PAGE.format(app=app)))
            page = ctx.new_page()
            page.goto(evil)
            page.wait_for_function("window.results && window.results.posted", timeout=30000)
            status, body = page.evaluate("window.results.rebinding")
            assert status == 403 and "Host" in body and "glmono_camera" not in body
            assert page.evaluate("window.results.rebinding_write") == 403
            assert "error" not in page.evaluate("window.results")
            # a form submission (a top-level cross-site navigation with a file): it reaches
            # the app, which refuses it (the SameSite=Strict cookie stayed behind)
            csv = tmp_path / "gcps.csv"
            csv.write_text("id,u,v,x,y,z,use\n")
            page.set_input_files("#file", str(csv))
            with page.expect_navigation():
                page.evaluate("document.getElementById('f').submit()")
            assert "wants its token" in page.content()
            assert TOKEN not in page.content()
            assert digest() == before
        finally:
            b.close()
            opener.unlink()
            opener.parent.rmdir()
    assert not errors, errors
