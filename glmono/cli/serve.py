"""glmono serve: the local web app (photo and map side by side)."""

from __future__ import annotations

import click

from .options import handle_errors, verbosity

NO_TOKEN_WARNING = (
    "WARNING: --no-token: every program and every user on this machine can now read and "
    "change this project through http://127.0.0.1:{port}/ (only the Host and Origin checks "
    "remain). Use it only on a machine that is yours alone.")


@click.command("serve", short_help="Local web app: GCPs, calibration, monoplotting.")
@click.argument("project_dir", required=False, default=".",
                type=click.Path(file_okay=False))
@click.option("--port", type=click.IntRange(0, 65535), default=8765, show_default=True,
              help="Port on 127.0.0.1 (the server never listens on other interfaces).")
@click.option("--no-browser", is_flag=True, help="Do not open the page in a browser.")
@click.option("--token", envvar="GLMONO_TOKEN", default=None, metavar="TOKEN",
              help="The token to require (default: a new random one each launch). For "
                   "scripts; prefer the GLMONO_TOKEN environment variable, since other "
                   "users can read command lines (ps).")
@click.option("--no-token", is_flag=True,
              help="Require no token: any local user or program gets in. Not recommended.")
@click.option("--max-upload", type=click.FloatRange(min=0, min_open=True), default=4096,
              show_default=True, metavar="MIB",
              help="Largest upload (photo, DEM, raster, vector layer, GCP table) in MiB; "
                   "larger ones get HTTP 413.")
@click.option("--dem-crs", default=None,
              help="CRS of a DEM file that carries none (e.g. EPSG:32632); stored in the "
                   "project.")
@verbosity
@handle_errors
def command(project_dir, port, no_browser, token, no_token, max_upload, dem_crs, verbose,
            quiet):
    """Serve the project in PROJECT_DIR (default: the current folder) as a web app on
    127.0.0.1:PORT. It prints the URL to open, with a new random token each launch, and
    opens it in the browser (unless --no-browser; if the browser cannot follow the
    private redirect file it is given, e.g. a snap-confined one, open the printed URL):

    \b
        glmono serve: http://127.0.0.1:8765/?token=Zq3… (project …)

    The first request with the token sets a cookie (HttpOnly, SameSite=Strict), so the
    page works from then on. Every other request needs the token; scripts send it as
    `Authorization: token TOKEN` (or ?token=TOKEN) and choose it themselves:

    \b
        GLMONO_TOKEN=my-long-secret glmono serve --no-browser &
        curl -H "Authorization: token my-long-secret" http://127.0.0.1:8765/api/project

    Requests under another Host name (DNS rebinding) and state-changing requests from
    other origins are refused (403); uploads over --max-upload get 413. The token is
    never written to the project folder or to a log.

    The folder holds plain files in the CLI's formats, saved as you work: project.json
    (photo and DEM paths), gcps.csv, camera.json, drawn_photo.geojson (features drawn on
    the photo, pixels), drawn_photo_map.gpkg (the same on the map) and drawn_map.gpkg;
    exports are downloads, not kept in the folder. Closing the browser loses nothing.
    Try it with `glmono demo` output or any folder holding photo.jpg and dem.tif.
    """
    import importlib.util

    from ..errors import InputError

    missing = [m for m in ("fastapi", "uvicorn", "multipart")
               if importlib.util.find_spec(m) is None]
    if missing:
        raise InputError("glmono serve needs fastapi, uvicorn and python-multipart: "
                         "pip install 'glmono[serve]'")
    from ..server.security import Access, new_token
    from ..server.serve import run

    if no_token and token:
        raise InputError("--token and --no-token exclude each other")
    if no_token:
        click.secho(NO_TOKEN_WARNING.format(port=port), err=True, fg="red", bold=True)
    access = Access(token=None if no_token else (token or new_token()),
                    max_upload=int(max_upload * 2 ** 20))
    run(project_dir, port=port, open_browser=not no_browser, access=access,
        echo=lambda m: click.echo(m, err=True), dem_crs=dem_crs)
