"""A glmono project folder: plain files in the CLI's formats, saved as the user works.

Layout (every file optional until the user provides it)::

    project.json               {"glmono_project": 1, "photo": ..., "dem": ..., "dem_crs": ...,
                                "base_layers": [{"name": ..., "path": ...}]}
    gcps.csv                   id,u,v,x,y,z,use (the CLI's GCP table)
    camera.json                the calibrated camera (glmono calibrate's format)
    drawn_photo.geojson        features drawn on the photo, pixel coordinates (u, v)
    drawn_photo_map.gpkg       the same features monoplotted onto the map (DEM CRS, 3D)
    drawn_map.gpkg             features drawn on the map (DEM CRS)
    .glmono-cache/             tile pyramids and rendered map layers (safe to delete)

Paths in project.json are relative to the folder when inside it. Every write is atomic
(:func:`glmono.io.atomic_path`). Without project.json the folder is searched for a photo
(photo.* or the only image) and a DEM (dem.tif) and a GCP table (gcps.csv). Exports
(ortho, viewshed, vectors, areas, camera) are downloads: they are not kept in the folder.

All OpenGL work runs on one worker thread (:meth:`Project.gl`): the EGL context is bound
to the thread that made it, and the renderer is not thread-safe.
"""

from __future__ import annotations

import concurrent.futures
import csv
import json
import logging
import math
import os
import threading
from pathlib import Path

import numpy as np

from ..errors import DemError, GcpError, InputError, worded
from ..io import atomic_path

log = logging.getLogger("glmono")

PROJECT_FILE = "project.json"
GCP_FILE = "gcps.csv"
CAMERA_FILE = "camera.json"
PHOTO_LAYER = "drawn_photo.geojson"
PHOTO_LAYER_MAP = "drawn_photo_map.gpkg"
MAP_LAYER = "drawn_map.gpkg"
CACHE = ".glmono-cache"
PHOTO_EXTENSIONS = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".webp")
#: LUTs and synthetic views are computed on a camera sampled down to about this many
#: pixels (a 300 MP scan would need 10 GB for a full LUT); below it, on the full camera
WORK_PIXELS = 4_000_000
#: the web app's words for the library's inputs (GlmonoError.input): its controls
FIELDS = {
    "dem_crs": "{message}: enter it in the Project dialog's DEM CRS field (the CRS box "
               "next to DEM…) and upload the DEM again",
    "dem_nodata": "{message} (the nodata box next to DEM…)",
    "overwrite": "{message}",
}
GEOMETRY_TYPES = ("Point", "LineString", "Polygon", "MultiPoint", "MultiLineString",
                  "MultiPolygon")


def write_text_atomic(path: Path, text: str) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        fh.write(text)


def geometry_from_json(doc, what="geometry"):
    """A shapely geometry from a GeoJSON geometry dict (InputError when malformed)."""
    import shapely.geometry

    if not isinstance(doc, dict) or doc.get("type") not in GEOMETRY_TYPES:
        raise InputError(f"{what}: expected a GeoJSON Point, LineString or Polygon")
    try:
        g = shapely.geometry.shape(doc)
    except (ValueError, TypeError, AttributeError, IndexError) as exc:
        raise InputError(f"{what}: malformed GeoJSON geometry ({exc})") from None
    if g.is_empty:
        raise InputError(f"{what}: the geometry is empty")
    if g.geom_type.endswith("Polygon") and not g.is_valid:
        import shapely

        g = shapely.make_valid(g)
    return g


def geometry_to_json(g):
    import shapely
    import shapely.geometry

    if g is None or g.is_empty:
        return None
    if g.has_z and not np.all(np.isfinite(shapely.get_coordinates(g, include_z=True))):
        g = shapely.force_2d(g)  # a vertex off the DEM has no height (JSON has no NaN)
    return shapely.geometry.mapping(g)


class Project:
    """The state of one project folder (see the module docstring)."""

    def __init__(self, folder, dem_crs=None):
        """dem_crs : the CRS of a DEM file that carries none (``glmono serve --dem-crs``);
        given, it is stored in project.json."""
        self.folder = Path(folder).resolve()
        if not self.folder.is_dir():
            raise InputError(f"{folder}: project folder does not exist")
        self._executor = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="gl")
        self.lock = threading.RLock()
        self.config = self._load_config()
        if dem_crs and dem_crs != self.config.get("dem_crs"):
            self.config["dem_crs"] = dem_crs
            self.save_config()
        self.gcps: list[dict] = self._load_gcps()
        self.camera = self._load_camera()
        self.features = {"photo": self._load_layer("photo"), "map": self._load_layer("map")}
        self._terrain = None
        self._scene = None
        self._lut = None
        self._pyramids: dict = {}
        self._photo_size = None
        self.last_calibration: dict | None = None

    # ------------------------------------------------------------------ files
    def path(self, name) -> Path | None:
        if not name:
            return None
        p = Path(name)
        return p if p.is_absolute() else self.folder / p

    def rel(self, path) -> str:
        p = Path(path).resolve()
        try:
            return str(p.relative_to(self.folder))
        except ValueError:
            return str(p)

    def _load_config(self) -> dict:
        f = self.folder / PROJECT_FILE
        if f.exists():
            try:
                doc = json.loads(f.read_text())
            except json.JSONDecodeError as exc:
                raise InputError(f"{f}: not valid JSON ({exc.msg} at line {exc.lineno})") \
                    from None
            if not isinstance(doc, dict):
                raise InputError(f"{f}: expected a JSON object")
        else:
            doc = {}
        doc.setdefault("glmono_project", 1)
        doc.setdefault("base_layers", [])
        doc.setdefault("dem_crs", None)
        doc.setdefault("dem_nodata", None)
        if not doc.get("photo"):
            doc["photo"] = self._find_photo()
        if not doc.get("dem"):
            doc["dem"] = "dem.tif" if (self.folder / "dem.tif").exists() else None
        return doc

    def _find_photo(self) -> str | None:
        images = sorted(p.name for p in self.folder.iterdir()
                        if p.suffix.lower() in PHOTO_EXTENSIONS and p.is_file()
                        and not p.name.startswith("."))
        named = [n for n in images if n.lower().startswith("photo.")]
        if named:
            return named[0]
        others = [n for n in images if n.lower() not in ("dem.tif",)
                  and not n.lower().endswith((".tif", ".tiff"))]
        return others[0] if len(others) == 1 else None

    def save_config(self) -> None:
        write_text_atomic(self.folder / PROJECT_FILE, json.dumps(self.config, indent=2) + "\n")

    # ------------------------------------------------------------------ GL worker
    def gl(self, fn, *args, **kwargs):
        """Run ``fn`` on the project's GL thread and return its result."""
        return self._executor.submit(fn, *args, **kwargs).result()

    def close(self) -> None:
        def release():
            if self._scene is not None:
                self._scene.release()
                self._scene = None

        try:
            self.gl(release)
        finally:
            self._executor.shutdown(wait=True)

    # ------------------------------------------------------------------ photo
    @property
    def photo_path(self) -> Path | None:
        return self.path(self.config.get("photo"))

    def require_photo(self) -> Path:
        p = self.photo_path
        if p is None:
            raise InputError("the project has no photo yet: add one")
        if not p.exists():
            raise InputError(f"{p}: photo file not found")
        return p

    @property
    def photo_size(self) -> tuple[int, int]:
        if self._photo_size is None:
            self._photo_size = self.pyramid("photo").info()["width"], \
                self.pyramid("photo").info()["height"]
        return self._photo_size

    def pyramid(self, key: str):
        """The tile pyramid of the photo ('photo') or of a map layer."""
        from .tiles import Pyramid

        with self.lock:
            if key in self._pyramids:
                return self._pyramids[key]
            cache = self.folder / CACHE / "pyramids"
            if key == "photo":
                pyr = Pyramid(self.require_photo(), cache, "photo")
            elif key == "hillshade":
                pyr = Pyramid(self._hillshade_file(), cache, "raster")
            elif key == "ortho":
                pyr = Pyramid(self._ortho_file(), cache, "raster")
            elif key.startswith("base:"):
                pyr = Pyramid(self._base_file(key[5:]), cache, "raster")
            else:
                raise InputError(f"no map layer {key!r}")
            self._pyramids[key] = pyr
            return pyr

    def set_photo(self, path: Path) -> None:
        from ..photo import read_photo

        photo = read_photo(path)  # InputError for anything that is not an image
        with self.lock:
            self.config["photo"] = self.rel(path)
            self.save_config()
            self._pyramids.pop("photo", None)
            self._pyramids.pop("ortho", None)
            self._photo_size = photo.size
            self._lut = None
            if self.camera is not None and self.camera.image_size != photo.size:
                log.warning("the new photo's size differs from the camera's: camera dropped")
                self.camera = None

    # ------------------------------------------------------------------ DEM
    @property
    def dem_path(self) -> Path | None:
        return self.path(self.config.get("dem"))

    def terrain(self):
        from ..terrain import load_dem

        with self.lock:
            if self._terrain is None:
                p = self.dem_path
                if p is None:
                    raise InputError("the project has no DEM yet: add one")
                self._terrain = load_dem(p, dem_crs=self.config.get("dem_crs"),
                                         nodata=self.config.get("dem_nodata"))
            return self._terrain

    def set_dem(self, path: Path, dem_crs=None, dem_nodata: float | None = None) -> None:
        """Use the DEM file ``path``; dem_crs : its CRS when it carries none; dem_nodata :
        a height that marks its missing cells when it declares none."""
        from ..terrain import load_dem

        load_dem(path, dem_crs=dem_crs, nodata=dem_nodata)  # DemError: unreadable / no CRS
        with self.lock:
            self.config["dem"] = self.rel(path)
            self.config["dem_crs"] = dem_crs
            self.config["dem_nodata"] = dem_nodata
            self.save_config()
            self._terrain = None
            self._lut = None
            for k in [k for k in self._pyramids if k != "photo"]:
                del self._pyramids[k]
            self.gl(self._drop_scene)

    def _drop_scene(self):
        if self._scene is not None:
            self._scene.release()
            self._scene = None

    def dem_error(self) -> str | None:
        """Why the project's DEM cannot be used, in the web app's words (None when it
        can, or when there is none): the page still shows the photo."""
        if self.dem_path is None:
            return None
        try:
            self.terrain()
        except DemError as exc:
            return worded(exc, FIELDS).replace(str(self.dem_path), self.config["dem"])
        return None

    def camera_terrain(self, cam=None, memory_limit=None):
        """The DEM window the camera sees, as every front end reads it
        (workflow.open_terrain; rejects a camera under the terrain)."""
        from ..workflow import open_terrain

        cam = cam or self.require_camera()
        if self.dem_path is None:
            raise InputError("the project has no DEM yet: add one")
        return open_terrain(self.dem_path, cam, camera_paths=CAMERA_FILE,
                            dem_crs=self.config.get("dem_crs"), memory_limit=memory_limit,
                            dem_nodata=self.config.get("dem_nodata"))

    def dem_info(self) -> dict | None:
        if self.dem_path is None or self.dem_error() is not None:
            return None
        from ..terrain import suspect_nodata

        t = self.terrain()
        nodata = self.config.get("dem_nodata")
        suspect = None
        if nodata is None and self._file_nodata() is None:
            found = suspect_nodata(t.heights)
            if found is not None:  # what the CLI warns about, shown by the app
                suspect = dict(zip(("value", "cells", "low", "high"), found, strict=True))
        return {"path": self.config.get("dem"), "crs": t.crs.to_string(),
                "crs_name": t.crs.name, "bounds": list(t.bounds), "cell": [t.dx, t.dy],
                "shape": list(t.shape), "nodata": nodata, "suspect_nodata": suspect,
                "z_range": [float(np.nanmin(t.heights)), float(np.nanmax(t.heights))]}

    def _file_nodata(self):
        """The nodata value the DEM file declares (None: none)."""
        from ..terrain import open_dem

        with open_dem(str(self.dem_path)) as src:
            return src.nodata

    def height_at(self, x: float, y: float) -> float | None:
        z = float(self.terrain().height_at(np.array([x]), np.array([y]))[0])
        return z if math.isfinite(z) else None

    # ------------------------------------------------------------------ map rasters
    def _cache_file(self, name: str) -> Path:
        d = self.folder / CACHE
        d.mkdir(exist_ok=True)
        return d / name

    def _hillshade_file(self) -> Path:
        import rasterio

        from ..render import hillshade

        t = self.terrain()
        out = self._cache_file("hillshade.tif")
        stamp = self._cache_file("hillshade.json")
        key = json.dumps([str(self.dem_path), os.stat(self.dem_path).st_mtime_ns])
        if out.exists() and stamp.exists() and stamp.read_text() == key:
            return out
        shade = hillshade(t)
        grey = np.clip(40 + 215 * np.nan_to_num(shade, nan=0.0), 0, 255).astype(np.uint8)
        alpha = np.where(np.isfinite(t.heights), 255, 0).astype(np.uint8)
        with atomic_path(out) as tmp, rasterio.open(
                tmp, "w", driver="GTiff", width=t.shape[1], height=t.shape[0], count=4,
                dtype="uint8", crs=t.crs.to_wkt(), transform=t.transform, tiled=True,
                blockxsize=256, blockysize=256) as dst:
            dst.write(np.stack([grey, grey, grey, alpha]))
        stamp.write_text(key)
        return out

    def _ortho_file(self) -> Path:
        out = self._cache_file("ortho.tif")
        if not out.exists():
            if self.camera is None:
                raise InputError("no orthophoto yet: calibrate the camera first")
            self.write_ortho(out)
        return out

    def write_ortho(self, path: Path) -> None:
        """The orthophoto with the CLI's defaults (workflow.make_ortho)."""
        from ..workflow import DEFAULT_MEMORY_LIMIT, make_ortho

        cam = self.require_camera()
        photo = self.require_photo()
        terrain = self.camera_terrain(cam, memory_limit=DEFAULT_MEMORY_LIMIT)
        self.gl(make_ortho, path, photo, cam, terrain, overwrite=True)

    def write_viewshed(self, path: Path) -> None:
        """The camera's viewshed on the DEM grid (workflow.make_viewshed)."""
        from ..workflow import make_viewshed

        cam = self.require_camera()
        terrain = self.camera_terrain(cam)
        self.gl(make_viewshed, path, [cam], self.dem_path, dem_crs=self.config.get("dem_crs"),
                overwrite=True, terrains=[terrain], dem_nodata=self.config.get("dem_nodata"))

    def _base_file(self, name: str) -> Path:
        for layer in self.config["base_layers"]:
            if layer["name"] == name:
                return self._warped(layer)
        raise InputError(f"no base layer {name!r}")

    def _warped(self, layer: dict) -> Path:
        """The base layer in the DEM's CRS (a warped copy in the cache when it differs)."""
        import rasterio
        from rasterio.vrt import WarpedVRT

        src_path = self.path(layer["path"])
        t = self.terrain()
        with rasterio.open(src_path) as src:
            if src.crs is not None and src.crs.to_wkt() and \
                    rasterio.crs.CRS.from_wkt(t.crs.to_wkt()) == src.crs and \
                    src.transform.b == 0 and src.transform.d == 0:
                return src_path
            out = self._cache_file(f"base-{layer['name']}.tif")
            if out.exists() and out.stat().st_mtime_ns >= src_path.stat().st_mtime_ns:
                return out
            with WarpedVRT(src, crs=rasterio.crs.CRS.from_wkt(t.crs.to_wkt())) as vrt, \
                    atomic_path(out) as tmp:
                profile = dict(driver="GTiff", width=vrt.width, height=vrt.height,
                               count=vrt.count, dtype=vrt.dtypes[0], crs=vrt.crs,
                               transform=vrt.transform, nodata=vrt.nodata, tiled=True,
                               blockxsize=256, blockysize=256)
                with rasterio.open(tmp, "w", **profile) as dst:
                    dst.write(vrt.read())
        return out

    def add_base_layer(self, path: Path) -> dict:
        import rasterio
        from rasterio.errors import RasterioIOError

        from .tiles import _quiet

        try:
            with _quiet(), rasterio.open(path) as src:
                crs, transform = src.crs, src.transform
        except RasterioIOError:
            raise InputError(f"{path.name}: not a raster GDAL can read") from None
        if crs is None or transform.is_identity:
            raise InputError(f"{path.name}: the raster is not georeferenced (no CRS or "
                             "geotransform); add a georeferenced GeoTIFF")
        name = path.stem
        with self.lock:
            names = {b["name"] for b in self.config["base_layers"]}
            base, i = name, 2
            while name in names:
                name, i = f"{base}-{i}", i + 1
            entry = {"name": name, "path": self.rel(path)}
            self.config["base_layers"].append(entry)
            self.save_config()
        try:
            self.map_layer_info(f"base:{name}")
        except Exception:
            with self.lock:
                self.config["base_layers"].remove(entry)
                self.save_config()
            raise
        return entry

    def remove_base_layer(self, name: str) -> None:
        with self.lock:
            before = len(self.config["base_layers"])
            self.config["base_layers"] = [b for b in self.config["base_layers"]
                                          if b["name"] != name]
            if len(self.config["base_layers"]) == before:
                raise InputError(f"no base layer {name!r}")
            self.save_config()
            self._pyramids.pop(f"base:{name}", None)

    def map_layer_info(self, key: str) -> dict:
        import rasterio

        pyr = self.pyramid(key)
        info = pyr.info()
        with rasterio.open(pyr.source) as src:
            tr = src.transform
        info.update(id=key, transform=[tr.a, tr.b, tr.c, tr.d, tr.e, tr.f])
        return info

    def map_layers(self) -> list[dict]:
        out = []
        if self.dem_path is None or self.dem_error() is not None:
            return out
        out.append(dict(self.map_layer_info("hillshade"), name="Hillshade (DEM)"))
        for b in self.config["base_layers"]:
            try:
                out.append(dict(self.map_layer_info("base:" + b["name"]), name=b["name"]))
            except Exception as exc:  # a base layer file that went missing
                log.warning("base layer %s: %s", b["name"], exc)
        if self.camera is not None and self.photo_path is not None:
            out.append(dict(self.map_layer_info("ortho"), name="Orthophoto"))
        return out

    # ------------------------------------------------------------------ GCPs
    def _load_gcps(self) -> list[dict]:
        from ..gcps import read_gcps

        f = self.folder / GCP_FILE
        if not f.exists():
            return []
        return self.gcps_from_table(read_gcps(f))

    @staticmethod
    def gcps_from_table(table) -> list[dict]:
        rows = []
        for i in range(len(table)):
            z = float(table.xyz[i, 2])
            rows.append({"id": str(table.ids[i]), "u": float(table.uv[i, 0]),
                         "v": float(table.uv[i, 1]), "x": float(table.xyz[i, 0]),
                         "y": float(table.xyz[i, 1]), "z": z if math.isfinite(z) else None,
                         "use": bool(table.use[i]), "sigma_px": float(table.sigma_px[i])})
        return rows

    def gcp_table(self, rows=None):
        from ..gcps import GcpTable

        rows = self.gcps if rows is None else rows
        return GcpTable.from_arrays(
            [[r["u"], r["v"]] for r in rows],
            [[r["x"], r["y"], np.nan if r.get("z") is None else r["z"]] for r in rows],
            ids=[r["id"] for r in rows], use=[r["use"] for r in rows],
            sigma_px=[r.get("sigma_px", 1.0) for r in rows], source="GCPs")

    def gcp_csv(self, rows=None) -> str:
        import io

        rows = self.gcps if rows is None else rows
        sigma = any(abs(r.get("sigma_px", 1.0) - 1.0) > 1e-12 for r in rows)
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["id", "u", "v", "x", "y", "z", "use"] + (["sigma_px"] if sigma else []))
        for r in rows:
            w.writerow([r["id"], f"{r['u']:.3f}", f"{r['v']:.3f}", f"{r['x']:.3f}",
                        f"{r['y']:.3f}", "" if r["z"] is None else f"{r['z']:.3f}",
                        int(bool(r["use"]))] + ([f"{r.get('sigma_px', 1.0):g}"] if sigma
                                                else []))
        return buf.getvalue()

    def save_gcps(self) -> None:
        write_text_atomic(self.folder / GCP_FILE, self.gcp_csv())

    def _check_gcp(self, row: dict, others: list[dict]) -> dict:
        from ..gcps import check_in_frame

        for k in ("u", "v", "x", "y"):
            try:
                row[k] = float(row[k])
            except (KeyError, TypeError, ValueError):
                raise GcpError(f"GCP {row.get('id', '?')}: {k} must be a number") from None
            if not math.isfinite(row[k]):
                raise GcpError(f"GCP {row.get('id', '?')}: {k} must be finite")
        row["id"] = str(row.get("id") or "").strip()
        if not row["id"]:
            raise GcpError("a GCP needs a name")
        if any(o["id"] == row["id"] for o in others):
            raise GcpError(f"GCP name {row['id']!r} is already used")
        row["use"] = bool(row.get("use", True))
        row["sigma_px"] = float(row.get("sigma_px") or 1.0)
        table = self.gcp_table([row])
        if self.photo_path is not None:
            check_in_frame(table, self.photo_size)
        if row.get("z") is None:
            row["z"] = self.height_at(row["x"], row["y"]) if self.dem_path else None
            if row["z"] is None:
                raise GcpError(f"GCP {row['id']}: ({row['x']:.2f}, {row['y']:.2f}) is off "
                               "the DEM (or in a hole): no height for it")
        else:
            row["z"] = float(row["z"])
        return row

    def next_gcp_id(self) -> str:
        used = {r["id"] for r in self.gcps}
        i = len(self.gcps) + 1
        while f"p{i}" in used:
            i += 1
        return f"p{i}"

    def add_gcp(self, row: dict) -> dict:
        with self.lock:
            row = dict(row)
            if not row.get("id"):
                row["id"] = self.next_gcp_id()
            row = self._check_gcp(row, self.gcps)
            self.gcps.append(row)
            self.save_gcps()
            return row

    def update_gcp(self, gid: str, changes: dict) -> dict:
        with self.lock:
            idx = self._gcp_index(gid)
            row = dict(self.gcps[idx])
            moved_xy = any(k in changes and changes[k] != row[k] for k in ("x", "y"))
            row.update({k: v for k, v in changes.items()
                        if k in ("id", "u", "v", "x", "y", "z", "use", "sigma_px")})
            if moved_xy and "z" not in changes:
                row["z"] = None  # moved on the map: height from the DEM again
            row = self._check_gcp(row, self.gcps[:idx] + self.gcps[idx + 1:])
            self.gcps[idx] = row
            self.save_gcps()
            return row

    def delete_gcp(self, gid: str) -> None:
        with self.lock:
            del self.gcps[self._gcp_index(gid)]
            self.save_gcps()

    def _gcp_index(self, gid: str) -> int:
        for i, r in enumerate(self.gcps):
            if r["id"] == gid:
                return i
        raise InputError(f"no GCP named {gid!r}")

    def import_gcps(self, path: Path, replace: bool = True) -> int:
        from ..gcps import fill_heights, read_gcps

        table = read_gcps(path)
        if self.dem_path is not None:
            table = fill_heights(table, self.terrain())
        rows = self.gcps_from_table(table)
        with self.lock:
            base = [] if replace else list(self.gcps)
            new = []
            for r in rows:
                new.append(self._check_gcp(r, base + new))
            self.gcps = base + new
            self.save_gcps()
        return len(rows)

    # ------------------------------------------------------------------ camera
    def _load_camera(self):
        from ..camera import Camera

        f = self.folder / CAMERA_FILE
        return Camera.load(f) if f.exists() else None

    def require_camera(self):
        if self.camera is None:
            raise InputError("no camera yet: add GCPs and calibrate first")
        return self.camera

    def calibrate(self, robust: bool = False, free=None) -> dict:
        from ..workflow import calibrate_from_files

        if len(self.gcps) == 0:
            raise GcpError("no GCPs yet: click a point on the photo, then its place on "
                           "the map")
        terrain = self.terrain()
        done = calibrate_from_files(self.gcp_table(), size=self.photo_size, terrain=terrain,
                                    robust=robust, free=free or None, loo=True,
                                    ground_checks=False, gcp_file=GCP_FILE)
        result, cam = done.result, done.camera
        with self.lock:
            cam.save(self.folder / CAMERA_FILE)
            self.camera = cam
            self._lut = None
            self._pyramids.pop("ortho", None)
            ortho = self.folder / CACHE / "ortho.tif"
            ortho.unlink(missing_ok=True)
            self.last_calibration = self._calibration_summary(result)
        self.remonoplot_all()
        return self.last_calibration

    @staticmethod
    def _calibration_summary(result) -> dict:
        def num(v):
            return None if v is None or not math.isfinite(v) else float(v)

        rows = []
        loo = result.loo_residuals_px
        for i, gid in enumerate(result.gcps.ids):
            du, dv = result.residuals_px[i]
            rows.append({"id": str(gid), "du": num(du), "dv": num(dv),
                         "residual_px": num(math.hypot(du, dv)),
                         "loo_px": None if loo is None else num(math.hypot(*loo[i])),
                         "residual_m": num(float(result.residuals_m[i])),
                         "check": bool(result.check[i]), "outlier": bool(result.outlier[i]),
                         "used": bool(result.gcps.use[i])})
        cam = result.camera
        return {"rmse_px": num(result.rmse_px), "check_rmse_px": num(result.check_rmse_px),
                "loo_rmse_px": num(result.loo_rmse_px), "sigma0": num(result.sigma0),
                "free": list(result.free), "redundancy": result.redundancy,
                "sigma": {k: num(v) for k, v in result.sigma.items()},
                "warnings": list(result.warnings), "gcps": rows,
                "camera": {"position": list(cam.position), "pan": cam.pan,
                           "tilt": cam.tilt, "roll": cam.roll, "f": cam.f}}

    def camera_summary(self) -> dict | None:
        if self.camera is None:
            return None
        if self.last_calibration is None:
            self.last_calibration = self._summary_from_camera()
        return self.last_calibration

    def _summary_from_camera(self) -> dict:
        cam = self.camera
        cal = cam.calibration or {}
        rows = []
        for g in cal.get("gcps", []):
            r = g.get("residual_px") or [None, None]
            ok = all(isinstance(a, (int, float)) for a in r)
            lo = g.get("loo_residual_px")
            rows.append({"id": str(g.get("id")), "du": r[0], "dv": r[1],
                         "residual_px": math.hypot(*r) if ok else None,
                         "loo_px": math.hypot(*lo) if lo else None,
                         "residual_m": None, "check": not g.get("used", True),
                         "outlier": bool(g.get("outlier", False)),
                         "used": bool(g.get("used", True))})
        return {"rmse_px": cal.get("rmse_px"), "check_rmse_px": cal.get("check_rmse_px"),
                "loo_rmse_px": cal.get("loo_rmse_px"), "sigma0": cal.get("sigma0"),
                "free": cal.get("free", []), "sigma": cal.get("sigma", {}),
                "warnings": [], "gcps": rows, "redundancy": None,
                "camera": {"position": list(cam.position), "pan": cam.pan, "tilt": cam.tilt,
                           "roll": cam.roll, "f": cam.f}}

    # ------------------------------------------------------------------ work LUT
    @property
    def stride(self) -> int:
        W, H = self.require_camera().image_size
        return max(1, math.ceil(math.sqrt(W * H / WORK_PIXELS)))

    def work_camera(self):
        from ..errormap import sample_camera

        return sample_camera(self.require_camera(), self.stride)

    def _scene_for(self, cam, terrain):
        """The GL scene of the terrain (GL thread only; never takes the lock)."""
        from ..gl.passes import Scene

        if self._scene is None:
            self._scene = Scene.create(terrain, origin=cam.center)
        return self._scene

    def work_lut(self):
        """(work camera, its LUT, stride); computed once per camera on the GL thread."""
        from ..lookup import compute_lut

        lut = self._lut
        if lut is None:
            cam = self.work_camera()
            terrain = self.terrain()

            def run():
                self._drop_scene()
                return compute_lut(cam, terrain, scene=self._scene_for(cam, terrain))

            lut = (cam, self.gl(run))
            self._lut = lut
        return lut[0], lut[1], self.stride

    # ------------------------------------------------------------------ read-outs
    def readout_photo(self, u: float, v: float) -> dict:
        from ..uncertainty import propagate

        cam = self.require_camera()
        W, H = cam.image_size
        if not (-0.5 <= u <= W - 0.5 and -0.5 <= v <= H - 0.5):
            raise InputError(f"({u:g}, {v:g}) is outside the {W}x{H} photo")
        wcam, lut, s = self.work_lut()
        xyz = lut.world_at([u / s], [v / s])[0]
        out = {"u": u, "v": v, "hit": bool(np.all(np.isfinite(xyz)))}
        if not out["hit"]:
            return out
        x, y, z = (float(a) for a in xyz)
        dist = float(np.linalg.norm(xyz - cam.center))
        out.update(x=x, y=y, z=z, distance=dist,
                   horizontal_distance=float(np.hypot(*(xyz[:2] - cam.center[:2]))))
        if cam.calibration and cam.calibration.get("covariance"):
            g = self.gl(propagate, cam, self.terrain(), xyz[None], pixel_sigma=1.0)
            out.update(sigma_h=_num(g.sigma_h[0]), sigma_z=_num(g.sigma_z[0]),
                       sigma_ray=_num(g.sigma_ray[0]))
        return out

    def readout_map(self, x: float, y: float) -> dict:
        from ..lookup import visible_pixels

        z = self.height_at(x, y)
        out = {"x": x, "y": y, "z": z}
        if z is None:
            out.update(state="off the DEM")
            return out
        cam = self.require_camera()
        wcam, lut, s = self.work_lut()
        uv_full = cam.project(np.array([[x, y, z]]))[0]
        _uvw, ok = visible_pixels(wcam, lut, np.array([[x, y, z]]))
        inside = bool(np.all(np.isfinite(uv_full)) and cam.in_frame(uv_full[None])[0])
        out.update(u=_num(uv_full[0]), v=_num(uv_full[1]), in_frame=inside,
                   visible=bool(ok[0]),
                   state="visible" if ok[0] else "hidden" if inside else "outside the photo")
        return out

    # ------------------------------------------------------------------ vectors
    def monoplot(self, geoms) -> list:
        """Photo geometries (u, v) -> world geometries (None where nothing maps)."""
        import shapely

        from ..vectors import monoplot

        wcam, lut, s = self.work_lut()
        terrain = self.terrain()
        if s != 1:
            geoms = [shapely.transform(g, lambda c: c / s) for g in geoms]
        res = self.gl(lambda: monoplot(wcam, terrain, np.asarray(geoms, dtype=object),
                                       lut=lut, scene=self._scene_for(wcam, terrain)))
        return list(res.geometry)

    def project_geoms(self, geoms) -> list:
        """World geometries -> photo geometries (occluded parts removed)."""
        import shapely

        from ..vectors import project

        wcam, lut, s = self.work_lut()
        terrain = self.terrain()
        res = self.gl(lambda: project(wcam, terrain, np.asarray(geoms, dtype=object),
                                      lut=lut, scene=self._scene_for(wcam, terrain)))
        out = list(res.geometry)
        if s != 1:
            out = [None if g is None else shapely.transform(g, lambda c: c * s) for g in out]
        return out

    def _load_layer(self, space: str) -> list[dict]:
        from ..vectors import read_vectors

        f = self.folder / (PHOTO_LAYER if space == "photo" else MAP_LAYER)
        if not f.exists():
            return []
        layer = read_vectors(f)
        feats = []
        for i, g in enumerate(layer.geometry):
            if g is None:
                continue
            props = {name: _plain(col[i]) for name, col in zip(layer.fields, layer.columns,
                                                                strict=True)}
            fid = int(props.get("fid") or len(feats) + 1)
            attrs = {k: _json_value(v) for k, v in props.items() if k not in ("fid", "class")}
            feats.append({"fid": fid, "class": str(props.get("class") or ""),
                          "geometry": g, "other": None, "attrs": attrs})
        return feats

    def _save_layer(self, space: str) -> None:
        from ..vectors import Layer, write_vectors

        feats = self.features[space]
        fids = np.array([f["fid"] for f in feats], dtype=np.int64)
        classes = np.array([f["class"] for f in feats], dtype=object)
        geoms = np.array([f["geometry"] for f in feats], dtype=object)
        if space == "photo":
            write_vectors(self.folder / PHOTO_LAYER,
                          Layer(geoms, ["fid", "class"], [fids, classes], None, "Unknown"))
            if self.camera is not None:
                crs = self.terrain().crs.to_wkt()
                other = np.array([f["other"] for f in feats], dtype=object)
                write_vectors(self.folder / PHOTO_LAYER_MAP,
                              Layer(other, ["fid", "class"], [fids, classes], crs,
                                    "Unknown"))
        else:
            crs = self.terrain().crs.to_wkt()
            names, cols = _attr_columns(feats)
            write_vectors(self.folder / MAP_LAYER,
                          Layer(_same_dimension(geoms, self.terrain()), ["fid", "class", *names],
                                [fids, classes, *cols], crs, "Unknown"))

    def _counterpart(self, space: str, geoms) -> list:
        if self.camera is None:
            return [None] * len(geoms)
        return self.monoplot(geoms) if space == "photo" else self.project_geoms(geoms)

    def remonoplot_all(self) -> None:
        for space in ("photo", "map"):
            feats = self.features[space]
            if not feats:
                continue
            others = self._counterpart(space, [f["geometry"] for f in feats])
            with self.lock:
                for f, o in zip(feats, others, strict=True):
                    f["other"] = o
                self._save_layer(space)

    def ensure_counterparts(self, space: str) -> None:
        feats = [f for f in self.features[space] if f["other"] is None]
        if feats and self.camera is not None:
            for f, o in zip(feats, self._counterpart(space, [f["geometry"] for f in feats]),
                            strict=True):
                f["other"] = o

    def add_feature(self, space: str, geometry, cls: str = "") -> dict:
        other = self._counterpart(space, [geometry])[0]
        with self.lock:
            feats = self.features[space]
            fid = max((f["fid"] for f in feats), default=0) + 1
            feat = {"fid": fid, "class": str(cls or ""), "geometry": geometry, "other": other,
                    "attrs": {}}
            feats.append(feat)
            self._save_layer(space)
            return feat

    def update_feature(self, space: str, fid: int, geometry=None, cls=None) -> dict:
        feat = self._feature(space, fid)
        other = feat["other"]
        if geometry is not None:
            other = self._counterpart(space, [geometry])[0]
        with self.lock:
            if geometry is not None:
                feat["geometry"], feat["other"] = geometry, other
            if cls is not None:
                feat["class"] = str(cls)
            self._save_layer(space)
            return feat

    def delete_feature(self, space: str, fid: int) -> None:
        feat = self._feature(space, fid)
        with self.lock:
            self.features[space].remove(feat)
            self._save_layer(space)

    def _feature(self, space: str, fid: int) -> dict:
        if space not in self.features:
            raise InputError(f"unknown layer {space!r} (photo or map)")
        for f in self.features[space]:
            if f["fid"] == fid:
                return f
        raise InputError(f"no feature {fid} in the {space} layer")

    def world_layer(self):
        """Every feature on the map (monoplotted photo features + map features)."""
        from ..vectors import Layer

        self.ensure_counterparts("photo")
        geoms, fids, classes, source = [], [], [], []
        for f in self.features["photo"]:
            if f["other"] is not None:
                geoms.append(f["other"])
                fids.append(f["fid"])
                classes.append(f["class"])
                source.append("photo")
        for f in self.features["map"]:
            geoms.append(f["geometry"])
            fids.append(f["fid"])
            classes.append(f["class"])
            source.append("map")
        names, cols = _attr_columns(self.features["photo"] + self.features["map"],
                                    only=[f for f in self.features["photo"]
                                          if f["other"] is not None] + self.features["map"])
        return Layer(np.array(geoms, dtype=object), ["fid", "class", "drawn_on", *names],
                     [np.array(fids, dtype=np.int64), np.array(classes, dtype=object),
                      np.array(source, dtype=object), *cols], self.terrain().crs.to_wkt(),
                     "Unknown")

    # ------------------------------------------------------------------ imported layers
    def import_map_layer(self, files, source: str) -> dict:
        """Add the features of vector files (world CRS) to the map layer.

        Reprojected to the DEM's CRS with pyproj when theirs differs; 2-D features keep
        no Z (heights come from the DEM wherever they are used, as for drawn features),
        3-D ones keep theirs. Attributes are kept; a ``class`` attribute becomes the
        class. Features wholly outside the DEM, without geometry or of another geometry
        type are left out (counted in the result); InputError when nothing is left.
        """
        import shapely

        from ..vectors import read_vectors

        terrain = self.terrain()
        dem_box = shapely.box(*terrain.bounds)
        skipped = {"no geometry": 0, "not a point, line or polygon": 0,
                   "outside the DEM": 0}
        new, total, bounds = [], 0, []
        for f in files:
            layer = read_vectors(f)
            label = Path(f).name
            if not len(layer):
                continue
            total += len(layer)
            if total > MAX_IMPORT_FEATURES:
                raise InputError(f"{source}: more than {MAX_IMPORT_FEATURES} features; "
                                 "import a smaller part of the layer")
            if not layer.crs:
                raise InputError(f"{label}: the layer has no CRS; save it with one (e.g. "
                                 "a .prj beside the shapefile) and import it again")
            layer = _to_crs(layer, terrain.crs, label)
            for i, g in enumerate(layer.geometry):
                if g is None or shapely.is_empty(g):
                    skipped["no geometry"] += 1
                    continue
                if g.geom_type not in GEOMETRY_TYPES:
                    skipped["not a point, line or polygon"] += 1
                    continue
                if not np.all(np.isfinite(shapely.get_coordinates(g))) or \
                        not g.intersects(dem_box):
                    skipped["outside the DEM"] += 1
                    bounds.append(g.bounds)
                    continue
                if g.geom_type.endswith("Polygon") and not g.is_valid:
                    g = shapely.make_valid(g)
                attrs, cls = {}, ""
                for name, col in zip(layer.fields, layer.columns, strict=True):
                    key = name.lower()
                    if key == "class":
                        v = _json_value(col[i])
                        cls = "" if v is None else str(v)
                    elif key == "fid":
                        attrs["source_fid"] = _json_value(col[i])
                    else:
                        attrs[name] = _json_value(col[i])
                new.append({"class": cls, "geometry": g, "attrs": attrs})
        if not new:
            if total == 0:
                raise InputError(f"{source}: the layer has no features")
            if skipped["outside the DEM"] == total:
                b = np.array(bounds, float)
                with np.errstate(invalid="ignore"):
                    ext = (np.nanmin(b[:, 0]), np.nanmin(b[:, 1]), np.nanmax(b[:, 2]),
                           np.nanmax(b[:, 3]))
                x0, y0, x1, y1 = terrain.bounds
                raise InputError(
                    f"{source}: every feature lies outside the DEM (layer extent "
                    f"{ext[0]:.0f}, {ext[1]:.0f} – {ext[2]:.0f}, {ext[3]:.0f}; DEM "
                    f"{x0:.0f}, {y0:.0f} – {x1:.0f}, {y1:.0f} in {terrain.crs.name})")
            why = ", ".join(f"{n} {k}" for k, n in skipped.items() if n)
            raise InputError(f"{source}: no feature could be imported ({why})")
        out = self._append_map_features(new, source)
        return {"features": out, "skipped": {k: n for k, n in skipped.items() if n}}

    def _append_map_features(self, new: list[dict], source: str) -> list[dict]:
        """Add features {class, geometry, attrs} to the map layer (with their photo
        counterparts, attributes merged case-insensitively, imported_from = source)."""
        others = self._counterpart("map", [f["geometry"] for f in new])
        with self.lock:
            feats = self.features["map"]
            names = {k.lower(): k for f in feats for k in f.get("attrs", {})}
            fid = max((f["fid"] for f in feats), default=0)
            out = []
            for f, o in zip(new, others, strict=True):
                fid += 1
                attrs = {names.setdefault(k.lower(), k): v for k, v in f["attrs"].items()}
                attrs["imported_from"] = source
                feat = dict(f, fid=fid, other=o, attrs=attrs)
                feats.append(feat)
                out.append(feat)
            self._save_layer("map")
        return out

    def import_label_image(self, path, source: str) -> dict:
        """Classes painted on the photo (a label image of the photo's size: palette,
        one-band integer or RGB colours; glmono.labels) → one map feature per class: the
        ground the camera saw of it on the DEM's grid, class = its index (name unknown
        here), attributes colour, cells, planimetric_m2, surface_m2. Needs a camera."""
        from ..labels import label_map, label_polygons, read_label_image

        cam = self.require_camera()
        terrain = self.camera_terrain(cam)
        img = read_label_image(path, expected_size=cam.image_size)
        if not img.classes or not img.codes.any():
            raise InputError(f"{source}: the label image has no labelled pixel")

        def run():
            self._drop_scene()
            return label_polygons(label_map(cam, terrain, img), terrain)

        layer = self.gl(run)
        if not len(layer):
            raise InputError(f"{source}: no labelled pixel sees the terrain")
        new = []
        for i, g in enumerate(layer.geometry):
            attrs = {f: _json_value(c[i]) for f, c in zip(layer.fields, layer.columns,
                                                            strict=True)
                     if f not in ("class", "name")}
            new.append({"class": str(layer.column("class")[i]), "geometry": g,
                        "attrs": attrs})
        return {"features": self._append_map_features(new, source), "skipped": {}}


MAX_IMPORT_FEATURES = 20_000


def _to_crs(layer, crs, label):
    """The layer's geometries transformed into ``crs`` (a pyproj CRS)."""
    import shapely
    from pyproj import CRS, Transformer
    from pyproj.exceptions import CRSError

    try:
        a = CRS.from_user_input(layer.crs)
    except CRSError:
        raise InputError(f"{label}: the layer's CRS is not one pyproj knows") from None
    if a == crs:
        return layer
    t = Transformer.from_crs(a, crs, always_xy=True)

    def fn(c):
        if c.shape[1] == 3:
            return np.column_stack(t.transform(c[:, 0], c[:, 1], c[:, 2]))
        return np.column_stack(t.transform(c[:, 0], c[:, 1]))

    geoms = np.array([None if g is None else
                      shapely.transform(g, fn, include_z=bool(shapely.has_z(g)))
                      for g in layer.geometry], dtype=object)
    log.info("%s: transformed from %s to %s", label, a.name, crs.name)
    return layer.replace(geoms, crs=crs.to_wkt())


def _json_value(v):
    """An attribute value as plain JSON (NaN -> None; dates and bytes -> text)."""
    v = _plain(v)
    if v is None or isinstance(v, (bool, int, str)):
        return v
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, bytes):
        return v.hex()
    if hasattr(v, "isoformat"):
        return v.isoformat()
    return str(v)


def _attr_columns(feats, only=None):
    """(names, columns) of the features' extra attributes for a vector file.

    Columns cover every attribute any of ``feats`` has; rows are ``only`` (default
    ``feats``). Whole-number columns with gaps become float (NaN), mixed ones text.
    """
    rows = feats if only is None else only
    names: list[str] = []
    for f in feats:
        for k in f.get("attrs", {}):
            if k not in names:
                names.append(k)
    cols = []
    for k in names:
        vals = [f.get("attrs", {}).get(k) for f in rows]
        present = [v for v in vals if v is not None]
        if present and all(isinstance(v, bool) for v in present) and \
                len(present) == len(vals):
            cols.append(np.array(vals, dtype=bool))
        elif present and all(isinstance(v, int) and not isinstance(v, bool)
                             for v in present) and len(present) == len(vals):
            cols.append(np.array(vals, dtype=np.int64))
        elif present and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                             for v in present):
            cols.append(np.array([np.nan if v is None else float(v) for v in vals]))
        else:
            cols.append(np.array([None if v is None else str(v) for v in vals],
                                 dtype=object))
    return names, cols


def _same_dimension(geoms, terrain):
    """2-D geometries draped on the DEM when the layer also holds 3-D ones (a vector
    file has one dimension; a 2-D geometry in a 3-D layer would read back at Z = 0)."""
    import shapely

    from ..vectors import drape

    z = [bool(shapely.has_z(g)) for g in geoms]
    if not any(z) or all(z):
        return geoms
    return np.array([g if hz else drape(g, terrain) for g, hz in zip(geoms, z, strict=True)],
                    dtype=object)


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else None


def _plain(v):
    if isinstance(v, np.generic):
        return v.item()
    return v
