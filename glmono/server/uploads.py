"""Files the web app receives: which names and kinds each upload route takes, streaming
an upload to disk, unpacking a zipped vector layer, and keeping temporary paths out of
the messages the page shows.

Names are checked by :func:`glmono.server.security.safe_upload_name` (no folders, no
hidden or control characters) and files kept in the project by
:func:`~glmono.server.security.new_file_in` (never replaces a file already there); the
body limit is the Guard's (:class:`glmono.server.security.Guard`). An upload is an
object with an async ``read(n)`` and a ``filename`` (Starlette's UploadFile).
"""

from __future__ import annotations

import contextlib
import shutil
import tempfile
import zipfile
from pathlib import Path

from ..errors import GlmonoError, InputError
from ..io import atomic_path
from .security import new_file_in, safe_upload_name, too_large

RASTER_EXTENSIONS = (".tif", ".tiff", ".vrt", ".img", ".jp2", ".png", ".jpg", ".jpeg")
GCP_TABLE_EXTENSIONS = (".csv", ".txt", ".geojson", ".json")
VECTOR_UPLOADS = (".gpkg", ".geojson", ".json", ".zip")
ZIPPED_VECTORS = (".shp", ".gpkg", ".geojson", ".json")
LABEL_IMAGE_EXTENSIONS = (".png", ".tif", ".tiff")
MASK_EXTENSIONS = (".png", ".tif", ".tiff", ".bmp")  # Find camera's mask (lossless)
CHUNK = 1 << 20  # bytes read at a time


async def stream_upload(upload, path: Path, name: str) -> None:
    """Copy an upload to ``path`` in 1 MiB chunks; InputError when empty (the Guard has
    refused a request body over the upload limit already)."""
    size = 0
    with open(path, "wb") as fh:
        while chunk := await upload.read(CHUNK):
            size += len(chunk)
            fh.write(chunk)
    if size == 0:
        raise InputError(f"{name}: the file is empty")


async def keep_upload(upload, folder: Path, allowed, what: str, use):
    """Save an upload (a ``what`` file with one of the ``allowed`` extensions) as a new
    file of the project ``folder`` and return ``use(path)``; the file is removed again
    when ``use`` raises a GlmonoError (the project does not keep a file it refused),
    whose message then names the file without its folder."""
    name = safe_upload_name(upload.filename, what)
    if Path(name).suffix.lower() not in allowed:
        raise InputError(f"{name}: not a {what} file (expected {', '.join(allowed)})")
    dest = new_file_in(folder, name, what)
    with atomic_path(dest) as tmp:
        await stream_upload(upload, tmp, name)
    try:
        return use(dest)
    except GlmonoError as exc:
        dest.unlink(missing_ok=True)
        exc.args = tuple(a.replace(str(dest), dest.name) if isinstance(a, str) else a
                         for a in exc.args)
        raise


def gcp_table_name(upload) -> str:
    """The name of an uploaded GCP table (InputError for another kind of file)."""
    name = safe_upload_name(upload.filename, "GCP table")
    if Path(name).suffix.lower() not in GCP_TABLE_EXTENSIONS:
        raise InputError(f"{name}: not a GCP table (expected a .csv or .geojson file)")
    return name


def map_layer_name(upload) -> str:
    """The name of an uploaded vector layer: a GeoPackage, a GeoJSON file or a zipped
    shapefile (InputError for a bare .shp or anything else)."""
    name = safe_upload_name(upload.filename, "map layer")
    ext = Path(name).suffix.lower()
    if ext == ".shp":
        raise InputError(f"{name}: a shapefile is several files; upload it as a .zip "
                         "with its .shx, .dbf and .prj")
    if ext not in VECTOR_UPLOADS:
        raise InputError(f"{name}: not a vector layer (expected a GeoPackage, a "
                         "GeoJSON file or a zipped shapefile)")
    return name


def label_image_name(upload) -> str:
    """The name of an uploaded label image: a PNG or TIFF (InputError otherwise)."""
    name = safe_upload_name(upload.filename, "label image")
    if Path(name).suffix.lower() not in LABEL_IMAGE_EXTENSIONS:
        raise InputError(f"{name}: not a label image (expected a PNG or TIFF of the "
                         "photo's size, one class per pixel)")
    return name


@contextlib.asynccontextmanager
async def received(upload, name: str):
    """The upload streamed into a private temporary folder, deleted afterwards: yields
    its path. A GlmonoError raised inside names no temporary path."""
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / name
        await stream_upload(upload, path, name)
        try:
            yield path
        except GlmonoError as exc:
            text = str(exc).replace(str(Path(d) / UNZIPPED) + "/", "")
            raise type(exc)(text.replace(d + "/", ""), input=exc.input) from None


UNZIPPED = "unzipped"  # the folder beside a received .zip that its members go to


def vector_files(path: Path, name: str, limit: int) -> list[Path]:
    """The vector files of a received map layer ``path`` (see :func:`received`): itself,
    or the vector files in it when it is a .zip (:func:`unzip_vectors`, at most
    ``limit`` bytes unpacked)."""
    if path.suffix.lower() != ".zip":
        return [path]
    return unzip_vectors(path, path.parent / UNZIPPED, name, limit)


def unzip_vectors(path: Path, dest: Path, name: str, limit: int) -> list[Path]:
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
