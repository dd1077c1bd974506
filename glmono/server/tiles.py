"""Image pyramids for the web viewer: 256 px tiles of any raster, cached on disk.

A :class:`Pyramid` turns one raster (a photo, a hillshade, an orthophoto, a base layer)
into levels 0..n-1, level k being the image shrunk 2^k times (2x2 box means), until the
whole image fits one tile. Each level is an uncompressed, 256 px tiled 8-bit TIFF in the
cache folder, so a tile request is one window read of a few blocks plus a JPEG/PNG
encode: milliseconds, whatever the size of the original (a 300 MP scan included).

Level 0 is the source itself when it already is a tiled 8-bit TIFF (a large scan is
never copied); any other raster (JPEG, PNG, 16-bit or float TIFF) is converted to one
first. Levels are built lazily, on the first request of the pyramid, strip by strip (never
the whole image in memory when the source is tiled), and reused across runs while the
source's size and modification time are unchanged.

Tile (z, x, y) covers level-z pixels [x*256, x*256+256) x [y*256, y*256+256), clipped
at the level's edge (edge tiles are smaller).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import os
import threading
import warnings
from pathlib import Path

import numpy as np

from ..errors import InputError

TILE = 256
#: rows read at a time while building a level (a multiple of 2 * TILE)
STRIP = 2048


@contextlib.contextmanager
def _quiet():
    """Silence rasterio's NotGeoreferencedWarning for photo-space rasters."""
    from rasterio.errors import NotGeoreferencedWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        yield


def to_uint8(block: np.ndarray, dtype) -> np.ndarray:
    """(bands, h, w) of any sample type -> uint8 for display."""
    dtype = np.dtype(dtype)
    if dtype == np.uint8:
        return block
    if dtype == np.uint16:
        return (block // 257).astype(np.uint8)
    b = block.astype(np.float32)
    finite = np.isfinite(b)
    if not finite.any():
        return np.zeros(b.shape, np.uint8)
    lo, hi = float(np.nanmin(b[finite])), float(np.nanmax(b[finite]))
    if dtype.kind == "f" and lo >= 0 and hi <= 1.0:
        lo, hi = 0.0, 1.0
    scale = 255.0 / (hi - lo) if hi > lo else 1.0
    return np.clip(np.nan_to_num((b - lo) * scale), 0, 255).astype(np.uint8)


def _profile(width, height, count):
    return dict(driver="GTiff", width=width, height=height, count=count, dtype="uint8",
                tiled=True, blockxsize=TILE, blockysize=TILE, interleave="pixel",
                BIGTIFF="IF_SAFER")


def _is_tiled_uint8(path) -> bool:
    import rasterio
    from rasterio.errors import RasterioIOError

    try:
        with _quiet(), rasterio.open(path) as src:
            if src.driver != "GTiff" or src.count not in (1, 3, 4):
                return False
            if any(dt != "uint8" for dt in src.dtypes):
                return False
            bh, bw = src.block_shapes[0]
            return bw < src.width and bh <= 1024 and bw <= 1024
    except RasterioIOError:
        return False


class Pyramid:
    """A lazily built tile pyramid of ``source`` cached in ``cache_dir``.

    source : a raster file, or None with ``array`` (H, W, bands) uint8 given instead
        (written once as level 0).
    kind : 'photo' (read through :func:`glmono.photo.read_photo` when not a tiled 8-bit
        TIFF, so EXIF orientation is applied) or 'raster' (read with rasterio).
    """

    def __init__(self, source, cache_dir, kind: str = "photo"):
        self.source = Path(source)
        self.kind = kind
        st = self.source.stat()
        key = hashlib.sha1(f"{self.source.resolve()}|{st.st_size}|{st.st_mtime_ns}"
                           .encode()).hexdigest()[:16]
        self.folder = Path(cache_dir) / key
        self._lock = threading.Lock()
        self._levels: list[Path] | None = None
        self.width = self.height = self.bands = 0

    # ------------------------------------------------------------------ building
    def ensure(self) -> Pyramid:
        """Build the levels that are missing (once; thread-safe)."""
        with self._lock:
            if self._levels is None:
                self._build()
        return self

    def _build(self) -> None:
        import rasterio

        self.folder.mkdir(parents=True, exist_ok=True)
        meta_path = self.folder / "pyramid.json"
        if meta_path.exists():
            meta = json.loads(meta_path.read_text())
            levels = [Path(p) for p in meta["levels"]]
            if all(p.exists() for p in levels):
                self._levels = levels
                self.width, self.height, self.bands = meta["width"], meta["height"], \
                    meta["bands"]
                return
        if _is_tiled_uint8(self.source):
            level0 = self.source
        else:
            level0 = self.folder / "level0.tif"
            self._convert(level0)
        with _quiet(), rasterio.open(level0) as src:
            self.width, self.height, self.bands = src.width, src.height, src.count
        levels = [level0]
        w, h = self.width, self.height
        while max(w, h) > TILE:
            nxt = self.folder / f"level{len(levels)}.tif"
            w, h = self._shrink(levels[-1], nxt)
            levels.append(nxt)
        self._levels = levels
        tmp = meta_path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"levels": [str(p) for p in levels], "width": self.width,
                                   "height": self.height, "bands": self.bands}))
        os.replace(tmp, meta_path)

    def _convert(self, dest: Path) -> None:
        """Level 0 as a tiled uint8 TIFF from any photo or raster."""
        import rasterio

        if self.kind == "photo":
            from ..photo import read_photo

            photo = read_photo(self.source)
            rgb = photo.as_rgb8()
            if photo.color_bands == 1:
                rgb = rgb[..., :1]
            if photo.has_alpha:
                a = to_uint8(photo.array[..., -1][None], photo.dtype)[0]
                rgb = np.concatenate([rgb, a[..., None]], axis=2)
            bands = np.ascontiguousarray(rgb.transpose(2, 0, 1))
        else:
            from rasterio.errors import RasterioIOError

            try:
                with _quiet(), rasterio.open(self.source) as src:
                    data = src.read(masked=True)
                    count = src.count
                    dtype = src.dtypes[0]
            except RasterioIOError as exc:
                raise InputError(f"{self.source}: not a readable raster ({exc})") from None
            mask = np.ma.getmaskarray(data).any(axis=0)
            data = to_uint8(np.asarray(data.filled(0)), dtype)
            if count == 2 or count > 4:
                data = data[:1] if count > 4 else data
            if count in (1, 3) and mask.any():
                data = np.concatenate([data, np.where(mask, 0, 255)[None].astype(np.uint8)])
            bands = data
        tmp = dest.with_suffix(".tmp.tif")
        with _quiet(), rasterio.open(tmp, "w", **_profile(bands.shape[2], bands.shape[1],
                                                            bands.shape[0])) as dst:
            dst.write(bands)
        os.replace(tmp, dest)

    @staticmethod
    def _shrink(src_path: Path, dest: Path) -> tuple[int, int]:
        """Write ``src`` shrunk 2x (2x2 means, edges replicated) to ``dest``."""
        import rasterio
        from rasterio.windows import Window

        tmp = dest.with_suffix(".tmp.tif")
        with _quiet(), rasterio.open(src_path) as src:
            W, H, n = src.width, src.height, src.count
            w, h = math.ceil(W / 2), math.ceil(H / 2)
            with rasterio.open(tmp, "w", **_profile(w, h, n)) as dst:
                for r0 in range(0, H, STRIP):
                    rows = min(STRIP, H - r0)
                    block = src.read(window=Window(0, r0, W, rows))
                    if rows % 2:
                        block = np.concatenate([block, block[:, -1:]], axis=1)
                    if W % 2:
                        block = np.concatenate([block, block[:, :, -1:]], axis=2)
                    b = block.astype(np.uint16)
                    small = (b[:, 0::2, 0::2] + b[:, 1::2, 0::2] + b[:, 0::2, 1::2]
                             + b[:, 1::2, 1::2] + 2) // 4
                    dst.write(small.astype(np.uint8),
                              window=Window(0, r0 // 2, w, small.shape[1]))
        os.replace(tmp, dest)
        return w, h

    # ------------------------------------------------------------------ reading
    @property
    def levels(self) -> int:
        return len(self.ensure()._levels)

    def info(self) -> dict:
        self.ensure()
        return {"width": self.width, "height": self.height, "levels": len(self._levels),
                "tile": TILE, "bands": self.bands}

    def tile(self, z: int, x: int, y: int, fmt: str = "auto") -> tuple[bytes, str]:
        """Encoded tile bytes and media type; InputError for a tile that does not exist.

        fmt : 'jpeg', 'png' or 'auto' (PNG when the raster has alpha, else JPEG).
        """
        import rasterio
        from PIL import Image
        from rasterio.windows import Window

        self.ensure()
        if not 0 <= z < len(self._levels):
            raise InputError(f"tile level {z} does not exist (0..{len(self._levels) - 1})")
        lw = math.ceil(self.width / 2 ** z)
        lh = math.ceil(self.height / 2 ** z)
        if not (0 <= x < math.ceil(lw / TILE) and 0 <= y < math.ceil(lh / TILE)):
            raise InputError(f"tile {z}/{x}/{y} is outside the image")
        c0, r0 = x * TILE, y * TILE
        win = Window(c0, r0, min(TILE, lw - c0), min(TILE, lh - r0))
        with _quiet(), rasterio.open(self._levels[z]) as src:
            data = src.read(window=win)
        arr = data.transpose(1, 2, 0)
        if arr.shape[2] == 1:
            img = Image.fromarray(arr[..., 0], "L")
        elif arr.shape[2] == 2:
            img = Image.fromarray(arr, "LA")
        else:
            img = Image.fromarray(arr[..., :4] if arr.shape[2] >= 4 else arr[..., :3],
                                  "RGBA" if arr.shape[2] >= 4 else "RGB")
        alpha = img.mode in ("RGBA", "LA")
        if fmt == "auto":
            fmt = "png" if alpha else "jpeg"
        buf = io.BytesIO()
        if fmt == "jpeg":
            if alpha:
                img = img.convert("RGB")
            img.save(buf, "JPEG", quality=85)
            return buf.getvalue(), "image/jpeg"
        img.save(buf, "PNG", compress_level=1)
        return buf.getvalue(), "image/png"
