"""The FastAPI application of ``glmono serve`` (see :func:`create_app`).

Every endpoint is under ``/api``; the single-page front end is served from ``static/``.
Every request passes :class:`.security.Guard` first (Host allow-list, token, Origin
check, body limit). Errors the library raises on purpose
(:class:`glmono.errors.GlmonoError`) become HTTP 400 with ``{"error": message}``;
anything unexpected becomes 500 with a one-line ``{"error": ...}`` (the traceback goes
to the server log, never to the page).
"""

from __future__ import annotations

import contextlib
import logging
import shutil
import tempfile
from pathlib import Path
from typing import Annotated

from fastapi import FastAPI, File, Query, Request, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.background import BackgroundTask
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException

from ..errors import GlmonoError, InputError, worded
from .features import check_space, feature_json, geometry_from_json, import_summary
from .folder import FIELDS, PHOTO_EXTENSIONS, internal_error_message
from .project import Project
from .registration import register_options
from .security import Access, Guard
from .uploads import (
    MASK_EXTENSIONS,
    RASTER_EXTENSIONS,
    gcp_table_name,
    keep_upload,
    label_image_name,
    map_layer_name,
    received,
    vector_files,
)

log = logging.getLogger("glmono")
STATIC = Path(__file__).parent / "static"
VECTOR_FORMATS = {"gpkg": ".gpkg", "shp": ".shp", "geojson": ".geojson"}


def _json_error(status: int, message: str) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status)


def _temporary_download(write, name: str, media: str) -> FileResponse:
    """``write(path)`` into a private temporary folder, sent as the download ``name`` and
    deleted once sent: an export never writes into the project folder."""
    d = Path(tempfile.mkdtemp(prefix="glmono-export-"))
    try:
        write(d / name)
    except BaseException:
        shutil.rmtree(d, ignore_errors=True)
        raise
    return FileResponse(d / name, media_type=media, filename=name,
                        background=BackgroundTask(shutil.rmtree, d, ignore_errors=True))


def create_app(project_dir, access: Access | None = None, dem_crs=None) -> FastAPI:
    """The app for one project folder (created if missing), guarded by ``access`` (by
    default a fresh random token, in ``app.state.access``); dem_crs : the CRS of a DEM
    file that carries none (stored in the project)."""
    access = access if access is not None else Access()
    folder = Path(project_dir)
    folder.mkdir(parents=True, exist_ok=True)
    project = Project(folder, dem_crs=dem_crs)

    @contextlib.asynccontextmanager
    async def lifespan(app):
        yield
        project.close()

    app = FastAPI(title="glmono", docs_url=None, redoc_url=None, openapi_url=None,
                  lifespan=lifespan)
    app.state.project = project
    app.state.access = access
    app.add_middleware(Guard, access=access)

    # ------------------------------------------------------------------ errors
    @app.exception_handler(GlmonoError)
    async def glmono_error(request: Request, exc: GlmonoError):
        return _json_error(400, worded(exc, FIELDS))

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError):
        parts = []
        for e in exc.errors():
            where = ".".join(str(p) for p in e.get("loc", ()) if p not in ("body", "query"))
            parts.append(f"{where}: {e.get('msg')}" if where else str(e.get("msg")))
        return _json_error(422, "bad request: " + "; ".join(parts))

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException):
        return _json_error(exc.status_code, str(exc.detail))

    @app.exception_handler(Exception)
    async def internal_error(request: Request, exc: Exception):
        log.exception("internal error in %s", request.url.path)
        return _json_error(500, internal_error_message(exc))

    # ------------------------------------------------------------------ page
    @app.get("/", include_in_schema=False)
    def index():
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    # ------------------------------------------------------------------ project
    @app.get("/api/project")
    def get_project():
        return project.state()

    @app.post("/api/photo")
    async def upload_photo(file: Annotated[UploadFile, File()]):
        await keep_upload(file, project.folder, PHOTO_EXTENSIONS, "photo", project.set_photo)
        return project.state()

    @app.post("/api/dem")
    async def upload_dem(file: Annotated[UploadFile, File()],
                         dem_crs: Annotated[str | None, Query()] = None,
                         dem_nodata: Annotated[float | None, Query()] = None):
        await keep_upload(file, project.folder, RASTER_EXTENSIONS, "DEM", lambda dest:
                          project.set_dem(dest, (dem_crs or "").strip() or None, dem_nodata))
        return project.state()

    # ------------------------------------------------------------------ tiles
    def _tile(key: str, z: int, x: int, y: int, fmt: str):
        data, media = project.pyramid(key).tile(z, x, y, fmt)
        return Response(data, media_type=media,
                        headers={"Cache-Control": "private, max-age=3600"})

    @app.get("/api/photo/info")
    def photo_info():
        return project.photo_info()

    @app.get("/api/photo/tiles/{z}/{x}/{y}.jpg")
    def photo_tile(z: int, x: int, y: int):
        project.require_photo()
        return _tile("photo", z, x, y, "jpeg")

    @app.get("/api/map/layers")
    def map_layers():
        return project.map_layers()

    @app.get("/api/map/{layer}/tiles/{z}/{x}/{y}.png")
    def map_tile(layer: str, z: int, x: int, y: int):
        return _tile(layer, z, x, y, "png")

    @app.post("/api/map/layers")
    async def add_layer(file: Annotated[UploadFile, File()]):
        entry = await keep_upload(file, project.folder, RASTER_EXTENSIONS, "raster",
                                  project.add_base_layer)
        return {"added": entry, "map_layers": project.map_layers()}

    @app.delete("/api/map/layers/{name}")
    def remove_layer(name: str):
        project.remove_base_layer(name)
        return project.map_layers()

    @app.get("/api/height")
    def height(x: float, y: float):
        return {"x": x, "y": y, "z": project.height_at(x, y)}

    # ------------------------------------------------------------------ GCPs
    @app.get("/api/gcps")
    def list_gcps():
        return project.gcps

    @app.post("/api/gcps")
    def add_gcp(body: dict):
        return project.add_gcp(body)

    @app.put("/api/gcps/{gid}")
    def update_gcp(gid: str, body: dict):
        return project.update_gcp(gid, body)

    @app.delete("/api/gcps/{gid}")
    def delete_gcp(gid: str):
        project.delete_gcp(gid)
        return project.gcps

    @app.post("/api/gcps/import")
    async def import_gcps(file: Annotated[UploadFile, File()], replace: bool = True):
        async with received(file, gcp_table_name(file)) as path:
            n = project.import_gcps(path, replace=replace)
        return {"imported": n, "gcps": project.gcps}

    @app.get("/api/gcps/export")
    def export_gcps():
        return Response(project.gcp_csv(), media_type="text/csv", headers={
            "Content-Disposition": 'attachment; filename="gcps.csv"'})

    # ------------------------------------------------------------------ calibration
    @app.post("/api/calibrate")
    def calibrate(body: dict | None = None):
        body = body or {}
        return {"calibration": project.calibrate(robust=bool(body.get("robust")),
                                                 free=body.get("free")),
                "camera": project.camera.to_dict(), "map_layers": project.map_layers()}

    @app.post("/api/register", status_code=202)
    def register(body: dict):
        """Find camera: start the registration from the clicked position as a job (see
        server.registration); 202 with its status, which GET /api/register then reports
        (progress, and the result or the one-line reason of a refusal, which changes
        nothing); bad fields are a 400 at once."""
        return project.start_register(**register_options(body))

    @app.get("/api/register")
    def register_status():
        status = project.register_status()
        if status.get("state") == "done":
            status["map_layers"] = project.map_layers()
        return status

    @app.delete("/api/register")
    def cancel_register():
        return project.cancel_register()

    @app.post("/api/register/mask")
    async def upload_register_mask(file: Annotated[UploadFile, File()]):
        """The mask of Find camera (white = pixels to ignore: a frame, a caption, people),
        kept in the project like the other uploads (removed again when refused)."""
        await run_in_threadpool(project.require_photo)  # 'no photo yet' before reading
        mask = await keep_upload(file, project.folder, MASK_EXTENSIONS, "mask",
                                 project.set_register_mask)
        return {"register_mask": mask}

    @app.delete("/api/register/mask")
    def remove_register_mask():
        project.remove_register_mask()
        return {"register_mask": None}

    @app.get("/api/camera")
    def camera():
        return project.require_camera().to_dict()

    @app.get("/api/synthetic.png")
    def synthetic(mode: str = "view"):
        return Response(project.synthetic_png(mode), media_type="image/png",
                        headers={"Cache-Control": "no-store"})

    # ------------------------------------------------------------------ read-outs
    @app.get("/api/readout/photo")
    def readout_photo(u: float, v: float):
        return project.readout_photo(u, v)

    @app.get("/api/readout/map")
    def readout_map(x: float, y: float):
        return project.readout_map(x, y)

    # ------------------------------------------------------------------ vectors
    @app.post("/api/monoplot")
    def monoplot(body: dict):
        """Photo geometry (u, v) -> map geometry (live preview while drawing)."""
        return project.counterpart_json("photo", body.get("geometry"))

    @app.post("/api/project")
    def project_geometry(body: dict):
        """Map geometry -> photo geometry, occluded parts removed."""
        return project.counterpart_json("map", body.get("geometry"))

    @app.get("/api/features")
    def features():
        return project.feature_lists()

    @app.post("/api/features/map/import")
    async def import_map_layer(file: Annotated[UploadFile, File()]):
        """A vector file (.gpkg, .geojson, zipped shapefile) added to the map layer."""
        name = map_layer_name(file)
        await run_in_threadpool(project.terrain)  # 'no DEM yet' before reading anything
        async with received(file, name) as path:
            files = vector_files(path, name, access.max_upload)
            res = await run_in_threadpool(project.import_map_layer, files, name)
        return import_summary(res, camera_known=project.camera is not None)

    @app.post("/api/features/labels/import")
    async def import_label_image(file: Annotated[UploadFile, File()]):
        """A label image on the photo (classes painted on it: PNG/TIFF of the photo's
        size) → one map feature per class, the ground the camera saw of it."""
        name = label_image_name(file)
        await run_in_threadpool(project.require_camera)  # 'calibrate first' before reading
        async with received(file, name) as path:
            res = await run_in_threadpool(project.import_label_image, path, name)
        return import_summary(res)

    @app.post("/api/features/{space}")
    def add_feature(space: str, body: dict):
        check_space(space)
        g = geometry_from_json(body.get("geometry"), "geometry")
        return feature_json(space, project.add_feature(space, g, body.get("class", "")))

    @app.put("/api/features/{space}/{fid}")
    def update_feature(space: str, fid: int, body: dict):
        check_space(space)
        g = geometry_from_json(body["geometry"], "geometry") if "geometry" in body else None
        return feature_json(space, project.update_feature(space, fid, g, body.get("class")))

    @app.delete("/api/features/{space}/{fid}")
    def delete_feature(space: str, fid: int):
        project.delete_feature(check_space(space), fid)
        return {"deleted": fid}

    # ------------------------------------------------------------------ exports
    # GET is safe: each product is made in a temporary folder and streamed as a download
    # (nothing is written into the project folder)
    @app.get("/api/export/ortho.tif")
    def export_ortho():
        return _temporary_download(project.write_ortho, "ortho.tif", "image/tiff")

    @app.get("/api/export/viewshed.tif")
    def export_viewshed():
        return _temporary_download(project.write_viewshed, "viewshed.tif", "image/tiff")

    @app.get("/api/export/camera.json")
    def export_camera():
        return _temporary_download(project.require_camera().save, "camera.json",
                                   "application/json")

    @app.get("/api/export/vectors.{fmt}")
    def export_vectors(fmt: str, space: str = "map"):
        from ..vectorio import write_shapefile_zip, write_vectors

        if fmt not in VECTOR_FORMATS:
            raise InputError(f"vector format {fmt!r}: gpkg, shp or geojson")
        layer, stem = project.feature_layer(space)
        if fmt != "shp":
            media = "application/geopackage+sqlite3" if fmt == "gpkg" else \
                "application/geo+json"
            return _temporary_download(lambda out: write_vectors(out, layer),
                                       f"{stem}{VECTOR_FORMATS[fmt]}", media)
        return _temporary_download(
            lambda out: write_shapefile_zip(out, layer, stem, force_3d=space == "map"),
            f"{stem}_shp.zip", "application/zip")

    @app.get("/api/export/areas.csv")
    def export_areas(by: str = "class"):
        return _temporary_download(project.area_table(by).to_csv, "areas.csv", "text/csv")

    @app.post("/api/cache/clear")
    def clear_cache():
        project.clear_cache()
        return {"cleared": True}

    return app
