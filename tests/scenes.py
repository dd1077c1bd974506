"""Synthetic scenes with known answers, and an independent exact ray caster.

The reference ray caster uses Embree (embreex) on the same triangulation as glmono
(Terrain.mesh), in apparent (curvature-corrected) coordinates relative to the camera,
then refines each hit in float64 on the triangle Embree reports — the pipeline a careful
user would write without glmono.
"""

from __future__ import annotations

import numpy as np
from pyproj import CRS

from glmono.camera import Camera
from glmono.terrain import Terrain

UTM32 = CRS.from_epsg(32632)
X0, Y0 = 419000.0, 6719000.0  # UTM-sized coordinates (precision test built in)


def grid(rows, cols, cell, func, x0=X0, y0=Y0) -> Terrain:
    """A terrain whose heights are func(x, y) at the cell centres."""
    xs = x0 + (np.arange(cols) + 0.5) * cell
    ys = y0 - (np.arange(rows) + 0.5) * cell
    X, Y = np.meshgrid(xs, ys)
    return Terrain(np.asarray(func(X, Y), dtype=float), x0, y0, cell, cell, UTM32, "synthetic")


def hills(rows=300, cols=300, cell=5.0) -> Terrain:
    """Rolling hills, a ridge and a steep cliff (occlusion), in UTM coordinates."""
    def f(x, y):
        a, b = (x - X0) / (cols * cell), (Y0 - y) / (rows * cell)
        z = 1000 + 80 * np.sin(6 * a) * np.cos(5 * b) + 40 * np.sin(17 * a + 3 * b)
        z += 150 * np.exp(-((b - 0.55) / 0.04) ** 2)  # an east-west ridge
        z += np.where(a > 0.7, 60.0, 0.0)  # a cliff
        return z
    return grid(rows, cols, cell, f)


def hills_camera(**kw) -> Camera:
    base = dict(image_size=(480, 320), position=(X0 + 750.0, Y0 - 100.0, 1250.0),
                pan=175.0, tilt=-12.0, roll=2.0, f=380.0, k1=-0.25, k2=0.06, p1=8e-4,
                p2=-4e-4, k3=0.0, curvature=True, crs="EPSG:32632")
    base.update(kw)
    return Camera(**base)


def embree_mesh(camera: Camera, terrain: Terrain, clearance: float = 0.0):
    """(scene, rel, faces): an Embree scene of the terrain's triangles with the APPARENT
    heights seen from ``camera``, relative to camera.center (rel (n, 3) float64; Embree
    holds them in float32). clearance : triangles with a vertex closer than this to the
    camera horizontally are left out (the camera's own ground)."""
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh

    verts, faces, _ = terrain.mesh()
    rel = verts - camera.center
    if clearance > 0:
        near = np.hypot(rel[:, 0], rel[:, 1]) < clearance
        faces = faces[~near[faces].any(axis=1)]
    rel[:, 2] = camera.apparent_height(verts) - camera.center[2]
    scene = rtcs.EmbreeScene()
    TriangleMesh(scene, rel.astype(np.float32), faces.astype(np.int32))
    return scene, rel, faces


def embree_hits(scene, rel, faces, origins, dirs):
    """(hit (n,) bool, p (hit.sum(), 3) float64): the triangle Embree reports for each ray
    origin + t dir (relative coordinates, NaN dirs = no ray), refined by a float64 ray-plane
    intersection on it."""
    ok = np.all(np.isfinite(dirs), axis=1)
    d0 = np.where(ok[:, None], dirs, [0.0, 0.0, 1.0])
    prim = scene.run(origins.astype(np.float32), d0.astype(np.float32))
    hit = (prim >= 0) & ok
    tri = rel[faces[prim[hit]]]  # (m, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    t = (np.einsum("ij,ij->i", n, tri[:, 0] - origins[hit])
         / np.einsum("ij,ij->i", n, d0[hit]))
    return hit, origins[hit] + t[:, None] * d0[hit]


def reference_lut(camera: Camera, terrain: Terrain, uv=None,
                  clearance: float = 0.0) -> np.ndarray:
    """(n, 4) or (H, W, 4) x, y, z, depth by Embree + float64 refinement; NaN = no hit.
    clearance : as in :func:`embree_mesh`."""
    W, H = camera.image_size
    shape = None
    if uv is None:
        v, u = np.mgrid[0:H, 0:W]
        uv = np.stack([u.ravel(), v.ravel()], 1).astype(float)
        shape = (H, W, 4)
    scene, rel, faces = embree_mesh(camera, terrain, clearance)
    C = camera.center
    d = camera.rays(uv)
    hit, p = embree_hits(scene, rel, faces, np.zeros_like(d), d)
    out = np.full((len(uv), 4), np.nan)
    z_true = p[:, 2] + C[2] + camera.curvature_coefficient * (p[:, 0] ** 2 + p[:, 1] ** 2)
    depth = p @ camera.R[2]
    out[hit] = np.column_stack([p[:, 0] + C[0], p[:, 1] + C[1], z_true, depth])
    return out.reshape(shape) if shape else out


def summit(cell: float = 25.0, n: int = 200, under: float = 8.0, **kw):
    """(terrain, camera): a coarse DEM (``cell`` m) of a sharp summit (3000 m, flanks of
    60 deg near the top) over valleys at ~2000 m, ringed by mountains ~2 km out, and a
    camera ``under`` metres under the surface at the summit cell's centre, looking out
    over the valleys (the photochrom of issue 23)."""
    c = n // 2
    sx, sy = X0 + (c + 0.5) * cell, Y0 - (c + 0.5) * cell

    def f(x, y):
        r = np.hypot(x - sx, y - sy)
        return (2000 + 1000 * np.exp(-r / 600) + 700 * np.exp(-((r - 2000) / 400) ** 2)
                + 40 * np.sin((x - sx) / 300) * np.sin((y - sy) / 370))
    terrain = grid(n, n, cell, f)
    base = dict(image_size=(320, 200), position=(sx, sy, 3000.0 - under), pan=60.0,
                tilt=-10.0, roll=1.0, f=300.0, k1=-0.08, curvature=True, crs="EPSG:32632")
    base.update(kw)
    return terrain, Camera(**base)


def depth_edges(depth: np.ndarray, rel: float = 0.02) -> np.ndarray:
    """(H, W) bool: pixels within 1 px of a depth discontinuity or a hit/no-hit edge."""
    from scipy.ndimage import maximum_filter, minimum_filter

    filled = np.where(np.isfinite(depth), depth, 1e12)
    hi = maximum_filter(filled, size=3)
    lo = minimum_filter(filled, size=3)
    return (hi - lo) > rel * lo
