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
               camera_gcps.csv); position_sigma (m, default 10) weights it; mask
               an image whose white (non-zero) pixels register ignores (as its
               --mask); auto_mask false: no printed frame, caption or burnt-in text
               is looked for (--no-auto-mask)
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
               not 0 (black = ignore a timestamp overlay); registration: see position
               (there, as in glmono register, white = ignore)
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

import contextlib
import csv
import logging
import os
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from .batch_manifest import (
    PRODUCTS,
    RESULT_FIELDS,
    Job,
    is_complete,
    output_paths,
)
from .batch_tasks import run_product
from .errors import InputError
from .progress import report

log = logging.getLogger("glmono")


# ----------------------------------------------------------------------- the client side

def write_results(path, rows: list[dict]) -> None:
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
    progress : a glmono.progress.Progress in products (those submitted), or None.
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
    total = len(futures)
    report(progress, 0, total)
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
        report(progress, 1, total)
        if time.monotonic() - last > results_every:
            write_results(results_path, rows)
            last = time.monotonic()
        del futures[fut]
    order = {(j.id, p): i for i, j in enumerate(jobs) for p in ("camera",) + PRODUCTS}
    rows.sort(key=lambda r: order.get((r["job"], r["product"]), 0))
    write_results(results_path, rows)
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
        raise InputError("batch processing needs dask.distributed: pip install "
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
