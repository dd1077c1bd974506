"""The top-down pass: orthographic renders of the DEM mesh textured from the photo.

:class:`DepthView` rasterises the mesh from the camera (a compute shader with the full
camera model, ``depth_map.glsl``, and the GL rasteriser for its few large triangles) into
a photo-sized depth map of z_cam. :class:`TopDownPass` renders the mesh from above over
an output grid (``topdown.glsl``): every output cell centre becomes the exact mesh point
there, which is projected into the photo with distortion and curvature, kept when its
z_cam is within the visibility tolerance of the depth map, and sampled from the photo.

All positions sent to GL are relative to the scene's local origin (see passes.Scene).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from ..errors import InputError
from ..frustum import view_blocks
from ..grids import OutputGrid
from ..tessellate import tessellate
from ..visibility import VISIBILITY
from .context import GLResources, release_framebuffer
from .passes import (
    MAX_TILE,
    VIEW_MARGIN,
    Scene,
    _set,
    extension_radius,
    sub_tiles,
    view_tiles,
)
from .programs import build_compute, build_program

GL_NEAREST = 0x2600
GL_R32UI = 0x8236
GL_MIN = 0x8007
GL_FUNC_ADD = 0x8006
GL_LINEAR = 0x2601
GL_LINEAR_MIPMAP_LINEAR = 0x2703
GL_MAX = 0x8008

RESAMPLING = {"nearest": 0, "bilinear": 1, "area": 2}
#: cells of a row that one top-down fragment shades (the 4 channels of a target texel)
PACK = 4
#: what cells owned by another photo tile write (passed to topdown.glsl; targets blend by
#: MAX and are cleared to it, 8-bit ones clamp it to 0)
NOT_OWNED = -3.402823e38
#: depth map: triangles whose pixel bounding box is larger go to the GL rasteriser
LARGE_PX = 1024
#: large triangles the first compute pass can hand over (more: the pass runs again)
LARGE_CAPACITY = 65536
_TEXTURE_DTYPES = {np.dtype(np.uint8): "f1", np.dtype(np.uint16): "nu2",
                   np.dtype(np.float32): "f4"}

@dataclass(frozen=True)
class TopDownTile:
    """One rendered tile of the output grid (rows north to south).

    bands : one (h, w) array per photo band (none for visibility alone), 0 where not
        seen: uint8 for 8-bit photos (the sample itself), else float32 normalized to
        [0, 1] for integer photos (value / dtype max) or the float value.
    seen : (h, w) bool, True = seen.
    quality : (3, h, w) float32 distance to the camera (m), incidence angle (degrees
        from the surface normal), ground size of a photo pixel (m: square root of the map
        area one photo pixel covers); all 0 where there is no DEM. None unless asked.
    """

    bands: tuple[np.ndarray, ...]
    seen: np.ndarray
    quality: np.ndarray | None = None


#: photo pixels around a photo tile's own region that its textures also hold (bilinear
#: neighbours, and the footprint of area sampling up to this many pixels)
PHOTO_TILE_MARGIN = 32
#: photo tile sides are multiples of this (mipmap levels of tiles align with the photo's)
PHOTO_TILE_ALIGN = 64
#: largest photo tile (its own region) so that tile + margins fit one GL texture
MAX_PHOTO_TILE = (MAX_TILE - 2 * PHOTO_TILE_MARGIN) // PHOTO_TILE_ALIGN * PHOTO_TILE_ALIGN


@dataclass(frozen=True)
class PhotoTile:
    """A photo tile: ``own`` (u0, v0, w, h) = the photo pixels it is responsible for,
    ``region`` (u0, v0, w, h) = own grown by PHOTO_TILE_MARGIN, clipped to the photo (what
    its photo texture holds); ``view`` = the index of the view tile (passes.view_tiles)
    that contains ``own`` and whose depth map it reads."""

    own: tuple[int, int, int, int]
    region: tuple[int, int, int, int]
    view: int = 0


def photo_tile_layout(width: int, height: int,
                      photo_tile: int | None = None) -> list[PhotoTile]:
    """Photo tiles covering width x height: the view tiles (passes.view_tiles: one for
    photos up to 16380 px a side), each cut into squares of ``photo_tile`` pixels
    (rounded down to PHOTO_TILE_ALIGN) when smaller. The tiles change where the photo is
    split into textures, never the depth maps, so every layout gives the same
    orthophoto."""
    if photo_tile is not None:
        photo_tile = max(PHOTO_TILE_ALIGN, min(MAX_PHOTO_TILE, photo_tile // PHOTO_TILE_ALIGN
                                               * PHOTO_TILE_ALIGN))
    m = PHOTO_TILE_MARGIN
    out = []
    for k, view in enumerate(view_tiles(width, height)):
        for u0, v0, w, h in sub_tiles(view, photo_tile or MAX_PHOTO_TILE):
            ru0, rv0 = max(0, u0 - m), max(0, v0 - m)
            ru1, rv1 = min(width, u0 + w + m), min(height, v0 + h + m)
            out.append(PhotoTile((u0, v0, w, h), (ru0, rv0, ru1 - ru0, rv1 - rv0), k))
    return out


class DepthView(GLResources):
    """The camera's depth map of the mesh (R32F textures of z_cam / far, 1 = no terrain),
    one texture per view tile (passes.view_tiles), each holding its own pixels and
    VIEW_MARGIN more around them; rasterised by a compute shader (shaders/depth_map.glsl)
    plus the GL rasteriser for its few large triangles (shaders/depth_large.glsl).

    tiles : the photo tiles (photo_tile_layout) that will read it.
    Use as a context manager; the textures are released on exit.
    """

    def __init__(self, scene: Scene, camera: Camera, tiles: list[PhotoTile] | None = None):
        W, H = camera.image_size
        self.tiles = tiles if tiles is not None else photo_tile_layout(W, H)
        self.views = view_tiles(W, H)
        self.near, self.far = scene.depth_range(camera)
        self.textures = []
        self._objects = self.textures
        #: triangles handed over to the GL rasteriser (large, or crossing the near plane)
        self.large_triangles = 0
        #: the DEM blocks that may appear in the depth textures (the frame and their
        #: margin; frustum.view_blocks, None: every cell); only their cells are drawn
        self.blocks = view_blocks(camera, scene.terrain, margin_px=VIEW_MARGIN + 0.5)
        ctx = scene.ctx
        cs = build_compute(ctx, "depth_map.glsl")
        large = build_program(ctx, "depth_large.glsl")
        count = ctx.buffer(reserve=4)
        tris = ctx.buffer(reserve=36 * LARGE_CAPACITY)
        try:
            scene.set_camera_uniforms(cs, camera)
            scene.set_grid_uniforms(cs)
            _set(cs, "near_m", self.near)
            _set(cs, "far_m", self.far)
            _set(cs, "heights", 0)
            _set(cs, "large_px", float(LARGE_PX))
            _set(large, "far_m", self.far)
            for k in range(len(self.views)):
                u0, v0, w, h = self.texture_rect(k)
                tex = ctx.texture((w, h), 1, dtype="f4")
                tex.repeat_x = tex.repeat_y = False
                tex.filter = (GL_NEAREST, GL_NEAREST)
                self.textures.append(tex)
                _set(cs, "tile_origin", (u0, v0))
                _set(cs, "tile_size", (w, h))
                _set(large, "tile_size", (float(w), float(h)))
                tris, n = self._render(scene, camera, cs, large, tex, (u0, v0), count, tris)
                self.large_triangles += n
        finally:
            for obj in (tris, count):
                obj.release()

    def _render(self, scene, camera, cs, large, tex, origin, count, tris):
        """Rasterise the mesh into ``tex`` (texel (0, 0) = photo pixel ``origin``): the
        compute pass, then its large triangles, tessellated, with GL. Returns the
        large-triangle buffer (grown when it was too small) and how many there were."""
        ctx = scene.ctx
        rows, cols = scene.terrain.shape
        fbo = ctx.framebuffer(color_attachments=[tex])
        try:
            while True:
                fbo.clear(1.0, 1.0, 1.0, 1.0)
                count.write(np.zeros(1, np.uint32).tobytes())
                capacity = tris.size // 36
                _set(cs, "large_capacity", capacity)
                scene.heights.use(0)
                tex.bind_to_image(0, read=True, write=True, format=GL_R32UI)
                count.bind_to_storage_buffer(1)
                tris.bind_to_storage_buffer(2)
                bands = [(0, 0, cols - 1, rows - 1)] if self.blocks is None \
                    else self.blocks.cell_bands((rows, cols))
                for c0, r0, nc, nr in bands:
                    _set(cs, "cell_offset", (c0, r0))
                    _set(cs, "cell_end", (c0 + nc, r0 + nr))
                    cs.run(group_x=-(-nc // 64), group_y=nr)
                ctx.memory_barrier()
                n = int(np.frombuffer(count.read(), np.uint32)[0])
                if n <= capacity:
                    break
                tris.release()
                tris = ctx.buffer(reserve=36 * n)
            pieces = np.zeros((0, 3, 3))
            if n:
                pc = np.frombuffer(tris.read(size=36 * n), np.float32).reshape(n, 3, 3)
                pieces = tessellate(camera, pc, self.near, extension_radius(camera), origin,
                                    tex.size)
            if len(pieces):
                vbo = ctx.buffer(np.ascontiguousarray(pieces, dtype=np.float32).tobytes())
                vao = ctx.vertex_array(large, [(vbo, "3f", "in_vertex")])
                try:
                    fbo.use()
                    ctx.viewport = (0, 0) + tex.size
                    ctx.disable(ctx.DEPTH_TEST)
                    ctx.enable(ctx.BLEND)
                    ctx.blend_equation = GL_MIN
                    vao.render(mode=ctx.TRIANGLES, vertices=3 * len(pieces))
                finally:
                    ctx.blend_equation = GL_FUNC_ADD
                    ctx.disable(ctx.BLEND)
                    vao.release()
                    vbo.release()
        finally:
            release_framebuffer(fbo)
        return tris, n

    def texture_rect(self, k: int) -> tuple[int, int, int, int]:
        """(u0, v0, w, h) of the photo pixels that depth texture k holds."""
        u0, v0, w, h = self.views[k]
        m = VIEW_MARGIN
        return u0 - m, v0 - m, w + 2 * m, h + 2 * m

    @property
    def texture(self):
        """The depth texture of an untiled photo."""
        if len(self.textures) != 1:
            raise InputError("the depth map is tiled: use .textures")
        return self.textures[0]

    def read(self) -> np.ndarray:
        """The depth map (H, W) float64 of z_cam in metres, NaN where no terrain."""
        W = max(u0 + w for u0, _, w, _ in self.views)
        H = max(v0 + h for _, v0, _, h in self.views)
        out = np.full((H, W), np.nan)
        m = VIEW_MARGIN
        for (u0, v0, w, h), tex in zip(self.views, self.textures, strict=True):
            d = np.frombuffer(tex.read(), dtype=np.float32).reshape(h + 2 * m, w + 2 * m)
            d = d[m:m + h, m:m + w]
            out[v0:v0 + h, u0:u0 + w] = np.where(d < 1.0, d.astype(np.float64) * self.far,
                                                 np.nan)
        return out


def photo_texture(ctx, array: np.ndarray, mipmaps: bool = True):
    """Upload a photo (H, W, bands) uint8/uint16/float32 as a (mipmapped) texture."""
    H, W, bands = array.shape
    dtype = _TEXTURE_DTYPES.get(array.dtype)
    if dtype is None:
        raise InputError(f"photos of type {array.dtype} are not supported (uint8, uint16, "
                         "float32)")
    if W > MAX_TILE or H > MAX_TILE:
        raise InputError(f"photo tile of {W}x{H} pixels exceeds {MAX_TILE} pixels a side")
    tex = ctx.texture((W, H), bands, data=np.ascontiguousarray(array), dtype=dtype,
                      alignment=1)
    tex.repeat_x = tex.repeat_y = False
    if mipmaps:
        tex.build_mipmaps()
        tex.filter = (GL_LINEAR_MIPMAP_LINEAR, GL_LINEAR)
        # no anisotropic filtering: llvmpipe's depends on the tile layout (seams)
    else:
        tex.filter = (GL_LINEAR, GL_LINEAR)
    return tex


def uncovered(rects: list, w: int, h: int) -> list:
    """Rectangles (x, y, w, h) covering the part of a w x h target that ``rects`` (x, y,
    w, h; None = the whole target) leave uncovered, band by band of rows."""
    if None in rects:
        return []
    edges = sorted({0, h} | {r[1] for r in rects} | {r[1] + r[3] for r in rects})
    out = []
    for y0, y1 in zip(edges[:-1], edges[1:], strict=True):
        spans = sorted((x, x + rw) for x, y, rw, rh in rects if y <= y0 and y + rh >= y1)
        x = 0
        for a, b in spans + [(w, w)]:
            if a > x:
                out.append((x, y0, min(a, w) - x, y1 - y0))
            x = max(x, b)
    return out


def _read_cells(tex, out: np.ndarray) -> None:
    """Read a top-down target (PACK cells a texel) into ``out`` (h, w), C-contiguous of
    the target's type: straight when w is a multiple of PACK, else through a copy."""
    h, w = out.shape
    if w % PACK == 0:
        tex.read_into(out, alignment=1)
        return
    full = np.empty((h, tex.width * PACK), out.dtype)
    tex.read_into(full, alignment=1)
    out[:] = full[:, :w]


class TopDownPass(GLResources):
    """Renders output-grid tiles of the orthophoto (or the visibility alone).

    scene : the terrain on the GL side; camera : the camera; depth : its DepthView.
    photo : (H, W, bands) array, a glmono.photo Photo or PhotoFile (read photo tile by
    photo tile), or None (visibility only). resampling : nearest, bilinear or area.
    max_distance : horizontal distance limit (m) or None.
    Use as a context manager; every GL object is released on exit.
    """

    def __init__(self, scene: Scene, camera: Camera, depth: DepthView, photo=None,
                 resampling: str = "bilinear", max_distance: float | None = None,
                 quality: bool = False):
        if resampling not in RESAMPLING:
            raise InputError(f"unknown resampling method {resampling!r} "
                             f"(choose {', '.join(RESAMPLING)})", input="resampling")
        ctx = scene.ctx
        self.ctx, self.scene, self.camera, self.depth = ctx, scene, camera, depth
        self.quality = quality
        self._window_targets = None
        mip = resampling == "area"
        has_photo = photo is not None
        if photo is None:
            photo = np.zeros((1, 1, 1), np.uint8)
            self.photos = [photo_texture(ctx, photo, mip)] * len(depth.tiles)
            self._objects = [self.photos[0]]
        else:
            if isinstance(photo, np.ndarray):
                def region(u0, v0, w, h):
                    return photo[v0:v0 + h, u0:u0 + w]
            else:  # a glmono.photo Photo or PhotoFile: read one photo tile at a time
                region = photo.region
            self.photos = []
            self._objects = []
            for t in depth.tiles:
                tex = photo_texture(ctx, region(*t.region), mip)
                self.photos.append(tex)
                self._objects.append(tex)
        bands = photo.shape[2] if isinstance(photo, np.ndarray) else len(photo.band_names)
        #: photo bands rendered (none for visibility alone), one target each: 8-bit
        #: photos render into 8-bit targets that read back as the samples themselves
        self.bands = bands if has_photo else 0
        if self.bands > 4:
            raise InputError(f"photos with {self.bands} bands are not supported (1 to 4)")
        self.band_dtype = np.uint8 if photo.dtype == np.uint8 else np.float32
        #: several photo tiles: each writes only the cells it owns (blending by MAX)
        self.photo_tiled = len(depth.tiles) > 1
        self.prog = prog = build_program(ctx, "topdown.glsl", {
            "RESAMPLING": RESAMPLING[resampling], "QUALITY": int(quality),
            "BANDS": self.bands, "PHOTO_TILED": int(self.photo_tiled),
            "MAX_DIST": int(bool(max_distance)), "CLEARANCE": int(scene.clearance(camera) > 0),
            "NOT_OWNED": repr(NOT_OWNED)})
        self.vao = ctx.vertex_array(prog, [])
        self._objects.append(self.vao)
        t = scene.terrain
        #: the DEM blocks that may be seen (frustum.view_blocks; None: shade every cell)
        self.blocks = view_blocks(camera, t, max_distance=max_distance) if max_distance \
            else depth.blocks
        scene.set_camera_uniforms(prog, camera)
        scene.set_grid_uniforms(prog)
        cell = max(t.dx, t.dy)
        # the one visibility rule (glmono.visibility), applied by the shader
        _set(prog, "vis_tol", (VISIBILITY.cell_factor * cell, VISIBILITY.relative))
        _set(prog, "far_m", depth.far)
        _set(prog, "photo_size", tuple(float(v) for v in camera.image_size))
        if max_distance:
            _set(prog, "max_dist", float(max_distance))
        _set(prog, "heights", 0)
        _set(prog, "depth_map", 1)
        _set(prog, "photo", 2)

    def _set_grid(self, grid: OutputGrid) -> None:
        """The affine maps from cellc = (col, row) + 0.5 of ``grid`` (float64 here)."""
        t, C = self.scene.terrain, self.camera.center
        # fractional DEM (col, row) of centres: ((x - x_c0) / dx, (y_c0 - y) / dy)
        _set(self.prog, "cell_to_grid", (grid.res_x / t.dx, grid.res_y / t.dy,
                                         (grid.left - (t.x0 + 0.5 * t.dx)) / t.dx,
                                         ((t.y0 - 0.5 * t.dy) - grid.top) / t.dy))
        _set(self.prog, "cell_to_d", (grid.res_x, -grid.res_y, grid.left - C[0],
                                      grid.top - C[1]))
        _set(self.prog, "out_res", (grid.res_x, grid.res_y))

    def _set_photo_tile(self, k: int) -> None:
        """Uniforms of photo tile k: its texture's region and the depth texture's."""
        prog, t = self.prog, self.depth.tiles[k]
        (u0, v0, tw, th), (ru0, rv0, rw, rh) = t.own, t.region
        _set(prog, "photo_tile", t.region)
        _set(prog, "photo_st", (1.0 / rw, 1.0 / rh, (0.5 - ru0) / rw, (0.5 - rv0) / rh))
        du0, dv0, dw, dh = self.depth.texture_rect(t.view)
        _set(prog, "depth_st", (1.0 / dw, 1.0 / dh, (1.0 - du0) / dw, (1.0 - dv0) / dh))
        if self.photo_tiled:
            W, H = self.camera.image_size
            inf = 1e30
            _set(prog, "own_rect", (-inf if u0 == 0 else u0 - 0.5,
                                    -inf if v0 == 0 else v0 - 0.5,
                                    inf if u0 + tw >= W else u0 + tw - 0.5,
                                    inf if v0 + th >= H else v0 + th - 0.5))
            _set(prog, "own_outside", k == 0)

    def render(self, grid: OutputGrid, window, out_bands=None,
               out_seen: np.ndarray | None = None) -> TopDownTile:
        """Render window (col0, row0, w, h) of ``grid`` (w <= 4 * 16384, h <= 16384; col0
        a multiple of 8 so that fragment quads line up as in other windows).

        Each output cell centre takes the exact mesh point under it (on the DEM's own
        grid: the cell's height itself).
        out_bands : optional sequence of ``self.bands`` C-contiguous (h, w) arrays of
        ``self.band_dtype`` (or None entries) that bands are read straight into (views of
        the final band-planar output: no copies); out_seen : the same for ``seen``, bool.
        """
        c0, r0, w, h = window
        if -(-w // PACK) > MAX_TILE or h > MAX_TILE:
            raise InputError("tile larger than the GL limit")
        ctx, scene, prog = self.ctx, self.scene, self.prog
        self._set_grid(grid)
        _set(prog, "tile_offset", (c0, r0))
        targets, fbo = self._targets(w, h)
        tw = targets[0].width  # texels of PACK cells
        try:
            fbo.use()
            ctx.viewport = (0, 0, tw, h)
            # only the bins that may hold a seen cell are drawn (the rest stays 0 = not
            # seen), in texels of PACK cells
            rects = [None] if self.blocks is None else [
                (x // PACK, y, -(-(x + rw) // PACK) - x // PACK, rh)
                for x, y, rw, rh in self.blocks.window_rects(grid, window)]
            if self.photo_tiled:  # photo tiles blend: everything starts at NOT_OWNED
                fbo.clear(NOT_OWNED, NOT_OWNED, NOT_OWNED, NOT_OWNED)
            else:  # every texel of a drawn rectangle is written: clear the others
                for rect in uncovered(rects, tw, h):
                    fbo.clear(0.0, 0.0, 0.0, 0.0, viewport=rect)
            ctx.disable(ctx.DEPTH_TEST)
            ctx.disable(ctx.CULL_FACE)
            if self.photo_tiled:  # every cell is owned by one photo tile, which writes the maximum
                ctx.enable(ctx.BLEND)
                ctx.blend_equation = GL_MAX
            scene.heights.use(0)
            for k, (t, ptex) in enumerate(zip(self.depth.tiles, self.photos, strict=True)):
                self._set_photo_tile(k)
                self.depth.textures[t.view].use(1)
                ptex.use(2)
                for rect in rects:
                    fbo.scissor = rect
                    self.vao.render(mode=ctx.TRIANGLES, vertices=3)
        finally:
            fbo.scissor = None
            if self.photo_tiled:
                ctx.blend_equation = GL_FUNC_ADD
                ctx.disable(ctx.BLEND)
        outs = list(out_bands or [None] * self.bands) + [out_seen]
        read = []
        for tex, out, dtype in zip(targets, outs, [self.band_dtype] * self.bands
                                   + [np.bool_], strict=False):
            if out is None:
                out = np.empty((h, w), dtype)
            if out.shape != (h, w) or out.dtype != dtype or not out.flags.c_contiguous:
                raise InputError("out arrays must be C-contiguous (h, w) of the band "
                                 "type (bool for seen)")
            _read_cells(tex, out)
            read.append(out)
        seen = read[-1]
        if self.photo_tiled and self.band_dtype != np.uint8:
            # float targets keep NOT_OWNED where no tile wrote: unseen cells are 0
            for band in read[:-1]:
                np.copyto(band, 0, where=~seen)
        quality = None
        if self.quality:
            quality = np.empty((3, h, w), np.float32)
            for tex, plane in zip(targets[-3:], quality, strict=True):
                _read_cells(tex, plane)
            if self.photo_tiled:  # cells of culled bins: NOT_OWNED; every quantity is >= 0
                np.maximum(quality, 0, out=quality)
        return TopDownTile(tuple(read[:-1]), seen, quality)

    def _targets(self, w: int, h: int):
        """The render targets (one per band, seen, info) and their framebuffer for a
        w x h window, kept for the next window of the same size."""
        if self._window_targets is not None and self._window_targets[0] == (w, h):
            return self._window_targets[1:]
        self._release_targets()
        ctx = self.ctx
        band_dtype = "f1" if self.band_dtype == np.uint8 else "f4"
        size = (-(-w // PACK), h)  # PACK cells a texel
        targets = [ctx.texture(size, 4, dtype=band_dtype) for _ in range(self.bands)]
        targets.append(ctx.texture(size, 4, dtype="f1"))  # seen: bytes 0/1
        if self.quality:  # distance, incidence, ground size
            targets += [ctx.texture(size, 4, dtype="f4") for _ in range(3)]
        fbo = ctx.framebuffer(color_attachments=targets)
        self._window_targets = ((w, h), targets, fbo)
        return targets, fbo

    def _release_targets(self) -> None:
        if self._window_targets is not None:
            _, targets, fbo = self._window_targets
            release_framebuffer(fbo)
            for obj in targets:
                obj.release()
            self._window_targets = None

    def release(self) -> None:
        self._release_targets()
        super().release()
