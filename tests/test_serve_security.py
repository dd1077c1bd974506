"""glmono serve is no door into the user's files: the attacks of issue 18 against a real
server on loopback (uvicorn in a thread, or the ``glmono serve`` command itself), over
real HTTP (httpx).

Each attack must be refused with a 4xx and leave every file of the project folder as it
was (the folder is hashed before and after, hidden files and links included); the
controls show that the printed URL opens the app and that the page's own requests (same
origin, with the cookie) work.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import re
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
from conftest import run_cli

pytest.importorskip("fastapi", reason="glmono serve needs fastapi (pip install glmono[serve])")
httpx = pytest.importorskip("httpx", reason="the serve tests talk HTTP through httpx")

from serve_helpers import TOKEN, demo_scene, fresh_project, live_server  # noqa: E402

EVIL = "http://evil.example"
#: one GCP on the demo's DEM, new to its table
GCP_CSV = b"id,u,v,x,y,z,use\nx1,720.5,670.5,416370.0,6721170.0,1200.0,1\n"


def _png(size=(64, 48)) -> bytes:
    """A real PNG: a Find camera mask (its top third white = ignored)."""
    import numpy as np
    from PIL import Image

    a = np.zeros(size[::-1], np.uint8)
    a[: size[1] // 3] = 255
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, "PNG")
    return buf.getvalue()


MASK_PNG = _png()


@pytest.fixture(scope="module")
def scene_base(tmp_path_factory):
    base = tmp_path_factory.mktemp("serve-security")
    demo_scene(base)
    return base


@pytest.fixture
def project(scene_base, tmp_path):
    """The demo project with its true camera as camera.json (so that exports work)."""
    folder = fresh_project(scene_base, tmp_path / "proj")
    shutil.copy(demo_scene(scene_base) / "truth_camera.json", folder / "camera.json")
    return folder


@pytest.fixture
def server(project):
    with live_server(project) as (srv, url):
        yield srv, url, project


def folder_hash(folder: Path, skip=()) -> dict[str, str]:
    """{relative path: sha256 or link target} of every file and link under ``folder``."""
    out = {}
    for root, dirs, files in os.walk(folder):
        dirs[:] = [d for d in dirs if d not in skip]
        for name in files + [d for d in dirs if os.path.islink(os.path.join(root, d))]:
            p = Path(root) / name
            rel = str(p.relative_to(folder))
            out[rel] = ("-> " + os.readlink(p)) if p.is_symlink() else \
                hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def base_of(url: str) -> str:
    return url.split("?")[0].rstrip("/")


@contextlib.contextmanager
def browser_like(url: str):
    """A client that opened the printed URL (so it holds the cookie), like the page."""
    with httpx.Client(base_url=base_of(url), timeout=60) as c:
        r = c.get(url)
        assert r.status_code == 200 and 'id="photo-canvas"' in r.text
        yield c


def refused(r, status=403):
    assert r.status_code == status, (r.status_code, r.text)
    body = r.json()
    assert set(body) == {"error"} and body["error"]
    return body["error"]


#: every state-changing route with a body that would change the project if accepted
def _writes(gcp_file=GCP_CSV):
    return [
        ("POST", "/api/gcps/import", dict(files={"file": ("gcps.csv", gcp_file, "text/csv")})),
        ("POST", "/api/gcps", dict(json={"id": "x", "u": 1, "v": 1, "x": 1, "y": 1})),
        ("PUT", "/api/gcps/g01", dict(json={"use": False})),
        ("DELETE", "/api/gcps/g01", {}),
        ("POST", "/api/photo", dict(files={"file": ("photo.jpg", b"\xff\xd8junk", "image/jpeg")})),
        ("POST", "/api/dem", dict(files={"file": ("dem.tif", b"II*\0junk", "image/tiff")})),
        ("POST", "/api/map/layers", dict(files={"file": ("evil.tif", b"II*\0", "image/tiff")})),
        ("DELETE", "/api/map/layers/landcover", {}),
        ("POST", "/api/calibrate", dict(json={})),
        ("POST", "/api/register", dict(json={"x": 412000.0, "y": 6712000.0})),
        ("DELETE", "/api/register", {}),
        ("POST", "/api/register/mask", dict(files={"file": ("mask.png", MASK_PNG, "image/png")})),
        ("DELETE", "/api/register/mask", {}),
        ("POST", "/api/features/photo", dict(json={"geometry": {
            "type": "Point", "coordinates": [100, 100]}})),
        ("POST", "/api/features/map/import", dict(files={"file": ("x.geojson", b"{}")})),
        ("POST", "/api/features/labels/import",
         dict(files={"file": ("labels.png", b"\x89PNGjunk", "image/png")})),
        ("PUT", "/api/features/photo/1", dict(json={"class": "x"})),
        ("DELETE", "/api/features/photo/1", {}),
        ("POST", "/api/cache/clear", {}),
    ]


#: state-changing methods whose routes only compute (live previews): nothing to write
COMPUTE_ONLY = {("POST", "/api/monoplot"), ("POST", "/api/project")}


def test_every_state_changing_route_is_among_the_attacked(project):
    """A route added to the app with POST/PUT/PATCH/DELETE is tried by the attack tests
    below (or is a documented compute-only preview)."""
    from glmono.server.app import create_app

    tried = [(m, p) for m, p, _ in _writes()]
    for route in create_app(project).routes:
        pattern = re.sub(r"\{[^}]+\}", "[^/]+", getattr(route, "path", ""))
        for method in set(getattr(route, "methods", ()) or ()) - {"GET", "HEAD", "OPTIONS"}:
            if (method, route.path) in COMPUTE_ONLY:
                continue
            assert any(m == method and re.fullmatch(pattern, p) for m, p in tried), \
                (method, route.path)


# ---------------------------------------------------------------------- the attacks
def test_cross_site_writes_are_refused(server):
    """A page on another site posts to the app (a multipart form needs no pre-flight):
    refused whatever credential rides along, and nothing in the folder changes."""
    srv, url, folder = server
    before = folder_hash(folder)
    with browser_like(url) as c:  # even holding the cookie (SameSite would drop it)
        for method, path, kw in _writes():
            for headers in ({"Origin": EVIL}, {"Origin": "null"},
                            {"Referer": EVIL + "/page.html"},
                            {"Origin": base_of(url).replace("127.0.0.1", "localhost")},
                            {}):  # cookie alone, no Origin nor Referer
                msg = refused(c.request(method, path, headers=headers, **kw))
                assert "Origin" in msg or "origin" in msg
        # the token in a header does not excuse a foreign Origin either
        r = c.post("/api/gcps/import", headers={"Origin": EVIL,
                                                "Authorization": f"token {TOKEN}"},
                   files={"file": ("gcps.csv", GCP_CSV, "text/csv")})
        refused(r)
    assert folder_hash(folder) == before


def test_dns_rebinding_is_refused(server):
    """Requests under a foreign Host name (a rebinding domain) read nothing, even with the
    token; the loopback names of the same port are served."""
    srv, url, folder = server
    port = int(base_of(url).rsplit(":", 1)[1])
    before = folder_hash(folder)
    with httpx.Client(base_url=base_of(url), timeout=60,
                      headers={"Authorization": f"token {TOKEN}"}) as c:
        for host in (f"evil.example:{port}", "evil.example", f"127.0.0.1:{port + 1}",
                     f"127.0.0.1.evil.example:{port}", ""):
            for path in ("/", "/api/export/camera.json", "/api/project", "/static/app.js",
                         "/api/gcps/export", f"/?token={TOKEN}"):
                msg = refused(c.get(path, headers={"Host": host}))
                assert "Host" in msg
        for host in (f"localhost:{port}", f"[::1]:{port}", f"LOCALHOST:{port}"):
            assert c.get("/api/gcps", headers={"Host": host}).status_code == 200
    assert folder_hash(folder) == before


def test_no_token_no_entry(server):
    """Another local user (no token, a wrong one, the cookie name of another port) gets
    403 on every page, route and static file, reading or writing."""
    srv, url, folder = server
    port = int(base_of(url).rsplit(":", 1)[1])
    before = folder_hash(folder)
    own = {"Origin": base_of(url)}
    wrong = [{}, {"Authorization": "token wrong-token-123"},
             {"Authorization": TOKEN}, {"Authorization": f"Basic {TOKEN}"},
             {"Cookie": f"glmono-token-{port + 1}={TOKEN}"},
             {"Cookie": f"glmono-token-{port}=wrong-token-123"}]
    with httpx.Client(base_url=base_of(url), timeout=60) as c:
        for headers in wrong:
            for path in ("/", "/static/app.js", "/api/project", "/api/export/camera.json",
                         "/api/photo/tiles/0/0/0.jpg", "/?token=wrong-token-123"):
                msg = refused(c.get(path, headers=headers))
                assert "token" in msg
            for method, path, kw in _writes():
                refused(c.request(method, path, headers={**headers, **own}, **kw))
    assert folder_hash(folder) == before


def test_safe_methods_write_nothing(server):
    """GET (the exports included) leaves the folder's files as they were; only the
    derived tile cache (.glmono-cache/) may fill."""
    srv, url, folder = server
    before = folder_hash(folder, skip={".glmono-cache"})
    with browser_like(url) as c:
        for path in ("/api/project", "/api/gcps", "/api/features", "/api/camera",
                     "/api/gcps/export", "/api/map/layers", "/api/export/camera.json",
                     "/api/export/ortho.tif", "/api/export/viewshed.tif",
                     "/api/photo/tiles/0/0/0.jpg"):
            r = c.get(path)
            assert r.status_code == 200, (path, r.text)
            if path.startswith("/api/export/"):
                assert "attachment" in r.headers["content-disposition"]
                assert len(r.content) > 100
    assert folder_hash(folder, skip={".glmono-cache"}) == before
    assert not (folder / "exports").exists()


# ---------------------------------------------------------------------- names + sizes
BAD_NAMES = ["../evil{ext}", "../../evil{ext}", "/tmp/evil{ext}", "..", ".", "sub/evil{ext}",
             "a\\..\\evil{ext}", ".evil{ext}", ""]
NAME_ROUTES = [("/api/photo", ".jpg"), ("/api/dem", ".tif"), ("/api/map/layers", ".tif"),
               ("/api/gcps/import", ".csv"), ("/api/features/map/import", ".geojson"),
               ("/api/register/mask", ".png")]


def test_upload_names_never_reach_a_path(server, tmp_path):
    """Every route that takes an upload's file name refuses a name with a folder part,
    '..', an absolute path or a hidden name (400), and writes nothing anywhere."""
    srv, url, folder = server
    real = {".jpg": (folder / "photo.jpg").read_bytes(), ".tif": (folder / "dem.tif")
            .read_bytes(), ".csv": GCP_CSV, ".geojson": b'{"type": "FeatureCollection", '
            b'"features": []}', ".png": MASK_PNG}
    before = folder_hash(folder)
    outside = folder_hash(folder.parent, skip={folder.name})
    with browser_like(url) as c:
        for route, ext in NAME_ROUTES:
            for bad in BAD_NAMES:
                name = bad.format(ext=ext)
                r = c.post(route, headers={"Origin": base_of(url)},
                           files={"file": (name, real[ext], "application/octet-stream")})
                assert 400 <= r.status_code < 500, (route, name, r.text)
    assert folder_hash(folder) == before
    assert folder_hash(folder.parent, skip={folder.name}) == outside
    assert not Path("/tmp/evil.jpg").exists() and not Path("/tmp/evil.tif").exists()


def test_uploads_never_replace_a_file(server, tmp_path):
    """An upload named like a file already in the folder (the DEM, a raster not yet a
    layer, a link to outside the project) is refused (400) and every file stays as it
    was, the link's target included; before, a junk 'photo' named dem.tif replaced the
    DEM and then, failing to read, deleted it."""
    srv, url, folder = server
    target = tmp_path / "elsewhere.jpg"
    target.write_bytes(b"the user's other file")
    (folder / "linked.jpg").symlink_to(target)
    before = folder_hash(folder)
    with browser_like(url) as c:
        own = {"Origin": base_of(url)}
        for route, name, data in [
                ("/api/photo", "linked.jpg", (folder / "photo.jpg").read_bytes()),
                ("/api/photo", "dem.tif", b"II*\0junk"),
                ("/api/photo", "photo.jpg", b"\xff\xd8junk"),
                ("/api/dem", "landcover.tif", (folder / "dem.tif").read_bytes()),
                ("/api/map/layers", "landcover.tif", (folder / "landcover.tif").read_bytes()),
                ("/api/map/layers", "dem.tif", (folder / "dem.tif").read_bytes()),
                ("/api/register/mask", "landcover.tif", MASK_PNG)]:
            r = c.post(route, headers=own, files={"file": (name, data)})
            assert "already in the project folder" in refused(r, 400), (route, name)
    assert target.read_bytes() == b"the user's other file"
    assert folder_hash(folder) == before


def test_names_in_paths_are_looked_up_not_opened(server):
    """Route parameters that name things (layers, GCP ids, static files) are looked up,
    never joined to a path: traversal gets 4xx and changes nothing."""
    srv, url, folder = server
    before = folder_hash(folder)
    with browser_like(url) as c:
        own = {"Origin": base_of(url)}
        for method, path in [
                ("DELETE", "/api/map/layers/..%2F..%2Fgcps"),
                ("DELETE", "/api/map/layers/%2Fetc%2Fpasswd"),
                ("GET", "/api/map/..%2F..%2Fdem/tiles/0/0/0.png"),
                ("GET", "/api/map/base:..%2Fdem/tiles/0/0/0.png"),
                ("PUT", "/api/gcps/..%2Fgcps.csv"), ("DELETE", "/api/gcps/..%2F..%2Fx"),
                ("GET", "/static/..%2Fproject.py"), ("GET", "/static/%2Fetc%2Fpasswd"),
                ("GET", "/static/../app.py"), ("DELETE", "/api/features/..%2Fmap/1"),
                ("PUT", "/api/features/photo/..%2F1")]:
            kw = {"json": {"use": False}} if method == "PUT" else {}
            r = c.request(method, path, headers=own, **kw)
            assert 400 <= r.status_code < 500, (method, path, r.status_code, r.text)
            assert "root:" not in r.text and "def create_app" not in r.text
    assert folder_hash(folder) == before


def test_uploads_are_bounded(project, scene_base):
    """An upload over --max-upload gets a clear 413 (announced by its Content-Length or
    streamed without one) and leaves nothing half-written; one under the limit works."""
    limit = 256 * 1024
    with live_server(project, max_upload=limit) as (srv, url):
        before = folder_hash(project)
        with browser_like(url) as c:
            own = {"Origin": base_of(url)}
            big = b"\xff\xd8" + os.urandom(2 * limit)
            for route, name in [("/api/photo", "big.jpg"), ("/api/dem", "big.tif"),
                                ("/api/map/layers", "big.tif"),
                                ("/api/gcps/import", "big.csv"),
                                ("/api/features/map/import", "big.geojson"),
                                ("/api/register/mask", "big.png")]:
                msg = refused(c.post(route, headers=own, files={"file": (name, big)}), 413)
                assert "limit" in msg and "--max-upload" in msg

            def chunks():  # no Content-Length: the limit counts what arrives
                yield (b'--x\r\nContent-Disposition: form-data; name="file"; '
                       b'filename="big.jpg"\r\nContent-Type: image/jpeg\r\n\r\n\xff\xd8')
                for _ in range(8):
                    yield os.urandom(limit // 2)
                yield b"\r\n--x--\r\n"

            r = c.post("/api/photo", content=chunks(),
                       headers={**own, "Content-Type": "multipart/form-data; boundary=x"})
            assert "limit" in refused(r, 413)
            # a zip under the limit that unpacks to more than it
            buf = io.BytesIO()
            with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
                zf.writestr("roads.geojson", b" " * (4 * limit))
            r = c.post("/api/features/map/import", headers=own,
                       files={"file": ("roads.zip", buf.getvalue())})
            assert "upload limit" in refused(r, 413)
            assert folder_hash(project) == before
            r = c.post("/api/gcps/import?replace=false", headers=own,
                       files={"file": ("more.csv", GCP_CSV)})
            assert r.status_code == 200, r.text
            assert r.json()["imported"] == 1


# ---------------------------------------------------------------------- the controls
def test_the_page_own_requests_work_with_the_cookie(server):
    """The printed URL sets the HttpOnly, SameSite=Strict cookie; with it (and the
    page's Origin) every kind of request works, and the token can leave the URL."""
    srv, url, folder = server
    port = int(base_of(url).rsplit(":", 1)[1])
    with httpx.Client(base_url=base_of(url), timeout=60) as c:
        r = c.get(url)
        assert r.status_code == 200
        cookie = r.headers["set-cookie"]
        assert cookie.startswith(f"glmono-token-{port}={TOKEN};")
        assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
        assert r.headers["referrer-policy"] == "same-origin"
        assert r.headers["x-frame-options"] == "DENY"
        assert "set-cookie" not in c.get("/").headers  # once is enough
        own = {"Origin": base_of(url)}
        assert c.get("/static/app.js").status_code == 200
        assert len(c.get("/api/gcps").json()) == 30
        r = c.post("/api/gcps", headers=own,
                   json={"id": "new", "u": 700, "v": 670, "x": 416380, "y": 6721180})
        assert r.status_code == 200, r.text
        assert c.put("/api/gcps/new", headers=own, json={"use": False}).status_code == 200
        # a Referer of the page stands in for a missing Origin
        r = c.delete("/api/gcps/new", headers={"Referer": base_of(url) + "/"})
        assert r.status_code == 200 and len(r.json()) == 30
        r = c.post("/api/gcps/import?replace=false", headers=own,
                   files={"file": ("more.csv", GCP_CSV)})
        assert r.status_code == 200 and r.json()["imported"] == 1
    assert "x1" in (folder / "gcps.csv").read_text()
    # the cookie among other local apps' cookies, odd values included
    messy = f'_xsrf=2|ab|"q"; json=[1, 2]; glmono-token-{port}={TOKEN}; z="a b"'
    r = httpx.get(base_of(url) + "/api/gcps", headers={"Cookie": messy}, timeout=60)
    assert r.status_code == 200, r.text
    # a script: the token in a header, no Origin needed (not a browser)
    with httpx.Client(base_url=base_of(url), timeout=60,
                      headers={"Authorization": f"token {TOKEN}"}) as s:
        assert s.delete("/api/gcps/x1").status_code == 200
        assert s.get(f"/api/gcps?token={TOKEN}").status_code == 200


@pytest.mark.slow
def test_printed_url_opens_the_app(project, tmp_path):
    """`glmono serve` itself: it prints http://127.0.0.1:PORT/?token=… with a fresh token;
    that URL opens the app, the bare URL does not; the token is in no file of the project
    and in no line of the server's output but the one with the URL."""
    env = dict(os.environ)
    env.pop("GLMONO_TOKEN", None)
    errlog = tmp_path / "serve.err"
    cmd = [*_glmono(), "serve", str(project), "--port", "0", "--no-browser"]
    with open(errlog, "w") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, env=env)
    try:
        t0, url = time.time(), None
        while url is None and time.time() - t0 < 60 and proc.poll() is None:
            m = re.search(r"(http://127\.0\.0\.1:\d+/\?token=[\w-]+)", errlog.read_text())
            url = m.group(1) if m else None
            time.sleep(0.1)
        assert url, errlog.read_text()
        token = url.split("token=")[1]
        assert len(token) >= 40
        with httpx.Client(timeout=60) as c:
            assert refused(c.get(base_of(url) + "/"))
            with browser_like(url) as page:
                assert page.get("/api/project").json()["photo"]["width"] == 1200
                assert page.get("/api/nowhere").status_code == 404
                assert page.get(f"/api/readout/photo?u=x&token={token}").status_code == 422
    finally:
        proc.terminate()
        proc.wait(30)
    out = errlog.read_text()
    assert out.count(token) == 1, out
    for p in project.rglob("*"):
        if p.is_file():
            assert token.encode() not in p.read_bytes(), p


def test_no_token_mode_keeps_the_host_and_origin_checks(project):
    """--no-token (Access(token=None)): anyone local gets in, but a foreign Host or a
    foreign Origin is still refused and changes nothing."""
    with live_server(project, token=None) as (srv, url):
        assert "?" not in url
        before = folder_hash(project)
        with httpx.Client(base_url=base_of(url), timeout=60) as c:
            assert c.get("/api/gcps").status_code == 200
            port = int(base_of(url).rsplit(":", 1)[1])
            refused(c.get("/api/project", headers={"Host": f"evil.example:{port}"}))
            for method, path, kw in _writes():
                refused(c.request(method, path, headers={"Origin": EVIL}, **kw))
            assert folder_hash(project) == before
            r = c.post("/api/gcps/import?replace=false", files={"file": ("m.csv", GCP_CSV)})
            assert r.status_code == 200, r.text


def test_no_token_warns_loudly(tmp_path):
    """`glmono serve --no-token` says what it gives away before it starts (here it then
    fails on a port in use, with one line)."""
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        res = subprocess.run([*_glmono(), "serve", str(tmp_path / "p"), "--no-token",
                              "--no-browser", "--port", str(port)],
                             capture_output=True, text=True, timeout=120)
    assert res.returncode != 0
    assert "WARNING: --no-token" in res.stderr and "every user" in res.stderr
    assert "Traceback" not in res.stderr


def _glmono() -> list[str]:
    exe = Path(sys.executable).with_name("glmono")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "glmono.cli.main"]


def test_cli_token_options():
    """--help shows the token flow; --no-token warns loudly; a short --token and a
    conflicting pair are one-line errors."""


    res = run_cli("serve", "--help")
    assert res.exit_code == 0
    for needle in ("?token=", "--token", "--no-token", "GLMONO_TOKEN", "Authorization: token",
                   "--max-upload", "SameSite=Strict"):
        assert needle in res.output, needle
    res = run_cli("serve", "--token", "short", "--no-browser")
    assert res.exit_code != 0 and "8 characters" in res.output
    assert "Traceback" not in res.output
    res = run_cli("serve", "--token", "long-enough-token", "--no-token")
    assert res.exit_code != 0 and "exclude" in res.output
