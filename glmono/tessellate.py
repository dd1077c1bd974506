"""Large triangles seen from a camera, cut into pieces that are small in the photo.

A rasteriser draws a triangle between the images of its three vertices with straight
edges and interpolates 1 / z linearly in the image: right for a pinhole, but under lens
distortion the image of a large triangle is curved and its depth is not projective, so a
DEM cell right in front of the camera, spanning much of the frame, comes out misplaced
and tens of percent too near. Cut into pieces a few pixels across, each piece is drawn
as the distorted image of a small planar patch, exact to a fraction of a pixel. Triangles
that cross the camera's plane are clipped there first, in the camera frame (after the
nonlinear projection, clipping in the GL pipeline is wrong).

All float64 numpy; the depth map (gl/topdown.py) draws the pieces with GL.
"""

from __future__ import annotations

import numpy as np

from .camera import Camera

#: largest side of a piece in the photo (pixels)
PIECE_PX = 32.0
#: most pieces in all
MAX_PIECES = 4_000_000


def image_points(camera: Camera, pc: np.ndarray, r_lim: float) -> np.ndarray:
    """Pixels (n, 2) of camera-frame points pc (n, 3) with z > 0: the exact model inside
    undistorted radius r_lim, its linear continuation beyond (shaders/camera.glsl,
    cam_image_h), so far-off points never fold back into the frame."""
    x, y = pc[:, 0] / pc[:, 2], pc[:, 1] / pc[:, 2]
    r = np.hypot(x, y)
    xd, yd = camera.distort(x, y)
    beyond = r >= r_lim
    if beyond.any():
        k1, k2, k3 = camera.k1, camera.k2, camera.k3
        rl2 = r_lim * r_lim
        slope = 1.0 + rl2 * (3.0 * k1 + rl2 * (5.0 * k2 + rl2 * 7.0 * k3))
        rb = np.where(r[beyond] > 0, r[beyond], 1.0)
        dx, dy = np.where(r[beyond] > 0, x[beyond] / rb, 1.0), y[beyond] / rb
        ox, oy = camera.distort(dx * r_lim, dy * r_lim)
        xd[beyond] = slope * x[beyond] + ox - dx * slope * r_lim
        yd[beyond] = slope * y[beyond] + oy - dy * slope * r_lim
    return np.column_stack([camera.f * xd + camera.cx, camera.focal_y * yd + camera.cy])


def clip_near(tris: np.ndarray, near: float) -> np.ndarray:
    """Triangles (n, 3, 3) of camera-frame points clipped by the plane z = near: the
    parts in front, as (m, 3, 3) triangles (orientation kept)."""
    front = tris[..., 2] > near
    k = front.sum(axis=1)
    out = [tris[k == 3]]
    for count in (1, 2):
        t, f = tris[k == count], front[k == count]
        if not len(t):
            continue
        # rotate each triangle so that its odd vertex (the one in front when count is 1,
        # behind when 2) comes first
        odd = np.argmax(f if count == 1 else ~f, axis=1)
        idx = (odd[:, None] + np.arange(3)[None, :]) % 3
        t = np.take_along_axis(t, idx[..., None], axis=1)
        a, b, c = t[:, 0], t[:, 1], t[:, 2]
        ab = a + (b - a) * ((near - a[:, 2]) / (b[:, 2] - a[:, 2]))[:, None]
        ac = a + (c - a) * ((near - a[:, 2]) / (c[:, 2] - a[:, 2]))[:, None]
        if count == 1:
            out.append(np.stack([a, ab, ac], axis=1))
        else:
            out += [np.stack([ab, b, c], axis=1), np.stack([ab, c, ac], axis=1)]
    return np.concatenate(out) if out else tris[:0]


def tessellate(camera: Camera, tris: np.ndarray, near: float, r_lim: float,
               origin: tuple[float, float] = (0.0, 0.0),
               size: tuple[float, float] = (np.inf, np.inf)) -> np.ndarray:
    """Triangles (n, 3, 3) of camera-frame points → pieces (m, 3, 3) of (u - origin_u +
    0.5, v - origin_v + 0.5, z_cam): image positions in the texel coordinates of a tile
    of ``size`` texels whose texel (0, 0) is photo pixel ``origin``.

    The triangles are clipped by the plane z = near, then halved along their edges
    (four pieces each, in the camera frame: exact) until each piece is at most PIECE_PX
    pixels a side; pieces whose image lies off the tile (with a margin of a tenth of
    their size and 2 px) are dropped as soon as they are found, so the work follows what
    the tile shows. Once splitting once more would pass MAX_PIECES, the pieces still too
    large are kept as they are.
    """
    tris = clip_near(np.asarray(tris, dtype=float), near)
    w, h = size
    off = np.asarray(origin, dtype=float) - 0.5
    done = []
    while len(tris):
        img = image_points(camera, tris.reshape(-1, 3), r_lim).reshape(-1, 3, 2) - off
        lo, hi = img.min(axis=1), img.max(axis=1)
        side = np.max(np.linalg.norm(img - np.roll(img, 1, axis=1), axis=2), axis=1)
        margin = 0.1 * np.nan_to_num(side, nan=np.inf) + 2.0
        on_tile = ((hi[:, 0] + margin >= 0) & (lo[:, 0] - margin <= w)
                   & (hi[:, 1] + margin >= 0) & (lo[:, 1] - margin <= h)
                   & np.isfinite(side))
        small = on_tile & (side <= PIECE_PX)
        done.append(np.concatenate([img[small], tris[small][..., 2:]], axis=2))
        big = tris[on_tile & ~small]
        if sum(len(d) for d in done) + 4 * len(big) > MAX_PIECES:
            done.append(np.concatenate([img[on_tile & ~small], big[..., 2:]], axis=2))
            break
        a, b, c = big[:, 0], big[:, 1], big[:, 2]
        ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
        tris = np.concatenate([np.stack(t, axis=1) for t in
                               ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
    return np.concatenate(done) if done else np.zeros((0, 3, 3))
