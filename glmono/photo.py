"""Reading photographs for sampling (orthophotos, draped renders).

Pillow reads the common formats (JPEG, PNG, TIFF, ...) and honours the EXIF orientation
tag; rasterio (GDAL) reads what Pillow cannot, e.g. 16-bit RGB TIFF scans. The sample
type is kept: uint8 and uint16 (8- and 16-bit scans), float32 for float rasters.
Pillow's decompression-bomb limit is lifted: huge scans are passed on purpose.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import numpy as np

from .errors import InputError

log = logging.getLogger("glmono")

_EXIF_ORIENTATION = 0x0112


@dataclass(frozen=True)
class Photo:
    """A photo as an array.

    array : (H, W, bands) in the file's sample type (uint8, uint16 or float32); row 0 is
        the top of the image as displayed (EXIF orientation applied); pixel (u, v) is
        ``array[v, u]``.
    band_names : one name per band, e.g. ('red', 'green', 'blue') or ('gray',); an alpha
        band of the file, when present, is last and named 'alpha'.
    path : where it was read from.
    """

    array: np.ndarray
    band_names: tuple[str, ...]
    path: str = ""

    @property
    def dtype(self) -> np.dtype:
        return self.array.dtype

    @property
    def size(self) -> tuple[int, int]:
        """(W, H) in pixels."""
        return (self.array.shape[1], self.array.shape[0])

    @property
    def has_alpha(self) -> bool:
        return self.band_names[-1] == "alpha"

    @property
    def color_bands(self) -> int:
        """Number of bands without the alpha band."""
        return len(self.band_names) - (1 if self.has_alpha else 0)

    def region(self, u0: int, v0: int, w: int, h: int) -> np.ndarray:
        """Pixels u0 .. u0 + w - 1, v0 .. v0 + h - 1 as (h, w, bands)."""
        return self.array[v0:v0 + h, u0:u0 + w]

    @property
    def resident_bytes(self) -> int:
        """Bytes of the photo held in memory."""
        return self.array.nbytes

    def as_rgb8(self) -> np.ndarray:
        """(H, W, 3) uint8 for display: grey repeated, 16-bit and float scaled to 0..255."""
        a = self.array[..., :self.color_bands]
        if a.dtype == np.uint16:
            a = (a.astype(np.float32) / 257.0)
        elif a.dtype.kind == "f":
            hi = float(np.nanmax(a)) if a.size else 1.0
            a = a * (255.0 / hi if hi > 1.0 else 255.0)
        a = np.clip(a, 0, 255).astype(np.uint8)
        if a.shape[2] == 1:
            a = np.repeat(a, 3, axis=2)
        return a[..., :3]


_NAMES = {1: ("gray",), 2: ("gray", "alpha"), 3: ("red", "green", "blue"),
          4: ("red", "green", "blue", "alpha")}


def _from_pillow(img, name: str) -> np.ndarray:
    mode = img.mode
    if mode in ("1", "P", "PA", "CMYK", "YCbCr", "LAB", "HSV", "La", "RGBa", "RGBX"):
        img = img.convert("RGBA" if "A" in mode or "transparency" in img.info else
                          "L" if mode == "1" else "RGB")
        mode = img.mode
    if mode in ("L", "LA", "RGB", "RGBA"):
        arr = np.asarray(img, dtype=np.uint8)
    elif mode.startswith("I;16"):
        arr = np.asarray(img).astype(np.uint16)
    elif mode == "I":
        arr = np.asarray(img, dtype=np.int32)
        if arr.min() < 0 or arr.max() > 65535:
            raise InputError(f"{name}: 32-bit integer photos are not supported")
        arr = arr.astype(np.uint16)
    elif mode == "F":
        arr = np.asarray(img, dtype=np.float32)
    else:
        raise InputError(f"{name}: unsupported image mode {mode!r}")
    return arr if arr.ndim == 3 else arr[..., None]


def _from_rasterio(name: str) -> np.ndarray | None:
    import warnings

    import rasterio
    from rasterio.errors import NotGeoreferencedWarning, RasterioIOError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            with rasterio.open(name) as src:
                if src.count > 4:
                    raise InputError(f"{name}: photos with {src.count} bands are not "
                                     "supported (1 to 4)")
                arr = src.read()
    except RasterioIOError:
        return None
    if arr.dtype == np.uint8 or arr.dtype == np.uint16:
        pass
    elif arr.dtype in (np.int16, np.int32, np.uint32) and arr.min() >= 0 and \
            arr.max() <= 65535:
        arr = arr.astype(np.uint16)
    elif arr.dtype.kind == "f":
        arr = arr.astype(np.float32)
    else:
        raise InputError(f"{name}: photos of sample type {arr.dtype} are not supported")
    return np.ascontiguousarray(arr.transpose(1, 2, 0))


def _existing_photo(path) -> str:
    """The photo's path as a str, Pillow's decompression-bomb limit lifted (the user passed
    this photo deliberately); InputError when there is no such file."""
    from PIL import Image

    Image.MAX_IMAGE_PIXELS = None
    name = os.fspath(path)
    if not os.path.isfile(name):
        raise InputError(f"{name}: photo file not found")
    return name


def check_photo_size(photo, expected_size) -> None:
    """InputError when the photo's (W, H) is not ``expected_size`` (None: no check)."""
    if expected_size is not None and tuple(expected_size) != photo.size:
        W, H = photo.size
        raise InputError(f"{photo.path}: the photo is {W}x{H} pixels but the camera's "
                         f"image_size is {expected_size[0]}x{expected_size[1]}")


def photo_size(path: str | os.PathLike) -> tuple[int, int]:
    """(W, H) of a photo as :func:`read_photo` gives it (EXIF orientation applied), read
    from the header only (no pixels decoded, no decompression-bomb limit)."""
    import warnings

    from PIL import Image, UnidentifiedImageError

    name = _existing_photo(path)
    try:
        with Image.open(name) as img:
            W, H = img.size
            if img.format != "TIFF" and img.getexif().get(_EXIF_ORIENTATION, 1) in (5, 6, 7, 8):
                W, H = H, W  # rotated by 90 degrees as a viewer shows it
            return W, H
    except (UnidentifiedImageError, OSError, ValueError):
        pass
    import rasterio
    from rasterio.errors import NotGeoreferencedWarning, RasterioIOError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            with rasterio.open(name) as src:
                return src.width, src.height
    except RasterioIOError:
        raise InputError(f"{name}: not a readable image (neither Pillow nor GDAL can read "
                         "it)") \
            from None


def read_photo(path: str | os.PathLike, expected_size: tuple[int, int] | None = None) -> Photo:
    """Read a photo (any Pillow or GDAL raster) as a :class:`Photo`.

    expected_size : (W, H) the camera's image_size; a photo of another size (after EXIF
        orientation) is an InputError.
    Raises InputError naming the file when it is missing or not an image.
    """
    from PIL import Image, ImageOps, UnidentifiedImageError

    name = _existing_photo(path)
    arr = None
    try:
        with Image.open(name) as img:
            orientation = img.getexif().get(_EXIF_ORIENTATION, 1)
            # TIFF scans (16-bit RGB among them) are read by GDAL, which keeps the depth
            if img.format != "TIFF":
                if orientation not in (1, None):
                    log.info("%s: EXIF orientation %s applied (the photo is rotated/flipped "
                             "as a viewer shows it)", name, orientation)
                    img = ImageOps.exif_transpose(img)
                arr = _from_pillow(img, name)
    except UnidentifiedImageError:
        arr = None
    except (OSError, ValueError) as exc:
        if isinstance(exc, InputError):
            raise
        arr = None
    if arr is None:
        arr = _from_rasterio(name)
    if arr is None:
        raise InputError(f"{name}: not an image (neither Pillow nor GDAL can read it)")
    bands = arr.shape[2]
    if bands not in _NAMES:
        raise InputError(f"{name}: photos with {bands} bands are not supported (1 to 4)")
    photo = Photo(np.ascontiguousarray(arr), _NAMES[bands], name)
    check_photo_size(photo, expected_size)
    return photo


@dataclass(frozen=True)
class PhotoFile:
    """A photo read from its file region by region (GDAL), never held whole in memory:
    the same pixels as :func:`read_photo` gives (TIFF scans, read by GDAL there too).

    Has Photo's dtype, size, band_names, has_alpha, color_bands and region(); ``array``
    reads the whole photo.
    """

    path: str
    size: tuple[int, int]
    dtype: np.dtype
    band_names: tuple[str, ...]

    has_alpha = Photo.has_alpha
    color_bands = Photo.color_bands
    resident_bytes = 0

    def region(self, u0: int, v0: int, w: int, h: int) -> np.ndarray:
        import warnings

        import rasterio
        from rasterio.errors import NotGeoreferencedWarning
        from rasterio.windows import Window

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            with rasterio.open(self.path) as src:
                arr = src.read(window=Window(u0, v0, w, h))
        return np.ascontiguousarray(arr.astype(self.dtype, copy=False).transpose(1, 2, 0))

    @property
    def array(self) -> np.ndarray:
        return self.region(0, 0, *self.size)


def open_photo(path: str | os.PathLike, expected_size: tuple[int, int] | None = None):
    """The photo for sampling region by region: a :class:`PhotoFile` for the TIFF scans
    that :func:`read_photo` reads by GDAL as they are (uint8, uint16, float), so that a huge
    scan is never held whole in memory; else :func:`read_photo`'s Photo."""
    import warnings

    from PIL import Image, UnidentifiedImageError

    name = _existing_photo(path)
    try:
        with Image.open(name) as img:
            gdal = img.format == "TIFF"
    except (UnidentifiedImageError, OSError, ValueError):
        gdal = True
    if gdal:
        import rasterio
        from rasterio.errors import NotGeoreferencedWarning, RasterioIOError

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", NotGeoreferencedWarning)
                with rasterio.open(name) as src:
                    dtypes, count, size = set(src.dtypes), src.count, (src.width, src.height)
        except RasterioIOError:
            dtypes = set()
        if len(dtypes) == 1 and 1 <= count <= 4 and \
                dtypes <= {"uint8", "uint16", "float32", "float64"}:
            dtype = np.dtype(dtypes.pop())
            photo = PhotoFile(name, size, np.dtype(np.float32) if dtype.kind == "f" else dtype,
                              _NAMES[count])
            check_photo_size(photo, expected_size)
            return photo
    return read_photo(name, expected_size)
