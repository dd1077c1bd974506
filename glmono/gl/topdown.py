"""The top-down pass: orthographic renders of the DEM mesh textured from the photo.

:class:`DepthView` rasterises the mesh from the camera (the view pass's program,
``view_ids.glsl``, with the full camera model in the vertex shader) into a photo-sized
depth map of z_cam. :class:`TopDownPass` renders the mesh from above over an output grid
(``topdown.glsl``): every output cell centre becomes the exact mesh point there, which is
projected into the photo with distortion and curvature, kept when its z_cam is within the
visibility tolerance of the depth map, and sampled from the photo texture.

All positions sent to GL are relative to the scene's local origin (see passes.Scene).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from ..errors import InputError
from ..grids import OutputGrid
from .context import GLResources
from .passes import MAX_TILE, Scene, ViewPass
from .programs import build_program

GL_NEAREST = 0x2600
GL_LINEAR = 0x2601
GL_LINEAR_MIPMAP_LINEAR = 0x2703

RESAMPLING = {"nearest": 0, "bilinear": 1, "area": 2}
_TEXTURE_DTYPES = {np.dtype(np.uint8): "f1", np.dtype(np.uint16): "nu2",
                   np.dtype(np.float32): "f4"}

#: visibility tolerance: a point is seen when its z_cam <= the depth map's z_cam + tol,
#: tol = CELL_FACTOR * DEM cell size + RELATIVE * z_cam (metres)
TOLERANCE_CELL_FACTOR = 0.5
TOLERANCE_RELATIVE = 0.002


def visibility_tolerance(cell_size: float, depth):
    """The visibility tolerance in metres at z_cam ``depth`` (array or scalar, metres)."""
    return TOLERANCE_CELL_FACTOR * cell_size + TOLERANCE_RELATIVE * np.asarray(depth)


@dataclass(frozen=True)
class TopDownTile:
    """One rendered tile of the output grid (rows north to south).

    color : (h, w, 4) photo sample, 0 where not seen: uint8 for 8-bit photos (the
        sample itself), else float32 normalized to [0, 1] for integer photos (value /
        dtype max) or the float value.
    info : (h, w, 4) float32 with quality (else (h, w, 1)) = seen (1/0), distance to the
        camera (m), incidence angle (degrees from the surface normal), ground size of a
        photo pixel (m: square root of the map area one photo pixel covers). All 0 where
        there is no DEM.
    """

    color: np.ndarray
    info: np.ndarray


class DepthView(GLResources):
    """The camera's photo-sized depth map of the mesh (a depth texture, z_cam / far).

    Use as a context manager; the texture is released on exit.
    """

    def __init__(self, scene: Scene, camera: Camera):
        W, H = camera.image_size
        if W > MAX_TILE or H > MAX_TILE:
            raise InputError(f"photo of {W}x{H} pixels exceeds {MAX_TILE} pixels a side")
        self.near, self.far = scene.depth_range(camera)
        with ViewPass(scene) as vp:
            ids, self.texture = vp.render_ids(camera, 0, 0, W, H, margin=0)
        ids.release()
        self.texture.compare_func = ""
        self.texture.filter = (GL_NEAREST, GL_NEAREST)
        self._objects = [self.texture]

    def read(self) -> np.ndarray:
        """The depth map (H, W) float64 of z_cam in metres, NaN where no terrain."""
        W, H = self.texture.size
        d = np.frombuffer(self.texture.read(), dtype=np.float32).reshape(H, W)
        return np.where(d < 1.0, d.astype(np.float64) * self.far, np.nan)


def photo_texture(ctx, array: np.ndarray, mipmaps: bool = True):
    """Upload a photo (H, W, bands) uint8/uint16/float32 as a (mipmapped) texture."""
    H, W, bands = array.shape
    dtype = _TEXTURE_DTYPES.get(array.dtype)
    if dtype is None:
        raise InputError(f"photos of type {array.dtype} are not supported (uint8, uint16, "
                         "float32)")
    if W > MAX_TILE or H > MAX_TILE:
        raise InputError(f"photo of {W}x{H} pixels exceeds {MAX_TILE} pixels a side")
    tex = ctx.texture((W, H), bands, data=np.ascontiguousarray(array).tobytes(), dtype=dtype,
                      alignment=1)
    tex.repeat_x = tex.repeat_y = False
    if mipmaps:
        tex.build_mipmaps()
        tex.filter = (GL_LINEAR_MIPMAP_LINEAR, GL_LINEAR)
        # no anisotropic filtering: llvmpipe's depends on the tile layout (seams)
    else:
        tex.filter = (GL_LINEAR, GL_LINEAR)
    return tex


class TopDownPass(GLResources):
    """Renders output-grid tiles of the orthophoto (or the visibility alone).

    scene : the terrain on the GL side; camera : the camera; depth : its DepthView.
    photo : (H, W, bands) array or None (visibility only). resampling : nearest,
    bilinear or area. max_distance : horizontal distance limit (m) or None.
    Use as a context manager; every GL object is released on exit.
    """

    def __init__(self, scene: Scene, camera: Camera, depth: DepthView, photo=None,
                 resampling: str = "bilinear", max_distance: float | None = None,
                 quality: bool = False):
        if resampling not in RESAMPLING:
            raise InputError(f"--resampling: unknown method {resampling!r} "
                             f"(choose {', '.join(RESAMPLING)})")
        ctx = scene.ctx
        self.ctx, self.scene, self.camera, self.depth = ctx, scene, camera, depth
        self.quality = quality
        self.prog = build_program(ctx, "topdown.glsl", {"RESAMPLING": RESAMPLING[resampling],
                                                        "QUALITY": int(quality)})
        self.vao = ctx.vertex_array(self.prog, [])
        if photo is None:
            photo = np.zeros((1, 1, 1), np.uint8)
        # 8-bit photos render into an 8-bit target (a quarter of the read-back)
        self.color_dtype = "f1" if photo.dtype == np.uint8 else "f4"
        self.photo = photo_texture(ctx, photo, mipmaps=resampling == "area")
        self._objects = [self.photo, self.vao, self.prog]
        prog = self.prog
        scene.set_camera_uniforms(prog, camera)
        scene.set_grid_uniforms(prog)
        t = scene.terrain
        cell = max(t.dx, t.dy)
        prog["vis_tol"].value = (TOLERANCE_CELL_FACTOR * cell, TOLERANCE_RELATIVE)
        prog["far_m"].value = depth.far
        prog["photo_size"].value = tuple(float(v) for v in camera.image_size)
        prog["max_dist"].value = float(max_distance) if max_distance else -1.0
        prog["heights"].value = 0
        prog["depth_map"].value = 1
        prog["photo"].value = 2


    def render(self, grid: OutputGrid, window) -> TopDownTile:
        """Render window (col0, row0, w, h) of ``grid`` (w, h <= 16384).

        Each output cell centre takes the exact mesh point under it (on the DEM's own
        grid: the cell's height itself).
        """
        c0, r0, w, h = window
        if w > MAX_TILE or h > MAX_TILE:
            raise ValueError("tile larger than the GL limit")
        ctx, scene, prog = self.ctx, self.scene, self.prog
        origin = scene.origin
        prog["out_origin"].value = (grid.left - origin[0], grid.top - origin[1])
        prog["out_res"].value = (grid.res_x, grid.res_y)
        prog["tile_offset"].value = (c0, r0)
        color = ctx.texture((w, h), 4, dtype=self.color_dtype)
        info = ctx.texture((w, h), 4 if self.quality else 1, dtype="f4")
        fbo = ctx.framebuffer(color_attachments=[color, info])
        try:
            fbo.use()
            ctx.viewport = (0, 0, w, h)
            fbo.clear(0.0, 0.0, 0.0, 0.0)
            ctx.disable(ctx.DEPTH_TEST)
            ctx.disable(ctx.CULL_FACE)
            scene.heights.use(0)
            self.depth.texture.use(1)
            self.photo.use(2)
            self.vao.render(mode=ctx.TRIANGLES, vertices=3)
            out_c = np.frombuffer(color.read(), dtype=np.uint8 if self.color_dtype == "f1"
                                  else np.float32).reshape(h, w, 4)
            out_i = np.frombuffer(info.read(), dtype=np.float32).reshape(h, w, -1)
        finally:
            for obj in (fbo, color, info):
                obj.release()
        return TopDownTile(out_c, out_i)
