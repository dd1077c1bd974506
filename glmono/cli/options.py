"""Options shared by the subcommands, defined once, and the error handling wrapper."""

from __future__ import annotations

import functools
import logging
import sys
import traceback

import click

from ..errors import GlmonoError, worded
from ..workflow import DEFAULT_MEMORY_LIMIT

log = logging.getLogger("glmono")

#: the CLI's words for the library's inputs (GlmonoError.input): its flags
FLAGS = {
    "dem_crs": "--dem-crs", "crs": "--crs", "gcp_crs": "--gcp-crs", "dem": "--dem",
    "max_distance": "--max-distance",
    "res": "--res", "bounds": "--bounds", "resampling": "--resampling",
    "memory_limit": "--memory-limit", "stride": "--stride", "pixel_sigma": "--pixel-sigma",
    "dem_sigma": "--dem-sigma", "draws": "--draws", "components": "--components",
    "preview": "--preview", "columns": "--columns", "fixed": "--fix", "free": "--free",
    "nodata": "--nodata", "classes": "--classes", "token": "--token",
    "max_upload": "--max-upload", "mask": "--mask",
    "clearance": "--clearance", "dem_nodata": "--dem-nodata",
    "fov": "{message} (--fov MIN MAX, --gcps)", "position_sigma": "--position-sigma",
    "gcps": "{message} (--gcps GCPS.csv, --mask MASK.png; or pick GCPs by hand and "
            "run glmono calibrate)", "position": "{message} (--position X Y [Z])",
    "position_crs": "--position-crs", "profile": "--profile",
    "overwrite": "{message} (--overwrite replaces it)",
    "initial": "{message} (--position, --pan, --tilt, --roll, --f or --init)",
    "image_size": "{message} (--photo or --image-size W H)",
}


def verbosity(f):
    """-v / -q: -v shows details and tracebacks; -q hides progress bars and notices."""
    f = click.option("-q", "--quiet", is_flag=True, help="No progress bars or notices.")(f)
    f = click.option("-v", "--verbose", is_flag=True,
                     help="More detail; show tracebacks on errors.")(f)
    return f


def dem_nodata_option(f):
    """--dem-nodata VALUE: cells of this value are missing data (for a DEM file that
    declares no nodata value)."""
    return click.option("--dem-nodata", type=float, default=None, metavar="VALUE",
                        help="Height value that marks missing DEM cells (for a file "
                             "that declares none, e.g. 0 or -9999 around the data).")(f)


def dem_options(f):
    """--dem, --dem-crs, --dem-nodata, --no-curvature, --max-distance, --clearance."""
    f = click.option("--clearance", type=float, default=None, metavar="METRES",
                     help="Ignore the DEM within this horizontal distance of the camera "
                          "(its own ground, which a coarse DEM can put above a camera on "
                          "a summit or roof; 0 = off). Default: derived from the DEM, 0 "
                          "unless the camera stands under its surface or within its "
                          "uncertainty.")(f)
    f = click.option("--max-distance", type=float, default=None,
                     help="Ignore terrain farther than this from the camera (metres).")(f)
    f = click.option("--no-curvature", is_flag=True,
                     help="Turn off Earth curvature and refraction for this run.")(f)
    f = dem_nodata_option(f)
    f = click.option("--dem-crs", default=None,
                     help="CRS of a DEM file that carries none (e.g. EPSG:32632).")(f)
    f = click.option("--dem", "dem_path", required=True, type=click.Path(dir_okay=False),
                     help="Digital elevation model (any GDAL raster).")(f)
    return f


def output_options(f):
    """-o/--output and --overwrite."""
    f = click.option("--overwrite", is_flag=True, help="Replace an existing output file.")(f)
    f = click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
                     help="Output file.")(f)
    return f


#: default working-memory budget of a run, MiB (--memory-limit)
DEFAULT_MEMORY_MIB = DEFAULT_MEMORY_LIMIT / 2 ** 20


def memory_option(f):
    """--memory-limit MiB: the working-memory budget (photo and DEM textures, render
    targets, read-back buffers); larger work is tiled, or the DEM decimated (LOD)."""
    return click.option("--memory-limit", type=float, default=DEFAULT_MEMORY_MIB,
                        show_default=True, metavar="MIB",
                        help="Working-memory budget in MiB; larger photos, outputs and DEMs "
                             "are tiled or decimated to fit.")(f)


def memory_bytes(memory_limit_mib: float) -> int:
    """--memory-limit in bytes; InputError unless it is a positive number."""
    import math

    from ..errors import InputError

    if not (math.isfinite(memory_limit_mib) and memory_limit_mib > 0):
        raise InputError(f"must be a positive number of MiB, got {memory_limit_mib}",
                         input="memory_limit")
    return int(memory_limit_mib * 2 ** 20)


class _ClickHandler(logging.Handler):
    """Log records to stderr through click (so CliRunner and pipes see them)."""

    def emit(self, record):
        try:
            prefix = "Warning: " if record.levelno >= logging.WARNING else ""
            click.echo(prefix + self.format(record), err=True)
        except Exception:  # pragma: no cover - logging must never raise
            self.handleError(record)


def setup_logging(verbose: bool = False, quiet: bool = False) -> None:
    """glmono's log: INFO by default, DEBUG with -v, warnings only with -q."""
    log.handlers[:] = [_ClickHandler()]
    log.propagate = False
    log.setLevel(logging.DEBUG if verbose else logging.WARNING if quiet else logging.INFO)


class Terminated(KeyboardInterrupt):
    """Raised by the SIGTERM handler: a kill unwinds like Ctrl-C (temporary files removed)."""


def _on_sigterm(signum, frame):  # noqa: ARG001
    raise Terminated()


def _terminate_like_ctrl_c() -> None:
    """Make SIGTERM raise :class:`Terminated` (main thread only; signals need it)."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_sigterm)


def handle_errors(f):
    """Run a command body: a GlmonoError becomes one line on stderr and exit code 1.

    The command must accept ``verbose`` and ``quiet`` (see :func:`verbosity`). With -v the
    traceback is printed too. Unexpected exceptions are reported as internal errors.
    """

    @functools.wraps(f)
    def wrapper(*args, **kwargs):
        verbose = kwargs.get("verbose", False)
        quiet = kwargs.get("quiet", False)
        setup_logging(verbose, quiet)
        _terminate_like_ctrl_c()
        try:
            return f(*args, **kwargs)
        except GlmonoError as exc:
            if verbose:
                traceback.print_exc()
            click.echo(f"Error: {worded(exc, FLAGS)}", err=True)
            sys.exit(1)
        except KeyboardInterrupt as exc:
            click.echo("Terminated." if isinstance(exc, Terminated) else "Interrupted.",
                       err=True)
            sys.exit(143 if isinstance(exc, Terminated) else 130)
        except MemoryError:
            click.echo("Error: out of memory (try --memory-limit, a smaller --res or "
                       "--max-distance)", err=True)
            sys.exit(1)
        except (click.exceptions.Exit, click.ClickException, SystemExit):
            raise
        except Exception as exc:  # an internal error: one line unless -v
            if verbose:
                traceback.print_exc()
            click.echo(f"Error: internal error: {type(exc).__name__}: {exc} "
                       "(run with -v for the traceback and report it)", err=True)
            sys.exit(2)

    return wrapper


#: environment variable: "1" shows the progress bars on stderr even when it is not a
#: terminal, for front ends that read them (the QGIS plugin's runner); -q still hides them
PROGRESS_ENV = "GLMONO_PROGRESS"


def progress(iterable=None, total=None, desc="", quiet=False, unit="it"):
    """A tqdm progress bar on a terminal (stderr), silent with -q or when not a tty
    (unless $GLMONO_PROGRESS is 1: then a plain bar, updated at most 4 times a second)."""
    import os

    from tqdm import tqdm

    forced = os.environ.get(PROGRESS_ENV) == "1"
    disable = quiet or not (forced or sys.stderr.isatty())
    extra = dict(mininterval=0.25, ascii=True, ncols=80) if forced else {}
    return tqdm(iterable, total=total, desc=desc, disable=disable, unit=unit, leave=False,
                **extra)
