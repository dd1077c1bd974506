"""Render passes: the scene on the GL side and the view pass with exact refinement.

Everything sent to OpenGL is relative to a float64 local origin near the camera, so
float32 on the GL side keeps sub-millimetre precision even with UTM coordinates.

View pass (per view tile): the DEM mesh is rasterised from the camera in distorted
photo geometry (the vertex shader applies the full camera model) into a triangle-id
buffer. The refine compute shader then casts each pixel's true ray in double precision
and intersects it with the triangles seen at and around that pixel. The result is the
exact ray–mesh intersection, whatever the distortion.

View tiles (:func:`view_tiles`) depend on the photo size alone: one tile for photos up to
SINGLE_VIEW_MAX pixels a side, else VIEW_TILE squares. Rasterisation in float32 is not
exactly invariant under a change of the render target's origin (a pixel centre within
~1e-3 px of an edge may fall to either triangle), so every consumer (LUT, point lookups,
depth maps of the orthophoto) renders exactly these tiles and subdivides them for its own
memory needs: results do not depend on --memory-limit or any other tile size.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from ..errors import InputError
from ..progress import report
from ..terrain import Terrain
from .context import GLResources, get_context, release_framebuffer
from .programs import build_compute, build_program

#: largest render target side we use (GL_MAX_TEXTURE_SIZE of llvmpipe and most GPUs)
MAX_TILE = 16384
#: pixels rendered around a view tile's own pixels (the refine pass's 3x3 neighbourhood,
#: the top-down pass's bilinear depth neighbours)
VIEW_MARGIN = 2
#: a depth jump (relative to the nearer depth) whose pixels ViewPass.recast_edges casts
#: again under distortion, and the change (metres) it counts as none
EDGE_JUMP = 0.01
EDGE_SAME_M = 1e-6
#: photos up to this side are rendered as one view tile
SINGLE_VIEW_MAX = MAX_TILE - 2 * VIEW_MARGIN
#: side of the view tiles of larger photos (GL targets of 8 bytes a pixel: ~0.5 GiB)
VIEW_TILE = 8192
#: default block side of the LUT: a multiple of 256 rows, at least a view tile
LUT_TILE = MAX_TILE - 256
#: the SSBO of one refine dispatch holds at most this many bytes (llvmpipe's limit)
MAX_SSBO_BYTES = 128 * 1024 * 1024
GL_CLIP_DISTANCE0 = 0x3000


def _mat3(R) -> tuple:
    return tuple(float(x) for x in np.asarray(R, dtype=float).T.ravel())  # column-major


def _set(prog, name, value):
    if name in prog:
        prog[name].value = value


def extension_radius(camera: Camera) -> float:
    """r_lim of shaders/camera.glsl: past it the radial model is continued linearly.

    It lies beyond every ray of the frame (so the frame is rendered with the exact model)
    and inside the fold of the radial function (so the continuation is one-to-one).
    Finite also without distortion (the continuation is then the pinhole itself): the
    continuation's float arithmetic overflows for huge radii, and vertices behind the
    camera, which GL clips, go through it.
    """
    xn, yn = camera.normalized_rays(camera.frame_edge(65, 65))
    r = np.hypot(xn, yn)
    r_frame = float(np.nanmax(r)) if np.isfinite(r).any() else camera.frame_radius()
    r_lim = 1.25 * r_frame + 0.05
    if math.isfinite(camera.fold_radius):
        r_lim = min(r_lim, 0.995 * camera.fold_radius)
    return r_lim


#: how far (pixels) a rasterised straight triangle edge may lie from the true, distorted
#: edge before the refine pass checks the neighbouring pixels' triangles too
EDGE_SAG_PX = 0.01


def large_triangle_px(camera: Camera) -> float:
    """Side (pixels) above which a triangle's rasterised edges may sag more than
    EDGE_SAG_PX from the true, distorted edges (inf for a pinhole camera).

    The sag of a straight edge of length L under a mapping of curvature kappa (1/px) is
    about kappa L^2 / 8; kappa is bounded by the distortion's second derivative over
    the frame: (6 k1 r + 20 k2 r^3 + 42 k3 r^5) / f for the radial part, 6 (|p1| + |p2|)
    / f for the tangential one.
    """
    if not camera.has_distortion:
        return math.inf
    r = np.linspace(0.0, extension_radius(camera), 256)
    radial = np.abs(6 * camera.k1 * r + 20 * camera.k2 * r ** 3 + 42 * camera.k3 * r ** 5)
    kappa = (radial.max() + 6 * (abs(camera.p1) + abs(camera.p2))) / min(camera.f,
                                                                         camera.focal_y)
    return math.sqrt(8 * EDGE_SAG_PX / kappa) if kappa > 0 else math.inf


def depth_jumps(depth: np.ndarray) -> np.ndarray:
    """(h, w) bool: the pixels of a depth image (h, w; NaN = no terrain) with a
    4-neighbour across a depth jump: depths differing by more than EDGE_JUMP of the
    nearer, or one of the two without terrain (none where both have none)."""
    d = np.ascontiguousarray(depth)
    fin = np.isfinite(d)
    out = np.zeros(d.shape, bool)
    for a, b in (((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
                 ((slice(1, None), slice(None)), (slice(None, -1), slice(None)))):
        da, db = d[a], d[b]
        with np.errstate(invalid="ignore"):  # NaN (no terrain) compares as a jump
            jump = ~(np.abs(da - db) <= EDGE_JUMP * np.fmin(da, db))
        jump &= fin[a] | fin[b]
        out[a] |= jump
        out[b] |= jump
    return out


@dataclass
class Scene(GLResources):
    """A terrain uploaded to the GL context, relative to a local origin.

    origin : (3,) float64 world coordinates that GL positions are relative to.
    heights : RG32F texture (cols x rows) of height - origin z as a float pair
        (hi = float32(h), lo = float32(h - hi)), so shaders can rebuild the float64
        height exactly (hi + lo); NaN = hole.
    luts : None, or a dict in which glmono.lookup.compute_lut keeps the last LUTs it
        computed with this scene, by camera (a caller that asks again for the LUT of a
        camera it has just used, as a registration does, gets the same read-only one).
    """

    terrain: Terrain
    origin: np.ndarray
    ctx: object
    heights: object
    row_indices: object = None
    luts: dict | None = None

    @classmethod
    def create(cls, terrain: Terrain, origin=None, ctx=None) -> Scene:
        ctx = ctx or get_context()
        rows, cols = terrain.shape
        if rows > MAX_TILE or cols > MAX_TILE:
            from ..errors import DemError

            raise DemError(f"{terrain.source}: the DEM window of {cols}x{rows} cells exceeds "
                           f"{MAX_TILE} cells a side; limit the distance or use a coarser DEM",
                           input="max_distance")
        if origin is None:
            xs, ys = terrain.cell_centres()
            origin = np.array([xs.mean(), ys.mean(), float(np.nanmedian(terrain.heights))])
        origin = np.round(np.asarray(origin, dtype=float), 0)
        rel = terrain.heights - origin[2]
        hi = rel.astype(np.float32)
        lo = (rel - hi).astype(np.float32)
        pair = np.ascontiguousarray(np.stack([hi, lo], axis=-1))
        tex = ctx.texture((cols, rows), 2, data=pair.tobytes(), dtype="f4")
        tex.filter = (ctx.NEAREST if hasattr(ctx, "NEAREST") else 0x2600,) * 2
        tex.repeat_x = tex.repeat_y = False
        return cls(terrain, origin, ctx, tex, ctx.buffer(row_indices(cols).tobytes()))

    def __post_init__(self):
        self._objects = [self.heights] + ([self.row_indices] if self.row_indices else [])

    @property
    def grid_origin(self) -> tuple[float, float]:
        """Centre of cell (0, 0) relative to the origin."""
        t = self.terrain
        return (t.x0 + 0.5 * t.dx - self.origin[0], t.y0 - 0.5 * t.dy - self.origin[1])

    @property
    def triangle_count(self) -> int:
        rows, cols = self.terrain.shape
        return 2 * (rows - 1) * (cols - 1)

    def mesh_vertex_array(self, prog):
        """A vertex array for view_ids.glsl's layout: no attributes, the shared row
        index buffer (see :func:`row_indices`)."""
        return self.ctx.vertex_array(prog, [], index_buffer=self.row_indices,
                                     index_element_size=4)

    def draw_mesh(self, vao) -> None:
        """Draw the whole mesh: one instance per row of cells, 6 indices per cell, with
        holes clipped away (GL_CLIP_DISTANCE0 on while drawing)."""
        rows, cols = self.terrain.shape
        self.ctx.enable_direct(GL_CLIP_DISTANCE0)
        try:
            vao.render(mode=self.ctx.TRIANGLES, vertices=6 * (cols - 1), instances=rows - 1)
        finally:
            self.ctx.disable_direct(GL_CLIP_DISTANCE0)

    def depth_range(self, camera: Camera) -> tuple[float, float]:
        """(near, far) in metres along the optical axis covering the whole terrain."""
        t = self.terrain
        left, bottom, right, top = t.bounds
        zmin, zmax = np.nanmin(t.heights), np.nanmax(t.heights)
        corners = np.array([[x, y, z] for x in (left, right) for y in (bottom, top)
                            for z in (zmin, zmax)])
        far = float(np.max(np.linalg.norm(corners - camera.center, axis=1))) * 1.01 + 10.0
        return 0.01, far

    def clearance(self, camera: Camera) -> float:
        """The camera's clearance over this terrain (metres): Camera.clearance, or the
        DEM's default when it is None (ground.resolve_clearance)."""
        from ..ground import resolve_clearance

        return resolve_clearance(camera, self.terrain)

    def set_camera_uniforms(self, prog, camera: Camera):
        """Upload the float camera (camera.glsl) and the double camera (camera_f64.glsl),
        with the camera's clearance."""
        C = camera.center - self.origin
        R = camera.R
        _set(prog, "cam_R", _mat3(R))
        _set(prog, "cam_C", tuple(C))
        _set(prog, "cam_K", (camera.f, camera.focal_y, camera.cx, camera.cy))
        _set(prog, "cam_radial", (camera.k1, camera.k2, camera.k3, extension_radius(camera)))
        _set(prog, "cam_tangential", (camera.p1, camera.p2))
        _set(prog, "cam_curv", camera.curvature_coefficient)
        # the camera's own ground (Camera.clearance), in every pass that reads the DEM
        clearance = self.clearance(camera)
        _set(prog, "cam_clearance", clearance)
        _set(prog, "mesh_clearance", clearance)
        for i in range(3):
            _set(prog, f"dcam_R{i}", tuple(float(x) for x in R[i]))
        _set(prog, "dcam_C", tuple(float(x) for x in C))
        _set(prog, "dcam_K", (camera.f, camera.focal_y, camera.cx, camera.cy))
        _set(prog, "dcam_radial", (camera.k1, camera.k2, camera.k3))
        _set(prog, "dcam_tangential", (camera.p1, camera.p2))
        rf = camera.fold_radius
        _set(prog, "dcam_rfold", rf if math.isfinite(rf) else 1e300)
        _set(prog, "dcam_curv", camera.curvature_coefficient)
        _set(prog, "world_origin", tuple(float(x) for x in self.origin))

    def set_grid_uniforms(self, prog):
        t = self.terrain
        go = self.grid_origin
        _set(prog, "grid_origin", go)
        _set(prog, "grid_step", (t.dx, -t.dy))
        _set(prog, "dgrid_origin", go)
        _set(prog, "dgrid_step", (t.dx, -t.dy))
        _set(prog, "grid_cols", t.shape[1])
        _set(prog, "grid_rows", t.shape[0])
        _set(prog, "heights_inv_size", (1.0 / t.shape[1], 1.0 / t.shape[0]))


@contextlib.contextmanager
def scene_for(terrain: Terrain, origin, scene: Scene | None = None):
    """Use ``scene`` (a Scene of ``terrain``) when given, else make one around ``origin``
    (world metres, usually the camera's centre) and release it on exit."""
    if scene is not None:
        yield scene
        return
    made = Scene.create(terrain, origin=origin)
    try:
        yield made
    finally:
        made.release()


def row_indices(cols: int) -> np.ndarray:
    """Index buffer of one row of cells, shared by every row (view_ids.glsl).

    Index c < cols is the centre (row, c), cols + c the centre (row + 1, c); for each
    cell c the triangles half 0 = (r,c), (r+1,c), (r+1,c+1) and half 1 = (r,c),
    (r+1,c+1), (r,c+1) of glmono/terrain.py, in that order (triangle 2 c + half).
    """
    c = np.arange(cols - 1, dtype=np.uint32)
    top, bottom = c, cols + c
    tris = np.stack([top, bottom, bottom + 1, top, bottom + 1, top + 1], axis=1)
    return np.ascontiguousarray(tris.ravel(), dtype=np.uint32)


def photo_tiles(width: int, height: int, tile: int = MAX_TILE - 2):
    """Tiles (u0, v0, w, h) covering a width x height photo, each at most tile a side."""
    for v0 in range(0, height, tile):
        for u0 in range(0, width, tile):
            yield u0, v0, min(tile, width - u0), min(tile, height - v0)


def view_tiles(width: int, height: int) -> list[tuple[int, int, int, int]]:
    """The view pass's render tiles (u0, v0, w, h) of a width x height photo (own pixels;
    each is rendered with VIEW_MARGIN more pixels around). A function of the photo size
    alone (see the module docstring)."""
    side = max(width, height) if max(width, height) <= SINGLE_VIEW_MAX else VIEW_TILE
    return list(photo_tiles(width, height, max(1, side)))


def sub_tiles(rect, tile: int | None):
    """Tiles (u0, v0, w, h) of at most ``tile`` a side covering rect (u0, v0, w, h)."""
    u0, v0, w, h = rect
    if tile is None or tile >= max(w, h):
        yield rect
        return
    for du, dv, sw, sh in photo_tiles(w, h, tile):
        yield u0 + du, v0 + dv, sw, sh


class ViewPass(GLResources):
    """Renders triangle ids from a camera and refines them into exact XYZ per pixel.

    Use as a context manager; every GL object is released on exit.
    """

    def __init__(self, scene: Scene):
        self.scene = scene
        ctx = scene.ctx
        self.ctx = ctx
        self.ids_prog = build_program(ctx, "view_ids.glsl")
        self.vao = scene.mesh_vertex_array(self.ids_prog)
        self._objects = [self.vao]
        self._refine = None
        self._caster = None

    @property
    def refine(self):
        """The refine compute program, compiled on first use."""
        if self._refine is None:
            self._refine = build_compute(self.ctx, "refine.glsl")
        return self._refine

    def render_ids(self, camera: Camera, u0: int, v0: int, w: int, h: int,
                   margin: int = 1):
        """Triangle codes and depths of a photo tile, with a margin of ``margin`` pixels.

        Returns (ids, depth): textures of (w + 2 margin) x (h + 2 margin) texels; ids holds
        the view-pass triangle code + 1 (uint32, 0 = nothing; see view_ids.glsl), depth
        holds z_cam / far (24-bit). Texel (i, j) is photo pixel (u0 - margin + i,
        v0 - margin + j): rows run DOWN the photo. The caller releases both.
        """
        tw, th = w + 2 * margin, h + 2 * margin
        ids = self.ctx.texture((tw, th), 1, dtype="u4")
        ids.filter = (0x2600, 0x2600)  # GL_NEAREST: integer textures need it
        depth = self.ctx.depth_texture((tw, th))
        self._render(self.ids_prog, self.vao, camera, [ids], depth, u0 - margin, v0 - margin)
        return ids, depth

    def _render(self, prog, vao, camera, colors, depth, x0: int, y0: int) -> None:
        """Draw the mesh into colors + depth, texel (0, 0) = photo pixel (x0, y0)."""
        ctx, scene = self.ctx, self.scene
        tw, th = depth.size
        fbo = ctx.framebuffer(color_attachments=colors, depth_attachment=depth)
        try:
            fbo.use()
            ctx.viewport = (0, 0, tw, th)
            fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            ctx.enable(ctx.DEPTH_TEST)
            ctx.disable(ctx.CULL_FACE)
            scene.set_camera_uniforms(prog, camera)
            scene.set_grid_uniforms(prog)
            near, far = scene.depth_range(camera)
            prog["near_m"].value = near
            prog["far_m"].value = far
            _set(prog, "large_px", min(large_triangle_px(camera), 1e30))
            prog["tile"].value = (x0 - 0.5, y0 - 0.5, float(tw), float(th))
            scene.heights.use(0)
            prog["heights"].value = 0
            scene.draw_mesh(vao)
            ctx.disable(ctx.DEPTH_TEST)
        finally:
            release_framebuffer(fbo)

    def lookup(self, camera: Camera, out: np.ndarray, *, progress=None,
               lut_tile: int = LUT_TILE, exact_edges: bool = True) -> None:
        """Exact world XYZ and depth of every photo pixel into ``out``.

        out : (H, W, 4) float64 C-contiguous, filled with x, y, z (TRUE height), depth
        (z_cam in metres) in WORLD coordinates; NaN where the pixel sees no terrain.
        progress : glmono.progress.Progress in photo pixels (total W * H), or None.
        lut_tile : largest block side refined at once (the result does not depend on it).
        exact_edges : as :meth:`lookup_blocks`.
        """
        W, H = camera.image_size
        if out.shape != (H, W, 4) or out.dtype != np.float64:
            raise InputError("out must be (H, W, 4) float64")
        for u0, v0, block in self.lookup_blocks(camera, lut_tile=lut_tile, progress=progress,
                                                 out=out, exact_edges=exact_edges):
            if not np.shares_memory(block, out):
                out[v0:v0 + block.shape[0], u0:u0 + block.shape[1]] = block

    def lookup_blocks(self, camera: Camera, *, lut_tile: int = LUT_TILE, progress=None,
                      out: np.ndarray | None = None, exact_edges: bool = True):
        """:meth:`lookup` block by block, for outputs larger than memory: yields
        (u0, v0, block) with block (h, w, 4) float64 world x, y, z, depth of photo pixels
        u0 .. u0 + w - 1, v0 .. v0 + h - 1 (a fresh array each time). Each view tile
        (:func:`view_tiles`) is rendered once and refined in sub-tiles of at most ``lut_tile``
        pixels a side, in strips of 256 rows or a multiple of it when the strip allows
        (aligned with 256-pixel TIFF blocks); ``lut_tile`` changes the blocks, not the
        result. progress : a glmono.progress.Progress in photo pixels (total W * H).
        out : an (H, W, 4) float64 array; blocks spanning whole rows are read straight into
        it (the block yielded is then a view of it). exact_edges : False skips
        :meth:`recast_edges` (under distortion the pixels within a few of a silhouette may
        then see the terrain behind it, or none): for views that only score a camera."""
        W, H = camera.image_size
        scene, cs = self.scene, self.refine
        scene.set_camera_uniforms(cs, camera)
        scene.set_grid_uniforms(cs)
        cs["point_count"].value = 0
        report(progress, 0, W * H)
        edges = exact_edges and camera.has_distortion
        for view in view_tiles(W, H):
            ids, depth = self.render_ids(camera, *view, margin=VIEW_MARGIN)
            try:
                def rebind(ids=ids, view=view):
                    self._bind_tile(ids, view)

                rebind()
                for u0, v0, w, h in sub_tiles(view, lut_tile):
                    for bu, bv, block in self._refine_strips(u0, v0, w, h, (W, H), progress,
                                                             out, rebind if edges else None):
                        if edges:
                            self.recast_edges(camera, bu, bv, block)
                        yield bu, bv, block
            finally:
                ids.release()
                depth.release()

    def recast_edges(self, camera: Camera, u0: int, v0: int, block: np.ndarray) -> int:
        """Make a refined block exact at the silhouettes of a distorted camera, in place.

        Under distortion the view pass rasterises a large triangle between the images of
        its vertices with straight edges, while its true image is curved: near a
        silhouette the straight edge of a large near triangle can sag many pixels from
        the true one (the Finse webcam, k1 -0.35: up to ~10 px), beyond refine.glsl's
        1-pixel neighbourhood, and the pixels between take the terrain behind, or none.
        Those pixels lie next to a depth jump or the edge of the terrain, so every pixel
        next to one (4-neighbours, depth differing by more than EDGE_JUMP of the nearer)
        is cast again by the ray caster (glmono.gl.raycast, exact first hits, brute force
        tested); where that changed the hit, its neighbours are cast too, until nothing
        changes (the band between the two edges is filled from its border).

        Every jump pixel is cast, whatever the lens's sag there: a seed rule from a
        bound on the sag (the straight edge of a cell vs its curved image, from the
        distortion's second derivative) was measured and not kept (17 Dec). On Finse
        the far silhouettes' cells sag 0.002-0.009 px, and the recast still fixes
        sub-pixel slivers there that the rasteriser missed: seeding only cells that
        may sag > 0.01 px cast 101 k instead of 137 k pixels but left 24 more pixels
        wrong; > 0.002 px, 135 k and 1 more; and the same slivers (float32
        rasterisation, not the lens) leave 37 pixels of the undistorted Finse camera
        wrong, which casts nothing (7 with the recast).

        block : (h, w, 4) float64 x, y, z, depth of photo pixels (u0.., v0..). Returns
        how many pixels changed.
        """
        d = block[..., 3]
        seed = depth_jumps(d)
        h, w = d.shape
        done = np.zeros(d.shape, bool)
        rr, cc = np.nonzero(seed)
        changed_total = 0
        while rr.size:
            done[rr, cc] = True
            hit = self._cast_points(camera, np.column_stack([cc + u0, rr + v0]).astype(float))
            old = block[rr, cc]
            same = (np.isnan(old[:, 0]) & np.isnan(hit[:, 0])) | (
                np.abs(old[:, :3] - hit[:, :3]).max(axis=1) <= EDGE_SAME_M)
            # only changed hits are written: where both routes agree the refine's value
            # stays, so the result does not depend on which pixels were cast again
            rr, cc = rr[~same], cc[~same]
            block[rr, cc] = hit[~same]
            changed_total += rr.size
            # next: the 4-neighbours of the changed pixels not cast yet (row-major order)
            nr = np.concatenate([rr - 1, rr + 1, rr, rr])
            nc = np.concatenate([cc, cc, cc - 1, cc + 1])
            inside = (nr >= 0) & (nr < h) & (nc >= 0) & (nc < w)
            nr, nc = nr[inside], nc[inside]
            key = np.unique((nr * w + nc)[~done[nr, nc]])
            rr, cc = key // w, key % w
        return changed_total

    @property
    def caster(self):
        """The ray caster of this scene (glmono.gl.raycast.RayCaster), made on first use."""
        if self._caster is None:
            from .raycast import RayCaster

            self._caster = RayCaster(self.scene)
            self._objects.append(self._caster)
        return self._caster

    def _refine_strips(self, u0, v0, w, h, size, progress, out, rebind=None):
        """Refine the view tile's pixels (u0.., v0..) of size w x h in strips; yields
        (u0, v0, block). rebind: called before each strip (work between the strips, the
        ray caster, binds its own textures and buffers)."""
        ctx, cs = self.ctx, self.refine
        W, H = size
        rows_per_strip = max(1, min(h, MAX_SSBO_BYTES // (32 * w)))
        if rows_per_strip >= 256 and rows_per_strip < h:
            rows_per_strip = rows_per_strip // 256 * 256
        buf = ctx.buffer(reserve=32 * w * rows_per_strip)
        try:
            for s0 in range(0, h, rows_per_strip):
                if rebind is not None:
                    rebind()
                buf.bind_to_storage_buffer(0)
                sh = min(rows_per_strip, h - s0)
                cs["strip_origin"].value = (u0, v0 + s0)
                cs["strip_size"].value = (w, sh)
                cs.run((w + 7) // 8, (sh + 7) // 8)
                if out is not None and w == W:  # straight into the caller's rows
                    block = out[v0 + s0:v0 + s0 + sh]
                else:
                    block = np.empty((sh, w, 4))
                buf.read_into(block, size=32 * w * sh)
                report(progress, w * sh, W * H)
                yield u0, v0 + s0, block
        finally:
            buf.release()

    def _cast_points(self, camera: Camera, uv: np.ndarray) -> np.ndarray:
        """:meth:`lookup_points` by the ray caster: (n, 4) world x, y, z, depth z_cam."""
        from .raycast import camera_rays

        origins, dirs = camera_rays(camera, uv)
        hit = self.caster.cast(origins, dirs, camera.curvature_coefficient,
                               self.scene.clearance(camera))
        hit[:, 3] *= dirs @ camera.R[2]  # ray parameter -> depth z_cam
        return hit

    def _bind_tile(self, ids, view) -> None:
        """Bind the ids of view tile ``view`` (rendered with VIEW_MARGIN) for refine."""
        cs = self.refine
        ids.use(0)
        self.scene.heights.use(1)
        cs["ids"].value = 0
        cs["heights"].value = 1
        # refine.glsl: tile_origin = the photo pixel of ids texel (1, 1)
        cs["tile_origin"].value = (view[0] - VIEW_MARGIN + 1, view[1] - VIEW_MARGIN + 1)

    def lookup_points(self, camera: Camera, uv: np.ndarray) -> np.ndarray:
        """Exact world x, y, z (TRUE height), depth (z_cam) of arbitrary pixel positions.

        uv : (n, 2) float64 photo pixel coordinates (sub-pixel allowed). Returns (n, 4)
        float64 in world coordinates, NaN rows where the ray sees no terrain or the
        position is outside the frame.
        """
        uv = np.ascontiguousarray(uv, dtype=np.float64).reshape(-1, 2)
        if camera.has_distortion:  # the ray caster: exact at silhouettes too (recast_edges)
            return self._cast_points(camera, uv)
        out = np.full((len(uv), 4), np.nan)
        W, H = camera.image_size
        ctx, scene, cs = self.ctx, self.scene, self.refine
        scene.set_camera_uniforms(cs, camera)
        scene.set_grid_uniforms(cs)
        pix = np.floor(uv + 0.5)
        inside = np.all(np.isfinite(uv), axis=1) & camera.in_frame(uv)
        pix = np.where(inside[:, None], np.clip(pix, 0, [W - 1, H - 1]), -1)
        chunk = MAX_SSBO_BYTES // 32
        for view in view_tiles(W, H):
            u0, v0, w, h = view
            sel = np.flatnonzero((pix[:, 0] >= u0) & (pix[:, 0] < u0 + w)
                                 & (pix[:, 1] >= v0) & (pix[:, 1] < v0 + h))
            if sel.size == 0:
                continue
            ids, depth = self.render_ids(camera, *view, margin=VIEW_MARGIN)
            try:
                self._bind_tile(ids, view)
                for c0 in range(0, sel.size, chunk):
                    part = sel[c0:c0 + chunk]
                    n = part.size
                    pts = ctx.buffer(np.ascontiguousarray(uv[part]).tobytes())
                    res = ctx.buffer(reserve=32 * n)
                    try:
                        res.bind_to_storage_buffer(0)
                        pts.bind_to_storage_buffer(1)
                        gw = min(n, 8 * 4096)
                        gh = (n + gw - 1) // gw
                        cs["point_count"].value = n
                        cs["strip_size"].value = (gw, gh)
                        cs.run((gw + 7) // 8, (gh + 7) // 8)
                        block = np.frombuffer(res.read(), dtype=np.float64).reshape(n, 4)
                    finally:
                        pts.release()
                        res.release()
                        cs["point_count"].value = 0
                    out[part] = block
            finally:
                ids.release()
                depth.release()
        return out

