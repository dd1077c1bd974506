"""Exact first hits of arbitrary rays on the DEM mesh (shaders/raycast.glsl).

The view pass answers "what does each pixel of ONE camera see"; the Monte Carlo of
glmono/uncertainty.py asks the same of a few hundred pixels under thousands of perturbed
cameras, where one view pass per camera would cost a render of the whole mesh each.
:class:`RayCaster` instead walks each ray over the DEM's cells in double precision
(skipping blocks that lie wholly below it) and returns the same exact intersection as
the view pass + refine (the nearest triangle hit, apparent heights for curvature).
"""

from __future__ import annotations

import numpy as np

from .context import GLResources
from .passes import MAX_SSBO_BYTES, Scene
from .programs import build_compute

#: log2 of the side (cells) of the blocks whose highest vertex lets rays skip them
BLOCK_SHIFT = 3


def block_maxima(heights: np.ndarray, shift: int = BLOCK_SHIFT) -> np.ndarray:
    """(nbr, nbc) float32: the highest finite height of the vertices of each block of
    2^shift x 2^shift cells (its 2^shift + 1 vertices a side), rounded up to float32;
    -inf where none. heights : (rows, cols) vertex heights."""
    rows, cols = heights.shape
    b = 1 << shift
    nbr, nbc = max(1, -(-(rows - 1) // b)), max(1, -(-(cols - 1) // b))
    pad = np.full((nbr * b + 1, nbc * b + 1), -np.inf)
    pad[:rows, :cols] = np.where(np.isfinite(heights), heights, -np.inf)
    core = pad[:-1, :-1].reshape(nbr, b, nbc, b).max(axis=(1, 3))
    # the blocks' far edges: the first row / column of the next block
    edge_r = pad[b::b, :-1].reshape(nbr, nbc, b).max(axis=2)
    edge_c = pad[:-1, b::b].reshape(nbr, b, nbc).max(axis=1)
    corner = pad[b::b, b::b]
    top = np.maximum(np.maximum(core, edge_r), np.maximum(edge_c, corner))
    up = top.astype(np.float32)
    return np.where(up < top, np.nextafter(up, np.float32(np.inf)), up).astype(np.float32)


class RayCaster(GLResources):
    """Casts rays (origins, directions in world coordinates) onto a Scene's mesh.

    Use as a context manager; every GL object is released on exit.
    """

    def __init__(self, scene: Scene):
        self.scene = scene
        ctx = scene.ctx
        self.ctx = ctx
        self.prog = build_compute(ctx, "raycast.glsl")
        tops = block_maxima(scene.terrain.heights - scene.origin[2])
        self.blocks = ctx.texture((tops.shape[1], tops.shape[0]), 1,
                                  data=np.ascontiguousarray(tops).tobytes(), dtype="f4")
        self.blocks.filter = (0x2600, 0x2600)
        self._objects = [self.blocks]

    def cast(self, origins, directions, curvature: float = 0.0,
             clearance: float = 0.0) -> np.ndarray:
        """Nearest hits of rays origin + t direction (t > 0) on the mesh.

        origins, directions : (n, 3) float64 world coordinates (any direction length;
        apparent space: the mesh's heights are lowered by curvature * D², D the
        horizontal distance to each ray's origin). clearance : metres; DEM vertices
        closer than it to a ray's origin horizontally are holes for that ray (the
        camera's own ground, Camera.clearance). Returns (n, 4) float64 world x, y, z
        (TRUE height), t; NaN rows where the ray meets no triangle.
        """
        o = np.asarray(origins, dtype=float).reshape(-1, 3) - self.scene.origin
        d = np.asarray(directions, dtype=float).reshape(-1, 3)
        n = len(o)
        out = np.full((n, 4), np.nan)
        if n == 0:
            return out
        packed = np.zeros((n, 2, 4))
        packed[:, 0, :3], packed[:, 1, :3] = o, d
        ctx, prog, scene = self.ctx, self.prog, self.scene
        scene.set_grid_uniforms(prog)
        prog["world_origin"].value = tuple(float(x) for x in scene.origin)
        prog["curv"].value = float(curvature)
        prog["mesh_clearance"].value = float(clearance)
        prog["block_shift"].value = BLOCK_SHIFT
        scene.heights.use(0)
        self.blocks.use(1)
        prog["heights"].value = 0
        prog["block_max"].value = 1
        chunk = MAX_SSBO_BYTES // 64
        for c0 in range(0, n, chunk):
            m = min(chunk, n - c0)
            rays = ctx.buffer(np.ascontiguousarray(packed[c0:c0 + m]).tobytes())
            res = ctx.buffer(reserve=32 * m)
            try:
                res.bind_to_storage_buffer(0)
                rays.bind_to_storage_buffer(1)
                prog["ray_count"].value = m
                prog.run((m + 63) // 64)
                out[c0:c0 + m] = np.frombuffer(res.read(), dtype=np.float64).reshape(m, 4)
            finally:
                rays.release()
                res.release()
        return out


def camera_rays(camera, uv, frame: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(origins (n, 3), directions (n, 3)) of photo positions uv (n, 2) of ``camera``:
    NaN directions past the fold of the distortion, and outside the frame when
    ``frame``."""
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    d = camera.rays(uv)
    if frame:
        d[~camera.in_frame(uv)] = np.nan
    return np.broadcast_to(camera.center, d.shape), d
