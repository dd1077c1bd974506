"""Exact pixel → world lookup tables, and world → pixel with visibility.

:func:`compute_lut` gives, for every photo pixel centre, the first intersection of its
ray with the triangulated DEM surface (terrain.py), exact in float64: the renderer finds
which triangle each pixel sees and the refine shader intersects the pixel's true ray
(distortion inverted exactly, curvature applied) with it in double precision.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import numpy as np

from .camera import Camera
from .errors import InputError
from .terrain import Terrain

log = logging.getLogger("glmono")


@dataclass(frozen=True)
class Lut:
    """Per-pixel lookup table in photo geometry.

    data : (H, W, 4) float64 — x, y, z (TRUE heights, the DEM's datum) in the camera's
        CRS and depth (z_cam: distance along the optical axis, metres). NaN where the
        pixel sees no terrain (sky, off the DEM, or no ray past a folded distortion).
    crs_wkt : WKT of the world CRS ('' if unknown).
    """

    data: np.ndarray
    crs_wkt: str = ""

    @property
    def x(self) -> np.ndarray:
        return self.data[..., 0]

    @property
    def y(self) -> np.ndarray:
        return self.data[..., 1]

    @property
    def z(self) -> np.ndarray:
        return self.data[..., 2]

    @property
    def depth(self) -> np.ndarray:
        return self.data[..., 3]

    @property
    def xyz(self) -> np.ndarray:
        """(H, W, 3) view of the world coordinates."""
        return self.data[..., :3]

    @property
    def hit(self) -> np.ndarray:
        """(H, W) bool: the pixel sees terrain."""
        return np.isfinite(self.data[..., 3])

    def world_at(self, u, v) -> np.ndarray:
        """World XYZ (n, 3) at integer pixel positions (nearest pixel centre)."""
        W = self.data.shape[1]
        H = self.data.shape[0]
        ui = np.clip(np.rint(np.asarray(u, dtype=float)), 0, W - 1).astype(int)
        vi = np.clip(np.rint(np.asarray(v, dtype=float)), 0, H - 1).astype(int)
        return self.data[vi, ui, :3]

    def save(self, path, overwrite: bool = True) -> None:
        """Write as .npz (keys x, y, z, depth, crs) or 3-band float64 GeoTIFF (.tif)."""
        write_lut(self, path, overwrite=overwrite)


def compute_lut(camera: Camera, terrain: Terrain, progress=None, scene=None) -> Lut:
    """The exact per-pixel LUT of ``camera`` over ``terrain`` (see :class:`Lut`).

    progress : optional callable(n_pixels_done) for progress bars.
    scene : an existing :class:`glmono.gl.passes.Scene` of this terrain (reused).
    """
    from .gl.passes import Scene, ViewPass

    W, H = camera.image_size
    out = np.empty((H, W, 4), dtype=np.float64)
    own = scene is None
    scene = scene or Scene.create(terrain, origin=camera.center)
    try:
        with ViewPass(scene) as vp:
            vp.lookup(camera, out, progress=progress)
    finally:
        if own:
            scene.release()
    if not camera.is_one_to_one():
        log.warning("the camera's distortion folds inside the frame: pixels past the fold "
                    "have no ray and are NaN")
    return Lut(out, terrain.crs_wkt())


def write_lut(lut: Lut, path, overwrite: bool = True) -> None:
    """Write a LUT atomically: .npz (x, y, z, depth, crs) or .tif/.tiff (bands X, Y, Z).

    The TIFF has no geotransform (it is in photo geometry); the CRS WKT is stored in the
    metadata tag GLMONO_CRS, NaN marks pixels without terrain.
    """
    from .io import atomic_path

    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext not in (".npz", ".tif", ".tiff"):
        raise InputError(f"{path}: LUT output must end in .tif, .tiff or .npz")
    with atomic_path(path, overwrite=overwrite) as tmp:
        if ext == ".npz":
            with open(tmp, "wb") as fh:
                np.savez(fh, x=lut.x, y=lut.y, z=lut.z, depth=lut.depth,
                         crs=np.array(lut.crs_wkt))
        else:
            _write_lut_tiff(lut, tmp)


def _write_lut_tiff(lut: Lut, path) -> None:
    import warnings

    import rasterio
    from rasterio.errors import NotGeoreferencedWarning

    H, W = lut.data.shape[:2]
    profile = dict(driver="GTiff", width=W, height=H, count=3, dtype="float64",
                   nodata=np.nan, tiled=True, blockxsize=256, blockysize=256,
                   compress="deflate", predictor=3, BIGTIFF="IF_SAFER")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        with rasterio.open(path, "w", **profile) as dst:
            dst.update_tags(GLMONO_CRS=lut.crs_wkt, GLMONO_PRODUCT="lut")
            for i, name in enumerate(("X", "Y", "Z")):
                dst.set_band_description(i + 1, name)
            step = 1024
            for r0 in range(0, H, step):
                block = lut.data[r0:r0 + step, :, :3]
                window = rasterio.windows.Window(0, r0, W, block.shape[0])
                dst.write(np.ascontiguousarray(block.transpose(2, 0, 1)), window=window)


def read_lut(path) -> Lut:
    """Read a LUT written by :func:`write_lut` (.npz or .tif)."""
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext == ".npz":
        with np.load(path) as f:
            data = np.stack([f["x"], f["y"], f["z"], f["depth"]], axis=-1)
            return Lut(data, str(f["crs"]))
    import rasterio

    with rasterio.open(path) as src:
        xyz = src.read().astype(np.float64)
        crs = src.tags().get("GLMONO_CRS", "")
    depth = np.full(xyz.shape[1:], np.nan)
    return Lut(np.concatenate([xyz.transpose(1, 2, 0), depth[..., None]], axis=-1), crs)
