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
import zipfile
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
from ..io import atomic_path
from .features import geometry_from_json, geometry_to_json
from .folder import CACHE, FIELDS, PHOTO_EXTENSIONS
from .project import Project
from .security import Access, Guard, new_file_in, safe_upload_name, too_large

log = logging.getLogger("glmono")
STATIC = Path(__file__).parent / "static"
RASTER_EXTENSIONS = (".tif", ".tiff", ".vrt", ".img", ".jp2", ".png", ".jpg", ".jpeg")
CSV_EXTENSIONS = (".csv", ".txt", ".geojson", ".json")
VECTOR_FORMATS = {"gpkg": ".gpkg", "shp": ".shp", "geojson": ".geojson"}

VECTOR_UPLOADS = (".gpkg", ".geojson", ".json", ".zip")
ZIPPED_VECTORS = (".shp", ".gpkg", ".geojson", ".json")


def _unzip_vectors(path: Path, dest: Path, name: str, limit: int) -> list[Path]:
    """The vector files in an uploaded .zip (a shapefile and its sidecars, usually), at
    most ``limit`` bytes unpacked; members are written flat into ``dest`` under their
    base names."""
    try:
        zf = zipfile.ZipFile(path)
    except zipfile.BadZipFile:
        raise InputError(f"{name}: not a zip file") from None
    dest.mkdir()
    out = []
    with zf:
        members = [m for m in zf.infolist() if not m.is_dir()
                   and not Path(m.filename).name.startswith((".", "__MACOSX"))
                   and "__MACOSX" not in m.filename]
        if sum(m.file_size for m in members) > limit:
            raise too_large(limit, f"{name} unpacked")
        for m in members:
            target = dest / Path(m.filename).name  # flat: no paths from the archive
            with zf.open(m) as src, open(target, "wb") as dst:
                shutil.copyfileobj(src, dst)
            if target.suffix.lower() in ZIPPED_VECTORS:
                out.append(target)
    if not out:
        raise InputError(f"{name}: no shapefile (.shp), GeoPackage or GeoJSON in the zip")
    for shp in out:
        if shp.suffix.lower() == ".shp":
            missing = [s for s in (".shx", ".dbf") if not any(
                (dest / (shp.stem + c)).exists() for c in (s, s.upper()))]
            if missing:
                raise InputError(f"{name}: {shp.name} comes without its "
                                 f"{' and '.join(missing)} file in the zip")
    return sorted(out)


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
        return _json_error(500, f"internal error: {type(exc).__name__}: "
                                f"{str(exc).splitlines()[0] if str(exc) else ''}")

    # ------------------------------------------------------------------ page
    @app.get("/", include_in_schema=False)
    def index():
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    # ------------------------------------------------------------------ project
    async def _stream_upload(upload: UploadFile, path: Path, name: str) -> None:
        """Copy an upload to ``path`` in 1 MiB chunks; InputError when empty (the Guard
        has refused a request body over the upload limit already)."""
        size = 0
        with open(path, "wb") as fh:
            while chunk := await upload.read(1 << 20):
                size += len(chunk)
                fh.write(chunk)
        if size == 0:
            raise InputError(f"{name}: the file is empty")

    def state() -> dict:
        photo = None
        if project.photo_path is not None and project.photo_path.exists():
            info = project.pyramid("photo").info()
            photo = dict(info, name=project.config["photo"])
        return {"folder": str(project.folder), "name": project.folder.name,
                "photo": photo, "dem": project.dem_info(), "dem_error": project.dem_error(),
                "gcps": project.gcps,
                "next_gcp_id": project.next_gcp_id(),
                "camera": project.camera.to_dict() if project.camera else None,
                "calibration": project.camera_summary(),
                "map_layers": project.map_layers()}

    @app.get("/api/project")
    def get_project():
        return state()

    async def _save_upload(upload: UploadFile, allowed, what: str) -> Path:
        name = safe_upload_name(upload.filename, what)
        if Path(name).suffix.lower() not in allowed:
            raise InputError(f"{name}: not a {what} file (expected {', '.join(allowed)})")
        dest = new_file_in(project.folder, name, what)
        with atomic_path(dest) as tmp:
            await _stream_upload(upload, tmp, name)
        return dest

    @app.post("/api/photo")
    async def upload_photo(file: Annotated[UploadFile, File()]):
        dest = await _save_upload(file, PHOTO_EXTENSIONS, "photo")
        try:
            project.set_photo(dest)
        except GlmonoError:
            dest.unlink(missing_ok=True)
            raise
        return state()

    @app.post("/api/dem")
    async def upload_dem(file: Annotated[UploadFile, File()],
                         dem_crs: Annotated[str | None, Query()] = None,
                         dem_nodata: Annotated[float | None, Query()] = None):
        dest = await _save_upload(file, RASTER_EXTENSIONS, "DEM")
        try:
            project.set_dem(dest, (dem_crs or "").strip() or None, dem_nodata)
        except GlmonoError as exc:
            dest.unlink(missing_ok=True)
            exc.args = (str(exc).replace(str(dest), dest.name),)
            raise
        return state()

    # ------------------------------------------------------------------ tiles
    def _tile(key: str, z: int, x: int, y: int, fmt: str):
        data, media = project.pyramid(key).tile(z, x, y, fmt)
        return Response(data, media_type=media,
                        headers={"Cache-Control": "private, max-age=3600"})

    @app.get("/api/photo/info")
    def photo_info():
        project.require_photo()
        return dict(project.pyramid("photo").info(), name=project.config["photo"])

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
        dest = await _save_upload(file, RASTER_EXTENSIONS, "raster")
        try:
            entry = project.add_base_layer(dest)
        except GlmonoError:
            dest.unlink(missing_ok=True)
            raise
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
        name = safe_upload_name(file.filename, "GCP table")
        if Path(name).suffix.lower() not in CSV_EXTENSIONS:
            raise InputError(f"{name}: not a GCP table (expected a .csv or .geojson file)")
        with tempfile.TemporaryDirectory() as d:
            tmp = Path(d) / name
            await _stream_upload(file, tmp, name)
            n = project.import_gcps(tmp, replace=replace)
        return {"imported": n, "gcps": project.gcps}

    @app.get("/api/gcps/export")
    def export_gcps():
        return Response(project.gcp_csv(), media_type="text/csv", headers={
            "Content-Disposition": 'attachment; filename="gcps.csv"'})

    # ------------------------------------------------------------------ calibration
    @app.post("/api/calibrate")
    def calibrate(body: dict | None = None):
        body = body or {}
        free = body.get("free")
        if free is not None and not isinstance(free, str):
            raise InputError("free: a comma-separated list of parameter names")
        return {"calibration": project.calibrate(robust=bool(body.get("robust")), free=free),
                "camera": project.camera.to_dict(), "map_layers": project.map_layers()}

    @app.get("/api/camera")
    def camera():
        return project.require_camera().to_dict()

    @app.get("/api/synthetic.png")
    def synthetic(mode: str = "view"):
        import io

        import numpy as np
        from PIL import Image

        from ..render import depth_edges, synthetic_view

        if mode not in ("view", "skyline"):
            raise InputError("mode: 'view' or 'skyline'")
        wcam, lut, s = project.work_lut()
        if mode == "view":
            img = Image.fromarray(synthetic_view(lut, project.terrain(), edges=True))
        else:
            edges = depth_edges(lut)
            rgba = np.zeros(edges.shape + (4,), np.uint8)
            rgba[edges] = (255, 40, 40, 255)
            img = Image.fromarray(rgba, "RGBA")
        buf = io.BytesIO()
        img.save(buf, "PNG", compress_level=1)
        return Response(buf.getvalue(), media_type="image/png",
                        headers={"Cache-Control": "no-store"})

    # ------------------------------------------------------------------ read-outs
    @app.get("/api/readout/photo")
    def readout_photo(u: float, v: float):
        return project.readout_photo(u, v)

    @app.get("/api/readout/map")
    def readout_map(x: float, y: float):
        return project.readout_map(x, y)

    # ------------------------------------------------------------------ vectors
    def map_one(body: dict, fn) -> dict:
        project.require_camera()
        g = geometry_from_json(body.get("geometry"), "geometry")
        return {"geometry": geometry_to_json(fn([g])[0])}

    @app.post("/api/monoplot")
    def monoplot(body: dict):
        """Photo geometry (u, v) -> map geometry (live preview while drawing)."""
        return map_one(body, project.monoplot)

    @app.post("/api/project")
    def project_geometry(body: dict):
        """Map geometry -> photo geometry, occluded parts removed."""
        return map_one(body, project.project_geoms)

    def feature_json(space: str, f: dict) -> dict:
        return {"fid": f["fid"], "space": space, "class": f["class"],
                "geometry": geometry_to_json(f["geometry"]),
                "counterpart": geometry_to_json(f["other"]),
                "attributes": f.get("attrs") or {}}

    def _space(space: str) -> str:
        if space not in ("photo", "map"):
            raise InputError(f"unknown layer {space!r} (photo or map)")
        return space

    @app.get("/api/features")
    def features():
        if project.camera is not None:
            project.ensure_counterparts("photo")
            project.ensure_counterparts("map")
        return {s: [feature_json(s, f) for f in project.features[s]] for s in ("photo", "map")}

    @app.post("/api/features/map/import")
    async def import_map_layer(file: Annotated[UploadFile, File()]):
        """A vector file (.gpkg, .geojson, zipped shapefile) added to the map layer."""
        name = safe_upload_name(file.filename, "map layer")
        ext = Path(name).suffix.lower()
        if ext == ".shp":
            raise InputError(f"{name}: a shapefile is several files; upload it as a .zip "
                             "with its .shx, .dbf and .prj")
        if ext not in VECTOR_UPLOADS:
            raise InputError(f"{name}: not a vector layer (expected a GeoPackage, a "
                             "GeoJSON file or a zipped shapefile)")
        await run_in_threadpool(project.terrain)  # 'no DEM yet' before reading anything
        with tempfile.TemporaryDirectory() as d:
            tmp = Path(d) / name
            await _stream_upload(file, tmp, name)
            files = _unzip_vectors(tmp, Path(d) / "unzipped", name, access.max_upload) \
                if ext == ".zip" else [tmp]
            try:
                res = await run_in_threadpool(project.import_map_layer, files, name)
            except GlmonoError as exc:  # no temporary paths in the message
                raise type(exc)(str(exc).replace(str(Path(d)) + "/unzipped/", "")
                                .replace(str(Path(d)) + "/", "")) from None
        out = {"imported": len(res["features"]), "skipped": res["skipped"],
               "features": [feature_json("map", f) for f in res["features"]]}
        out["hidden"] = sum(1 for f in res["features"] if f["other"] is None) \
            if project.camera is not None else None
        return out

    @app.post("/api/features/labels/import")
    async def import_label_image(file: Annotated[UploadFile, File()]):
        """A label image on the photo (classes painted on it: PNG/TIFF of the photo's
        size) → one map feature per class, the ground the camera saw of it."""
        name = safe_upload_name(file.filename, "label image")
        if Path(name).suffix.lower() not in (".png", ".tif", ".tiff"):
            raise InputError(f"{name}: not a label image (expected a PNG or TIFF of the "
                             "photo's size, one class per pixel)")
        await run_in_threadpool(project.require_camera)  # 'calibrate first' before reading
        with tempfile.TemporaryDirectory() as d:
            tmp = Path(d) / name
            await _stream_upload(file, tmp, name)
            try:
                res = await run_in_threadpool(project.import_label_image, tmp, name)
            except GlmonoError as exc:  # no temporary paths in the message
                raise type(exc)(str(exc).replace(str(Path(d)) + "/", "")) from None
        return {"imported": len(res["features"]), "skipped": {},
                "features": [feature_json("map", f) for f in res["features"]],
                "hidden": sum(1 for f in res["features"] if f["other"] is None)}

    @app.post("/api/features/{space}")
    def add_feature(space: str, body: dict):
        _space(space)
        if space == "map":
            project.terrain()
        g = geometry_from_json(body.get("geometry"), "geometry")
        if space == "photo" and project.photo_path is not None:
            _check_in_photo(g)
        return feature_json(space, project.add_feature(space, g, body.get("class", "")))

    def _check_in_photo(g) -> None:
        W, H = project.photo_size
        x0, y0, x1, y1 = g.bounds
        if x0 < -0.5 or y0 < -0.5 or x1 > W - 0.5 or y1 > H - 0.5:
            raise InputError(f"the geometry reaches outside the {W}x{H} photo")

    @app.put("/api/features/{space}/{fid}")
    def update_feature(space: str, fid: int, body: dict):
        _space(space)
        g = None
        if "geometry" in body:
            g = geometry_from_json(body["geometry"], "geometry")
            if space == "photo":
                _check_in_photo(g)
        return feature_json(space, project.update_feature(space, fid, g, body.get("class")))

    @app.delete("/api/features/{space}/{fid}")
    def delete_feature(space: str, fid: int):
        _space(space)
        project.delete_feature(space, fid)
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
        import numpy as np

        from ..area import areas

        layer = project.world_layer()
        polys = [i for i, g in enumerate(layer.geometry)
                 if g is not None and g.geom_type.endswith("Polygon")]
        if not polys:
            raise InputError("no polygons on the map: draw some first")
        keys = None
        if by == "class":
            keys = np.array([str(layer.columns[1][i]) or "unclassified" for i in polys],
                            dtype=object)
        elif by != "feature":
            raise InputError("by: 'class' or 'feature'")
        table = areas(layer.geometry[polys], project.terrain(), keys=keys,
                      key_name="class" if keys is not None else "feature")
        return _temporary_download(table.to_csv, "areas.csv", "text/csv")

    @app.post("/api/cache/clear")
    def clear_cache():
        with project.lock:
            shutil.rmtree(project.folder / CACHE, ignore_errors=True)
            project._pyramids.clear()
        return {"cleared": True}

    return app
