"""Run the app with uvicorn on the loopback interface only, behind its token."""

from __future__ import annotations

import atexit
import functools
import os
import shutil
import tempfile
import threading
import webbrowser
from html import escape
from pathlib import Path

from .security import Access, url_with_token

#: the only interface the server listens on: the app reads and writes local files, so it
#: must never be reachable from another machine (local users are kept out by the token:
#: :mod:`.security`)
HOST = "127.0.0.1"


def make_server(project_dir, port: int = 8765, log_level: str = "warning",
                access: Access | None = None, dem_crs=None):
    """A uvicorn.Server for the project, bound to 127.0.0.1:port (port 0 = any free),
    guarded by ``access`` (default: a fresh random token, ``server.config.app.state``);
    dem_crs : the CRS of a DEM file that carries none.

    uvicorn's access log stays off: it would print every request's query string, the
    token of the printed URL included."""
    import uvicorn

    from .app import create_app

    app = create_app(project_dir, access, dem_crs=dem_crs)
    config = uvicorn.Config(app, host=HOST, port=port, log_level=log_level,
                            access_log=False, lifespan="on")
    return uvicorn.Server(config)


def bound_address(server) -> tuple[str, int]:
    """(host, port) the started server listens on."""
    sock = server.servers[0].sockets[0]
    host, port = sock.getsockname()[:2]
    return host, port


def server_url(server) -> str:
    """The URL that opens the started server's app, with its token (what
    :func:`run` prints)."""
    host, port = bound_address(server)
    return url_with_token(host, port, server.config.app.state.access.token)


def redirect_file(url: str) -> Path:
    """A private page (mode 0600 in a new 0700 temporary folder) that sends the browser
    on to ``url``: opened instead of the URL, it keeps the token off the browser's
    command line, where other users of the machine could read it (``ps``)."""
    d = Path(tempfile.mkdtemp(prefix="glmono-serve-"))
    page = d / "open.html"
    fd = os.open(page, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(f'<!doctype html><meta charset="utf-8">'
                 f'<meta http-equiv="refresh" content="0;url={escape(url)}">'
                 f'<title>glmono serve</title><a href="{escape(url)}">open glmono</a>\n')
    return page


def open_in_browser(url: str) -> None:
    """Open ``url`` in the default browser through :func:`redirect_file` (deleted a
    minute later, or when the server stops)."""
    page = redirect_file(url)
    remove = functools.partial(shutil.rmtree, page.parent, ignore_errors=True)
    atexit.register(remove)  # if the server stops sooner
    webbrowser.open(page.as_uri())
    t = threading.Timer(60, remove)  # long enough for a browser to start and read it
    t.daemon = True
    t.start()


def run(project_dir, port: int = 8765, open_browser: bool = True, echo=print,
        access: Access | None = None, dem_crs=None) -> None:
    """Serve until Ctrl-C; prints the URL (with its token) and opens it in the default
    browser unless told not to. dem_crs : the CRS of a DEM file that carries none."""
    server = make_server(project_dir, port, access=access, dem_crs=dem_crs)

    def announce():
        import time

        while not server.started and not server.should_exit:
            time.sleep(0.05)
        if server.started:
            url = server_url(server)
            echo(f"glmono serve: {url} (project {project_dir}); Ctrl-C to stop")
            if open_browser:
                open_in_browser(url)

    threading.Thread(target=announce, daemon=True).start()
    server.run()
