"""Shared pieces of the glmono serve tests: the demo project and a live server."""

from __future__ import annotations

import contextlib
import shutil
import threading
import time
from pathlib import Path

ARTIFACTS = Path(__file__).parent / "artifacts"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]

#: the token the tests' servers require (as `glmono serve --token` would); the page
#: and the clients get in with it like a user with the printed URL
TOKEN = "test-token-0123456789"
#: what TestClient's requests look like to the app: a loopback Host with a port
TEST_BASE = "http://127.0.0.1:8765"

_SCENE: dict = {}


def demo_scene(base: Path) -> Path:
    """The demo project (glmono.demo.make_scene), made once per test session."""
    if "path" not in _SCENE:
        from glmono.demo import make_scene

        folder = base / "demo-scene"
        make_scene(folder)
        _SCENE["path"] = folder
    return _SCENE["path"]


def fresh_project(base: Path, dest: Path, keep=("dem.tif", "photo.jpg", "gcps.csv",
                                                "landcover.tif")) -> Path:
    """A copy of the demo project with only ``keep`` in it."""
    src = demo_scene(base)
    dest.mkdir(parents=True, exist_ok=True)
    for name in keep:
        shutil.copy(src / name, dest / name)
    return dest


def app_client(folder: Path, raise_server_exceptions: bool = True, dem_crs=None, **access):
    """FastAPI's TestClient on the app of ``folder``, as a script would use it: a loopback
    Host and the token in an ``Authorization`` header (``access``: more Access fields;
    dem_crs: as ``glmono serve --dem-crs``)."""
    from fastapi.testclient import TestClient

    from glmono.server.app import create_app
    from glmono.server.security import Access

    app = create_app(folder, Access(**{"token": TOKEN, **access}), dem_crs=dem_crs)
    return TestClient(app, base_url=TEST_BASE, headers={"Authorization": f"token {TOKEN}"},
                      raise_server_exceptions=raise_server_exceptions)


@contextlib.contextmanager
def live_server(folder: Path, **access):
    """Run glmono serve on 127.0.0.1 (a free port) in a thread, with the token
    :data:`TOKEN`; yields (server, url), url being the one ``glmono serve`` prints
    (``http://127.0.0.1:PORT/?token=…``)."""
    from glmono.server.security import Access
    from glmono.server.serve import make_server, server_url

    server = make_server(folder, port=0, access=Access(**{"token": TOKEN, **access}))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    t0 = time.time()
    while not server.started:
        if time.time() - t0 > 30 or not thread.is_alive():
            raise RuntimeError("the server did not start")
        time.sleep(0.02)
    try:
        yield server, server_url(server)
    finally:
        server.should_exit = True
        thread.join(15)
