"""The batch tasks, run on the Dask workers: one product of one job through
glmono.workflow (:func:`run_product`), with the per-worker caches of DEM windows, GL
scenes and time-lapse sampling maps (one GL context per worker process)."""

from __future__ import annotations

import collections
import logging
import os
import threading
import time
from pathlib import Path

import numpy as np

from .batch_manifest import COLUMNS, Job, output_paths
from .batch_timelapse import SamplingMap
from .errors import GlmonoError, InputError, worded

log = logging.getLogger("glmono")


# --------------------------------------------------------------- per-worker state (caches)

_LOCK = threading.RLock()  # one GL context per process: GL work of threads is serialised
_CACHE_SIZE = {"terrain": 4, "scene": 4, "sampling": 2, "grid": 16, "reference": 2}
_caches: dict[str, collections.OrderedDict] = {k: collections.OrderedDict()
                                               for k in _CACHE_SIZE}


def _cached(kind: str, key, make, release=None):
    cache = _caches[kind]
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    value = make()
    cache[key] = value
    while len(cache) > _CACHE_SIZE[kind]:
        _, old = cache.popitem(last=False)
        if release is not None:
            release(old)
    return value


def cache_info() -> dict:
    """Entries in this process's caches and whether it has a GL context (for tests)."""
    from .gl import context

    return {**{k: len(v) for k, v in _caches.items()}, "context": context.contexts_made() > 0,
            "pid": os.getpid()}


def clear_caches() -> None:
    """Release every cached Scene and drop the cached terrains and sampling maps."""
    with _LOCK:
        for kind, cache in _caches.items():
            while cache:
                _, v = cache.popitem()
                if kind == "scene":
                    v.release()


def _camera(path, no_curvature, clearance=None):
    from .workflow import load_camera

    return load_camera(path, no_curvature=no_curvature, clearance=clearance)


def _terrain(job: Job, camera, memory_limit=None):
    """The DEM window the camera sees, as workflow.open_terrain reads it (cached per DEM
    file, CRS, distance, view and memory budget: a budget reads it at a level of detail,
    as the ortho and LUT of the single-photo commands do)."""
    from .dem import dem_extent
    from .frustum import camera_view_bounds
    from .workflow import open_terrain

    dem, dem_crs, md = job.get("dem"), job.get("dem_crs"), job.get("max_distance")
    st = os.stat(dem)
    _, extent = dem_extent(dem, dem_crs)
    view = camera_view_bounds(camera, extent, md)
    nodata = job.get("dem_nodata")
    key = (os.path.abspath(dem), st.st_mtime_ns, dem_crs, nodata, md, view, camera.crs,
           memory_limit, tuple(camera.to_vector()))
    return _cached("terrain", key, lambda: open_terrain(
        dem, camera, camera_paths=job.get("camera"), dem_crs=dem_crs, max_distance=md,
        memory_limit=memory_limit, dem_nodata=nodata))


def _scene(terrain, camera):
    """The GL Scene of ``terrain`` relative to the camera's centre (cached: key DEM
    source, window, cell size and origin, as Scene.create rounds it)."""
    from .gl.passes import Scene

    origin = tuple(np.round(np.asarray(camera.center, dtype=float), 0))
    key = (terrain.source, terrain.x0, terrain.y0, terrain.dx, terrain.dy, terrain.shape,
           id(terrain), origin)
    return _cached("scene", key, lambda: Scene.create(terrain, origin=camera.center),
                   release=lambda s: s.release())


def _timelapse_key(job: Job, terrain) -> tuple:
    """What a time-lapse group's grid and sampling map depend on."""
    cam = job.get("camera")
    return (job.get("timelapse"), os.path.abspath(cam), os.stat(cam).st_mtime_ns,
            job.get("no_curvature"), terrain.source, os.stat(job.get("dem")).st_mtime_ns,
            terrain.x0, terrain.y0, terrain.dx, terrain.dy, terrain.shape, job.get("res"),
            job.get("bounds"),
            job.get("resampling"), job.get("max_distance"))


def _sampling_map(job: Job, camera, terrain, scene, grid):
    key = _timelapse_key(job, terrain) + (grid,)
    return _cached("sampling", key, lambda: SamplingMap.render(
        camera, scene, grid, job.get("resampling"), job.get("max_distance")))


# -------------------------------------------------------------------------- the tasks

def _crash_hook(job: Job):
    """Testing hook: the first call (per marker file) ends this worker process abruptly."""
    marker = job.get("_crash_once")
    if marker is None:
        return None

    def hook(_n=1, _total=None):
        flag = Path(marker + ".crashed")
        if not flag.exists():
            flag.write_text(str(os.getpid()))
            os._exit(3)
    return hook


def _make(job: Job, product: str, camera_path: str, paths: list[Path],
          lookup: bool = True) -> None:
    """Make one product of one job (on a worker) through glmono.workflow; raises on
    failure. lookup: a time-lapse frame's ortho by the group's shared lookup (False:
    rendered with its camera)."""
    from . import workflow
    from .photo import read_photo

    job_dir = paths[0].parent
    job_dir.mkdir(parents=True, exist_ok=True)
    if product == "camera":
        if job.get("reorient"):
            _reorient(job, paths[0])
            return
        with _LOCK:  # the GCPs' ground checks (and registration) use the GL context
            if "position" in job.options:
                _register(job, paths[0])
            else:
                _calibrate(job, paths[0])
        return
    no_curv = bool(job.get("no_curvature"))
    md = job.get("max_distance")
    cam = _camera(camera_path, no_curv, job.get("clearance"))
    hook = _crash_hook(job)
    budget = workflow.DEFAULT_MEMORY_LIMIT if product in ("ortho", "lut") else None
    ortho = dict(res=job.get("res"), bounds=job.get("bounds"), max_distance=md,
                 resampling=job.get("resampling"), cog=job.get("cog"), overwrite=True)
    if product == "ortho" and job.get("timelapse") and job.get("resampling") != "area" \
            and lookup:
        photo = read_photo(job.get("photo"), expected_size=cam.image_size)  # no GL
        with _LOCK:
            terrain = _terrain(job, cam, budget)
            scene = _scene(terrain, cam)
            grid = _cached("grid", _timelapse_key(job, terrain),
                           lambda: _ortho_grid(job, cam, terrain, scene))
            smap = _sampling_map(job, cam, terrain, scene, grid)
        workflow.make_ortho(paths[0], cam, terrain, photo, grid=grid, **ortho,
                            source=lambda g, q, prog: smap.tiles(photo, progress=hook))
        return
    with _LOCK:
        terrain = _terrain(job, cam, budget)
        scene = _scene(terrain, cam)
        bars = (lambda total=None, desc="", unit="": _Bar(hook)) if hook else None
        if product == "ortho":
            grid = _group_grid(job, no_curv, budget) if job.get("reorient") else \
                _ortho_grid(job, cam, terrain, scene)
            workflow.make_ortho(paths[0], cam, terrain, job.get("photo"), grid=grid,
                                scene=scene, quality=paths[1] if len(paths) > 1 else None,
                                progress=bars, **ortho)
        elif product == "lut":
            workflow.make_lut(paths[0], cam, terrain, overwrite=True, scene=scene,
                              progress=bars)
        elif product == "viewshed":
            workflow.make_viewshed(paths[0], [cam], job.get("dem"),
                                   dem_crs=job.get("dem_crs"), max_distance=md,
                                   overwrite=True, scenes=[scene], progress=bars,
                                   dem_nodata=job.get("dem_nodata"))
        elif product == "error":
            workflow.make_error_map(paths[0], cam, terrain,
                                    pixel_sigma=job.get("pixel_sigma"),
                                    dem_sigma=job.get("dem_sigma"), stride=job.get("stride"),
                                    ortho_grid=job.get("error_ortho_grid"), overwrite=True,
                                    require_seen=True, scene=scene)
        elif product == "monoplot":
            from .labels import is_label_image_path

            for vec, out in zip(job.get("vectors"), paths, strict=True):
                if is_label_image_path(vec):
                    workflow.make_label_polygons(out, cam, terrain, vec,
                                                 classes=job.get("classes"),
                                                 res=job.get("res"), max_distance=md,
                                                 overwrite=True)
                    continue
                workflow.make_monoplot(out, cam, terrain, vec, qgis_y=job.get("qgis_y"),
                                       depth_jump=job.get("depth_jump"), overwrite=True,
                                       scene=scene)
        else:  # pragma: no cover - validated in read_manifest
            raise InputError(f"unknown product {product}")


class _Bar:
    """A progress bar that calls ``hook`` on update (the crash hook)."""

    def __init__(self, hook):
        self.hook = hook

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def update(self, n=1):
        self.hook(n)


def _group_grid(job: Job, no_curv: bool, budget):
    """A re-oriented time-lapse group's ortho grid: its reference camera's (the grid of
    the shared lookup), so that the orthos of frames rendered with their own camera
    stack on it too."""
    cam = _camera(job.get("camera"), no_curv, job.get("clearance"))
    terrain = _terrain(job, cam, budget)
    return _cached("grid", _timelapse_key(job, terrain),
                   lambda: _ortho_grid(job, cam, terrain, _scene(terrain, cam)))


def _ortho_grid(job: Job, camera, terrain, scene):
    from .ortho import ortho_grid

    return ortho_grid(camera, terrain, res=job.get("res"), bounds=job.get("bounds"),
                      max_distance=job.get("max_distance"), scene=scene)


def _calibrate(job: Job, path: Path) -> None:
    """What ``glmono calibrate GCPS --photo PHOTO --dem DEM`` does, with the job's
    dem_crs, gcp_crs, gcp_columns, robust, free, fix, no_curvature and loo."""
    from .workflow import calibrate_from_files, save_camera

    done = calibrate_from_files(
        job.get("gcps"), photo=job.get("photo"), dem=job.get("dem"),
        dem_crs=job.get("dem_crs"), dem_nodata=job.get("dem_nodata"),
        gcp_crs=job.get("gcp_crs"),
        columns=job.get("gcp_columns"), free=job.get("free"), fixed=job.get("fix"),
        robust=job.get("robust"), curvature=not job.get("no_curvature"),
        loo=job.get("loo"))
    save_camera(path, done.camera, overwrite=True)


def _reorient(job: Job, path: Path) -> None:
    """What ``glmono reorient PHOTO --reference REFERENCE CAMERA`` does, the reference
    prepared once per worker and group."""
    from .workflow import prepare_reference, reorient_frame

    ref_photo, ref_cam, mask = job.get("reference"), job.get("camera"), job.get("mask")
    no_curv = bool(job.get("no_curvature"))
    key = tuple((p, os.stat(p).st_mtime_ns) for p in (ref_photo, ref_cam, mask) if p) + (
        mask, no_curv)
    ref = _cached("reference", key, lambda: prepare_reference(
        ref_photo, ref_cam, mask=mask, no_curvature=no_curv))
    reorient_frame(job.get("photo"), ref, path, overwrite=True)


def reorient_fields(camera_path) -> dict:
    """The results-table columns of a re-oriented frame, from its camera.json."""
    from .camera import Camera

    rec = Camera.load(camera_path).calibration or {}
    rot = rec.get("rotation_deg", {})
    return {"rotation_pan": rot.get("pan"), "rotation_tilt": rot.get("tilt"),
            "rotation_roll": rot.get("roll"), "shift_px": rec.get("shift_px"),
            "residual_px": rec.get("rmse_px"), "inlier_share": rec.get("inlier_share")}


def _register(job: Job, path: Path) -> None:
    """What ``glmono register PHOTO --dem DEM --position X Y [Z]`` does, with the job's
    dem_crs, dem_nodata, position_crs, position_sigma, mask (white = ignore), auto_mask (default
    true), max_distance and no_curvature."""
    from .workflow import register_from_files, save_registration

    reg, _ = register_from_files(
        job.get("photo"), job.get("dem"), position=job.get("position"),
        position_crs=job.get("position_crs"),
        position_sigma=job.get("position_sigma") or 10.0, dem_crs=job.get("dem_crs"),
        dem_nodata=job.get("dem_nodata"), mask=job.get("mask"),
        auto_mask=job.get("auto_mask", True),
        max_distance=job.get("max_distance"), curvature=not job.get("no_curvature"))
    save_registration(path, reg, photo=job.get("photo"), overwrite=True)


def run_product(job: Job, product: str, outdir: str, camera=None) -> dict:
    """Dask task: make one product; returns its results-table row.

    camera : the camera file, or the row of this job's calibration task (a dict) when it
    was calibrated in this run. A GlmonoError (bad input: the job's own fault) becomes a
    failed row; any other exception propagates so that Dask retries the task.
    """
    from .gl.context import get_context  # noqa: F401 - the process's one context

    t0 = time.perf_counter()
    paths = output_paths(job, outdir)[product]
    row = dict(job=job.id, product=product, status="ok", error="",
               output=";".join(os.path.relpath(p, outdir) for p in paths),
               worker=f"{os.uname().nodename}:{os.getpid()}")
    if isinstance(camera, dict):
        if camera["status"] == "failed":
            how = ("re-orientation" if job.get("reorient") else "registration"
                   if "position" in job.options else "calibration")
            row.update(status="failed", error=f"{how} failed: {camera['error']}",
                       seconds=0.0)
            return row
        camera = str(Path(outdir) / camera["output"])
    camera = camera or job.get("camera")
    lookup = True
    try:
        if job.get("reorient") and product == "camera":
            _make(job, product, camera, paths)
            row.update(reorient_fields(paths[0]))
        else:
            if job.get("reorient"):  # camera: this frame's re-oriented camera.json
                row.update(reorient_fields(camera))
                if product == "ortho":
                    lookup = row["shift_px"] < job.get("reorient_threshold_px")
                    row["ortho_from"] = "lookup" if lookup else "own camera"
                    if lookup:  # turned by less than the threshold: the group's camera
                        camera = job.get("camera")
            _make(job, product, camera, paths, lookup=lookup)
    except GlmonoError as exc:
        row.update(status="failed", error=worded(exc, COLUMNS))
    row["seconds"] = round(time.perf_counter() - t0, 3)
    return row


