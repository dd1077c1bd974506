"""glmono batch: every product of many photos, on a Dask cluster (local or remote)."""

from __future__ import annotations

import click

from .options import handle_errors, verbosity


@click.command("batch", short_help="Many photos and products on a Dask cluster.")
@click.argument("manifest", type=click.Path(dir_okay=False))
@click.option("-o", "--output", "outdir", required=True, type=click.Path(file_okay=False),
              help="Output folder: one folder per job and results.csv.")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Run on an existing Dask scheduler (tcp://host:8786 or a scheduler "
                   "file) instead of a local cluster.")
@click.option("--workers", type=int, default=None,
              help="Worker processes of the local cluster (default: the CPU count).")
@click.option("--resume", is_flag=True,
              help="Skip products whose files are already complete.")
@click.option("--retries", type=int, default=2, show_default=True,
              help="Retries of a task that fails unexpectedly (I/O, memory).")
@verbosity
@handle_errors
def command(manifest, outdir, scheduler, workers, resume, retries, verbose, quiet):
    """Run the jobs listed in MANIFEST (CSV or JSON) and write their products to OUTDIR.

    Each job names a photo, a camera (or GCPs to calibrate first), a DEM and the products
    to make (lut, ortho, viewshed, monoplot, error) with their options; jobs sharing a
    `timelapse` group are frames of one fixed camera, orthorectified by lookup (with
    `reorient`, each frame's rotation is found first and frames that turned are rendered
    with their own camera). A job
    that fails is reported in OUTDIR/results.csv and the others go on. See the glmono.batch
    module documentation for the manifest's columns.
    """
    import logging
    import os

    from ..batch import dask_client, run_batch
    from ..batch_manifest import output_paths, read_manifest
    from ..errors import InputError
    from ..progress import bar_progress
    from .options import progress

    log = logging.getLogger("glmono")
    if scheduler and workers:
        raise InputError("give either --scheduler or --workers, not both")
    if workers is not None and workers < 1:
        raise InputError(f"--workers must be at least 1, got {workers}")
    if retries < 0:
        raise InputError(f"--retries must be >= 0, got {retries}")
    jobs = read_manifest(manifest)
    if os.path.exists(outdir) and not os.path.isdir(outdir):
        raise InputError(f"{outdir}: the output is a file, not a folder")
    os.makedirs(outdir, exist_ok=True)
    n_products = sum(len(j.products) + ("camera" in output_paths(j, ".")) for j in jobs)
    log.info("%s: %d jobs, %d products", manifest, len(jobs), n_products)
    with dask_client(scheduler, workers, dashboard=verbose) as client:
        if verbose:
            import importlib.util

            if scheduler or importlib.util.find_spec("bokeh") is not None:
                log.info("Dask dashboard: %s", client.dashboard_link)
            else:
                log.info("Dask dashboard: not served (pip install bokeh to get one)")
        with progress(total=n_products, desc="batch", quiet=quiet, unit="product") as bar:
            report = run_batch(jobs, outdir, client, resume=resume, retries=retries,
                               progress=bar_progress(bar))
    ok, failed, skipped = (report.count(s) for s in ("ok", "failed", "skipped"))
    log.info("%d made, %d skipped (complete), %d failed in %.1f s; results in %s", ok,
             skipped, failed, report.seconds, report.results_path)
    if failed:
        for r in report.rows:
            if r["status"] == "failed":
                click.echo(f"failed: {r['job']} {r['product']}: {r['error']}", err=True)
        raise SystemExit(1)
