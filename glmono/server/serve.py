"""Run the app with uvicorn on the loopback interface only."""

from __future__ import annotations

import threading
import webbrowser

#: the only interface the server listens on: the app reads and writes local files and
#: has no authentication, so it must never be reachable from another machine
HOST = "127.0.0.1"


def make_server(project_dir, port: int = 8765, log_level: str = "warning"):
    """A uvicorn.Server for the project, bound to 127.0.0.1:port (port 0 = any free)."""
    import uvicorn

    from .app import create_app

    app = create_app(project_dir)
    config = uvicorn.Config(app, host=HOST, port=port, log_level=log_level,
                            access_log=False, lifespan="on")
    return uvicorn.Server(config)


def bound_address(server) -> tuple[str, int]:
    """(host, port) the started server listens on."""
    sock = server.servers[0].sockets[0]
    host, port = sock.getsockname()[:2]
    return host, port


def run(project_dir, port: int = 8765, open_browser: bool = True, echo=print) -> None:
    """Serve until Ctrl-C; opens the page in the default browser unless told not to."""
    server = make_server(project_dir, port)
    url = f"http://{HOST}:{port}/"

    def announce():
        import time

        while not server.started and not server.should_exit:
            time.sleep(0.05)
        if server.started:
            echo(f"glmono serve: {url} (project {project_dir}); Ctrl-C to stop")
            if open_browser:
                webbrowser.open(url)

    threading.Thread(target=announce, daemon=True).start()
    server.run()
