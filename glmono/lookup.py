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

from .api import require_path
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
    clearance : the camera's clearance the LUT was computed with (metres: the DEM within
        it of the camera was ignored, Camera.clearance), None if unknown.
    cell_size : the DEM cell size (metres, the larger of the two) it was computed on,
        which sets the visibility tolerance (glmono.visibility); None if unknown.
    """

    data: np.ndarray
    crs_wkt: str = ""
    clearance: float | None = None
    cell_size: float | None = None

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
        write_lut(path, self, overwrite=overwrite)


def compute_lut(camera: Camera, terrain: Terrain, *, progress=None, scene=None,
                lut_tile: int | None = None, exact_edges: bool = True,
                warn_fold: bool = True) -> Lut:
    """The exact per-pixel LUT of ``camera`` over ``terrain`` (see :class:`Lut`).

    progress : a glmono.progress.Progress in photo pixels (total W * H), or None.
    scene : an existing :class:`glmono.gl.passes.Scene` of this terrain (reused).
    lut_tile : block side (photo pixels) the view pass refines at once (passes.LUT_TILE
    when None); the result does not depend on it.
    exact_edges : False for a LUT that only scores a camera: under distortion the pixels
    next to silhouettes are then left as the view pass found them (see
    :meth:`glmono.gl.passes.ViewPass.lookup_blocks`: a few pixels may see the terrain
    behind, or none); an exact LUT the scene keeps serves it too.
    warn_fold : log a warning when the camera's distortion folds inside the frame (its
    pixels past the fold are NaN); False for the LUTs of a search's trial cameras
    (glmono.register), which are no product.
    """
    from .gl.passes import LUT_TILE, ViewPass, scene_for

    kept = None if scene is None else scene.luts
    key = None if kept is None else (id(terrain), camera.replace(calibration=None),
                                     exact_edges)
    if kept is not None:
        for k in (key, key[:2] + (True,)):
            if k in kept:
                return kept[k]
    W, H = camera.image_size
    out = np.empty((H, W, 4), dtype=np.float64)
    with scene_for(terrain, camera.center, scene) as scene:
        clearance = scene.clearance(camera)
        with ViewPass(scene) as vp:
            vp.lookup(camera, out, progress=progress, lut_tile=lut_tile or LUT_TILE,
                      exact_edges=exact_edges)
    if warn_fold and not camera.is_one_to_one():
        log.warning("the camera's distortion folds inside the frame: pixels past the fold "
                    "have no ray and are NaN")
    lut = Lut(out, terrain.crs_wkt(), clearance, float(max(terrain.dx, terrain.dy)))
    if kept is not None and out.nbytes <= KEPT_LUT_BYTES:
        out.setflags(write=False)  # shared from now on
        while kept and sum(v.data.nbytes for v in kept.values()) + out.nbytes > KEPT_LUT_BYTES:
            kept.pop(next(iter(kept)))  # the oldest first
        kept[key] = lut
    return lut


#: most bytes of LUTs a Scene keeps when asked to (Scene.luts; see compute_lut): two of a
#: 1920 x 1080 photo
KEPT_LUT_BYTES = 2 * 1920 * 1080 * 32
#: GL memory per photo pixel of a rendered LUT tile (uint32 ids + 24/32-bit depth)
LUT_GL_BYTES_PER_PIXEL = 8
#: bytes per photo pixel of an in-memory LUT (x, y, z, depth float64)
LUT_BYTES_PER_PIXEL = 32


def lut_tile_for(memory_limit: int) -> int:
    """Photo tile side of the view pass keeping its GL targets under a quarter of
    memory_limit (bytes): a multiple of 256, at least 256, at most passes.LUT_TILE."""
    from .gl.passes import LUT_TILE

    side = int((max(1, memory_limit) / 4 / LUT_GL_BYTES_PER_PIXEL) ** 0.5)
    return max(256, min(LUT_TILE, side // 256 * 256))


def iter_lut(camera: Camera, terrain: Terrain, *, lut_tile: int | None = None,
             progress=None, scene=None):
    """The LUT of :func:`compute_lut` block by block (bounded memory): yields (u0, v0,
    block), block (h, w, 4) float64 x, y, z, depth of pixels (u0.., v0..). lut_tile,
    progress, scene : as :func:`compute_lut`."""
    from .gl.passes import LUT_TILE, ViewPass, scene_for

    with scene_for(terrain, camera.center, scene) as scene:
        with ViewPass(scene) as vp:
            yield from vp.lookup_blocks(camera, lut_tile=lut_tile or LUT_TILE,
                                        progress=progress)


def write_lut_blocks(path, camera: Camera, terrain: Terrain, *, overwrite: bool = True,
                     lut_tile: int | None = None, progress=None) -> dict:
    """Compute and write the LUT of a photo as a 3-band TIFF block by block (a photo of
    any size in bounded memory; see :func:`write_lut`). Returns stats: hit (pixels that
    see terrain), pixels, dmin / dmax (m, distance to the camera). lut_tile, progress :
    as :func:`compute_lut`."""
    import warnings

    import rasterio
    from rasterio.errors import NotGeoreferencedWarning

    from .ground import resolve_clearance
    from .io import atomic_path

    require_path(path, "write_lut_blocks(path, camera, terrain, *, overwrite, lut_tile, "
                 "progress)")
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext not in (".tif", ".tiff"):
        raise InputError(f"{path}: a LUT written block by block must be .tif or .tiff")
    W, H = camera.image_size
    stats = dict(hit=0, pixels=W * H, dmin=np.inf, dmax=-np.inf)
    with atomic_path(path, overwrite=overwrite) as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        with rasterio.open(tmp, "w", **_lut_profile(W, H)) as dst:
            _tag_lut(dst, terrain.crs_wkt(), resolve_clearance(camera, terrain))
            for u0, v0, block in iter_lut(camera, terrain, lut_tile=lut_tile,
                                          progress=progress):
                h, w = block.shape[:2]
                dst.write(np.ascontiguousarray(block[..., :3].transpose(2, 0, 1)),
                          window=rasterio.windows.Window(u0, v0, w, h))
                hit = np.isfinite(block[..., 3])
                if hit.any():
                    d = np.linalg.norm(block[hit][:, :3] - camera.center, axis=1)
                    stats["hit"] += int(hit.sum())
                    stats["dmin"] = min(stats["dmin"], float(d.min()))
                    stats["dmax"] = max(stats["dmax"], float(d.max()))
    if not camera.is_one_to_one():
        log.warning("the camera's distortion folds inside the frame: pixels past the fold "
                    "have no ray and are NaN")
    return stats


def pixel_to_world(camera: Camera, terrain: Terrain, uv, *, scene=None) -> np.ndarray:
    """Exact world points of arbitrary photo positions.

    uv : (n, 2) pixel coordinates (sub-pixel allowed, (0, 0) = centre of the top-left
    pixel). Returns (n, 4) float64: x, y, z (TRUE height), depth (z_cam, m); NaN rows where
    the ray sees no terrain or the position lies outside the frame.
    """
    from .gl.passes import ViewPass, scene_for

    with scene_for(terrain, camera.center, scene) as scene:
        with ViewPass(scene) as vp:
            return vp.lookup_points(camera, np.asarray(uv, dtype=float))


def visible_pixels(camera: Camera, lut: Lut, xyz, *, cell_size: float | None = None):
    """World points (n, 3) → pixels (n, 2) and a visibility flag (n,).

    The one visibility rule (glmono.visibility.VISIBILITY) against the LUT's depth: in
    the frame and not behind what the camera sees there by more than the tolerance.
    cell_size : the DEM cell size of the tolerance (default: the LUT's; 1 m if unknown).
    """
    from .visibility import VISIBILITY

    cell = cell_size if cell_size is not None else lut.cell_size or 1.0
    uv, _, ok = VISIBILITY.seen(camera, lut.depth, xyz, cell)
    return uv, ok


def write_lut(path, lut: Lut, *, overwrite: bool = True) -> None:
    """Write a LUT atomically: .npz (x, y, z, depth, crs) or .tif/.tiff (bands X, Y, Z).

    The TIFF has no geotransform (it is in photo geometry); the CRS WKT is stored in the
    metadata tag GLMONO_CRS, NaN marks pixels without terrain.
    """
    from .io import atomic_path

    require_path(path, "write_lut(path, lut, *, overwrite)")
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext not in (".npz", ".tif", ".tiff"):
        raise InputError(f"{path}: LUT output must end in .tif, .tiff or .npz")
    with atomic_path(path, overwrite=overwrite) as tmp:
        if ext == ".npz":
            with open(tmp, "wb") as fh:
                np.savez(fh, x=lut.x, y=lut.y, z=lut.z, depth=lut.depth,
                         crs=np.array(lut.crs_wkt), clearance=np.array(
                             np.nan if lut.clearance is None else lut.clearance),
                         cell_size=np.array(np.nan if lut.cell_size is None
                                            else lut.cell_size))
        else:
            _write_lut_tiff(lut, tmp)


def _lut_profile(W: int, H: int) -> dict:
    from .io import GTIFF_OPTIONS

    return dict(GTIFF_OPTIONS, width=W, height=H, count=3, dtype="float64", nodata=np.nan)


def _tag_lut(dst, crs_wkt: str, clearance: float | None) -> None:
    dst.update_tags(GLMONO_CRS=crs_wkt, GLMONO_PRODUCT="lut")
    if clearance is not None:
        dst.update_tags(GLMONO_CLEARANCE=clearance_tag(clearance))
    for i, name in enumerate(("X", "Y", "Z")):
        dst.set_band_description(i + 1, name)


def _write_lut_tiff(lut: Lut, path) -> None:
    import warnings

    import rasterio
    from rasterio.errors import NotGeoreferencedWarning

    H, W = lut.data.shape[:2]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        with rasterio.open(path, "w", **_lut_profile(W, H)) as dst:
            _tag_lut(dst, lut.crs_wkt, lut.clearance)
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
            clearance = float(f["clearance"]) if "clearance" in f else np.nan
            cell = float(f["cell_size"]) if "cell_size" in f else np.nan
            return Lut(data, str(f["crs"]), None if np.isnan(clearance) else clearance,
                       None if np.isnan(cell) else cell)
    import warnings

    import rasterio
    from rasterio.errors import NotGeoreferencedWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        src = rasterio.open(path)
    with src:
        xyz = src.read().astype(np.float64)
        crs = src.tags().get("GLMONO_CRS", "")
        clearance = src.tags().get("GLMONO_CLEARANCE")
    depth = np.full(xyz.shape[1:], np.nan)
    return Lut(np.concatenate([xyz.transpose(1, 2, 0), depth[..., None]], axis=-1), crs,
               None if clearance is None else float(clearance))


def clearance_tag(clearance: float) -> str:
    """The GLMONO_CLEARANCE metadata tag of the products: the camera's clearance (metres)
    they were made with (the DEM within it of the camera was not mapped)."""
    return f"{float(clearance):.3f}"
