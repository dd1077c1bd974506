"""Input rasters opened with one-line errors, and output files never left half written.

Every product glmono writes goes to a temporary name in the destination folder (same
extension, so GDAL and OGR pick the same driver) and is renamed over the destination only
when complete. An error or Ctrl-C removes the temporary file and leaves any old output as
it was.
"""

from __future__ import annotations

import contextlib
import os
import uuid
from pathlib import Path

from .errors import InputError


def open_raster(path: str | os.PathLike):
    """rasterio.open an input raster; InputError naming the file (with GDAL's first line)
    when it cannot be opened. DEMs have their own opener (dem.open_dem)."""
    import rasterio
    from rasterio.errors import RasterioIOError

    name = os.fspath(path)
    try:
        return rasterio.open(name)
    except RasterioIOError as exc:
        raise InputError(f"{name}: not a readable raster ({str(exc).splitlines()[0]})") \
            from None


def check_output(path: str | os.PathLike, overwrite: bool = True) -> Path:
    """Validate an output path: its folder exists; it exists only with ``overwrite``."""
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"{p}: output folder {parent} does not exist")
    if p.exists() and not overwrite:
        raise InputError(f"{p}: output exists (allow overwriting to replace it)",
                         input="overwrite")
    if p.is_dir():
        raise InputError(f"{p}: output path is a folder")
    return p


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, overwrite: bool = True):
    """Yield a temporary path beside ``path``; rename it to ``path`` on success.

    On any exception (KeyboardInterrupt included) the temporary file is deleted and the
    destination is untouched.
    """
    dest = check_output(path, overwrite)
    suffix = "".join(dest.suffixes[-1:])
    tmp = dest.with_name(f".{dest.stem}.tmp-{uuid.uuid4().hex[:8]}{suffix}")
    try:
        yield tmp
        os.replace(tmp, dest)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        for sidecar in tmp.parent.glob(tmp.name + ".*"):  # e.g. .aux.xml, .ovr
            with contextlib.suppress(OSError):
                sidecar.unlink()
        raise


#: GeoTIFF creation options of every raster glmono writes: tiled, deflate at a fast
#: level with horizontal differencing (lossless for any sample type; about 4x faster
#: than the floating-point predictor on float64 LUTs at a smaller size), compressed on
#: all cores, BigTIFF when needed.
GTIFF_OPTIONS = dict(driver="GTiff", tiled=True, blockxsize=256, blockysize=256,
                     compress="deflate", zlevel=1, predictor=2, num_threads="all_cpus",
                     BIGTIFF="IF_SAFER")
