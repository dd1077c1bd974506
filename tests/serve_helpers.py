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


@contextlib.contextmanager
def live_server(folder: Path):
    """Run glmono serve on 127.0.0.1 (a free port) in a thread; yields (server, url)."""
    from glmono.server.serve import bound_address, make_server

    server = make_server(folder, port=0)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    t0 = time.time()
    while not server.started:
        if time.time() - t0 > 30 or not thread.is_alive():
            raise RuntimeError("the server did not start")
        time.sleep(0.02)
    host, port = bound_address(server)
    try:
        yield server, f"http://{host}:{port}/"
    finally:
        server.should_exit = True
        thread.join(15)
