"""Automatic registration: the camera from a photo, a DEM and a rough position (no GCPs).

Stages (each measured in ``Registration.timings``):

1. **Skyline** of the photo (:mod:`glmono.skyline`).
2. **Panorama**: the DEM's skyline all round the position, rendered once
   (:mod:`glmono.panorama`).
3. **Search**: every heading (pan step :data:`PAN_STEP`), focal length (the ``fov``
   range in steps of :data:`F_RATIO`), tilt and roll hypothesis maps the photo's skyline
   points to directions and compares their elevations with the panorama's: a truncated
   quadratic score S in [0, 1] (1 = every point within the tolerance). The tilt is
   solved per heading (median elevation offset) around a coarse grid. The best few
   headings are refined by least squares on the same angles. The heading score curve is
   the best S for each heading; the **ambiguity** is the best S at least
   :data:`AMBIGUITY_SEPARATION_DEG` away from the chosen heading over the chosen S;
   above :data:`AMBIGUITY_SKYLINE_ONLY` it is measured again after the skyline fit
   (stage 4) of the chosen heading and of the best runner-ups (:func:`_second_look`).
4. **Skyline fit**: the DEM's silhouette is rendered at the candidate camera, its points
   (3-D) are fitted to the photo's skyline by robust least squares on pan, tilt, roll,
   f, k1 and the position (a weighted prior of ``position_sigma``), twice.
5. **Automatic GCPs**: a synthetic view at that camera (hillshade, or ``drape`` the
   ``--ortho`` image) is matched with the photo by SIFT (ratio test); matched synthetic
   pixels become 3-D points through the exact lookup, so photo pixel + world point = a
   GCP, whatever the parallax; a RANSAC on the camera model (the current lens, any pose:
   :func:`consistent_matches`) keeps those one camera agrees with.
6. **Calibration** of as many parameters as the GCPs support
   (:func:`glmono.calibrate.calibrate`, robust, position prior), from the skyline camera;
   kept only if it does not spoil the skyline fit.

A photo is refused (:class:`~glmono.errors.RegistrationError`, one line saying why and
what to give) when it shows too little sky, when its skyline is too short or flat to fix
a heading, when a second heading fits nearly as well (ambiguity above
:data:`AMBIGUITY_LIMIT`), when the best skyline fit leaves most of the skyline
unmatched, or when no automatic GCP confirms the skyline camera and a heading candidate
near it fits the skyline better (:func:`_near_rival`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from .api import require_camera, require_path
from .calibrate import CalibrationResult, calibrate, fold_penalty
from .camera import DEFAULT_REFRACTION, Camera, rotation_from_angles
from .errors import CalibrationError, GcpError, RegistrationError
from .gcps import GcpTable, independent_rows
from .panorama import Panorama, render_panorama
from .print_mask import PrintMask, detect_print_mask
from .progress import report
from .register_sigma import registration_sigma, skyline_sigma
from .skyline import Skyline, detect_skyline
from .terrain import Terrain

log = logging.getLogger("glmono")

#: default horizontal field-of-view search range (degrees)
FOV_RANGE_DEG = (15.0, 110.0)
#: search steps: heading (deg), focal length ratio, tilt grid (deg), roll grid (deg)
PAN_STEP = 1.0
F_RATIO = 1.08
TILT_STEP = 6.0
TILT_GRID = np.arange(-60.0, 60.1, TILT_STEP)
ROLL_GRID = np.arange(-6.0, 6.1, 1.5)
#: radial distortion k1 hypotheses of the search (barrel lenses of webcams reach -0.35)
K1_GRID = (0.0, -0.15, -0.3)
#: truncation of the search score (fraction of the photo width) and of the refined
#: score (pixels, at least; or FINE_TOL of the width)
COARSE_TOL = 0.012
FINE_TOL_PX = 4.0
FINE_TOL = 0.004
#: skyline points used by the search
SEARCH_POINTS = 120
#: heading candidates: local maxima of the heading curve (this many, this far apart, deg)
CANDIDATES = 10
CANDIDATE_SEPARATION = 3.0
#: refusals
MIN_COVERAGE = 0.3
MIN_RELIEF_PX = 4.0
AMBIGUITY_SEPARATION_DEG = 10.0
AMBIGUITY_LIMIT = 0.75
#: the stricter limit for a camera that no automatic GCPs confirm (skyline alone); the
#: search at roll steps of 1.5° finds better runner-ups than at 3° (Finse: the same
#: camera, its ambiguity 0.54 then and 0.60 now)
AMBIGUITY_SKYLINE_ONLY = 0.65
MIN_SKYLINE_SCORE = 0.75
#: cells next to the camera that reach its height are left out (see clear_around)
CLEAR_CELLS = 3
CLEAR_MIN_M = 12.0
CLEAR_BELOW_M = 0.5
#: automatic GCPs
MAX_GCPS = 150
#: relief matches kept as automatic GCPs, as a multiple of ``max_gcps``: their patches
#: overlap (GcpTable.patch_px, :func:`glmono.gcps.independent_rows`), so all of them are kept
#: up to about as many independent ones as ``max_gcps`` (on the Finse webcam 155-170
#: consistent matches, ~40 independent; thinned to one per 117 px cell, ~40 of them,
#: the registrations scattered 7.5-12.6 px RMS on the 45 surveyed GCPs under changes of
#: the prior that should not matter, with all of them 5.85-8.70 px;
#: benchmarks/bench_register_finse.py --perturb)
RELIEF_GCPS_PER_MAX = 4
SIFT_FEATURES = 6000
RATIO_TEST = 0.8
RANSAC_PX = 6.0
#: matches farther apart than this share of the photo width (synthetic view to photo)
#: are dropped before the RANSAC
SEARCH_WINDOW = 0.08
EDGE_MARGIN_PX = 4
#: sigma (px) of an automatic GCP from relief matching (half-resolution patches)
RELIEF_SIGMA_PX = 3.0
#: and in quadrature this share of a DEM cell in the world, seen at the GCP's
#: distance (see relief_sigma_px)
RELIEF_CELL_SIGMA = 0.5
#: the GcpTable.source of automatic GCPs from relief matching
RELIEF_SOURCE = "automatic GCPs (relief matching)"
#: prior on k1 in the skyline fit (the skyline alone hardly separates it from relief)
K1_PRIOR_SIGMA = 0.1
#: the skyline fit weights the skyline as this many independent points of this sigma
SKYLINE_EFFECTIVE_POINTS = 60
SKYLINE_SIGMA_PX = 1.5
#: chi-square (3 degrees of freedom, 1 %) that a free position must beat
POSITION_TEST_CHI2 = 11.34
#: each GCP's share of that test is capped at this (chi-square, 2 degrees of freedom, 1 %)
POSITION_CAP_CHI2 = 9.21
GCP_EFFECTIVE_COUNT = 10
#: rounds of matching + joint skyline/GCP fit, then of matching + calibration
MATCH_ROUNDS = 3
CALIBRATION_ROUNDS = 2
#: more rounds of matching + calibration (at most this many in all) while the GCPs move
#: the position (the test lets them) by POSITION_SETTLED_M (m) or more a round
CALIBRATION_ROUNDS_MAX = 5
POSITION_SETTLED_M = 0.3
#: the next round's synthetic view is rendered at the free fit's position when it lies
#: within this many position sigmas of the prior
PROBE_SIGMAS = 3.0
#: the calibration is kept when its skyline RMS is within this factor (+0.2 px) of the
#: joint fit's
JOINT_PREFERENCE = 1.1
JOINT_EFFECTIVE_GCPS = 30
JOINT_POSITION = ("z",)
#: the height scan (relief matching only, see _scan_height): offsets from the position
#: prior's height in its sigmas, then twice half the last step either side of the best
HEIGHT_SCAN_SIGMAS = (-2.0, -1.0, 0.0, 1.0, 2.0)
HEIGHT_SCAN_REFINE = 2
#: no scan under this position sigma (m): the prior holds the height closer than the
#: relief matches could tell (0.5 m at 100 m is 7 px, about their RANSAC tolerance)
HEIGHT_SCAN_MIN_SIGMA_M = 0.5
#: a scanned height replaces the prior's only with this many times its support
HEIGHT_SCAN_GAIN = 1.2
#: the least leave-one-out gain (standard errors) for which a calibration on automatic
#: GCPs frees a lens group (glmono.calibrate's ``min_gain_se``; registration's rounds and
#: the web app's Calibrate while its table holds them): they are dense matches whose
#: errors are not independent. Without it a registration freed the principal point on a
#: gain of 0.008 +- 0.009 (sigma units) where every GCP lay 1.6-3.5 km away and cy traded
#: with tilt (8 px, 1.7 deg): the near ground 0.89 px median off at 400 x 300, 0.07 px
#: with the margin (tests/test_register.py::test_the_position_scan_keeps_a_true_position;
#: which way that tie fell depended on the machine's floating point)
AUTO_GCP_MIN_GAIN_SE = 1.0
#: the position scan (SIFT matches only, see _adopt_position_scan): not under this
#: position sigma (m); adopted when it moves the camera this far (m) and lowers the near
#: view's dissimilarity this many times; then the prior's sigma (m) about it
POSITION_SCAN_MIN_SIGMA_M = 1.0
POSITION_SCAN_MIN_MOVE_M = 1.0
POSITION_SCAN_GAIN = 2.0
POSITION_SCAN_SIGMA_M = 2.0
#: the position scan runs only where the DEM's own surface at the prior is uncertain
#: (glmono.ground.GroundAtCamera.uncertainty: half the relief of the 3 x 3 cells round
#: it) by at most this (m): twice the scan's sigma; the near view it renders on a
#: coarser DEM is not the ground the photo shows (a sharp summit on a 25 m DEM, 14 m:
#: benchmarks/bench_register_summit.py)
POSITION_SCAN_MAX_GROUND_M = 2.0 * POSITION_SCAN_SIGMA_M
#: the parameters calibrated when glmono.calibrate's own choice fails
FALLBACK_FREE = ("x", "y", "z", "pan", "tilt", "roll", "f", "k1")


@dataclass(frozen=True)
class Registration:
    """Everything :func:`register_photo` found (the CLI's report draws it).

    result : the calibration result (camera with ``calibration.method`` = "register").
    skyline : the photo's detected skyline. dem_skyline_uv : (m, 2) the DEM's skyline
        rendered at the solution (photo px). heading_pan, heading_score : the heading
        score curve (degrees, S in [0, 1]). ambiguity : runner-up score / best score.
    skyline_rmse_px : RMS of the skyline residuals (photo minus DEM row, px) over the
        matched columns; skyline_match : fraction of the photo's skyline columns matched
        (within 3 FINE_TOL_PX). auto_gcps : the automatic GCPs (a GcpTable, maybe empty).
    timings : seconds per stage.
    """

    result: CalibrationResult
    skyline: Skyline
    dem_skyline_uv: np.ndarray
    heading_pan: np.ndarray
    heading_score: np.ndarray
    ambiguity: float
    runner_up_pan: float | None
    skyline_rmse_px: float
    skyline_match: float
    auto_gcps: GcpTable | None
    timings: dict = field(default_factory=dict)
    #: the frame, caption strips and text lines found by themselves (glmono.print_mask),
    #: or None
    print_mask: PrintMask | None = None


def _apart(a, b, deg: float = AMBIGUITY_SEPARATION_DEG):
    """Whether headings ``a`` and ``b`` (degrees; arrays broadcast) lie at least ``deg``
    apart round the circle."""
    return np.abs((np.subtract(a, b) + 180.0) % 360.0 - 180.0) >= deg


# ---------------------------------------------------------------------- search
def _photo_angles(norm: np.ndarray, tilt: float,
                  roll: float) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth (relative to pan 0) and elevation (deg) of the rays of undistorted
    normalized image coordinates (n, 2) for a camera at pan 0, ``tilt``, ``roll``."""
    d = np.column_stack([norm, np.ones(len(norm))])
    w = d @ rotation_from_angles(0.0, tilt, roll)  # R^T d for each row
    az = np.degrees(np.arctan2(w[:, 0], w[:, 1]))
    el = np.degrees(np.arctan2(w[:, 2], np.hypot(w[:, 0], w[:, 1])))
    return az, el


def _search(points, pano: Panorama, size, fov) -> tuple[np.ndarray, np.ndarray, dict]:
    """Coarse grid search. Returns the heading curve (pans, best S) and, per k1 of
    :data:`K1_GRID` and heading, the best (tilt, roll, f, k1) (``params``, (k, n, 4))
    and its S (``k1_best``, (k, n); -1 = none).

    Each hypothesis is a gather from the panorama (nearest azimuth sample: AZ_STEP is
    far below the tolerance), the tilt per heading the median elevation offset (by
    partition), and directions without a DEM skyline count as misses."""
    from .panorama import AZ_STEP

    W, H = size
    cx, cy = (W - 1) / 2.0, (H - 1) / 2.0
    f_lo, f_hi = _f_range(size, fov)
    n_f = max(2, int(math.ceil(math.log(f_hi / f_lo) / math.log(F_RATIO))) + 1)
    fs = np.geomspace(f_lo, f_hi, n_f)
    pans = np.arange(0.0, 360.0, PAN_STEP)
    best = np.full((len(K1_GRID), len(pans)), -1.0)
    params = np.zeros((len(K1_GRID), len(pans), 4))
    el_min, el_max = float(np.nanmin(pano.el)), float(np.nanmax(pano.el))
    # no skyline there: far below any photo direction, so a miss (not a NaN to carry)
    table = np.where(np.isfinite(pano.el), pano.el, -90.0)
    n_az = len(table)
    pan_idx = np.rint(pans / AZ_STEP).astype(np.int64)
    mid = len(points) // 2
    for f, (j, k1) in ((f, jk) for f in fs for jk in enumerate(K1_GRID)):
        inv_tol = 1.0 / math.degrees(COARSE_TOL * W / f)
        lens = Camera(image_size=size, position=(0.0, 0.0, 0.0), pan=0.0, tilt=0.0,
                      roll=0.0, f=f, k1=k1, curvature=False)
        norm = np.column_stack(lens.undistort((points[:, 0] - cx) / f,
                                              (points[:, 1] - cy) / f))
        if not np.isfinite(norm).all():  # the lens folds inside the frame
            continue
        for roll in ROLL_GRID:
            # tilts that can bring the photo's skyline to the panorama's elevations
            _, el0 = _photo_angles(norm, 0.0, roll)
            lo, hi = el_min - el0.max() - TILT_STEP, el_max - el0.min() + TILT_STEP
            for tilt in TILT_GRID[(TILT_GRID >= lo) & (TILT_GRID <= hi)]:
                az, el = _photo_angles(norm, tilt, roll)
                idx = np.rint(az / AZ_STEP).astype(np.int64)
                ref = table[(idx[None, :] + pan_idx[:, None]) % n_az]  # (pans, n)
                diff = ref - el[None, :]
                shift = np.partition(diff, mid, axis=1)[:, mid]
                ok = np.abs(shift) <= TILT_STEP / 2
                r = diff - shift[:, None]
                r *= inv_tol
                np.square(r, out=r)
                np.minimum(r, 1.0, out=r)
                s = np.where(ok, 1.0 - r.mean(axis=1), -1.0)
                better = s > best[j]
                best[j, better] = s[better]
                params[j, better] = np.column_stack([np.full(better.sum(), tilt)
                                                  + shift[better],
                                                  np.full(better.sum(), roll),
                                                  np.full(better.sum(), f),
                                                  np.full(better.sum(), k1)])
    return pans, best.max(axis=0), {"params": params, "k1_best": best}


def _f_range(size, fov) -> tuple[float, float]:
    """(f_lo, f_hi) in pixels for a horizontal field of view range (deg)."""
    W = size[0]
    return ((W / 2.0) / math.tan(math.radians(fov[1]) / 2.0),
            (W / 2.0) / math.tan(math.radians(fov[0]) / 2.0))


def _angle_residuals(points, pano: Panorama, size, p) -> np.ndarray:
    """Panorama minus photo skyline elevation (in px: radians x f) at the photo's skyline
    points (n, 2) for p = (pan, tilt, roll, f, k1); NaN where either is unknown."""
    cam = Camera(image_size=size, position=(0.0, 0.0, 0.0), pan=p[0], tilt=p[1],
                 roll=p[2], f=p[3], k1=p[4], curvature=False)
    d = cam.rays(points)
    az = np.degrees(np.arctan2(d[:, 0], d[:, 1]))
    el = np.degrees(np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1])))
    return (pano.elevation_at(az) - el) * math.radians(1.0) * p[3]


def _score(r: np.ndarray, tol_px: float) -> float:
    """Truncated quadratic score in [0, 1] of residuals r (px); NaN counts as a miss."""
    q = r / tol_px
    return float(np.mean(np.where(np.isfinite(q), 1.0 - np.minimum(q * q, 1.0), 0.0)))


def _refine_angles(points, pano: Panorama, size, fov, start, tols, rank_tol,
                   max_nfev: int = 60):
    """Least squares on (pan, tilt, roll, f) of the photo-skyline-to-panorama elevation
    residuals (px), robust (soft L1) at each tolerance of ``tols`` (px, coarse to fine)
    in turn, from ``start`` = (pan, tilt, roll, f, k1), k1 held at the search's value
    (freed, it slides along the valley it shares with f, tilt and the heading: 3° off
    on the Finse webcam); returns (pan, tilt, roll, f, k1) and the score S at
    ``rank_tol`` (px)."""
    from scipy.optimize import least_squares

    pan, tilt, roll, f, k1 = start
    f_lo, f_hi = _f_range(size, fov)
    lo = np.array([pan - 5.0, tilt - 10.0, roll - 10.0, f_lo])
    hi = np.array([pan + 5.0, tilt + 10.0, roll + 10.0, f_hi])
    p = np.clip(np.array([pan, tilt, roll, f]), lo + 1e-9, hi - 1e-9)
    for tol in tols:
        def resid(q, tol=tol):
            r = _angle_residuals(points, pano, size, np.append(q, k1))
            return np.where(np.isfinite(r), r, 2.0 * tol)

        p = least_squares(resid, p, loss="soft_l1", f_scale=tol, bounds=(lo, hi),
                          x_scale=np.array([0.1, 0.1, 0.1, 0.01 * f]),
                          max_nfev=max_nfev).x
    p = np.append(p, k1)
    return p, _score(_angle_residuals(points, pano, size, p), rank_tol)


def _refine_candidates(points, pano: Panorama, size, fov, pans, curve, params,
                       fine_tol: float, k1_best) -> list[tuple[float, np.ndarray]]:
    """The CANDIDATES best local maxima of the heading curve, refined
    (:func:`_refine_angles`) and sorted best first: [(S at ``fine_tol``,
    (pan, tilt, roll, f, k1)), ...]. Each candidate is refined at the coarse tolerance
    from the search's best start for every k1 (``params``, ``k1_best`` of
    :func:`_search`), then at ``fine_tol`` from the best of those: the coarse score
    hardly tells k1 apart, and a start at the wrong one stays in its f-tilt valley
    (Finse with its timestamp masked: k1 -0.15, f 1189 px, S 0.38 at the true heading,
    refused as ambiguous; from k1 -0.3: f 1480 px, S 0.63)."""
    W = size[0]
    refined = []
    for i in _candidates(pans, curve, count=CANDIDATES, separation=CANDIDATE_SEPARATION):
        tries = [_refine_angles(points, pano, size, fov, (pans[i], *params[j, i]),
                                (COARSE_TOL * W,), fine_tol)
                 for j in range(len(params)) if k1_best[j, i] > 0]
        p, _ = max(tries, key=lambda t: t[1])
        refined.append(_refine_angles(points, pano, size, fov, p, (fine_tol,), fine_tol)[::-1])
    refined.sort(key=lambda t: -t[0])
    return refined


def _candidates(pans, curve, count=10, separation=3.0) -> list[int]:
    """Indices of the best local maxima of the heading curve, ``separation`` deg apart."""
    order = np.argsort(-curve)
    picked: list[int] = []
    for i in order:
        if curve[i] <= 0:
            break
        if all(_apart(pans[i], pans[j], separation)
               for j in picked):
            picked.append(int(i))
        if len(picked) == count:
            break
    return picked


# ---------------------------------------------------------------------- skyline fit
def dem_skyline(camera: Camera, terrain: Terrain, *, scene=None, max_width: int = 800):
    """The DEM's skyline seen by ``camera``: (uv (m, 2) photo px of the sky/terrain
    boundary per column, xyz (m, 3) world points (TRUE heights) that ``camera`` projects
    onto those boundary positions)."""
    from .lookup import compute_lut
    from .register_position import scaled_camera

    k = max(1, int(math.ceil(camera.width / max_width)))
    small = scaled_camera(camera, k)
    lut = compute_lut(small, terrain, scene=scene, warn_fold=False)
    hit = lut.hit
    cols = np.flatnonzero(hit.any(axis=0))
    top = np.argmax(hit[:, cols], axis=0)
    keep = top > 0
    cols, top = cols[keep], top[keep]
    if not len(cols):
        return np.zeros((0, 2)), np.zeros((0, 3))
    uv_small = np.column_stack([cols, top - 0.5]).astype(float)
    rays = small.rays(uv_small)  # apparent space
    P = lut.xyz[top, cols]
    C = small.center
    reach = np.hypot(P[:, 0] - C[0], P[:, 1] - C[1]) / np.maximum(
        np.hypot(rays[:, 0], rays[:, 1]), 1e-12)
    app = C + reach[:, None] * rays
    xyz = app.copy()
    xyz[:, 2] += small.curvature_coefficient * np.sum((app[:, :2] - C[:2]) ** 2, axis=1)
    uv = (uv_small + 0.5) * k - 0.5
    return uv, xyz


def _skyline_residuals(camera: Camera, xyz, sky: Skyline) -> np.ndarray:
    """Photo skyline row minus projected DEM skyline row (px) at each DEM point; NaN
    where the photo has no trusted skyline there."""
    uv = camera.project(xyz)
    return uv[:, 1] - sky.row_at(uv[:, 0])


#: the skyline fit frees the orientation, f and k1; the position stays at the prior
#: (the skyline alone hardly fixes it: the calibration on GCPs may move it)
FIT_NAMES = ("pan", "tilt", "roll", "f", "k1")
#: a camera that stays the skyline fit's alone (no GCPs confirm it) is refitted with k2
#: following k1 as k1², the one-parameter division model's (Fitzgibbon 2001: 1 / (1 +
#: λr²) = 1 − λr² + λ²r⁴ − ...), which never folds: with k2 held at 0 a strong barrel
#: lens folded inside the frame or, kept one-to-one, bent f and k1 (the Finse webcam on a
#: 25 m DEM: k1 −0.25 folding at the corners, f −32 px, or −0.23 and −45 px one-to-one;
#: tied, k1 −0.341 and f −9 px against calibrate's −0.348 and 1442 px from the 45 GCPs,
#: whose k2 is 0.119). The skyline camera that GCP matching starts from keeps k2 at 0,
#: as the calibration after it does (the web app's Find camera on Finse freed another
#: lens set with the tie there).
SKYLINE_K2_TIED = True


def _fit_skyline(camera: Camera, xyz, sky: Skyline, tol_px: float, fov,
                 gcps: GcpTable | None = None, position=None,
                 position_sigma: float | None = None, k2_tied: bool = False) -> Camera:
    """Robust least squares of the DEM skyline points onto the photo's skyline (f held
    inside the ``fov`` range), with the automatic ``gcps`` (photo px, world points,
    sigma_px) as further observations when given; with ``position`` and
    ``position_sigma`` the position is free under that prior (m); ``k2_tied``: k2
    follows k1 as k1² (SKYLINE_K2_TIED), else it stays as ``camera`` has it. The lens
    is kept one-to-one over the frame (calibrate's fold penalty)."""
    from scipy.optimize import least_squares

    from .camera import PARAMETER_NAMES

    free_position = gcps is not None and position_sigma is not None
    names = (JOINT_POSITION if free_position else ()) + FIT_NAMES
    idx = [PARAMETER_NAMES.index(n) for n in names]
    v0 = camera.to_vector()
    r0 = _skyline_residuals(camera, xyz, sky)
    use = np.isfinite(r0) & (np.abs(r0) < 8.0 * tol_px)
    if use.sum() < 10:
        return camera
    pts = xyz[use]
    scale = np.array([*([1.0] * len(names[:-len(FIT_NAMES)])), 0.05, 0.05, 0.05,
                      0.005 * camera.f, 0.01])

    k1_at, k2_at = PARAMETER_NAMES.index("k1"), PARAMETER_NAMES.index("k2")

    def cam_of(p):
        v = v0.copy()
        v[idx] += p * scale
        if k2_tied:
            v[k2_at] = v[k1_at] ** 2  # see SKYLINE_K2_TIED
        return camera.with_vector(v)

    # the skyline's residuals are strongly correlated along it: weight them as
    # SKYLINE_EFFECTIVE_POINTS independent ones of SKYLINE_SIGMA_PX each
    w = math.sqrt(min(1.0, SKYLINE_EFFECTIVE_POINTS / len(pts)))
    if gcps is not None:
        g_uv, g_xyz = gcps.uv[gcps.use], gcps.xyz[gcps.use]
        # matches of one synthetic view share its errors (the DEM's, the matcher's):
        # weighted as at most JOINT_EFFECTIVE_GCPS independent ones
        g_sig = gcps.sigma_px[gcps.use][:, None] / SKYLINE_SIGMA_PX / math.sqrt(
            min(1.0, JOINT_EFFECTIVE_GCPS / max(len(g_uv), 1)))
    C = None if position is None else np.asarray(position, dtype=float)

    # the photo's skyline interpolated over its trusted columns only: a point that
    # crosses an untrusted column moves on continuously (a jump to a fixed penalty would
    # stall the least squares)
    su, sv = sky.u[sky.valid], sky.v[sky.valid]

    def resid(p):
        c = cam_of(p)
        uv = c.project(pts)
        r = _one_sided(uv[:, 1] - np.interp(uv[:, 0], su, sv), tol_px)
        # the lens one-to-one over the frame, as calibrate keeps it (a k1 of -0.25 with
        # k2 held at 0 folded the Finse webcam's corners on a 25 m DEM)
        parts = [np.where(np.isfinite(r), r, 8.0 * tol_px) * w,
                 [c.k1 / K1_PRIOR_SIGMA * SKYLINE_SIGMA_PX, fold_penalty(c)]]
        if gcps is not None:
            g = (c.project(g_xyz) - g_uv) / g_sig
            parts.append(np.where(np.isfinite(g), g, 8.0 * tol_px).ravel())
        if free_position:
            parts.append((c.center - C) / position_sigma * SKYLINE_SIGMA_PX)
        return np.concatenate(parts)

    f_lo, f_hi = _f_range(camera.image_size, fov)
    lo = np.full(len(idx), -np.inf)
    hi = np.full(len(idx), np.inf)
    k = names.index("f")
    lo[k], hi[k] = (f_lo - camera.f) / scale[k], (f_hi - camera.f) / scale[k]
    x0 = np.clip(np.zeros(len(idx)), lo + 1e-9, hi - 1e-9)
    sol = least_squares(resid, x0, loss="soft_l1", f_scale=tol_px, bounds=(lo, hi),
                        max_nfev=300)
    return cam_of(sol.x)


def _one_sided(r: np.ndarray, tol_px: float) -> np.ndarray:
    """Skyline residuals r (px, DEM minus photo row) for the fit: where the photo's
    skyline lies lower than the DEM's (r < 0), a cloud or haze may hide the terrain
    above it (and the photo's "skyline" there is a nearer ridge against the cloud), so
    such a residual is bounded at 2 tol_px (r / sqrt(1 + (r / 2 tol)²)) and stops
    pulling once it is well off; where it lies higher (ground where the DEM has sky)
    it counts in full. Clouds over a peak (the overcast synthetic scene of seed 947)
    had pulled the skyline fit to k1 -0.59 (true -0.02)."""
    neg = np.minimum(r, 0.0)
    return np.where(r < 0, neg / np.sqrt(1.0 + (neg / (2.0 * tol_px)) ** 2), r)


def _refit_skyline(camera: Camera, terrain: Terrain, sky: Skyline, tol_px: float, fov, *,
                   scene=None, **fit) -> Camera:
    """:func:`_fit_skyline` twice, each time on the DEM skyline of the camera it starts
    from (the DEM's skyline points move with the camera); ``fit``: its ``gcps``,
    ``position``, ``position_sigma``."""
    for _ in range(2):
        _, xyz = dem_skyline(camera, terrain, scene=scene)
        camera = _fit_skyline(camera, xyz, sky, tol_px, fov, **fit)
    return camera


def skyline_agreement(camera: Camera, terrain: Terrain, sky: Skyline, *, scene=None,
                      tol_px: float = FINE_TOL_PX):
    """(rmse_px, match fraction, dem skyline uv) of ``camera``'s DEM skyline against the
    photo's: residuals within 3 tol_px count as matched, the photo's skyline more than
    that below the DEM's as hidden (left out of the fraction, unless they are half of
    it); the RMS is over the matched ones."""
    uv, xyz = dem_skyline(camera, terrain, scene=scene)
    if not len(uv):
        return math.inf, 0.0, uv
    r = uv[:, 1] - sky.row_at(uv[:, 0])
    r = -r  # photo minus DEM
    known = np.isfinite(r)
    good = known & (np.abs(r) <= 3 * tol_px)
    # the photo's skyline well below the DEM's: hidden (a cloud, haze; see
    # _one_sided), neither matched nor missed, unless that is most of it
    hidden = known & (r > 3 * tol_px)
    if hidden.sum() < 0.5 * known.sum():
        known &= ~hidden
    rmse = float(np.sqrt(np.mean(r[good] ** 2))) if good.any() else math.inf
    match = float(good.sum() / max(known.sum(), 1))
    return rmse, match, uv


# ---------------------------------------------------------------------- matching
def _grey(img: np.ndarray) -> np.ndarray:
    a = np.asarray(img)
    if a.ndim == 3:
        a = a[..., :3].astype(np.float32).mean(axis=2)
    return np.clip(a, 0, 255).astype(np.uint8)


def auto_gcps(camera: Camera, terrain: Terrain, photo_rgb: np.ndarray, *, scene=None,
              drape_path=None, mask=None, max_gcps: int = MAX_GCPS,
              sift: bool = True) -> GcpTable | None:
    """Automatic GCPs: SIFT matches between the photo and the synthetic view at
    ``camera`` or, when SIFT finds too few (snow on a hillshade) or ``sift`` is False,
    :func:`glmono.register_match.relief_matches`; the synthetic pixels turned into world
    points by the exact lookup. A photo wider than
    :data:`glmono.register_match.MATCH_MAX_WIDTH` is matched reduced by an integer factor
    k (block means); the GCPs come back in its own pixels, their sigma_px (and patch
    side) k times the reduced one's."""
    require_camera(camera, "auto_gcps(camera, terrain, photo_rgb, *, scene, ...)")
    from .register_match import reduction

    k = reduction(camera.width)
    if k > 1:
        return _reduced_auto_gcps(camera, terrain, photo_rgb, k, scene=scene,
                                  drape_path=drape_path, mask=mask, max_gcps=max_gcps,
                                  sift=sift)
    from scipy.ndimage import binary_dilation

    from .lookup import compute_lut, pixel_to_world
    from .register_match import PATCH_PX, matching_px, relief_matches, spread
    from .render import depth_edges

    lut = compute_lut(camera, terrain, scene=scene, warn_fold=False)

    def world_of(view_uv):
        xyz = pixel_to_world(camera, terrain, view_uv, scene=scene)[:, :3]
        return xyz, np.all(np.isfinite(xyz), axis=1)

    pairs = None
    if sift:
        near_edges = binary_dilation(depth_edges(lut), iterations=EDGE_MARGIN_PX)
        pairs = _sift_pairs(photo_rgb, lut, terrain, drape_path, mask, near_edges,
                            camera.width)
    sigma, source = 1.0, "automatic GCPs"
    if pairs is not None:
        # the matches one camera with this lens agrees with (near ones with parallax too)
        p1, (world, ok) = pairs[0], world_of(pairs[1])
        ok[ok] = consistent_matches(camera, p1[ok], world[ok], RANSAC_PX)
        if ok.sum() >= 8:
            p1, world = p1[ok], world[ok]
            keep = spread(p1, camera.image_size, max_gcps)
            pairs = (p1[keep], world[keep])
        else:
            pairs = None
    if pairs is None:
        rel = relief_matches(_grey(photo_rgb), lut, terrain, mask=mask)
        if rel is None:
            return None
        log.info("relief matching: %d consistent matches of %d patches (sign %+d)",
                 len(rel.score), rel.n_patches, rel.sign)
        # spread before the look-up (the relief matches are many)
        keep = spread(rel.photo_uv, camera.image_size, RELIEF_GCPS_PER_MAX * max_gcps)
        world, ok = world_of(rel.view_uv[keep])
        pairs = (rel.photo_uv[keep][ok], world[ok])
        sigma, source = relief_sigma_px(camera, terrain, world[ok]), RELIEF_SOURCE
    p1, world = pairs
    if len(p1) < 6:
        return None
    ids = [f"auto{i + 1:03d}" for i in range(len(p1))]
    sigma_px = np.broadcast_to(np.asarray(sigma, float), (len(p1),)).copy()
    patch = matching_px(camera.width, PATCH_PX) if source == RELIEF_SOURCE else 0.0
    return GcpTable.from_arrays(p1, world, ids=ids, sigma_px=sigma_px, source=source,
                                crs=camera.crs, patch_px=np.full(len(p1), float(patch)))


def _reduced_auto_gcps(camera: Camera, terrain: Terrain, photo_rgb: np.ndarray, k: int,
                       *, mask=None, **kw) -> GcpTable | None:
    """:func:`auto_gcps` of the photo reduced by the integer factor ``k`` (the block
    means of k x k pixels, :func:`glmono.register_match.reduced`), mapped back to the
    photo's pixels (centres kept: u = (u_k + 0.5) k - 0.5)."""
    from .register_match import reduced
    from .register_position import scaled_camera

    small, small_mask = reduced(photo_rgb, mask, k)
    found = auto_gcps(scaled_camera(camera, k), terrain, small, mask=small_mask, **kw)
    if found is None:
        return None
    return dataclasses.replace(found, uv=(found.uv + 0.5) * k - 0.5,
                               sigma_px=found.sigma_px * k, patch_px=found.patches * k)


def relief_sigma_px(camera: Camera, terrain: Terrain, xyz: np.ndarray) -> np.ndarray:
    """(n,) sigma (px) of relief-matched GCPs at world points ``xyz`` (n, 3): the
    matching's RELIEF_SIGMA_PX and, in quadrature, RELIEF_CELL_SIGMA of a DEM cell seen
    at the point's distance from the camera.

    The relief is the DEM's, smooth below its cell: a match places the photo's snow
    pattern on it to a fraction of a cell, whatever the pixel scale. Far away that is
    under a pixel; near the camera a cell spans more than a matching patch (Finse, 4 m
    cells: 200 px at 30 m), and the nearest relief matches lay 28-34 px from where the
    camera calibrated on the 45 surveyed GCPs projects them (0.6-1.3 m in the world at
    30-250 m, 2 px at 1 km). Neighbouring matches share the DEM's error there, so the
    share is larger than their scatter: half a cell (Finse register, RMS on the 45
    GCPs: 11.5 / 11.3 / 7.6 px at 1/8, 1/4, 1/2 of a cell; 14.3 px with 3 px for all)."""
    dist = np.linalg.norm(np.asarray(xyz, float) - camera.center, axis=1)
    cell_px = RELIEF_CELL_SIGMA * max(terrain.dx, terrain.dy) * camera.f / dist
    return np.hypot(RELIEF_SIGMA_PX, cell_px)


def _sift(grey: np.ndarray, usable: np.ndarray | None):
    """SIFT keypoints and descriptors of a grey image (contrast equalised by CLAHE) over
    its ``usable`` (bool) pixels (all when None)."""
    import cv2

    sift = cv2.SIFT_create(nfeatures=SIFT_FEATURES)
    clahe = cv2.createCLAHE(clipLimit=2.0, tileGridSize=(8, 8))
    m = None if usable is None else usable.astype(np.uint8) * 255
    return sift.detectAndCompute(clahe.apply(grey), m)


#: the photo's SIFT features by a digest of the photo and its mask (see _photo_sift)
_PHOTO_SIFT: dict = {}


def _photo_sift(photo_rgb: np.ndarray, mask: np.ndarray | None):
    """:func:`_sift` of the photo outside ``mask``, kept for the last photo and mask
    (registration matches the same photo with the synthetic views of up to ten cameras;
    keyed by a BLAKE2 digest of their pixels, so an edited photo is detected anew)."""
    import hashlib

    grey = _grey(photo_rgb)
    h = hashlib.blake2b(np.ascontiguousarray(grey).data, digest_size=16)
    h.update(repr(grey.shape).encode())
    if mask is not None:
        h.update(np.packbits(np.asarray(mask, bool)).data)
    key = (h.hexdigest(), mask is None, SIFT_FEATURES)
    found = _PHOTO_SIFT.get(key)
    if found is None:
        found = _sift(grey, None if mask is None else ~np.asarray(mask, bool))
        _PHOTO_SIFT.clear()
        _PHOTO_SIFT[key] = found
    return found


def _sift_pairs(photo_rgb, lut, terrain, drape_path, mask, near_edges, width):
    """(photo px (n, 2), synthetic px (n, 2)) of the SIFT matches between the photo and
    the synthetic view (hillshade or the drape) that pass the ratio test and lie within
    SEARCH_WINDOW of each other; None when fewer than 8."""
    import cv2

    from .render import read_drape, synthetic_view

    drape = read_drape(drape_path, lut, terrain.crs_wkt()) if drape_path else None
    synth = synthetic_view(lut, terrain, drape=drape, edges=False)
    ok_syn = lut.hit & ~near_edges
    kp1, d1 = _photo_sift(photo_rgb, mask)
    kp2, d2 = _sift(_grey(synth), ok_syn)
    if d1 is None or d2 is None or len(kp1) < 8 or len(kp2) < 8:
        return None
    matches = cv2.BFMatcher(cv2.NORM_L2).knnMatch(d1, d2, k=2)
    good = [m[0] for m in matches if len(m) == 2 and m[0].distance < RATIO_TEST
            * m[1].distance]
    if len(good) < 8:
        return None
    p1 = np.array([kp1[m.queryIdx].pt for m in good])
    p2 = np.array([kp2[m.trainIdx].pt for m in good])
    near = np.linalg.norm(p1 - p2, axis=1) < SEARCH_WINDOW * width
    p1, p2 = p1[near], p2[near]
    if len(p1) < 8:
        return None
    return p1, p2


def consistent_matches(camera: Camera, uv: np.ndarray, xyz: np.ndarray,
                       threshold_px: float, min_count: int = 8) -> np.ndarray:
    """(n,) bool: the matches (photo px ``uv`` (n, 2), world points ``xyz`` (n, 3), true
    heights) that one camera with ``camera``'s lens (f, principal point, distortion)
    and any position and orientation projects within ``threshold_px``; all False when
    fewer than ``min_count`` agree.

    A RANSAC on the camera model (OpenCV's solvePnPRansac, SQPnP on minimal samples),
    not a homography: a homography holds only for terrain far enough that the position
    error does not move it, and drops the near matches whose parallax is what corrects
    the position. Far matches fix the orientation but hardly the position, and they
    outnumber the near ones: a sample of far points alone agrees with nearly all far
    matches from the wrong position. So the RANSAC runs on all matches and on the
    nearest quarter and sixteenth (by distance from ``camera``); each pose is refined
    (Levenberg-Marquardt) on the matches it agrees with, three times, and the pose that
    agrees with the most matches wins. The points go to OpenCV in ``camera``'s apparent
    space (curvature and refraction applied) relative to its centre."""
    import cv2

    best = np.zeros(len(uv), bool)
    if len(uv) < min_count:
        return best
    C = camera.center
    app = np.column_stack([xyz[:, :2] - C[:2], camera.apparent_height(xyz) - C[2]])
    uv = np.asarray(uv, dtype=float)
    K = camera.K
    dist = np.array([camera.k1, camera.k2, camera.p1, camera.p2, camera.k3])
    order = np.argsort(np.linalg.norm(app, axis=1))

    def agree(rvec, tvec):
        proj = cv2.projectPoints(app, rvec, tvec, K, dist)[0].reshape(-1, 2)
        depth = (app @ cv2.Rodrigues(rvec)[0].T)[:, 2] + tvec.ravel()[2]
        return (np.linalg.norm(proj - uv, axis=1) < threshold_px) & (depth > 0)

    for share in (1, 4, 16):
        sub = order[:max(min_count, len(uv) // share)]
        if share > 1 and len(sub) == len(uv):
            break
        found, rvec, tvec, inl = cv2.solvePnPRansac(
            app[sub], uv[sub], K, dist, iterationsCount=1000,
            reprojectionError=float(threshold_px), confidence=0.999,
            flags=cv2.SOLVEPNP_SQPNP)
        if not found or inl is None or len(inl) < 4:
            continue
        ok = agree(rvec, tvec)
        for _ in range(3):
            if ok.sum() < 4:
                break
            rvec, tvec = cv2.solvePnPRefineLM(app[ok], uv[ok], K, dist, rvec, tvec)
            ok = agree(rvec, tvec)
        if ok.sum() > best.sum():
            best = ok
    return best if best.sum() >= min_count else np.zeros(len(uv), bool)


# ---------------------------------------------------------------------- driver
def clear_around(terrain: Terrain, position, radius: float | None = None) -> Terrain:
    """The terrain without the cells next to the camera that reach its height.

    A surface model carries the roof or mast a webcam is mounted on, and a coarse DEM can
    put the surface just above a camera on the ground: either would wall the panorama
    in. Cells within ``radius`` (default CLEAR_CELLS cells, at least CLEAR_MIN_M metres)
    of the position whose height is above the camera's minus CLEAR_BELOW_M become holes.
    """
    C = np.asarray(position, dtype=float)
    r = radius if radius is not None else max(CLEAR_CELLS * max(terrain.dx, terrain.dy),
                                              CLEAR_MIN_M)
    xs, ys = terrain.cell_centres()
    near = (np.hypot(xs[None, :] - C[0], ys[:, None] - C[1]) <= r) \
        & (terrain.heights > C[2] - CLEAR_BELOW_M)
    if not near.any():
        return terrain
    log.info("%d DEM cells next to the camera reach its height: left out", int(near.sum()))
    heights = terrain.heights.copy()
    heights[near] = np.nan
    return dataclasses.replace(terrain, heights=heights)


@dataclass(frozen=True)
class HeadingLook:
    """The heading search's answer on one skyline (:func:`_heading`): the camera fitted
    to the DEM's skyline, the ambiguity and its scores, the heading curve (pans, curve)
    and the skyline it was found on."""

    sky: Skyline
    camera: Camera
    ambiguity: float
    best_s: float
    runner_s: float
    runner_pan: float | None
    pans: np.ndarray
    curve: np.ndarray
    #: the refined candidates [(S, (pan, tilt, roll, f, k1)), ...] and the skyline
    #: points searched (m, 2; photo px moved by the principal point's offset)
    refined: list = field(default_factory=list)
    search_pts: np.ndarray | None = None
    #: (first, last) photo column of a stretch of the skyline left out as hidden (by a
    #: cloud, see _without_hidden_stretch), or None
    left_out: tuple | None = None


def _heading(sky: Skyline, base: Camera, pano: Panorama, terrain: Terrain, fov,
             fine_tol: float, *, scene=None, tick=None, fit: bool = True) -> HeadingLook:
    """Search, refine and fit the heading of the photo's skyline ``sky`` (steps 3-4 of
    the module docstring) for ``base`` (its size, position, principal point and
    curvature; its angles and lens are found); ``tick(stage)`` after the search and the
    refinement. ``fit`` False: the panorama's answer alone (:func:`_fit_look` not run:
    the camera as the search refined it, the panorama's ambiguity)."""
    tick = tick or (lambda name: None)
    size = base.image_size
    W, H = size
    pts = sky.points()
    pick = np.linspace(0, len(pts) - 1, min(SEARCH_POINTS, len(pts))).round().astype(int)
    search_pts = pts[pick] + np.array([(W - 1) / 2.0 - base.cx, (H - 1) / 2.0 - base.cy])
    pans, curve, extra = _search(search_pts, pano, size, fov)
    tick("search")
    refined = _refine_candidates(search_pts, pano, size, fov, pans, curve,
                                 extra["params"], fine_tol, extra["k1_best"])
    tick("refine headings")
    if not refined:
        raise RegistrationError("no heading fits the photo's skyline to the DEM; check "
                                "the position and the field of view range, or give "
                                "GCPs", input="fov")
    for s_, p_ in refined:
        log.debug("heading candidate: pan %.2f tilt %.2f roll %.2f f %.1f k1 %.3f: "
                  "score %.3f", *p_, s_)
    best_s, best_p = refined[0]
    best_pan = best_p[0] % 360.0
    runner = [(s, p[0] % 360.0) for s, p in refined[1:] if _apart(p[0], best_pan)]
    far = _apart(pans, best_pan)
    runner_s, runner_pan = max(runner) if runner else (0.0, None)
    if runner_pan is None and far.any():  # no refined candidate far away: the curve's
        j = int(np.flatnonzero(far)[np.argmax(curve[far])])
        runner_s, runner_pan = float(max(curve[j], 0.0)), float(pans[j])
    ambiguity = float(max(runner_s, 0.0) / best_s) if best_s > 0 else 1.0
    cam = _candidate_camera(base, best_p)
    look = HeadingLook(sky, cam, ambiguity, best_s, runner_s, runner_pan, pans, curve,
                       refined, search_pts)
    return _fit_look(look, terrain, fov, fine_tol, scene=scene) if fit else look


def _candidate_camera(cam: Camera, p) -> Camera:
    """``cam`` at a heading candidate's parameters ``p`` (pan, tilt, roll in degrees,
    f in px, k1: :func:`_refine_candidates`), the pan taken round to [0, 360)."""
    return cam.replace(pan=float(p[0] % 360.0), tilt=float(p[1]), roll=float(p[2]),
                       f=float(p[3]), k1=float(p[4]))


def _fit_look(look: HeadingLook, terrain: Terrain, fov, fine_tol: float, *,
              scene=None) -> HeadingLook:
    """``look`` with its camera fitted to the DEM's skyline (:func:`_refit_skyline`) and,
    when the panorama's ambiguity is above AMBIGUITY_SKYLINE_ONLY, the ambiguity
    measured again on that fit (:func:`_second_look`)."""
    cam = _refit_skyline(look.camera, terrain, look.sky, fine_tol, fov, scene=scene)
    best_s, runner_s, runner_pan, ambiguity = look.best_s, look.runner_s, \
        look.runner_pan, look.ambiguity
    far = [p for _, p in look.refined[1:] if _apart(p[0], look.camera.pan)]
    if ambiguity > AMBIGUITY_SKYLINE_ONLY and far:
        best_s, runner_s, runner_pan = _second_look(cam, look.refined, terrain, look.sky,
                                                    fine_tol, fov, scene=scene)
        ambiguity = float(runner_s / best_s) if best_s > 0 else 1.0
    return replace(look, camera=cam, ambiguity=ambiguity, best_s=best_s,
                   runner_s=runner_s, runner_pan=runner_pan)


#: a stretch of the skyline that a cloud may hide (see _without_hidden_stretch): this
#: share of the columns, tried at steps of half of it; the photo's skyline must lie
#: lower than the DEM's (by more than the tolerance) over at least HIDDEN_SHARE of the
#: stretch's trusted columns at the camera found without it
HIDDEN_STRETCH = 0.25
HIDDEN_SHARE = 0.5
#: the stretches (least ambiguous first, within AMBIGUITY_LIMIT on the panorama) whose
#: heading is fitted and measured again (on Finse with a cloud on its left peaks the
#: panorama put a wrong heading first, 0.63 against 0.72; fitted, 0.63 against 0.53)
HIDDEN_FITS = 3


def _without_hidden_stretch(look: HeadingLook, sky: Skyline, base: Camera, pano, terrain,
                            fov, fine_tol: float, *, scene=None) -> HeadingLook:
    """The heading found with one stretch of the skyline left out, when that makes it
    clear: a cloud that looks like the sky, sitting on a peak or lying across a ridge,
    hides the skyline there, and the photo's "skyline" in those columns is a nearer
    ridge's silhouette against the cloud, lower than the DEM's skyline. Each stretch of
    HIDDEN_STRETCH of the columns (at steps of half that) is left out in turn and the
    heading searched on the panorama without it; of the stretches where the photo's
    skyline lies lower than the panorama's over HIDDEN_SHARE of the stretch's trusted
    columns (what a cloud does; a wrong heading's misfits fall on both sides) and the
    search's ambiguity is within AMBIGUITY_LIMIT, the HIDDEN_FITS least ambiguous are
    fitted (:func:`_fit_look`), and the least ambiguous fit is kept when its ambiguity
    is at most AMBIGUITY_SKYLINE_ONLY (stricter than the limit: several tries were
    made) and the photo's skyline still lies lower than that camera's rendered DEM
    skyline there. Otherwise ``look`` as it is (refused as ambiguous). Costs a search
    and a refinement per stretch (7), a fit per kept one (at most HIDDEN_FITS). A
    camera found so must be confirmed by automatic GCPs (see register_photo): on Finse
    a wrong one fitted 99 % of the rest of the skyline (f 1094 px against 1383)."""
    n = len(sky.u)
    width = max(2, int(round(HIDDEN_STRETCH * n)))
    W, H = base.image_size
    shift = np.array([(W - 1) / 2.0 - base.cx, (H - 1) / 2.0 - base.cy])
    tries = []
    for a in range(0, n - width + 1, max(1, width // 2)):
        inside = np.zeros(n, bool)
        inside[a:a + width] = True
        cols = np.flatnonzero(inside & sky.valid)
        if len(cols) < 0.5 * width:
            continue  # little trusted there: leaving it out changes nothing
        part = replace(sky, v=np.where(inside, np.nan, sky.v))
        if part.coverage < MIN_COVERAGE:
            continue
        try:
            alt = _heading(part, base, pano, terrain, fov, fine_tol, scene=scene, fit=False)
        except RegistrationError:
            continue
        p = alt.refined[0][1]
        r = _angle_residuals(np.column_stack([sky.u[cols], sky.v[cols]]) + shift, pano,
                             base.image_size, p)
        hidden = float(np.mean(r > fine_tol))
        log.info("skyline columns %d-%d left out: pan %.2f, ambiguity %.2f; the photo's "
                 "skyline lies lower than the DEM's in %.0f %% of them", a, a + width - 1,
                 p[0] % 360.0, alt.ambiguity, 100 * hidden)
        if hidden >= HIDDEN_SHARE and alt.ambiguity <= AMBIGUITY_LIMIT:
            tries.append((alt.ambiguity, a, alt, cols))
    best = None
    for _, a, alt, cols in sorted(tries, key=lambda t: t[0])[:HIDDEN_FITS]:
        alt = _fit_look(alt, terrain, fov, fine_tol, scene=scene)
        uv, _ = dem_skyline(alt.camera, terrain, scene=scene)
        if len(uv) < 2 or alt.ambiguity > AMBIGUITY_SKYLINE_ONLY:
            continue
        order = np.argsort(uv[:, 0])
        r = sky.v[cols] - np.interp(sky.u[cols], uv[order, 0], uv[order, 1])
        if np.mean(r > fine_tol) >= HIDDEN_SHARE and (
                best is None or alt.ambiguity < best.ambiguity):
            u0, u1 = float(sky.u[a]), float(sky.u[min(a + width, n) - 1])
            best = replace(alt, left_out=(u0, u1))
    if best is None:
        return look
    log.info("a stretch of the skyline (photo columns %.0f-%.0f) lies lower than the "
             "DEM's, as under a cloud: left out (ambiguity %.2f without it, %.2f with it)",
             *best.left_out, best.ambiguity, look.ambiguity)
    return best


#: the stages of :func:`register_photo`, in order (its progress unit and timings keys)
STAGES = ("skyline", "panorama", "search", "refine headings", "skyline fit",
          "matching + calibration", "check")


def register_photo(photo_rgb: np.ndarray, terrain: Terrain, position, *,
                   position_sigma: float = 10.0, fov=FOV_RANGE_DEG,
                   gcps: GcpTable | None = None, drape_path=None, mask=None,
                   auto_mask: bool = True, curvature: bool = True,
                   refraction: float = DEFAULT_REFRACTION, crs: str | None = None,
                   progress=None) -> Registration:
    """Register a photo (see the module docstring). ``photo_rgb`` (H, W, 3) uint8;
    ``position`` (x, y, z) in the terrain's CRS (TRUE height, metres);
    ``position_sigma`` its standard deviation (m); ``fov`` (min, max) horizontal field
    of view (deg); ``gcps`` optional hand-picked GCPs fitted with the automatic ones;
    ``drape_path`` a georeferenced image to colour the synthetic view; ``mask`` (H, W)
    bool of pixels to ignore, joined by the printed frame and caption strips found in
    the photo (glmono.print_mask) unless ``auto_mask`` is False; ``progress`` a
    glmono.progress.Progress in stages (:data:`STAGES`)."""
    from .gl.passes import Scene

    timings: dict[str, float] = {}
    t0 = time.perf_counter()

    def tick(name):
        nonlocal t0
        now = time.perf_counter()
        timings[name] = round(now - t0, 2)
        t0 = now
        report(progress, 1, len(STAGES))

    report(progress, 0, len(STAGES))
    H, W = photo_rgb.shape[:2]
    size = (W, H)
    fine_tol = max(FINE_TOL_PX, FINE_TOL * W)
    C = np.asarray(position, dtype=float)
    fov = (float(fov[0]), float(fov[1]))
    if not (0 < fov[0] < fov[1] < 180):
        raise RegistrationError(f"the field of view range needs 0 < MIN < MAX < 180 "
                                f"degrees, got {fov}", input="fov")
    if not (position_sigma > 0 and math.isfinite(position_sigma)):
        raise RegistrationError(f"the position sigma must be positive, got {position_sigma}",
                                input="position_sigma")
    printed = detect_print_mask(photo_rgb) if auto_mask else None
    if printed is not None and printed.bands:
        log.info("left out as not landscape: %s", printed.summary())
        mask = printed.mask if mask is None else (np.asarray(mask, bool) | printed.mask)
    sky = detect_skyline(photo_rgb, mask)
    tick("skyline")
    if sky.coverage < MIN_COVERAGE:
        raise RegistrationError(
            f"the photo shows too little sky: a skyline was found in {100 * sky.coverage:.0f}"
            f" % of the columns (at least {100 * MIN_COVERAGE:.0f} % needed); calibrate it "
            "from hand-picked GCPs instead, or mask what hides the sky", input="gcps")
    pts = sky.points()
    if np.ptp(pts[:, 1]) < MIN_RELIEF_PX * sky.scale:
        raise RegistrationError(
            "the photo's skyline is flat (no relief to fix the heading); give two GCPs, "
            "or calibrate it from hand-picked GCPs instead", input="gcps")
    # the principal point: the centre of the picture inside a print's margins (which are
    # rarely even), else the frame's; the search assumes the frame's centre, so it sees
    # the skyline moved by the difference
    pp = None if printed is None else printed.picture_centre()
    pp = ((W - 1) / 2.0, (H - 1) / 2.0) if pp is None else pp

    dem = terrain
    terrain = clear_around(terrain, C)
    scene = Scene.create(terrain, origin=C)
    # the last LUTs are kept: the matching asks again for the LUT of the camera it has just
    # scored (relief support, then automatic GCPs; the skyline check twice)
    scene.luts = {}
    try:
        pano = render_panorama(terrain, C, curvature=curvature, refraction=refraction,
                               scene=scene)
        tick("panorama")
        if not np.isfinite(pano.el).any():
            raise RegistrationError("the DEM shows no skyline from this position (is the "
                                    "position on the DEM, and its CRS right?)")
        base = Camera(image_size=size, position=tuple(C), pan=0.0, tilt=0.0, roll=0.0,
                      f=1.0, cx=pp[0], cy=pp[1], curvature=curvature,
                      refraction=refraction, crs=crs)
        look = _heading(sky, base, pano, terrain, fov, fine_tol, scene=scene, tick=tick)
        if look.ambiguity > AMBIGUITY_LIMIT:
            # a cloud on a peak (or a bank across a ridge) that looks like the sky puts
            # a stretch of the skyline on a nearer ridge: the photo's skyline there is
            # lower than the DEM's, and two headings may fit about equally well
            look = _without_hidden_stretch(look, sky, base, pano, terrain, fov, fine_tol,
                                           scene=scene)
        sky, cam, ambiguity = look.sky, look.camera, look.ambiguity
        best_s, best_pan, runner_s, runner_pan = look.best_s, cam.pan % 360.0, \
            look.runner_s, look.runner_pan
        pans, curve = look.pans, look.curve
        if ambiguity > AMBIGUITY_LIMIT:
            raise RegistrationError(
                f"two headings fit the skyline about equally well (pan {best_pan:.1f}° and "
                f"{runner_pan:.1f}°, scores {best_s:.2f} and {runner_s:.2f}); give two GCPs, "
                "or mask the part of the photo that misleads", input="gcps")
        sky_rmse, sky_match, _ = skyline_agreement(cam, terrain, sky, scene=scene,
                                                   tol_px=fine_tol)
        tick("skyline fit")
        log.info("skyline fit: pan %.2f tilt %.2f roll %.2f f %.1f k1 %.3f; skyline RMS "
                 "%.2f px over %.0f %% of it; ambiguity %.2f", cam.pan, cam.tilt, cam.roll,
                 cam.f, cam.k1, sky_rmse, 100 * sky_match, ambiguity)
        if sky_match < MIN_SKYLINE_SCORE:
            raise RegistrationError(
                f"the DEM's skyline matches only {100 * sky_match:.0f} % of the photo's at "
                "the best camera; check the position and the DEM, widen the field of view "
                "range, or give GCPs", input="fov")
        result, table, joint, scan = _calibrate_from_matches(
            photo_rgb, cam, terrain, scene, drape_path, mask, gcps, C, position_sigma, crs,
            curvature, refraction, sky=sky, tol_px=fine_tol, fov=fov, dem=dem,
            principal=pp)
        tick("matching + calibration")
        if joint is not None:
            # the calibration sees the GCPs only, the joint fit the skyline too: where
            # the GCPs cover part of the frame, the one that fits the skyline better wins
            joint_cam, joint_table = joint
            rmse_j, match_j, _ = skyline_agreement(joint_cam, terrain, sky, scene=scene,
                                                   tol_px=fine_tol)
            rmse_c, match_c = (math.inf, 0.0) if result is None else skyline_agreement(
                result.camera, terrain, sky, scene=scene, tol_px=fine_tol)[:2]
            if rmse_c > JOINT_PREFERENCE * rmse_j + 0.2 or match_c + 0.02 < match_j:
                log.info("the joint skyline + GCP fit (skyline RMS %.2f px) beats the "
                         "calibration (%.2f px)", rmse_j, rmse_c)
                result, table = _skyline_only_result(joint_cam, joint_table, True), \
                    joint_table
        if result is not None:
            rmse2, match2, _ = skyline_agreement(result.camera, terrain, sky, scene=scene,
                                              tol_px=fine_tol)
            if match2 + 0.05 >= sky_match and rmse2 <= 2.0 * sky_rmse + 1.0:
                cam, sky_rmse, sky_match = result.camera, rmse2, match2
            else:
                log.info("the calibration on automatic GCPs spoils the skyline fit "
                         "(RMS %.2f px, %.0f %% matched): keeping the skyline camera",
                         rmse2, 100 * match2)
                result = None
        if result is None and look.left_out is not None:
            raise RegistrationError(
                f"part of the skyline (columns {look.left_out[0]:.0f}-{look.left_out[1]:.0f})"
                " lies lower than the DEM's, as under a cloud, and nothing in the photo's "
                "texture confirms the camera found without it; mask the cloud, give two "
                "GCPs, or an orthophoto to match", input="gcps")
        if result is None:
            # nothing in the photo's texture confirms the camera: the skyline alone must
            # single out the heading clearly
            chosen_s = skyline_score(cam, terrain, sky, tol_px=fine_tol, scene=scene)
            rival = _near_rival(cam, chosen_s, look.refined, terrain, sky, fine_tol, fov,
                                scene=scene)
            if rival is not None:
                raise RegistrationError(
                    f"no automatic GCPs confirm the camera found from the skyline, and "
                    f"the skyline does not fix its lens: a camera at pan "
                    f"{rival[1].pan % 360.0:.1f}° (f {rival[1].f:.0f} px against "
                    f"{cam.f:.0f}) fits it better (score {rival[0]:.2f} against "
                    f"{chosen_s:.2f}); give two GCPs, an orthophoto to match, or mask "
                    "what hides the skyline", input="gcps")
            if ambiguity > AMBIGUITY_SKYLINE_ONLY:
                raise RegistrationError(
                    f"no automatic GCPs confirm the camera found from the skyline, and "
                    f"another heading (pan {runner_pan:.1f}°) fits the skyline nearly as "
                    f"well (ambiguity {ambiguity:.2f}); give two GCPs, an orthophoto to "
                    "match, or mask what misleads", input="gcps")
            if SKYLINE_K2_TIED:
                cam = _refit_skyline(cam, terrain, sky, fine_tol, fov, scene=scene,
                                     k2_tied=True)
                sky_rmse, sky_match, _ = skyline_agreement(cam, terrain, sky, scene=scene,
                                                           tol_px=fine_tol)
            result = _skyline_only_result(cam, table)
        # the DEM's skyline at the camera found (the report draws it; a camera from the
        # skyline alone takes its σ from these points)
        dem_uv, dem_xyz = dem_skyline(result.camera, terrain, scene=scene)
        tick("check")
    finally:
        scene.release()
    record = dict(result.camera.calibration or {})
    record.update({
        "method": "register", "skyline_rmse_px": sky_rmse, "skyline_match": sky_match,
        "ambiguity": ambiguity, "runner_up_pan": runner_pan,
        "position_prior": [*map(float, C), float(position_sigma)],
        "auto_gcps": [] if table is None else [
            {"id": str(i), "u": float(u), "v": float(v), "x": float(x), "y": float(y),
             "z": float(z), "residual_px": float(np.hypot(*r))}
            for i, (u, v), (x, y, z), r in zip(table.ids, table.uv, table.xyz,
                                               result.camera.project(table.xyz) - table.uv,
                                               strict=True)],
        "auto_mask": None if printed is None else printed.record(),
        "position_scan": None if scan is None else {
            "position": [*map(float, scan.camera.center)], "moved_m": scan.moved_m,
            "correlation": [scan.start_score, scan.score],
            "evaluations": scan.evaluations},
        "timings_s": timings,
    })
    final = result.camera.replace(calibration=record)
    # the jackknife refits under the prior the calibration had: the scanned position's
    # once the position scan was adopted (see _calibrate_from_matches)
    prior = (*map(float, C), float(position_sigma)) if scan is None else \
        (*map(float, scan.camera.center), POSITION_SCAN_SIGMA_M)
    n_given = 0 if gcps is None else len(gcps)
    result = registration_sigma(_with_camera(result, final), n_given, prior=prior,
                                terrain=terrain, effective=_independent_count(result),
                                ground_sigma=_ground_sigma(result, terrain, n_given))
    if result.start_method == "skyline" and tuple(result.free) == FIT_NAMES:
        result = _with_skyline_sigma(result, dem_xyz, dem, sky, fine_tol, position_sigma)
    return Registration(result=result, skyline=sky, dem_skyline_uv=dem_uv,
                        heading_pan=pans, heading_score=curve, ambiguity=ambiguity,
                        runner_up_pan=runner_pan, skyline_rmse_px=sky_rmse,
                        skyline_match=sky_match, auto_gcps=table, timings=timings,
                        print_mask=printed)


def skyline_score(camera: Camera, terrain: Terrain, sky: Skyline, *, tol_px: float,
                  scene=None) -> float:
    """The truncated quadratic score S in [0, 1] (:func:`_score`, tolerance ``tol_px``)
    of ``camera``'s DEM skyline (:func:`dem_skyline`, rendered) against the photo's over
    the photo's trusted skyline columns; a column the DEM's skyline does not reach
    (farther than one of its column steps from the nearest) counts as a miss."""
    uv, _ = dem_skyline(camera, terrain, scene=scene)
    u, v = sky.u[sky.valid], sky.v[sky.valid]
    if len(uv) < 2 or not len(u):
        return 0.0
    order = np.argsort(uv[:, 0])
    du, dv = uv[order, 0], uv[order, 1]
    step = float(np.median(np.diff(du)))
    j = np.clip(np.searchsorted(du, u), 1, len(du) - 1)
    gap = np.minimum(np.abs(du[j] - u), np.abs(du[j - 1] - u))
    row = np.where(gap <= step, np.interp(u, du, dv), np.nan)
    return _score(v - row, tol_px)


#: the runner-up headings (at most this many) that get a second look (:func:`_second_look`)
SECOND_LOOK = 3


def _second_look(cam: Camera, refined, terrain: Terrain, sky: Skyline, tol_px: float,
                 fov, *, scene=None) -> tuple[float, float, float | None]:
    """(best score, runner-up score, runner-up pan) of the chosen camera ``cam`` (fitted
    to the DEM's skyline, :func:`_refit_skyline`) and of the best of the
    :data:`SECOND_LOOK` best heading candidates of ``refined`` (:func:`_refine_candidates`)
    at least AMBIGUITY_SEPARATION_DEG away from it (and half that from each other), each
    fitted the same way from its candidate: the scores of :func:`skyline_score`, not of
    the panorama's angles; a runner-up whose fit comes back to the chosen heading is no
    runner-up. Used when the panorama's ambiguity is above AMBIGUITY_SKYLINE_ONLY: a
    valley floor's near hills (bench_register.py --seed 420 --knoll 0, scene 2, no
    orthophoto: ambiguity 0.70 from the panorama, refused as unconfirmed) are told
    apart on the same fit the chosen camera gets (0.35: registered, 0.58 px median)."""

    best = skyline_score(cam, terrain, sky, tol_px=tol_px, scene=scene)
    runner_s, runner_pan = 0.0, None
    looks: list = []  # candidates half the separation apart: one look each
    for _, p in refined[1:]:
        if _apart(p[0], cam.pan) and all(_apart(p[0], q[0], AMBIGUITY_SEPARATION_DEG / 2)
                                        for q in looks):
            looks.append(p)
    for p in looks[:SECOND_LOOK]:
        c = _refit_skyline(_candidate_camera(cam, p), terrain, sky, tol_px, fov,
                           scene=scene)
        s = skyline_score(c, terrain, sky, tol_px=tol_px, scene=scene) if _apart(c.pan, cam.pan) \
            else 0.0
        log.info("second look at heading %.1f°: skyline fit at pan %.2f, score %.3f "
                 "(the chosen camera's %.3f)", p[0] % 360.0, c.pan % 360.0, s, best)
        if s > runner_s:
            runner_s, runner_pan = s, float(c.pan % 360.0)
    return best, runner_s, runner_pan


#: a camera that stays the skyline fit's alone must fit the skyline better than every
#: other heading candidate within AMBIGUITY_SEPARATION_DEG of it, fitted the same way,
#: by more than this (S): see :func:`_near_rival`
NEAR_RIVAL_MARGIN = 0.02


def _near_rival(cam: Camera, best_s: float, refined, terrain: Terrain, sky: Skyline,
                tol_px: float, fov, *, scene=None) -> tuple[float, Camera] | None:
    """(score, camera) of the best skyline fit (:func:`_refit_skyline`, scored by
    :func:`skyline_score`) from the heading candidates of ``refined``
    (:func:`_refine_candidates`) less than AMBIGUITY_SEPARATION_DEG from the chosen
    camera ``cam`` (score ``best_s``), when it beats ``best_s`` by more than
    NEAR_RIVAL_MARGIN; else None. The ambiguity measures the runner-up only farther
    than that, but heading and lens trade along a skyline: on Finse with a cloud over
    its left peaks (the photo's skyline there a nearer ridge) the search put first a
    candidate in the k1 -0.15 valley (pan 58.3°, f 1136 px, S 0.45: 150 px off on the
    45 GCPs) while the one at 61.5° fitted to S 0.57; a search whose choice is not the
    skyline's best fit has not singled out the camera. Costs a fit (two renders) per
    near candidate."""
    rival = None
    for _, p in refined:
        if _apart(p[0], cam.pan) or not _apart(p[0], cam.pan, CANDIDATE_SEPARATION / 2):
            continue  # far (the ambiguity's), or the chosen candidate itself
        c = _refit_skyline(_candidate_camera(cam, p), terrain, sky, tol_px, fov,
                           scene=scene)
        s = skyline_score(c, terrain, sky, tol_px=tol_px, scene=scene)
        log.info("near heading %.1f°: skyline fit at pan %.2f f %.1f k1 %.3f, score %.3f "
                 "(the chosen camera's %.3f)", p[0] % 360.0, c.pan % 360.0, c.f, c.k1, s,
                 best_s)
        if s > best_s + NEAR_RIVAL_MARGIN and (rival is None or s > rival[0]):
            rival = (s, c)
    return rival


def _with_camera(result: CalibrationResult, camera: Camera) -> CalibrationResult:
    return dataclasses.replace(result, camera=camera)


def _calibrate_from_matches(photo_rgb, cam, terrain, scene, drape_path, mask, gcps, C,
                            sigma_m, crs, curvature, refraction, sky=None, tol_px=None,
                            fov=FOV_RANGE_DEG, dem=None, principal=None):
    """Automatic GCPs + calibration; (result or None, GCP table or None, (joint camera,
    its GCP table) or None).

    Up to :data:`MATCH_ROUNDS` rounds of matching at the current camera, each followed
    (when the photo's skyline ``sky`` is given) by the joint fit of the skyline and the
    GCPs (:func:`_fit_skyline`: matches that cover part of the frame cannot fix the lens
    alone), then :data:`CALIBRATION_ROUNDS` (up to :data:`CALIBRATION_ROUNDS_MAX` while
    the free position still moves) of matching + glmono.calibrate. ``principal``: (cx,
    cy) px where a held principal point starts (default the frame's centre).
    """
    result, table, joint, scan = None, None, None, None
    current = cam
    sift_first = True  # whether auto_gcps_at tries SIFT before relief matching

    def auto_gcps_at(camera: Camera) -> GcpTable | None:
        nonlocal sift_first
        # once SIFT has found too few matches and the relief matches stood in, the later
        # rounds go straight to relief matching: what fails SIFT is the photo's look
        # against the synthetic view (snow on a hillshade), which a camera nearer the
        # truth hardly changes (its matches must lie within SEARCH_WINDOW of each other
        # already; on the Finse webcam it found no 8 pairs at any of 9 cameras)
        auto = auto_gcps(camera, terrain, photo_rgb, scene=scene, drape_path=drape_path,
                         mask=mask, sift=sift_first)
        if auto is not None and auto.source == RELIEF_SOURCE:
            sift_first = False
        return auto

    if sky is not None:
        auto = auto_gcps_at(current)
        relief = auto is not None and auto.source == RELIEF_SOURCE
        # no matches at all: the near ground may match only nearer the true height too
        # (the Finse webcam as a 1000 px sepia print: none at the measured height, 2.8 m
        # under the surveyed camera; benchmarks/bench_register_degraded.py)
        if (relief or auto is None) and sigma_m >= HEIGHT_SCAN_MIN_SIGMA_M:
            scanned = _scan_height(current, terrain, photo_rgb, scene, mask, C, sigma_m)
            if scanned is not current:
                current = _refit_skyline(scanned, terrain, sky, tol_px, fov, scene=scene)
                auto = auto_gcps_at(current)
                relief = auto is not None and auto.source == RELIEF_SOURCE
                auto = None if relief else auto
        n_last = 0
        for _ in range(MATCH_ROUNDS):
            if auto is None:
                auto = auto_gcps_at(current)
            both = _merge(auto, gcps)
            if both is None or both.n_used < 6 or both.n_used <= n_last:
                break
            n_last = both.n_used
            current = _refit_skyline(current, terrain, sky, tol_px, fov, scene=scene,
                                     gcps=both, position=C, position_sigma=sigma_m)
            log.info("joint skyline + %d GCP fit: pan %.2f tilt %.2f roll %.2f f %.1f k1 "
                     "%.3f, position moved %.1f m", both.n_used, current.pan, current.tilt,
                     current.roll, current.f, current.k1,
                     float(np.linalg.norm(current.center - C)))
            joint = (current, both)
            auto = None
        if (not relief and sigma_m >= POSITION_SCAN_MIN_SIGMA_M
                and _near_ground_resolved(terrain if dem is None else dem, C)):
            # the scan starts at the prior with the rotation and lens the skyline and
            # the GCPs give there (the position held): far matches leave the joint fit's
            # height free along with the tilt (seed 300 draw 5: 5.1 m lower, tilt
            # 0.13 deg up), and that camera's far field, carried back to the prior, tilts
            # the near view there and sends the scan 2 m off a true position
            start = current if joint is None else _refit_skyline(
                current.replace(position=tuple(map(float, C))), terrain, sky, tol_px,
                fov, scene=scene, gcps=joint[1])
            scan = _adopt_position_scan(start, terrain if dem is None else dem,
                                        photo_rgb, drape_path, mask, C, sigma_m)
            if scan is not None:
                # from here on the scanned position is the prior (the GCPs, far ones,
                # may move it only as the position test lets them)
                current, C, sigma_m = scan.camera, scan.camera.center, POSITION_SCAN_SIGMA_M
                if joint is not None:
                    joint = (_refit_skyline(current, terrain, sky, tol_px, fov, scene=scene,
                                            gcps=joint[1]), joint[1])
    moved = False  # whether the kept calibration frees the position (the test let it)
    held_support: dict = {}  # the relief support at the prior (see _relief_prefers)
    for k in range(CALIBRATION_ROUNDS_MAX):
        auto = auto_gcps_at(current)
        both = _merge(auto, gcps)
        if both is None or both.n_used < 6:
            if (k == 0 and gcps is None and joint is not None
                    and joint[1].source == RELIEF_SOURCE):
                # the joint fit's relief matches are not found again at its own camera:
                # they matched by chance (a snowless photo, where both signs match a
                # few; at a height scanned 10 m too high one sign won, 48 to 0 at the
                # prior, and the joint fit kept the camera 0.23 m high: 15 px over the
                # near ground of a synthetic scene given its true position), so the
                # skyline camera stands
                log.info("the joint fit's relief matches are not found again at its "
                         "camera: left out as chance")
                joint = None
            break
        try:
            res, free = _calibrate_position_if_supported(
                both, current, C, sigma_m, terrain, crs, curvature, refraction, principal,
                min_gain_se=None if auto is None else AUTO_GCP_MIN_GAIN_SE)
        except (CalibrationError, GcpError) as exc:
            log.info("calibration on the automatic GCPs failed: %s", exc)
            break
        if (free is not None and res is not free and auto is not None
                and auto.source == RELIEF_SOURCE and sigma_m >= HEIGHT_SCAN_MIN_SIGMA_M
                and np.linalg.norm(free.camera.center - C) <= PROBE_SIGMAS * sigma_m
                and _relief_prefers(free.camera, res.camera, terrain, photo_rgb, scene,
                                    mask, held_support)):
            res = free
        accepted = res is free
        if free is not None:
            log.info("calibration round %d: the free fit's position %s m from the prior "
                     "(%s)", k + 1, np.round(free.camera.center - C, 2).tolist(),
                     "kept" if accepted else "held at the prior")
        if k >= CALIBRATION_ROUNDS and not accepted:
            break  # an extra round only ever adds a position the GCPs moved
        # the next synthetic view is rendered where the GCPs put the camera when free
        # (if that is within PROBE_SIGMAS of the prior), whether or not the test let
        # them move it: a view nearer the true position shows the near ground as the
        # photo does, and its matches (near ones with parallax among them) decide the
        # next round's test (not for relief matches: their height scan has placed the
        # camera where the near ground matches, and a rejected free fit would lose them)
        probe = res
        if (free is not None and auto is not None and auto.source != RELIEF_SOURCE
                and np.linalg.norm(free.camera.center - C) <= PROBE_SIGMAS * sigma_m):
            probe = free
        step = float(np.linalg.norm(probe.camera.center - current.center))
        result, table, current, moved = res, both, probe.camera, accepted
        if k + 1 >= CALIBRATION_ROUNDS and not (accepted and step >= POSITION_SETTLED_M):
            break
    if (moved and joint is not None
            and np.linalg.norm(joint[0].center - result.camera.center) > sigma_m):
        # the calibration freed the position, but somewhere else than the joint fit
        # moved it: neither confirms the other (a cloud bank and cumulus, seed 200 of
        # bench_register_clouds.py's scene 0: the free fit went 26 m off the prior, the
        # joint fit 2.7 m down, and the joint fit won with the near ground 88 px off)
        log.info("the calibration's free position lies %.1f m from the joint fit's: "
                 "the joint fit is held at the prior", float(np.linalg.norm(
                     joint[0].center - result.camera.center)))
        moved = False
    if (joint is not None and not moved
            and np.linalg.norm(joint[0].center - C) > POSITION_SETTLED_M):
        # the GCPs do not say where the camera is (the position test held it, no
        # calibration ran to test it, or the one that freed it put it elsewhere), so
        # the joint fit may not move it either: refit it at the prior (a sepia print's
        # matches let it move the height 3.5 m, 115 px off over the near ground, and it
        # won on its skyline RMS; with a cloud bank over the middle distance 15 far
        # SIFT matches moved it 2.8 m, the calibration rounds found none, and the near
        # ground was 93 px off)
        joint_cam, joint_table = joint
        joint_cam = _refit_skyline(joint_cam.replace(position=tuple(map(float, C))),
                                   terrain, sky, tol_px, fov, scene=scene,
                                   gcps=joint_table)
        joint = (joint_cam, joint_table)
    return result, table, joint, scan


def _near_ground_resolved(dem: Terrain, C) -> bool:
    """Whether the DEM knows its surface at the prior ``C`` well enough for the position
    scan's near view (:data:`POSITION_SCAN_MAX_GROUND_M`): a summit or a ridge crest
    on a coarse DEM spans tens of metres within the cells round the camera, and the
    scan, which finds where the near ground rendered on the DEM looks as in the photo,
    then moves the camera to wherever that smoothed ground happens to fit (9 m off a
    true position on the summit stand-in's 25 m DEM), and its result became a 2 m
    prior the GCPs could no longer move."""
    from .ground import ground_at_camera

    u = ground_at_camera(dem, C).uncertainty
    if not (u <= POSITION_SCAN_MAX_GROUND_M):
        log.info("no position scan: the DEM's surface at the position is uncertain by "
                 "%.1f m (more than %.1f m)", u, POSITION_SCAN_MAX_GROUND_M)
        return False
    return True


def _adopt_position_scan(cam: Camera, terrain: Terrain, photo_rgb, drape_path, mask, C,
                         sigma_m: float):
    """The position scan (:func:`glmono.register_position.scan_position`) about ``cam``
    when it moves the camera by :data:`POSITION_SCAN_MIN_MOVE_M` or more (within
    PROBE_SIGMAS of the prior ``C``) and the near view's dissimilarity (1 - correlation)
    falls to 1 / :data:`POSITION_SCAN_GAIN` of the start's or less; otherwise None.
    ``terrain`` is the DEM as given, not cleared round the prior (:func:`clear_around`):
    holes next to the camera would show in the synthetic near view, not in the photo.

    On scenes whose near ground shows no fine texture the SIFT matches all lie far away
    and leave the position where the prior put it: with it 5 m off, the terrain near
    the camera was 140-220 px out (bench_register.py --offset 5)."""
    from .gl.passes import Scene
    from .register_position import scan_position

    t = time.perf_counter()
    scene = Scene.create(terrain, origin=C)
    try:
        scan = scan_position(cam, terrain, photo_rgb, sigma_m=sigma_m, scene=scene,
                             drape_path=drape_path, mask=mask,
                             settled_m=POSITION_SCAN_MIN_MOVE_M, start=C)
    finally:
        scene.release()
    if scan is None:
        return None
    seconds = time.perf_counter() - t
    off = float(np.linalg.norm(scan.camera.center - C))
    adopt = (off >= POSITION_SCAN_MIN_MOVE_M and off <= PROBE_SIGMAS * sigma_m
             and scan.dissimilarity_ratio >= POSITION_SCAN_GAIN)
    log.info("position scan (%.1f s): %s the camera %.2f m away (near view dissimilarity "
             "%.1f times lower)", seconds, "moves" if adopt else "would move",
             scan.moved_m, scan.dissimilarity_ratio)
    return scan if adopt else None


def _scan_height(cam: Camera, terrain: Terrain, photo_rgb, scene, mask, C,
                 sigma_m: float) -> Camera:
    """``cam`` at the height within about two position sigmas of the prior's at which the
    most relief matches agree (:func:`glmono.register_match.relief_support`), position
    otherwise unchanged; ``cam`` itself unless that support beats the prior height's by
    :data:`HEIGHT_SCAN_GAIN`.

    Relief matching (snow, no SIFT) finds consistent matches on the far hillside at any
    height near the truth, where a height error moves points by a few pixels only; the
    near ground, which fixes the height, matches only near the right one (Finse, sigma 2
    m: 67 consistent matches at the measured height, 153 at 3 m higher, where calibrate
    puts the camera from the 45 surveyed GCPs, 31 at 2 m lower). The scan steps one
    sigma, then half and a quarter of it around the best. The least squares that follow
    start from the found height and keep the position prior."""
    from .register_match import relief_support

    grey = _grey(photo_rgb)
    support: dict[float, int] = {}

    def at(s: float) -> Camera:
        return cam.replace(position=(float(C[0]), float(C[1]), float(C[2] + s * sigma_m)))

    def score(s: float) -> int:
        if s not in support:
            support[s] = relief_support(grey, at(s), terrain, scene=scene, mask=mask)
        return support[s]

    def best() -> float:
        return max(support, key=lambda s: (support[s], -abs(s)))

    for s in HEIGHT_SCAN_SIGMAS:
        score(s)
    step = float(min(np.diff(HEIGHT_SCAN_SIGMAS)))
    for _ in range(HEIGHT_SCAN_REFINE):
        step /= 2
        b = best()
        score(b - step)
        score(b + step)
    b = best()
    log.info("height scan: %s consistent relief matches at %s m from the prior's height",
             [support[s] for s in sorted(support)],
             [round(float(s) * sigma_m, 2) for s in sorted(support)])
    if support[b] < HEIGHT_SCAN_GAIN * max(support[0.0], 1):
        return cam
    log.info("the relief matches agree best %.2f m from the prior's height (%d against "
             "%d)", b * sigma_m, support[b], support[0.0])
    return at(b)


def _relief_prefers(free: Camera, held: Camera, terrain: Terrain, photo_rgb, scene,
                    mask, held_support: dict) -> bool:
    """Whether the relief matches say the position is the free fit's, not the prior's:
    the relief rendered at ``free`` (the calibration with the position free) has
    :data:`HEIGHT_SCAN_GAIN` times the consistent matches of the relief rendered at
    ``held`` (the position held at the prior), the height scan's criterion
    (:func:`_scan_height`).

    The chi-square test of :func:`position_supported` sees only the GCPs matched at one
    camera: the few near ones that carry the position (each capped) against a threshold
    that grows with all of them. The near ground, rendered at each position in turn,
    matches the photo only near the right one (Finse, sigma 2 m: 63 consistent matches
    at the measured position, 156 at the free fit's, 2.8 m higher, where calibrate puts
    the camera from the 45 surveyed GCPs, while the test's gain was 50.7 against 70.9).
    ``held_support`` caches the support at the prior (the held fits of later rounds
    differ in orientation only: their support, 60-63 on Finse, hardly)."""
    from .register_match import relief_support

    grey = _grey(photo_rgb)
    n_free = relief_support(grey, free, terrain, scene=scene, mask=mask)
    if "n" not in held_support:
        held_support["n"] = relief_support(grey, held, terrain, scene=scene, mask=mask)
    n_held = held_support["n"]
    prefers = n_free >= HEIGHT_SCAN_GAIN * max(n_held, 1)
    log.info("relief matches at the free position: %d, at the prior: %d%s", n_free,
             n_held, ": the position is free" if prefers else "")
    return prefers


def _calibrate_position_if_supported(gcps, start: Camera, C, sigma_m, terrain, crs,
                                     curvature, refraction, principal=None,
                                     min_gain_se=None):
    """Calibrate with the position held at the prior, and with it free under the prior;
    the free one only when it lowers the weighted sum of squares by more than
    POSITION_TEST_CHI2 (3 degrees of freedom at 1 %) times its sigma0² (at least 1),
    i.e. when the GCPs really say where the camera is. ``min_gain_se``: the lens
    selection's least margin (AUTO_GCP_MIN_GAIN_SE when automatic GCPs are among
    ``gcps``). Returns (the chosen result, the free one or None when the free fit
    failed)."""
    # the lens terms the selection may leave held start where a held term belongs (the
    # principal point at the frame's centre, or at ``principal`` (cx, cy): the centre of
    # the picture inside a print's margins; k2, k3, p1, p2 zero), not at a previous
    # round's estimate: held there, they moved tilt and pan by many of their reported σ
    # (benchmarks/bench_register_sigma.py); k1 keeps the skyline fit's or the last round's
    cx, cy = (None, None) if principal is None else principal
    start = start.replace(cx=cx, cy=cy, k2=0.0, k3=0.0, p1=0.0, p2=0.0, fy=None)
    common = dict(robust=True, terrain=terrain, curvature=curvature,
                  refraction=refraction, crs=crs, loo=False, min_gain_se=min_gain_se)
    held = _calibrate_or_simpler(gcps, start.image_size, fixed=("x", "y", "z"),
                                 initial=start.replace(position=tuple(C)), **common)
    try:
        free = _calibrate_or_simpler(gcps, start.image_size, initial=start,
                                     priors={"position": (*C, sigma_m)}, **common)
    except (CalibrationError, GcpError):
        return held, None
    if position_supported(held, free):
        log.info("the GCPs move the position by %.1f m",
                 float(np.linalg.norm(free.camera.center - C)))
        return free, free
    return held, free


def position_supported(held: CalibrationResult, free: CalibrationResult) -> bool:
    """Whether the GCPs say where the camera is: the calibration with the position free
    under its prior (``free``) lowers the weighted sum of squares of the one with it held
    at the prior (``held``), over the same GCPs and each GCP's term capped
    (:func:`_sum_of_squares_gain`), by more than POSITION_TEST_CHI2 (3 degrees of
    freedom at 1 %) times its sigma0² (at least 1), the GCPs counted as at most
    GCP_EFFECTIVE_COUNT independent ones (the position test of registration, and of the
    web app's recalibration from automatic GCPs)."""
    # the GCPs are no better than their nominal sigma_px, however well they agree: the
    # synthetic view's own errors (DEM, rendering) are in all of them (matches of a
    # synthetic photo agree to 0.15 px and still moved the position 0.5 m off)
    s0 = max(free.sigma0, 1.0)
    gain = _sum_of_squares_gain(held, free, POSITION_CAP_CHI2 * s0 ** 2)
    # matches of one synthetic view share its errors: count them as at most
    # GCP_EFFECTIVE_COUNT independent GCPs
    inflation = max(1.0, free.gcps.n_used / GCP_EFFECTIVE_COUNT)
    threshold = POSITION_TEST_CHI2 * inflation * s0 ** 2
    log.info("a free position lowers the sum of squares by %.1f (threshold %.1f)", gain,
             threshold)
    return bool(math.isfinite(gain) and gain > threshold)


def _sum_of_squares_gain(held: CalibrationResult, free: CalibrationResult,
                         cap: float) -> float:
    """How much lower the free camera's weighted sum of squared GCP residuals is than the
    held one's, over every used GCP, each term capped at ``cap`` (MSAC's truncated
    quadratic, in units of the GCPs' sigma_px squared).

    Over the same set, not each fit's own inliers: the robust fit with the position held
    5 m off flags every near GCP as an outlier (their parallax is what says where the
    camera is), and its own sum of squares then looks as good as the free fit's. Capped,
    so that a wrong match the free fit happens to explain gains it no more than ``cap``
    (on the Finse webcam, uncapped, the far relief matches moved the position 10 m)."""
    g = free.gcps
    if len(held.gcps) != len(g):
        return math.inf if held.redundancy <= 0 else (
            held.sigma0 ** 2 * held.redundancy - free.sigma0 ** 2 * free.redundancy)
    use = np.asarray(g.use, bool)

    def cost(cam):
        r = (cam.project(g.xyz[use]) - g.uv[use]) / g.sigma_px[use][:, None]
        r2 = np.sum(r * r, axis=1)
        return float(np.sum(np.minimum(np.where(np.isfinite(r2), r2, cap), cap)))

    return cost(held.camera) - cost(free.camera)


def _calibrate_or_simpler(gcps, size, fixed=(), **kwargs) -> CalibrationResult:
    """glmono.calibrate with its own choice of free parameters (made on the independent
    relief matches, GcpTable.patch_px), or, when that fails (a distortion that folds
    inside the frame: automatic GCPs seldom reach the corners), with
    :data:`FALLBACK_FREE` less ``fixed``."""
    try:
        return calibrate(gcps, size, fixed=fixed, **kwargs)
    except CalibrationError as exc:
        log.info("calibration failed (%s): again with %s free", exc,
                 ", ".join(FALLBACK_FREE))
        return calibrate(gcps, size, free=FALLBACK_FREE, fixed=fixed, user_free=False,
                         **kwargs)


def _independent_count(result: CalibrationResult) -> int | None:
    """How many independent GCPs the σ floor may count (register_sigma's ``effective``):
    of the used relief matches, those that share no patch pixels
    (:func:`glmono.gcps.independent_rows`), at most SIGMA_EFFECTIVE_COUNT; None (the
    default) when there are none."""
    from .register_sigma import SIGMA_EFFECTIVE_COUNT

    g = result.gcps
    patch = g.patches > 0
    used = np.asarray(g.use, bool) & ~np.asarray(result.outlier, bool) & patch
    if not used.any():
        return None
    n = int(independent_rows(g, used).sum())
    return max(1, min(SIGMA_EFFECTIVE_COUNT, n))


def _ground_sigma(result: CalibrationResult, terrain: Terrain,
                  n_given: int) -> np.ndarray | None:
    """(n, 3) σ (m; east, north, up) of the world points of the GCPs of ``result``
    from the DEM (register_sigma.dem_ground_sigma): the automatic GCPs' were looked up
    on it, the first ``n_given`` (hand-picked) were given and have none. Up only: the
    horizontal share of a relief match (RELIEF_CELL_SIGMA of a cell) stays in its
    sigma_px (on the Finse webcam, as a correlated error too, it made σ x of the 4 m
    DSM's registration 0.6 -> 0.9-1.7 m against a 0.01 m error, and hardly moved σ z
    on the 10 m DEM; docs/MEASUREMENTS.md)."""
    from .register_sigma import dem_ground_sigma

    cov = np.asarray(result.covariance, float)
    if not len(result.gcps) or not cov.size or not np.isfinite(cov).all():
        return None  # no covariance (the skyline alone): registration_sigma leaves it
    out = dem_ground_sigma(terrain, result.gcps.xyz)
    out[:n_given] = 0.0
    return out


def _merge(auto: GcpTable | None, user: GcpTable | None) -> GcpTable | None:
    if user is None:
        return auto
    if auto is None:
        return user
    return GcpTable(ids=np.concatenate([user.ids, auto.ids]),
                    uv=np.vstack([user.uv, auto.uv]), xyz=np.vstack([user.xyz, auto.xyz]),
                    use=np.concatenate([user.use, auto.use]),
                    sigma_px=np.concatenate([user.sigma_px, auto.sigma_px]),
                    source="automatic and given GCPs", crs=auto.crs,
                    patch_px=np.concatenate([user.patches, auto.patches]))


#: what a camera without a covariance can be expected to do, and what helps (in no
#: front end's words: the warning reaches the CLI, the web app and batch alike)
SKYLINE_ONLY_ADVICE = (": the skyline fixes the heading and the far terrain, not the lens or "
                       "the near ground (on the Finse webcam with a 25 m DEM: 45 px RMS at "
                       "surveyed points 25 m-2 km away, against 6 px with its 4 m DSM); "
                       "check the report picture, and add 2-3 hand-picked GCPs, a finer "
                       "DEM or an orthophoto of the area")


#: the skyline-only warning's clause on the uncertainty, without and with a sigma
_NOT_ESTIMATED = "; its uncertainty is not estimated"
_SKYLINE_SIGMA = ("; its sigma comes from the skyline's residuals, the position prior, the "
                  "lens terms it holds and the DEM's silhouette (sigma_note)")


def _skyline_only_result(cam: Camera, table: GcpTable | None,
                         joint: bool = False) -> CalibrationResult:
    """A CalibrationResult for a camera fitted to the skyline alone (no usable GCPs), or,
    with ``joint``, to the skyline and the GCPs of ``table`` together (_fit_skyline)."""
    empty = table if table is not None else GcpTable(
        ids=np.array([], dtype=str), uv=np.zeros((0, 2)), xyz=np.zeros((0, 3)),
        use=np.zeros(0, bool), sigma_px=np.zeros(0), source="automatic GCPs", crs=cam.crs)
    res = cam.project(empty.xyz) - empty.uv if len(empty) else np.zeros((0, 2))
    free = (("x", "y", "z") if joint else ()) + FIT_NAMES
    if joint:
        used = np.hypot(*res[empty.use].T)
        rmse = float(np.sqrt(np.mean(used ** 2))) if len(used) else math.nan
        warning = ("the camera is the joint fit of the skyline and the automatic GCPs "
                   "(glmono.calibrate on the GCPs alone fitted the skyline worse)"
                   + _NOT_ESTIMATED + SKYLINE_ONLY_ADVICE)
    else:
        rmse = math.nan
        warning = ("no automatic GCPs usable: the camera is fitted to the skyline alone"
                   + _NOT_ESTIMATED + SKYLINE_ONLY_ADVICE)
    record = {"rmse_px": None if math.isnan(rmse) else rmse, "free": list(free),
              "sigma": {}, "covariance": None, "covariance_params": list(free),
              "start": "skyline", "warnings": [warning]}
    n = len(empty)
    return CalibrationResult(camera=cam.replace(calibration=record), gcps=empty,
                             residuals_px=res, residuals_m=np.zeros(n),
                             outlier=np.zeros(n, bool), check=np.zeros(n, bool),
                             free=free, covariance=np.full((len(free), len(free)), np.nan),
                             sigma={}, sigma0=math.nan, rmse_px=rmse,
                             check_rmse_px=None, loo_rmse_px=None, redundancy=0,
                             start_method="skyline", warnings=record["warnings"])


def _with_skyline_sigma(result: CalibrationResult, xyz: np.ndarray, dem: Terrain,
                        sky: Skyline, tol_px: float, position_sigma: float
                        ) -> CalibrationResult:
    """``result`` (a camera fitted to the skyline alone) with the covariance of
    :func:`glmono.register_sigma.skyline_sigma` (``xyz`` (m, 3) the DEM skyline's points
    at its camera, :func:`dem_skyline`; the DEM's height errors of ``dem``); unchanged
    when too few skyline points fit."""
    cam = result.camera
    est = skyline_sigma(cam, xyz, sky, FIT_NAMES, position_sigma=position_sigma,
                        tol_px=tol_px, effective_points=SKYLINE_EFFECTIVE_POINTS,
                        priors={"k1": K1_PRIOR_SIGMA}, terrain=dem,
                        k2_tied=SKYLINE_K2_TIED)
    if est is None:
        return result
    log.info("sigma: %s", est.note())
    sigma = est.sigma
    warnings = [w.replace(_NOT_ESTIMATED, _SKYLINE_SIGMA) for w in result.warnings]
    record = dict(cam.calibration or {})
    record.update({"covariance": est.covariance.tolist(), "covariance_params":
                   list(est.names), "held": list(est.held), "sigma": dict(sigma),
                   "sigma_held_prior": dict(est.held), "sigma_parts": est.parts,
                   "sigma_note": est.note(), "warnings": warnings})
    return dataclasses.replace(result, covariance=est.covariance, sigma=sigma,
                               held=tuple(est.held), warnings=warnings,
                               camera=cam.replace(calibration=record))


def register(photo, terrain: Terrain, position, **kwargs) -> CalibrationResult:
    """Register a photo with no GCPs; the same result object as :func:`glmono.calibrate`.

    photo : a path, a :class:`glmono.photo.Photo` or an (H, W, 3) array. terrain : a
    Terrain (:func:`glmono.load_dem`). position : (x, y, z) in the terrain's CRS. Other
    keyword arguments: see :func:`register_photo`.
    """
    from .photo import Photo, read_photo

    if isinstance(photo, (str, bytes)) or hasattr(photo, "__fspath__"):
        photo = read_photo(photo)
    rgb = photo.as_rgb8() if isinstance(photo, Photo) else np.asarray(photo)
    kwargs.setdefault("crs", terrain.crs.to_string() if terrain.crs is not None else None)
    return register_photo(rgb, terrain, position, **kwargs).result


def write_gcps_csv(path, result: CalibrationResult, *, overwrite: bool = True) -> None:
    """The GCPs of a registration as a CSV that ``glmono calibrate`` reads
    (id,u,v,x,y,z,use,sigma_px,patch_px,residual_px; use = 0 for outliers; patch_px the
    side of a relief match's patch, 0 for a point), written atomically."""
    import csv

    from .io import atomic_path

    require_path(path, "write_gcps_csv(path, result, *, overwrite)")
    g = result.gcps
    res = np.hypot(*result.residuals_px.T) if len(g) else np.zeros(0)
    with atomic_path(path, overwrite) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "u", "v", "x", "y", "z", "use", "sigma_px", "patch_px",
                    "residual_px"])
        for i in range(len(g)):
            use = int(bool(g.use[i]) and not bool(result.outlier[i]))
            w.writerow([g.ids[i], f"{g.uv[i, 0]:.3f}", f"{g.uv[i, 1]:.3f}",
                        f"{g.xyz[i, 0]:.3f}", f"{g.xyz[i, 1]:.3f}", f"{g.xyz[i, 2]:.3f}",
                        use, f"{g.sigma_px[i]:.4g}", f"{g.patches[i]:g}", f"{res[i]:.3f}"])
