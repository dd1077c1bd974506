"""The batch manifest: its columns (see glmono.batch for the format), reading and
validating it into :class:`Job` rows, and the files each product of a job writes."""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ManifestError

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
    "position": str, "position_sigma": float, "position_crs": str, "auto_mask": bool,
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
        elif job.get("reorient") or job.get("reference") or (
                job.get("mask") and "position" not in job.options):
            raise ManifestError(f"{path.name} row {job.row}: reorient, reference and mask "
                                "are options of re-oriented time-lapse groups (give "
                                "timelapse and reorient; mask also of registered jobs: "
                                "give position)")
        if "auto_mask" in job.options and "position" not in job.options:
            raise ManifestError(f"{path.name} row {job.row}: auto_mask is an option of "
                                "registered jobs (give position)")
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


