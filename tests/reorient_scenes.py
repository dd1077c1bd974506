"""Time-lapse frames of a turned webcam, made independently of glmono's renderer.

:func:`ray_cast_frame` renders the demo relief with its land-cover texture by Embree
(tests/scenes.py: the same triangulation, float64-refined hits), 2 x 2 supersampled,
rays from OpenCV's undistortPoints (not glmono's undistortion). :func:`warp_frame` turns
a real photo by a rotation through OpenCV's camera model: each frame pixel's ray, turned
back into the reference camera, is projected by cv2.projectPoints and sampled there.
:func:`change_appearance` adds what changes between webcam frames.
"""

from __future__ import annotations

import math

import numpy as np

from glmono.camera import Camera


def turned(camera: Camera, dpan: float, dtilt: float, droll: float) -> Camera:
    """The camera with its pan, tilt and roll changed by the given degrees."""
    return camera.replace(pan=camera.pan + dpan, tilt=camera.tilt + dtilt,
                          roll=camera.roll + droll)


def relative_rotation(ref: Camera, frame: Camera) -> np.ndarray:
    """Q with x_cam,frame = Q x_cam,ref."""
    return frame.R @ ref.R.T


def angle_between_deg(Qa: np.ndarray, Qb: np.ndarray) -> float:
    """The angle of the rotation Qa Qbᵀ in degrees."""
    c = (np.trace(Qa @ Qb.T) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def _cv_rays(camera: Camera, uv: np.ndarray) -> np.ndarray:
    """Pixels (n, 2) -> undistorted camera-frame directions (n, 3) by OpenCV."""
    import cv2

    dist = np.array([camera.k1, camera.k2, camera.p1, camera.p2, camera.k3])
    pts = uv.reshape(-1, 1, 2).astype(np.float64)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4
        xn = cv2.undistortPointsIter(pts, camera.K, dist, None, None, crit)
    else:  # OpenCV 5: the criteria are an argument of undistortPoints
        xn = cv2.undistortPoints(pts, camera.K, dist, criteria=crit)
    xn = xn.reshape(-1, 2)
    return np.column_stack([xn, np.ones(len(xn))])


def ray_cast_frame(camera: Camera, terrain, texture, cloud=None, ss: int = 2,
                   mesh=None) -> np.ndarray:
    """(H, W, 3) float 0..255: the terrain seen by ``camera``, Embree ray casting.

    texture : (rgb (rows, cols, 3), x0, y0, cell) a north-up colour grid draped on the
        terrain (bilinear). cloud : (u, v, radius) a white cloud in the sky, or None.
    mesh : scenes.embree_mesh(camera, terrain) when already built (it depends on the
        camera's position only).
    """
    from scenes import embree_hits, embree_mesh
    from scipy.ndimage import map_coordinates

    W, H = camera.image_size
    off = (np.arange(ss) + 0.5) / ss - 0.5
    vv, uu = np.meshgrid(np.arange(H * ss) / ss + off[0], np.arange(W * ss) / ss + off[0],
                         indexing="ij")
    uv = np.column_stack([uu.ravel(), vv.ravel()])
    d_cam = _cv_rays(camera, uv)
    d = d_cam @ camera.R
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    scene, rel, faces = mesh or embree_mesh(camera, terrain)
    hit, p = embree_hits(scene, rel, faces, np.zeros_like(d), d)
    rgb, x0, y0, cell = texture
    X = p[:, 0] + camera.center[0]
    Y = p[:, 1] + camera.center[1]
    col = (X - x0) / cell - 0.5
    row = (y0 - Y) / cell - 0.5
    out = np.empty((len(uv), 3))
    t = np.clip(uv[:, 1] / H, 0, 1)[:, None]
    out[:] = np.array([90, 140, 215.0]) * (1 - t) + np.array([190, 210, 235.0]) * t
    if cloud is not None:
        cu, cv_, cr = cloud
        r = np.hypot((uv[:, 0] - cu) / 1.8, uv[:, 1] - cv_) / cr
        wisp = 0.5 + 0.5 * np.sin(uv[:, 0] * 0.21) * np.cos(uv[:, 1] * 0.17)
        a = np.clip(1.2 - r, 0, 1)[:, None] * (0.7 + 0.3 * wisp[:, None])
        out = out * (1 - a) + 250.0 * a
    dist = np.linalg.norm(p, axis=1)
    haze = np.clip(dist / 15000.0, 0, 0.5)[:, None]
    colours = np.stack([map_coordinates(rgb[..., k], [row, col], order=1, mode="nearest")
                        for k in range(3)], axis=1)
    out[hit] = colours * (1 - haze) + np.array([200, 215, 235.0]) * haze
    return out.reshape(H, ss, W, ss, 3).mean(axis=(1, 3)) if ss > 1 else \
        out.reshape(H, W, 3)


#: points per cv2.projectPoints call in warp_frame
PROJECT_CHUNK = 65536


def warp_frame(image: np.ndarray, ref: Camera, frame: Camera) -> np.ndarray:
    """The reference photo as the turned ``frame`` camera sees it (same centre and lens):
    float (H, W, bands), bilinear (cv2.remap), 0 where the frame sees beyond the photo."""
    import cv2

    W, H = frame.image_size
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float64)
    uv = np.column_stack([uu.ravel(), vv.ravel()])
    d_frame = _cv_rays(frame, uv)
    d_ref = d_frame @ relative_rotation(ref, frame)  # Qᵀ applied to row vectors
    dist = np.array([ref.k1, ref.k2, ref.p1, ref.p2, ref.k3])
    # in chunks: OpenCV 5's projectPoints on a whole frame's 2 M points took 5.4 s, in
    # 65,536-point chunks 1.1 s, the same values bit for bit
    src = np.concatenate([cv2.projectPoints(d_ref[i:i + PROJECT_CHUNK].reshape(-1, 1, 3),
                                            np.zeros(3), np.zeros(3), ref.K, dist)[0]
                          for i in range(0, len(d_ref), PROJECT_CHUNK)])
    src = src.reshape(H, W, 2).astype(np.float32)
    img = image.astype(np.float32)
    out = cv2.remap(img, src[..., 0], src[..., 1], cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out.reshape(img.shape)


def change_appearance(img: np.ndarray, rng, gain=1.0, bias=0.0, gamma=1.0,
                      cast=(1.0, 1.0, 1.0), noise=0.0) -> np.ndarray:
    """(H, W, 3) uint8: gain, bias, gamma, a colour cast and Gaussian noise applied."""
    a = np.clip(img / 255.0, 0, 1) ** gamma * 255.0
    a = a * gain + bias
    a = a * np.asarray(cast)[None, None, :]
    a = a + rng.normal(0.0, noise, a.shape) if noise else a
    return np.clip(np.round(a), 0, 255).astype(np.uint8)


def fog(img: np.ndarray, rng, density: float = 0.97) -> np.ndarray:
    """(H, W, 3) uint8: the view behind a thick fog (grey, a little noise)."""
    a = img * (1 - density) + 215.0 * density + rng.normal(0, 1.5, img.shape)
    return np.clip(np.round(a), 0, 255).astype(np.uint8)
