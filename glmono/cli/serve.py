"""glmono serve: the local web app (photo and map side by side)."""

from __future__ import annotations

import click

from .options import handle_errors, verbosity


@click.command("serve", short_help="Local web app: GCPs, calibration, monoplotting.")
@click.argument("project_dir", required=False, default=".",
                type=click.Path(file_okay=False))
@click.option("--port", type=click.IntRange(0, 65535), default=8765, show_default=True,
              help="Port on 127.0.0.1 (the server never listens on other interfaces).")
@click.option("--no-browser", is_flag=True, help="Do not open the page in a browser.")
@verbosity
@handle_errors
def command(project_dir, port, no_browser, verbose, quiet):
    """Serve the project in PROJECT_DIR (default: the current folder) as a web app at
    http://127.0.0.1:PORT/.

    The folder holds plain files in the CLI's formats, saved as you work: project.json
    (photo and DEM paths), gcps.csv, camera.json, drawn_photo.geojson (features drawn on
    the photo, pixels), drawn_photo_map.gpkg (the same on the map), drawn_map.gpkg and
    exports/. Closing the browser loses nothing. Try it with `glmono demo` output or any
    folder holding photo.jpg and dem.tif.
    """
    import importlib.util

    from ..errors import InputError

    missing = [m for m in ("fastapi", "uvicorn", "multipart")
               if importlib.util.find_spec(m) is None]
    if missing:
        raise InputError("glmono serve needs fastapi, uvicorn and python-multipart: "
                         "pip install 'glmono[serve]'")
    from ..server.serve import run

    run(project_dir, port=port, open_browser=not no_browser,
        echo=lambda m: click.echo(m, err=True))
