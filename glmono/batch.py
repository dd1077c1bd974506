"""Batch processing on Dask: many photos, many products, one manifest.

``glmono batch MANIFEST -o OUTDIR`` runs every product of every job of a manifest on a
dask.distributed cluster: a local cluster of worker processes (``--workers N``) or an
existing scheduler (``--scheduler ADDRESS``: dask-jobqueue on HPC, dask-kubernetes or
Coiled in the cloud, ``dask scheduler`` + ``dask worker`` by hand).

Manifest (CSV with a header, or JSON: a list of job objects, or ``{"defaults": {...},
"jobs": [...]}`` whose defaults fill every job; empty CSV cells take the defaults).
Relative paths are relative to the manifest's folder. Columns / keys:

=============  ==========================================================================
id             job name, also its output folder OUTDIR/<id>/ (default: the photo's stem)
photo          the photo (needed by ortho and by calibration)
camera         camera.json; or
gcps           a GCP table: the job is calibrated first (OUTDIR/<id>/camera.json); or
position       "X Y [Z]" (the DEM's CRS, or position_crs): with neither camera nor gcps
               the job is registered first (glmono register: OUTDIR/<id>/camera.json and
               camera_gcps.csv); position_sigma (m, default 10) weights it
dem, dem_crs   the DEM and the CRS of a DEM file that has none
dem_nodata     a height that marks missing DEM cells (a file that declares none)
clearance      metres of the camera's own ground ignored (default: from the DEM)
products       what to make, separated by ``;`` ``,`` or spaces (a list in JSON):
               lut, ortho, viewshed, monoplot, error
max_distance, no_curvature    as the single-photo commands
res, bounds, resampling, cog, quality     ortho options (bounds: "left bottom right top")
lut_format     tif (default) or npz
vectors, qgis_y, depth_jump   monoplot: photo-space vector file(s), ``;``-separated;
               label images (.png/.tif: classes painted on the photo) give one polygon
               per class on a grid of ``res`` (glmono.labels), ``classes`` their table
pixel_sigma, dem_sigma, stride, error_ortho_grid   error map options
gcp_columns, gcp_crs, robust, free, fix, loo      calibration options
timelapse      a group name: the jobs of a group are frames of one fixed camera (same
               camera file, DEM and ortho options); their orthos are made by lookup
reorient       true: the group's frames are re-oriented first (:mod:`glmono.reorient`)
               against its reference frame: the photo of its one row with a camera, or
               ``reference`` (then every row may carry the camera); frames without a
               camera take the group's
reference      the reference photo of a re-oriented time-lapse group (its camera's)
mask           re-orientation: an image of the photo's size, features only where it is
               not 0 (black = ignore a timestamp overlay)
reorient_threshold_px   a frame turned by less than this (the largest pixel shift its
               rotation causes; default 0.25) keeps the group's shared lookup; the
               others are rendered with their own camera
=============  ==========================================================================

Outputs: OUTDIR/<id>/{camera.json, lut.tif|lut.npz, ortho.tif (+ ortho_quality.tif),
viewshed.tif, error.tif, monoplot_<vector stem>.gpkg} and OUTDIR/results.csv (job,
product, status, error, seconds, output, worker; for re-oriented frames also the rotation
against the reference in degrees (rotation_pan, rotation_tilt, rotation_roll: frame minus
reference), shift_px, residual_px, inlier_share, and for their orthos ortho_from:
``lookup`` (the group's shared lookup) or ``own camera``). A re-oriented frame's camera is
OUTDIR/<id>/camera.json (product ``camera``). Every file is written to a temporary
name and renamed when complete (:func:`glmono.io.atomic_path`).

On the workers: one GL context per worker process (:func:`glmono.gl.context.get_context`,
made on first use and reused), the DEM window and its GL Scene cached per worker (LRU,
keyed by DEM file, CRS, window and origin), photos read by the worker from their paths
(nothing but paths and small dicts goes through the scheduler).

Time-lapse: for a group, a worker renders the top-down pass once with a *coordinate
texture* in place of the photo (texel (u, v) holds (u, v) in float32): the same shader,
the same visibility test and the same sampling (nearest texelFetch, or bilinear
filtering of the coordinates), so each ortho cell gets the photo position the renderer
would sample. Every frame is then a numpy gather of the photo at those positions
(:class:`SamplingMap`). Nearest: bitwise equal to ``glmono ortho --resampling nearest``.
Bilinear, 8-bit photos: the renderer's fixed-point filter is emulated (weights rounded to
1/256, ``x0 + ((x1 - x0) w + 128) >> 8``), bitwise equal on llvmpipe; 16-bit and float
photos are interpolated in float (within 1 digital number of the renderer's filter).
``area`` (mipmaps) has no lookup form: such groups are rendered frame by frame.

Failures: a job's error (bad photo, calibration that fails, ...) is its row in the
results table, the other jobs go on. Unexpected errors (I/O, memory) are retried by Dask
(``retries``); a worker process that dies is replaced and its task re-run elsewhere
(the scheduler's ``distributed.scheduler.allowed-failures``). ``resume`` skips products
whose file exists and opens; temporary files never count and are removed at the end.
"""

from __future__ import annotations

import collections
import contextlib
import csv
import functools
import json
import logging
import math
import os
import re
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import GlmonoError, InputError, ManifestError, worded

log = logging.getLogger("glmono")

PRODUCTS = ("lut", "ortho", "viewshed", "monoplot", "error")
#: results-table columns of a re-oriented time-lapse frame (camera and product rows)
REORIENT_FIELDS = ("rotation_pan", "rotation_tilt", "rotation_roll", "shift_px",
                   "residual_px", "inlier_share")
RESULT_FIELDS = ("job", "product", "status", "error", "seconds", "output", "worker",
                 *REORIENT_FIELDS, "ortho_from")
#: manifest keys and their types (str, float, int, bool, list, bounds)
KEYS = {
    "id": str, "photo": "path", "camera": "path", "gcps": "path", "dem": "path",
    "dem_crs": str, "dem_nodata": float, "clearance": float, "products": list,
    "max_distance": float, "no_curvature": bool,
    "res": float, "bounds": "bounds", "resampling": str, "cog": bool, "quality": bool,
    "lut_format": str, "vectors": "paths", "qgis_y": bool, "depth_jump": float,
    "pixel_sigma": float, "dem_sigma": float, "stride": int, "error_ortho_grid": bool,
    "gcp_columns": str, "gcp_crs": str, "robust": bool, "free": str, "fix": str,
    "loo": bool, "timelapse": str, "reorient": bool, "reference": "path",
    "reorient_threshold_px": float, "mask": "path", "classes": "path",
    "position": str, "position_sigma": float, "position_crs": str,
    "_crash_once": str,
}
DEFAULTS = {"resampling": "bilinear", "lut_format": "tif", "depth_jump": 0.05,
            "pixel_sigma": 1.0, "dem_sigma": 0.5, "stride": 4, "no_curvature": False,
            "cog": False, "quality": False, "qgis_y": False, "error_ortho_grid": False,
            "robust": False, "loo": False, "reorient": False,
            "reorient_threshold_px": 0.25}
#: options that every frame of a time-lapse group must share
TIMELAPSE_SHARED = ("camera", "dem", "dem_crs", "dem_nodata", "clearance", "max_distance",
                    "no_curvature", "res", "bounds", "resampling", "reorient_threshold_px", "mask")
_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
_TRUE = {"1", "true", "yes", "y", "on"}
_FALSE = {"0", "false", "no", "n", "off", ""}


#: batch's words for the library's inputs (GlmonoError.input): its manifest columns
COLUMNS = {k: f"manifest column {k}" for k in KEYS}
COLUMNS.update(fixed="manifest column fix", initial="manifest column camera (or gcps)",
               overwrite="{message} (batch replaces it with resume off)",
               image_size="manifest column photo", components="manifest column products")


# ----------------------------------------------------------------------------- manifest

@dataclass(frozen=True)
class Job:
    """One manifest row, validated: ``options`` holds every key of :data:`KEYS` that
    was given (or defaulted), paths absolute."""

    row: int
    id: str
    products: tuple[str, ...]
    options: dict

    def get(self, key, default=None):
        return self.options.get(key, default)


def _split(value) -> list[str]:
    if isinstance(value, (list, tuple)):
        return [str(v).strip() for v in value if str(v).strip()]
    return [p for p in re.split(r"[;,\s]+", str(value).strip()) if p]


def _convert(key, value, where: str, base: Path):
    kind = KEYS[key]
    if kind in ("path", "paths"):
        paths = [str(base / p) if not os.path.isabs(p) else p for p in
                 (_split(value) if kind == "paths" else [str(value).strip()])]
        for p in paths:
            if not os.path.exists(p):
                raise ManifestError(f"{where}: {key} {p} not found")
        return tuple(paths) if kind == "paths" else paths[0]
    if kind is bool:
        if isinstance(value, bool):
            return value
        text = str(value).strip().lower()
        if text in _TRUE | _FALSE:
            return text in _TRUE
        raise ManifestError(f"{where}: {key} must be true or false, got {value!r}")
    if kind is list:
        return tuple(p.lower() for p in _split(value))
    if kind == "bounds":
        parts = _split(value)
        try:
            b = tuple(float(p) for p in parts)
        except ValueError:
            b = ()
        if len(b) != 4 or not (b[2] > b[0] and b[3] > b[1]):
            raise ManifestError(f"{where}: bounds must be four numbers left bottom right "
                                f"top with left < right and bottom < top, got {value!r}")
        return b
    if kind in (float, int):
        try:
            number = kind(value) if kind is float else int(str(value).strip())
        except (TypeError, ValueError):
            raise ManifestError(f"{where}: {key} must be a number, got {value!r}") from None
        least_ok = 0 if key in ("pixel_sigma", "dem_sigma") else None
        if not math.isfinite(number) or number < 0 or (least_ok is None and number == 0):
            raise ManifestError(f"{where}: {key} must be a positive number, got {value!r}")
        return number
    return str(value).strip()


def _rows(path: Path) -> list[dict]:
    if path.suffix.lower() == ".json":
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ManifestError(f"{path}: not a readable JSON manifest ({exc})") from None
        defaults = {}
        if isinstance(doc, dict):
            defaults = doc.get("defaults", {}) or {}
            doc = doc.get("jobs")
        if not isinstance(doc, list) or not all(isinstance(j, dict) for j in doc) or \
                not isinstance(defaults, dict):
            raise ManifestError(f"{path}: a JSON manifest is a list of job objects or "
                                '{"defaults": {...}, "jobs": [...]}')
        return [{**defaults, **{k: v for k, v in j.items() if v is not None}} for j in doc]
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.DictReader(fh)
            rows = [{k.strip(): v for k, v in r.items() if k is not None and v not in
                     (None, "")} for r in reader]
            header = reader.fieldnames or []
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ManifestError(f"{path}: not a readable CSV manifest ({exc})") from None
    if not header:
        raise ManifestError(f"{path}: the CSV manifest has no header row")
    return rows


def read_manifest(path) -> list[Job]:
    """Read and validate a manifest (see the module docstring); ManifestError naming the
    row (1 = the first job) and the problem on the first bad entry."""
    path = Path(path).absolute()
    if not path.is_file():
        raise ManifestError(f"{path}: manifest not found")
    base = path.parent
    raw = _rows(path)
    if not raw:
        raise ManifestError(f"{path}: the manifest lists no jobs")
    jobs, seen_ids = [], {}
    for i, row in enumerate(raw, start=1):
        where = f"{path.name} row {i}"
        unknown = sorted(k for k in row if k not in KEYS)
        if unknown:
            raise ManifestError(f"{where}: unknown column(s) {', '.join(unknown)} (known: "
                                f"{', '.join(k for k in KEYS if not k.startswith('_'))})")
        opts = dict(DEFAULTS)
        for key, value in row.items():
            opts[key] = _convert(key, value, where, base)
        products = opts.pop("products", ())
        if not products:
            raise ManifestError(f"{where}: no products (choose from {', '.join(PRODUCTS)})")
        bad = [p for p in products if p not in PRODUCTS]
        if bad:
            raise ManifestError(f"{where}: unknown product(s) {', '.join(bad)} (choose "
                                f"from {', '.join(PRODUCTS)})")
        products = tuple(dict.fromkeys(products))
        if "dem" not in opts:
            raise ManifestError(f"{where}: no dem")
        given = [k for k in ("camera", "gcps", "position") if k in opts]
        if given == ["camera", "gcps"]:
            raise ManifestError(f"{where}: give either camera or gcps (to calibrate), "
                                "not both")
        if len(given) > 1:
            raise ManifestError(f"{where}: give one of camera, gcps (to calibrate) or "
                                f"position (to register), not {' and '.join(given)}")
        if not given and not (opts.get("timelapse") and opts.get("reorient")):
            raise ManifestError(f"{where}: no camera (give camera, gcps to calibrate, or "
                                "position to register)")
        if "position" in opts:
            try:
                numbers = [float(v) for v in opts["position"].replace(",", " ").split()]
            except ValueError:
                numbers = []
            if len(numbers) not in (2, 3) or not all(math.isfinite(v) for v in numbers):
                raise ManifestError(f"{where}: position must be 2 or 3 numbers (X Y [Z]), "
                                    f"got {opts['position']!r}")
            opts["position"] = tuple(numbers)
        if "photo" not in opts and ("ortho" in products or "gcps" in opts
                                    or "position" in opts):
            need = ("ortho" if "ortho" in products else "calibration" if "gcps" in opts
                    else "registration")
            raise ManifestError(f"{where}: no photo ({need} needs one)")
        if "monoplot" in products and not opts.get("vectors"):
            raise ManifestError(f"{where}: monoplot needs vectors (vector files drawn on "
                                "the photo)")
        if opts["resampling"] not in ("nearest", "bilinear", "area"):
            raise ManifestError(f"{where}: resampling must be nearest, bilinear or area, "
                                f"got {opts['resampling']!r}")
        if opts["lut_format"] not in ("tif", "npz"):
            raise ManifestError(f"{where}: lut_format must be tif or npz, got "
                                f"{opts['lut_format']!r}")
        job_id = opts.pop("id", None) or Path(opts.get("photo") or opts.get("camera") or
                                              f"job{i}").stem
        if not _ID.match(job_id):
            raise ManifestError(f"{where}: job id {job_id!r} is not a usable folder name "
                                "(letters, digits, . _ -)")
        if job_id in seen_ids:
            raise ManifestError(f"{where}: job id {job_id!r} repeats row {seen_ids[job_id]} "
                                "(give each job its own id)")
        seen_ids[job_id] = i
        jobs.append(Job(i, job_id, products, opts))
    jobs = _reoriented_groups(path, jobs)
    _check_timelapse(path, jobs)
    return jobs


def _reoriented_groups(path, jobs) -> list[Job]:
    """Re-oriented time-lapse groups: each frame gets the group's camera and reference
    photo (the ``reference`` key, else the photo of the group's one row with a camera)."""
    groups: dict[str, list[Job]] = {}
    for job in jobs:
        if job.get("timelapse") and job.get("reorient"):
            groups.setdefault(job.get("timelapse"), []).append(job)
        elif job.get("reorient") or job.get("reference") or job.get("mask"):
            raise ManifestError(f"{path.name} row {job.row}: reorient, reference and mask "
                                "are options of re-oriented time-lapse groups (give "
                                "timelapse and reorient)")
    filled = {}
    for group, members in groups.items():
        where = f"{path.name} time-lapse group {group!r}"
        if any(not j.get("reorient") for j in jobs if j.get("timelapse") == group):
            raise ManifestError(f"{where}: reorient must be the same on every row")
        with_camera = [j for j in members if "camera" in j.options]
        references = {j.get("reference") for j in members if j.get("reference")}
        if not with_camera:
            raise ManifestError(f"{where}: no row has the camera of the reference frame")
        if len(references) > 1:
            raise ManifestError(f"{where}: rows name different reference photos")
        if references:
            reference = references.pop()
        elif len(with_camera) == 1:
            reference = with_camera[0].get("photo")
        else:
            raise ManifestError(f"{where}: {len(with_camera)} rows have a camera: give the "
                                "camera on the reference frame's row only, or a reference "
                                "column (the photo the camera was calibrated on)")
        if reference is None:
            raise ManifestError(f"{where}: the reference frame (row "
                                f"{with_camera[0].row}) has no photo")
        camera = with_camera[0].get("camera")
        for j in members:
            if "photo" not in j.options:
                raise ManifestError(f"{path.name} row {j.row}: no photo (re-orientation "
                                    "needs one)")
            filled[j.row] = Job(j.row, j.id, j.products, {
                **j.options, "camera": j.options.get("camera", camera),
                "reference": reference})
    return [filled.get(j.row, j) for j in jobs]


def _check_timelapse(path, jobs) -> None:
    first: dict[str, Job] = {}
    for job in jobs:
        group = job.get("timelapse")
        if not group:
            continue
        where = f"{path.name} row {job.row}"
        if "camera" not in job.options:
            raise ManifestError(f"{where}: time-lapse group {group!r} needs a camera file "
                                "(calibrate once, then list the frames)")
        if job.get("quality"):
            raise ManifestError(f"{where}: time-lapse group {group!r}: quality rasters are "
                                "not made by lookup (drop quality or timelapse)")
        ref = first.setdefault(group, job)
        for key in TIMELAPSE_SHARED:
            if job.get(key) != ref.get(key):
                raise ManifestError(f"{where}: time-lapse group {group!r}: {key} differs from "
                                    f"row {ref.row} ({job.get(key)!r} != {ref.get(key)!r})")


# ------------------------------------------------------------------------ product plan

def output_paths(job: Job, outdir) -> dict[str, list[Path]]:
    """The files each product of ``job`` writes, by product (camera = calibration)."""
    d = Path(outdir) / job.id
    out: dict[str, list[Path]] = {}
    if "gcps" in job.options or "position" in job.options or job.get("reorient"):
        out["camera"] = [d / "camera.json"]
    for p in job.products:
        if p == "lut":
            out[p] = [d / f"lut.{job.get('lut_format')}"]
        elif p == "ortho":
            out[p] = [d / "ortho.tif"] + ([d / "ortho_quality.tif"] if job.get("quality")
                                          else [])
        elif p == "viewshed":
            out[p] = [d / "viewshed.tif"]
        elif p == "error":
            out[p] = [d / "error.tif"]
        elif p == "monoplot":
            out[p] = [d / f"monoplot_{Path(v).stem}.gpkg" for v in job.get("vectors")]
    return out


def is_complete(path) -> bool:
    """The product file exists and opens (a temporary file is never the product)."""
    p = Path(path)
    if not p.is_file() or p.stat().st_size == 0:
        return False
    try:
        ext = p.suffix.lower()
        if ext in (".tif", ".tiff"):
            import warnings

            import rasterio

            with warnings.catch_warnings():  # LUTs and error maps: photo geometry
                warnings.simplefilter("ignore")
                with rasterio.open(p) as src:
                    src.read(1, window=((src.height - 1, src.height), (0, src.width)))
        elif ext == ".npz":
            with np.load(p) as f:
                f["depth"]
        elif ext == ".json":
            json.loads(p.read_text())
        elif ext == ".gpkg":
            import pyogrio

            pyogrio.read_info(p)
        return True
    except Exception:
        return False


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
    from .terrain import camera_view_bounds, dem_extent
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


# ---------------------------------------------------------------------- time-lapse lookup

@dataclass(frozen=True)
class SamplingMap:
    """Where each seen ortho cell samples the photo, from one top-down render.

    grid : the OutputGrid; cells : (n,) flat indices (row * width + col) of the seen
    cells; u, v : (n,) float32 photo positions the renderer samples (integers for nearest
    and for skyline cells; clamped to the frame like the texture is); resampling :
    nearest or bilinear.
    """

    grid: object
    cells: np.ndarray
    u: np.ndarray
    v: np.ndarray
    resampling: str
    image_size: tuple[int, int]

    @classmethod
    def render(cls, camera, scene, grid, resampling="nearest", max_distance=None,
               tile_size=None) -> SamplingMap:
        """Render the top-down pass once with a coordinate texture (see module doc)."""
        from .gl.topdown import DepthView, TopDownPass
        from .ortho import tile_size_for

        if resampling not in ("nearest", "bilinear"):
            raise InputError(f"time-lapse lookup supports nearest and bilinear resampling, "
                             f"not {resampling!r}")
        W, H = camera.image_size
        coords = np.empty((H, W, 2), np.float32)
        coords[..., 0] = np.arange(W, dtype=np.float32)[None]
        coords[..., 1] = np.arange(H, dtype=np.float32)[:, None]
        cells, us, vs = [], [], []
        with DepthView(scene, camera) as depth, \
                TopDownPass(scene, camera, depth, coords, resampling, max_distance) as td:
            for c0, r0, w, h in grid.tiles(tile_size or tile_size_for()):
                tile = td.render(grid, (c0, r0, w, h))
                rr, cc = np.nonzero(tile.seen)
                cells.append(((rr + r0) * grid.width + cc + c0).astype(np.int64))
                us.append(tile.bands[0][rr, cc])
                vs.append(tile.bands[1][rr, cc])
        return cls(grid, np.concatenate(cells), np.concatenate(us), np.concatenate(vs),
                   resampling, (W, H))

    @functools.cached_property
    def _nearest(self):
        W = self.image_size[0]
        return self.v.astype(np.intp) * W + self.u.astype(np.intp)

    @functools.cached_property
    def _bilinear(self):
        """Flat indices of the 4 neighbours and the weights (n, 1) along u and v."""
        W, H = self.image_size
        u0, v0 = np.floor(self.u), np.floor(self.v)
        i0, j0 = u0.astype(np.intp), v0.astype(np.intp)
        i1, j1 = np.minimum(i0 + 1, W - 1), np.minimum(j0 + 1, H - 1)
        keys = (j0 * W + i0, j0 * W + i1, j1 * W + i0, j1 * W + i1)
        return keys, (self.u - u0)[:, None], (self.v - v0)[:, None]

    @functools.cached_property
    def _weights8(self):
        _, a, b = self._bilinear
        return np.rint(a * 256).astype(np.int32), np.rint(b * 256).astype(np.int32)

    @property
    def nbytes(self) -> int:
        return self.cells.nbytes + self.u.nbytes + self.v.nbytes

    def sample(self, array: np.ndarray) -> np.ndarray:
        """(n, bands) photo samples in the photo's dtype (what the renderer returns,
        scaled back as glmono.ortho does)."""
        H, W = array.shape[:2]
        if (W, H) != tuple(self.image_size):
            raise InputError(f"the frame is {W}x{H} pixels but the time-lapse camera's "
                             f"image_size is {self.image_size[0]}x{self.image_size[1]}")
        flat = array.reshape(H * W, -1)
        if self.resampling == "nearest":
            return flat[self._nearest]
        (k00, k01, k10, k11), a, b = self._bilinear
        p00, p01, p10, p11 = flat[k00], flat[k01], flat[k10], flat[k11]
        if array.dtype == np.uint8:
            # the renderer's 8-bit filter (llvmpipe; GPUs alike): weights rounded to
            # 1/256, fixed-point lerps x0 + ((x1 - x0) w + 128) >> 8
            wa, wb = self._weights8

            def lerp(x0, x1, w):
                x0 = x0.astype(np.int16)
                return x0 + (((x1.astype(np.int16) - x0).astype(np.int32) * w + 128) >> 8)

            return lerp(lerp(p00, p01, wa), lerp(p10, p11, wa), wb).astype(np.uint8)
        top = p00 * (1 - a) + p01 * a
        bottom = p10 * (1 - a) + p11 * a
        value = top * (1 - b) + bottom * b
        if array.dtype.kind == "u":
            top_value = np.iinfo(array.dtype).max
            return np.clip(np.rint(value), 0, top_value).astype(array.dtype)
        return value.astype(array.dtype)

    def tiles(self, photo, tile_size=None, progress=None):
        """What glmono.ortho.iter_ortho yields, made by lookup from ``photo``."""
        from .ortho import tile_size_for

        grid = self.grid
        n = photo.color_bands
        dtype = photo.dtype
        amax = np.iinfo(dtype).max if dtype.kind == "u" else 1.0
        values = self.sample(photo.array)
        data = np.zeros((n, grid.height * grid.width), dtype)
        data[:, self.cells] = values[:, :n].T
        alpha = np.zeros(grid.height * grid.width, dtype)
        alpha[self.cells] = values[:, n] if photo.has_alpha else amax
        data = data.reshape(n, grid.height, grid.width)
        alpha = alpha.reshape(grid.height, grid.width)
        for c0, r0, w, h in grid.tiles(tile_size or tile_size_for()):
            if progress is not None:
                progress(1)
            yield ((c0, r0, w, h), np.ascontiguousarray(data[:, r0:r0 + h, c0:c0 + w]),
                   np.ascontiguousarray(alpha[r0:r0 + h, c0:c0 + w]), None)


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

    def hook(_n=1):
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
        workflow.make_ortho(paths[0], photo, cam, terrain, grid=grid, **ortho,
                            source=lambda g, q, prog: smap.tiles(photo, progress=hook))
        return
    with _LOCK:
        terrain = _terrain(job, cam, budget)
        scene = _scene(terrain, cam)
        bars = (lambda total=None, desc="", unit="": _Bar(hook)) if hook else None
        if product == "ortho":
            grid = _group_grid(job, no_curv, budget) if job.get("reorient") else \
                _ortho_grid(job, cam, terrain, scene)
            workflow.make_ortho(paths[0], job.get("photo"), cam, terrain, grid=grid,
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

    return ortho_grid(camera, terrain, job.get("res"), job.get("bounds"),
                      job.get("max_distance"), scene=scene)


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
    dem_crs, position_crs, position_sigma, max_distance and no_curvature."""
    from .workflow import register_from_files, save_registration

    reg, _ = register_from_files(
        job.get("photo"), job.get("dem"), position=job.get("position"),
        position_crs=job.get("position_crs"),
        position_sigma=job.get("position_sigma") or 10.0, dem_crs=job.get("dem_crs"),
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


# ----------------------------------------------------------------------- the client side

def write_results(rows: list[dict], path) -> None:
    """Write the results table (CSV) atomically."""
    from .io import atomic_path

    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=RESULT_FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(r)


def remove_stale_temporaries(outdir, jobs) -> int:
    """Delete temporary files (``.<stem>.tmp-XXXXXXXX.*``) left in the job folders by
    processes that died; call only when no task is running. Returns how many."""
    n = 0
    for job in jobs:
        d = Path(outdir) / job.id
        if d.is_dir():
            for p in d.glob(".*.tmp-*"):
                with contextlib.suppress(OSError):
                    p.unlink()
                    n += 1
    return n


@dataclass
class BatchReport:
    rows: list[dict]
    results_path: Path
    seconds: float

    def count(self, status: str) -> int:
        return sum(r["status"] == status for r in self.rows)


def run_batch(jobs: list[Job], outdir, client, resume: bool = False, retries: int = 2,
              progress=None, results_every: float = 10.0) -> BatchReport:
    """Submit every product of ``jobs`` to ``client`` and collect the results table.

    resume : skip products whose files are complete (:func:`is_complete`).
    progress : a tqdm-like bar (``update``, ``set_postfix_str``) or None.
    The table is rewritten every ``results_every`` seconds and at the end
    (OUTDIR/results.csv).
    """
    from distributed import as_completed

    t0 = time.perf_counter()
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    results_path = outdir / "results.csv"
    run = uuid.uuid4().hex[:8]
    rows: list[dict] = []
    futures = {}
    # jobs whose lookup (time-lapse) frames go after one ordinary task per group
    for job in jobs:
        outs = output_paths(job, outdir)
        (outdir / job.id).mkdir(exist_ok=True)
        camera = job.get("camera")
        for product in outs:
            if resume and all(is_complete(p) for p in outs[product]):
                rows.append(dict(job=job.id, product=product, status="skipped",
                                 error="complete (resume)", seconds=0.0, output=";".join(
                                     os.path.relpath(p, outdir) for p in outs[product]),
                                 worker=""))
                if product == "camera":
                    camera = str(outs["camera"][0])
                continue
            fut = client.submit(run_product, job, product, str(outdir), camera,
                                key=f"glmono-{product}-{job.id}-{run}", retries=retries,
                                pure=False)
            futures[fut] = (job, product)
            if product == "camera":
                camera = fut
    if progress is not None:
        progress.total = len(futures)
        progress.refresh()
    last = time.monotonic()
    for fut in as_completed(list(futures)):
        job, product = futures[fut]
        try:
            row = fut.result()
        except Exception as exc:  # retries spent, or the worker died too often
            paths = output_paths(job, outdir)[product]
            row = dict(job=job.id, product=product, status="failed",
                       error=f"{type(exc).__name__}: {exc}".strip().replace("\n", " "),
                       seconds=0.0, output=";".join(os.path.relpath(p, outdir)
                                                     for p in paths), worker="")
        rows.append(row)
        if row["status"] == "failed":
            log.warning("%s %s: %s", row["job"], row["product"], row["error"])
        if progress is not None:
            progress.update(1)
        if time.monotonic() - last > results_every:
            write_results(rows, results_path)
            last = time.monotonic()
        del futures[fut]
    order = {(j.id, p): i for i, j in enumerate(jobs) for p in ("camera",) + PRODUCTS}
    rows.sort(key=lambda r: order.get((r["job"], r["product"]), 0))
    write_results(rows, results_path)
    n = remove_stale_temporaries(outdir, jobs)
    if n:
        log.info("removed %d temporary file(s) left by interrupted tasks", n)
    return BatchReport(rows, results_path, time.perf_counter() - t0)


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None,
                threads_per_worker: int = 1, dashboard: bool = False,
                memory_limit="auto"):
    """A dask.distributed Client: on ``scheduler`` (an address or a scheduler file), or on
    a new LocalCluster of ``workers`` processes (default: the CPU count)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover - a broken install
        raise InputError("glmono batch needs dask.distributed: pip install "
                         "'dask[distributed]'") from None
    if scheduler:
        kw = {"scheduler_file": scheduler} if scheduler.endswith(".json") and \
            os.path.isfile(scheduler) else {"address": scheduler}
        try:
            client = Client(timeout="20s", **kw)
        except (OSError, TimeoutError) as exc:
            raise InputError(f"{scheduler}: cannot connect to the scheduler ({exc})",
                             input="scheduler") from None
        try:
            yield client
        finally:
            client.close()
        return
    workers = workers or os.cpu_count() or 1
    with LocalCluster(n_workers=workers, threads_per_worker=threads_per_worker,
                      processes=True, memory_limit=memory_limit,
                      dashboard_address=":0" if dashboard else None,
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        yield client
