"""The camera's horizontal position from how the photo shows the ground near it.

When the position is a few metres off, the skyline and the far terrain hardly say so (5 m
at 2 km is 0.14°), and a synthetic view matched by SIFT finds its matches out there. The
ground near the camera fills the lower frame and moves most (on the bench scenes the
median terrain pixel is 13–17 m from the camera: 0.2 m of position is about 6 px at 800
px wide), but a land cover of metres-sized cells shows it as broad smooth patches,
shading and the brow where it ends against the far terrain: no corners for SIFT, yet
the whole near view lines up only from the right place.

:func:`scan_position` scores candidate positions by that: each candidate camera keeps
the far field where the current camera puts it (its rotation refitted to the far
terrain's pixels: far points do not move with the position, so the orientation the
skyline and the far matches gave stays right), the synthetic view is rendered there at a
reduced size, and its normalised cross-correlation with the photo over the near terrain
(the pixels nearer than :data:`NEAR_M` that the current camera sees) is the score. The
scan is coarse to fine: a 3 × 3 grid about the best position so far, the quadratic
through its scores, the grid step halved each level (:data:`STEPS_SIGMAS` of the
position sigma, down to :data:`MIN_STEP_M`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from .camera import Camera, angles_from_rotation
from .terrain import Terrain

log = logging.getLogger("glmono")

#: the terrain nearer than this (m) is what the score compares
NEAR_M = 300.0
#: the near terrain must fill at least this share of the frame for a scan
MIN_NEAR_SHARE = 0.05
#: and lie at most this far (m, its median) from the camera: there a metre of position
#: turns it by 0.57°; farther, what the photo and the synthetic view differ in besides
#: the position (shading, haze, the lens terms the skyline fit holds) moves the
#: correlation's peak by more than the position does. The demo scene (glmono demo: the
#: near view 223-300 m away, principal point 6 px off the centre, k2 0.03), given its
#: true position, was scanned 2.5 m off it (0.55 px median over the terrain, pan 1.8°
#: off; 0.13 px without the scan); the register tests' scenes have theirs 12-30 m away.
NEAR_MEDIAN_MAX_M = 100.0
#: the synthetic views are rendered at about this width (px)
SCAN_WIDTH = 400
#: grid steps: these multiples of the position sigma, those of at least MIN_STEP_M (m)
STEPS_SIGMAS = (0.4, 0.2, 0.1, 0.05)
MIN_STEP_M = 0.5
#: the height steps: this share of the horizontal ones
HEIGHT_STEP = 0.5
#: far-field pixels the orientation of each candidate is refitted to
FAR_POINTS = 3000


@dataclass(frozen=True)
class PositionScan:
    """What :func:`scan_position` found.

    camera : the best candidate camera (full size; its rotation refitted to keep the far
    field). start_score, score : the correlation (in [-1, 1]) at the starting camera and
    at the best candidate. moved_m : distance (m) from the start.
    evaluations : synthetic views rendered. steps : the grid steps (m).
    probe_scores : the scores at the ``probe`` positions given to :func:`scan_position`.
    """

    camera: Camera
    start_score: float
    score: float
    moved_m: float
    evaluations: int
    steps: tuple
    probe_scores: tuple = ()

    @property
    def dissimilarity_ratio(self) -> float:
        """(1 - start score) / (1 - best score): how much better the best candidate
        explains the near view than the start (1 = no better)."""
        return (1.0 - self.start_score) / max(1.0 - self.score, 1e-9)


def scaled_camera(camera: Camera, k: float) -> Camera:
    """``camera`` for its image scaled down by ``k`` (size // k; focal lengths / k;
    the principal point in the smaller pixel grid, centres of pixels kept)."""
    W, H = camera.image_size
    return camera.replace(image_size=(int(W // k), int(H // k)), f=camera.f / k,
                          fy=None if camera.fy is None else camera.fy / k,
                          cx=(camera.cx + 0.5) / k - 0.5, cy=(camera.cy + 0.5) / k - 0.5)


def reoriented(camera: Camera, position, uv: np.ndarray, xyz: np.ndarray) -> Camera:
    """``camera`` moved to ``position`` (x, y, z) with the rotation that brings the world
    points ``xyz`` (n, 3, true heights) closest to the pixels ``uv`` (n, 2) in direction
    (Wahba's problem, solved by SVD; the lens is kept)."""
    P = np.asarray(position, dtype=float)
    moved = camera.replace(position=tuple(map(float, P)))
    xn, yn = camera.normalized_rays(uv)
    b = np.column_stack([xn, yn, np.ones_like(xn)])
    app = np.column_stack([xyz[:, :2], moved.apparent_height(xyz)]) - P
    ok = np.all(np.isfinite(b), axis=1) & np.all(np.isfinite(app), axis=1)
    b = b[ok] / np.linalg.norm(b[ok], axis=1, keepdims=True)
    r = app[ok] / np.linalg.norm(app[ok], axis=1, keepdims=True)
    U, _, Vt = np.linalg.svd(b.T @ r)
    R = U @ np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)))]) @ Vt
    pan, tilt, roll = angles_from_rotation(R)
    return moved.replace(pan=pan, tilt=tilt, roll=roll)


def _quadratic_peak(offsets: np.ndarray, scores: np.ndarray):
    """The maximum (3,) of the quadratic fitted to ``scores`` (n,) at ``offsets`` (n, 3)
    that vary in x and y (a surface) or in z only (a parabola); None when it is not
    concave."""
    if np.ptp(offsets[:, 0]) == 0 and np.ptp(offsets[:, 1]) == 0:
        z = offsets[:, 2]
        c = np.polyfit(z, scores, 2)
        return None if c[0] >= 0 else np.array([0.0, 0.0, -c[1] / (2 * c[0])])
    x, y = offsets[:, 0], offsets[:, 1]
    A = np.column_stack([np.ones_like(x), x, y, x * x, x * y, y * y])
    c = np.linalg.lstsq(A, scores, rcond=None)[0]
    hess = np.array([[2 * c[3], c[4]], [c[4], 2 * c[5]]])
    if np.linalg.eigvalsh(hess).max() >= 0:
        return None
    return np.append(np.linalg.solve(hess, -c[1:3]), 0.0)


def scan_position(camera: Camera, terrain: Terrain, photo_rgb: np.ndarray, *,
                  sigma_m: float, scene=None, drape_path=None,
                  mask: np.ndarray | None = None,
                  settled_m: float = 0.0, start=None, probe=None) -> PositionScan | None:
    """Scan the position about ``camera``'s (see the module docstring): at each grid
    step a horizontal 3 x 3 grid, then three heights.

    photo_rgb : (H, W, 3) uint8 photo; sigma_m : the position prior's sigma (m), which
    sets the grid steps; drape_path : what colours the synthetic view (an orthophoto,
    or a list; None: the DEM's hillshade); mask : (H, W) bool photo pixels to ignore.
    start : the position (x, y, z) to scan about (default ``camera``'s), the camera
    reoriented there to keep its far field. settled_m : when the coarsest level moves
    the camera less than this (m), the scan stops there (the start already fits the
    near view). probe : positions (n, 3) also scored, not searched (a benchmark's true
    position: a miss that scores below it is the search's, one above it the score's);
    their scores in :attr:`PositionScan.probe_scores`. Returns None when too little
    near terrain is in view to score (under :data:`MIN_NEAR_SHARE` of the frame, or
    its median farther than :data:`NEAR_MEDIAN_MAX_M`).
    """
    import cv2

    from .lookup import compute_lut
    from .register import _grey
    from .render import read_drape, synthetic_view

    k = max(1.0, camera.width / SCAN_WIDTH)
    small0 = scaled_camera(camera, k)
    w, h = small0.image_size
    lut0 = compute_lut(small0, terrain, scene=scene, warn_fold=False)
    dist = np.linalg.norm(lut0.xyz - camera.center, axis=-1)
    vv, uu = np.nonzero(lut0.hit & (dist >= NEAR_M))
    if len(uu) < 50:
        return None
    pick = np.linspace(0, len(uu) - 1, min(FAR_POINTS, len(uu))).round().astype(int)
    far_uv = (np.column_stack([uu[pick], vv[pick]]).astype(float) + 0.5) * k - 0.5
    far_xyz = lut0.xyz[vv[pick], uu[pick]]
    start = camera.center if start is None else np.asarray(start, dtype=float)
    if not np.array_equal(start, camera.center):
        camera = reoriented(camera, start, far_uv, far_xyz)
        lut0 = compute_lut(scaled_camera(camera, k), terrain, scene=scene, warn_fold=False)
        dist = np.linalg.norm(lut0.xyz - start, axis=-1)
    # the near terrain the camera at the start sees
    region = lut0.hit & (dist < NEAR_M)
    region = cv2.erode(region.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    photo = cv2.resize(_grey(photo_rgb).astype(np.float32), (w, h),
                       interpolation=cv2.INTER_AREA)
    if mask is not None:
        small_mask = cv2.resize(np.asarray(mask, np.uint8), (w, h),
                                interpolation=cv2.INTER_NEAREST) > 0
        region &= ~small_mask
    if region.mean() < MIN_NEAR_SHARE:
        return None
    near_median = float(np.median(dist[region]))
    log.info("position scan: near view %.1f %% of the frame, median %.0f m away",
             100 * region.mean(), near_median)
    if near_median > NEAR_MEDIAN_MAX_M:
        return None

    def similarity(cam: Camera) -> float:
        """The correlation of ``cam``'s synthetic view with the photo over the near
        terrain that both see."""
        lut = compute_lut(scaled_camera(cam, k), terrain, scene=scene, warn_fold=False)
        drape = read_drape(drape_path, lut, terrain.crs_wkt()) if drape_path else None
        syn = _grey(synthetic_view(lut, terrain, drape=drape, edges=False))
        m = region & lut.hit
        a = photo[m] - photo[m].mean()
        b = syn[m].astype(np.float32) - float(syn[m].mean())
        den = math.sqrt(float((a * a).sum()) * float((b * b).sum()))
        return float((a * b).sum() / den) if den > 0 else -1.0

    def ground(x, y) -> float:
        z = float(terrain.height_at(np.array([x]), np.array([y]))[0])
        return z if math.isfinite(z) else float(start[2])

    # a horizontal move keeps the height above the ground: the near view depends on that
    # far more than on the height itself (at 3 m above the ground, 0.5 m of height tilts
    # the ground 15 m away by 2°); the third offset changes it
    above = float(start[2]) - ground(start[0], start[1])
    cache: dict[tuple, tuple[float, Camera]] = {}

    def at(offset) -> tuple[float, Camera]:
        """(correlation, camera) at ``offset`` (dx, dy, dh) m from the start."""
        key = tuple(round(float(o), 4) for o in offset)
        if key not in cache:
            x, y = start[0] + key[0], start[1] + key[1]
            cam = reoriented(camera, (x, y, ground(x, y) + above + key[2]), far_uv,
                             far_xyz)
            cache[key] = (similarity(cam), cam)
        return cache[key]

    def offset_of(p) -> np.ndarray:
        """The offset (dx, dy, dh) of the world position ``p`` (x, y, z)."""
        p = np.asarray(p, dtype=float)
        return np.array([p[0] - start[0], p[1] - start[1],
                         p[2] - ground(p[0], p[1]) - above])

    start_score = at((0.0, 0.0, 0.0))[0]
    best = np.zeros(3)
    steps = tuple(s * sigma_m for s in STEPS_SIGMAS if s * sigma_m >= MIN_STEP_M)
    plane = np.array([(i, j, 0) for i in (-1, 0, 1) for j in (-1, 0, 1)], float)
    for step in steps:
        # the horizontal grid, then the height through the best of it
        for grid in (plane * step, np.array([[0, 0, -1], [0, 0, 0], [0, 0, 1.0]])
                     * step * HEIGHT_STEP):
            scores = np.array([at(best + g)[0] for g in grid])
            top = grid[int(np.argmax(scores))]
            peak = _quadratic_peak(grid, scores)
            if peak is not None and np.abs(peak).max() <= np.abs(grid).max() and \
                    at(best + peak)[0] > scores.max():
                top = peak
            best = best + top
        if step == steps[0] and np.linalg.norm(best) < settled_m:
            break
    score, cam = at(best)
    evaluations = len(cache)
    probe_scores = tuple(at(offset_of(p))[0] for p in (() if probe is None else probe))
    log.info("position scan: %d synthetic views; the near view correlates %.4f at "
             "(%.2f, %.2f, %.2f) m from the start (%.4f there)", evaluations, score, *best,
             start_score)
    return PositionScan(camera=cam, start_score=start_score, score=score,
                        moved_m=float(np.linalg.norm(best)), evaluations=evaluations,
                        steps=steps, probe_scores=probe_scores)
