"""A glmono project folder: plain files in the CLI's formats, saved as the user works.

Layout (every file optional until the user provides it)::

    project.json               {"glmono_project": 1, "photo": ..., "dem": ..., "dem_crs": ...,
                                "base_layers": [{"name": ..., "path": ...}],
                                Find camera's "auto_gcps", "register_position" and
                                "register_mask" (see registration.py)}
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

:class:`Project` holds the configuration, the photo, the DEM, the camera and the GL
session (the work LUT, read-outs); its GCP table, map rasters, features and Find camera
(automatic registration) are mixins in gcp_table.py, map_layers.py, features.py and
registration.py, the folder's file names in folder.py.

All OpenGL work runs on one worker thread (:meth:`Project.gl`): the EGL context is bound
to the thread that made it, and the renderer is not thread-safe.
"""

from __future__ import annotations

import concurrent.futures
import json
import logging
import math
import threading
from pathlib import Path

import numpy as np

from ..errors import DemError, GcpError, InputError, worded
from .features import FeatureStore, _num
from .folder import (
    CACHE,
    CAMERA_FILE,
    FIELDS,
    GCP_FILE,
    PHOTO_EXTENSIONS,
    PROJECT_FILE,
    WORK_PIXELS,
    write_text_atomic,
)
from .gcp_table import GcpTable
from .map_layers import MapLayers
from .registration import Registering

log = logging.getLogger("glmono")


class Project(GcpTable, MapLayers, FeatureStore, Registering):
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
        self.last_registration: dict | None = None  # what Find camera found (this run)
        self._init_registering()

    def state(self) -> dict:
        """Everything the page shows of the project: the folder, the photo (its pyramid's
        size and levels), the DEM (or why it cannot be used), the GCPs, the camera and its
        calibration (and what Find camera found in this run), the map layers."""
        photo = None
        if self.photo_path is not None and self.photo_path.exists():
            photo = dict(self.pyramid("photo").info(), name=self.config["photo"])
        return {"folder": str(self.folder), "name": self.folder.name,
                "photo": photo, "dem": self.dem_info(), "dem_error": self.dem_error(),
                "gcps": self.gcps,
                "next_gcp_id": self.next_gcp_id(),
                "camera": self.camera.to_dict() if self.camera else None,
                "calibration": self.camera_summary(),
                "registration": self.last_registration,
                "register_job": self.register_status(result=False),
                "register_mask": self.register_mask_info(),
                "map_layers": self.map_layers()}

    def photo_info(self) -> dict:
        """The photo's pyramid (size, levels) and file name; InputError without one."""
        self.require_photo()
        return dict(self.pyramid("photo").info(), name=self.config["photo"])

    def clear_cache(self) -> None:
        """Delete the derived tile pyramids and map rasters (.glmono-cache/)."""
        import shutil

        with self.lock:
            shutil.rmtree(self.folder / CACHE, ignore_errors=True)
            self._pyramids.clear()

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
            self._close_registering()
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
            self.config["register_mask"] = None  # a Find camera mask belongs to its photo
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
        from ..dem import load_dem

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
        from ..dem import load_dem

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
        from ..dem import suspect_nodata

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
        from ..dem import open_dem

        with open_dem(str(self.dem_path)) as src:
            return src.nodata

    def height_at(self, x: float, y: float) -> float | None:
        z = float(self.terrain().height_at(np.array([x]), np.array([y]))[0])
        return z if math.isfinite(z) else None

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
        """Calibrate from the GCP table (glmono.workflow.calibrate_from_files), save and
        use the camera, re-map every feature; free : a comma-separated list of parameter
        names (None: the lens selection's). While the table fits automatic GCPs of Find
        camera, its position prior is kept (Registering.calibrate_keeping_position).
        Returns the calibration summary."""
        from ..workflow import calibrate_from_files

        if free is not None and not isinstance(free, str):
            raise InputError("free: a comma-separated list of parameter names")
        if len(self.gcps) == 0:
            raise GcpError("no GCPs yet: click a point on the photo, then its place on "
                           "the map")
        common = dict(size=self.photo_size, terrain=self.terrain(), robust=robust, loo=True,
                      ground_checks=False, gcp_file=GCP_FILE)
        prior = self.position_kept()
        if prior is None:
            done = calibrate_from_files(self.gcp_table(), free=free or None, **common)
            note = None
        else:
            done, note = self.calibrate_keeping_position(self.gcp_table(), prior,
                                                         free or None, **common)
        summary = self._calibration_summary(done.result)
        summary["position_note"] = note
        return self.use_camera(done.camera, summary)

    def use_camera(self, cam, summary: dict, gcps: list[dict] | None = None) -> dict:
        """Make ``cam`` the project's camera (camera.json), ``summary`` its calibration
        summary (and ``gcps`` the GCP table, when given); the products derived from the
        old camera are dropped and the features mapped again. Returns the summary."""
        with self.lock:
            if gcps is not None:
                self.gcps = gcps
                self.save_gcps()
            cam.save(self.folder / CAMERA_FILE)
            self.camera = cam
            self._lut = None
            self._pyramids.pop("ortho", None)
            ortho = self.folder / CACHE / "ortho.tif"
            ortho.unlink(missing_ok=True)
            self.last_calibration = summary
            self.last_registration = None
        self.remonoplot_all()
        return summary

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

    def synthetic_png(self, mode: str = "view") -> bytes:
        """The work camera's synthetic view of the DEM as PNG bytes: ``"view"`` the shaded
        terrain with its depth edges, ``"skyline"`` only the depth edges (red on
        transparent) to lay over the photo."""
        import io

        from PIL import Image

        from ..render import depth_edges, synthetic_view

        if mode not in ("view", "skyline"):
            raise InputError("mode: 'view' or 'skyline'")
        wcam, lut, s = self.work_lut()
        if mode == "view":
            img = Image.fromarray(synthetic_view(lut, self.terrain(), edges=True))
        else:
            edges = depth_edges(lut)
            rgba = np.zeros(edges.shape + (4,), np.uint8)
            rgba[edges] = (255, 40, 40, 255)
            img = Image.fromarray(rgba, "RGBA")
        buf = io.BytesIO()
        img.save(buf, "PNG", compress_level=1)
        return buf.getvalue()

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
