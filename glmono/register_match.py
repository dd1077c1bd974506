"""Matching a photo with the DEM's relief, across modality (snow, rock, haze).

A hillshade or an orthophoto rarely looks like a photo taken on another day: snow hides
the shading, and SIFT finds nothing to match. What survives is where snow lies: it melts
first on convex ground (ridges, knolls, wind-blown edges) and stays in hollows, so the
photo's brightness correlates with the DEM's *relief*, the topographic position index
(TPI = the cell's height minus the mean height around it; :func:`relief_grid`). In the
other direction (dark hollows in a snowless photo) the correlation is negative: both
signs are tried and the one whose matches agree best is kept.

:func:`relief_matches` renders the relief into the camera's view (through the exact LUT),
and for each patch of the view that sees terrain only, finds by normalised cross
correlation (OpenCV ``TM_CCOEFF_NORMED``, at half resolution) where it lies in the photo
within a search window. Most patches find nothing real (ambiguous snow fields): the
matches that move together (a RANSAC homography: for distant terrain a camera
correction is a rotation and a focal length change, i.e. a homography; near terrain
that the position error moves differently is dropped with the outliers) are kept.
Measured on the Finse webcam (README): about 20 % of the patches match within 10 px of
the truth, and of the RANSAC inliers about 95 %. Where the brightness does not follow
the relief (a snowless photo, shaded rock), both signs find a similar few "consistent"
matches by chance (on synthetic snowless scenes 13-16 each, 50-90 px from the truth;
Finse: 62-67 against 15-16): the matches are kept only when the better sign has
:data:`SIGN_RATIO` times the other's.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from .gcps import one_per_cell
from .lookup import Lut
from .terrain import Terrain

log = logging.getLogger("glmono")

#: the relief: DEM height minus the mean over this many cells (a square window)
RELIEF_CELLS = 7
#: patch side and search radius in photo pixels (full resolution) of a photo at least
#: REFERENCE_WIDTH px wide, and the matching scale (photo px per working px). A narrower
#: photo (a scan of a small print, a downscaled copy) gets all three in proportion to
#: its width (:func:`matching_px`, :func:`matching_scale`), so that it is matched as its
#: full-size original: the Finse webcam downscaled to 1000 px matched 41 of 144 patches
#: at the true camera with the full-size values, and from the skyline's camera 12
#: against 11 of the other sign (chance: no automatic GCPs); patches and search in
#: proportion at scale 2, 42 against 22 (still chance); in proportion at scale 1, 186
#: of 633 at the true camera as at full size (167 of 633);
#: benchmarks/bench_register_degraded.py
PATCH_PX = 96
SEARCH_PX = 96
SCALE = 2
REFERENCE_WIDTH = 1600
#: a patch is matched only when this share of it sees terrain (no sky, no holes)
MIN_TERRAIN = 0.95
#: RANSAC threshold of the homography (photo pixels; :func:`matching_px` of it below
#: REFERENCE_WIDTH)
RANSAC_PX = 12.0
MIN_MATCHES = 8
#: the better sign must have this many times the other sign's consistent matches
SIGN_RATIO = 2.0
#: relief_support renders the relief at the matching scale (a LUT of a camera scaled
#: down by this) without the view pass's exact recast of silhouettes: it only counts
#: matches (Finse height scan, 9 heights: the same best height within a 0.5 m step,
#: counts within ~5 % of the full-resolution exact LUT's, at a third of the CPU time)
SUPPORT_LUT_SCALE = SCALE
SUPPORT_EXACT_EDGES = False
#: the registration matches a photo at most this many pixels wide: a wider one (a
#: 6000 x 4000 time-lapse frame) is matched reduced by the smallest integer factor that
#: fits (:func:`reduced`), since the LUT, the synthetic view and SIFT grow with its area
#: (at 6000 x 4500: 34 s a LUT, 24 s and 6.4 GB for the photo's SIFT, each matching
#: round; about 4 s at 2000 x 1500)
MATCH_MAX_WIDTH = 2400


@dataclass(frozen=True)
class ReliefMatches:
    """Photo <-> synthetic view correspondences.

    photo_uv, view_uv : (n, 2) pixels (photo, and the synthetic view at the camera the
    relief was rendered for). score : (n,) the correlation of each match (sign applied).
    sign : +1 when the photo is bright where the ground is convex (snow in hollows),
    -1 for the opposite. n_patches : how many patches were tried.
    """

    photo_uv: np.ndarray
    view_uv: np.ndarray
    score: np.ndarray
    sign: int
    n_patches: int


def relief_grid(terrain: Terrain, cells: int = RELIEF_CELLS) -> np.ndarray:
    """The DEM's relief (rows, cols), metres: minus the topographic position index, so
    that hollows (where snow stays) are positive. Holes are filled with the mean height
    for the window mean and stay NaN in the result."""
    from scipy.ndimage import uniform_filter

    z = terrain.heights
    ok = np.isfinite(z)
    filled = np.where(ok, z, np.nanmean(z) if ok.any() else 0.0)
    out = uniform_filter(filled, cells, mode="nearest") - filled
    return np.where(ok, out, np.nan)


def relief_view(lut: Lut, terrain: Terrain) -> np.ndarray:
    """(H, W) float: the relief of :func:`relief_grid` at each pixel's terrain point; NaN
    where the pixel sees no terrain."""
    from .render import sample_grid

    out = np.full(lut.hit.shape, np.nan)
    hit = lut.hit
    out[hit] = sample_grid(relief_grid(terrain), terrain.x0, terrain.y0, terrain.dx,
                           terrain.dy, lut.x[hit], lut.y[hit])
    return out


def _downscale(a: np.ndarray, s: int) -> np.ndarray:
    import cv2

    H, W = a.shape
    return cv2.resize(a.astype(np.float32), (W // s, H // s), interpolation=cv2.INTER_AREA)


def _patch_matches(photo: np.ndarray, view: np.ndarray, usable: np.ndarray, patch: int,
                   search: int):
    """Best NCC position of each usable patch of ``view`` in ``photo`` (same scale), for
    the view and for its negative: {sign: (centres (n, 2) in the view, positions (n, 2)
    in the photo, scores (n,))} for sign +1 and -1.

    One correlation map serves both signs: the normalised cross correlation of the
    negated patch is the map negated (exactly, in floating point too), so the negative's
    best match is the map's minimum (OpenCV's minMaxLoc finds both, the first of ties
    each, as it would on the negated map)."""
    import cv2

    H, W = view.shape
    hp = patch // 2
    centres, found, scores = [], {1: [], -1: []}, {1: [], -1: []}
    for v in range(hp, H - hp, hp):
        for u in range(hp, W - hp, hp):
            if usable[v - hp:v + hp, u - hp:u + hp].mean() < MIN_TERRAIN:
                continue
            tpl = view[v - hp:v + hp, u - hp:u + hp]
            if float(tpl.std()) <= 1e-6:
                continue
            v0, v1 = max(0, v - hp - search), min(H, v + hp + search)
            u0, u1 = max(0, u - hp - search), min(W, u + hp + search)
            res = cv2.matchTemplate(photo[v0:v1, u0:u1], tpl, cv2.TM_CCOEFF_NORMED)
            worst, best, lo, loc = cv2.minMaxLoc(res)
            centres.append((u, v))
            for sign, at, score in ((1, loc, best), (-1, lo, -worst)):
                found[sign].append((u0 + at[0] + hp, v0 + at[1] + hp))
                scores[sign].append(score)
    c = np.array(centres, float).reshape(-1, 2)
    return {sign: (c, np.array(found[sign], float).reshape(-1, 2),
                   np.array(scores[sign], float)) for sign in (1, -1)}


def matching_px(width: int, px: float) -> float:
    """``px`` (PATCH_PX, SEARCH_PX, RANSAC_PX) for a photo ``width`` px wide: in
    proportion to the width below REFERENCE_WIDTH, unchanged above it."""
    return px * min(1.0, width / REFERENCE_WIDTH)


def matching_scale(width: int) -> int:
    """The matching scale (SCALE) for a photo ``width`` px wide: in proportion to the
    width below REFERENCE_WIDTH (at least 1), unchanged above it."""
    return max(1, int(round(SCALE * min(1.0, width / REFERENCE_WIDTH))))


def relief_matches(photo_grey: np.ndarray, lut: Lut, terrain: Terrain,
                   mask: np.ndarray | None = None, patch_px: int | None = None,
                   search_px: int | None = None, scale: int | None = None,
                   lut_scale: int = 1) -> ReliefMatches | None:
    """Matches of the DEM's relief rendered through ``lut`` with the photo.

    photo_grey : (H, W) grey photo (any range). lut : the LUT of the camera to correct,
    the photo's size, or the size of the photo scaled down by ``lut_scale`` (the LUT of
    glmono.register_position.scaled_camera(camera, lut_scale); ``scale`` must be a
    multiple of it). mask : (H, W) bool photo pixels to ignore (a frame, a caption,
    people). patch_px, search_px : patch side and search radius (full-resolution photo
    px; default :func:`matching_px` of PATCH_PX and SEARCH_PX). scale : photo px per
    working px (default :func:`matching_scale`, at least ``lut_scale``). Returns the
    RANSAC inliers of the better sign (photo pixels of the full photo), or None when
    neither sign gives :data:`MIN_MATCHES` consistent matches.
    """
    import cv2

    H, W = np.shape(photo_grey)[:2]
    patch_px = round(matching_px(W, PATCH_PX)) if patch_px is None else patch_px
    search_px = round(matching_px(W, SEARCH_PX)) if search_px is None else search_px
    s = max(matching_scale(W), lut_scale) if scale is None else max(1, int(scale))
    if lut_scale < 1 or s % lut_scale:
        raise ValueError(f"the matching scale {s} is not a multiple of lut_scale {lut_scale}")
    view = relief_view(lut, terrain)
    usable = lut.hit & np.isfinite(view)
    fill = float(np.nanmean(view[usable])) if usable.any() else 0.0
    view = np.where(usable, view, fill)
    photo = np.asarray(photo_grey, dtype=np.float32)
    if mask is not None and mask.any():
        # masked photo pixels take the mean: they correlate with nothing
        photo = np.where(mask, float(photo[~mask].mean()) if (~mask).any() else 0.0,
                         photo).astype(np.float32)
    ps = _downscale(photo, s)
    vs = _downscale(view, s // lut_scale)
    us = _downscale(usable.astype(np.float32), s // lut_scale) > 0.999
    patch = max(8, patch_px // s)
    search = max(2, search_px // s)
    best = None
    count = {1: 0, -1: 0}
    both = _patch_matches(ps, vs, us, patch, search)
    for sign in (1, -1):
        c, p, sc = both[sign]
        if len(c) < MIN_MATCHES:
            continue
        view_uv = (c + 0.5) * s - 0.5
        photo_uv = (p + 0.5) * s - 0.5
        if mask is not None:
            ui = np.clip(np.rint(photo_uv[:, 0]).astype(int), 0, W - 1)
            vi = np.clip(np.rint(photo_uv[:, 1]).astype(int), 0, H - 1)
            keep = ~mask[vi, ui]
            view_uv, photo_uv, sc = view_uv[keep], photo_uv[keep], sc[keep]
        if len(sc) < MIN_MATCHES:
            continue
        _, inl = cv2.findHomography(view_uv, photo_uv, cv2.RANSAC,
                                    matching_px(W, RANSAC_PX),
                                    maxIters=5000, confidence=0.999)
        if inl is None:
            continue
        inl = inl.ravel().astype(bool)
        count[sign] = int(inl.sum())
        if inl.sum() >= MIN_MATCHES and (best is None or inl.sum() > len(best.score)):
            best = ReliefMatches(photo_uv=photo_uv[inl], view_uv=view_uv[inl],
                                 score=sc[inl], sign=sign, n_patches=len(c))
    if best is not None and count[-best.sign] * SIGN_RATIO > len(best.score):
        # both signs as "consistent": chance agreement, not relief (a snowless photo's
        # shading correlates with the relief at wrong offsets either way)
        log.info("relief matching: %d consistent matches with one sign, %d with the "
                 "other: left out as chance", len(best.score), count[-best.sign])
        return None
    return best


def relief_support(photo_grey: np.ndarray, camera, terrain: Terrain, *, scene=None,
                   mask: np.ndarray | None = None) -> int:
    """How many relief matches agree (the inliers of :func:`relief_matches`) when the
    relief is rendered at ``camera``: the score of the registration's height scan.

    Near terrain moves in the photo with the camera's height (2.8 m at 100 m is 40 px on
    the Finse webcam) while the hillside beyond moves a few pixels: at a wrong height the
    near patches fall outside the search window or off the far terrain's homography, and
    only the far ones agree. The support is highest at the height that brings the near
    ground where the photo shows it.
    """
    from .lookup import compute_lut
    from .register_position import scaled_camera

    r = reduction(camera.width)
    if r > 1:  # the same scale for every height the scan tries
        small, small_mask = reduced(photo_grey, mask, r)
        return relief_support(small, scaled_camera(camera, r), terrain, scene=scene,
                              mask=small_mask)
    k = min(SUPPORT_LUT_SCALE, matching_scale(camera.width))
    if k == 1 and SUPPORT_EXACT_EDGES:
        lut = compute_lut(camera, terrain, scene=scene, warn_fold=False)
    else:
        lut = compute_lut(scaled_camera(camera, k), terrain, scene=scene, warn_fold=False,
                          exact_edges=SUPPORT_EXACT_EDGES)
    rel = relief_matches(photo_grey, lut, terrain, mask=mask, lut_scale=k)
    return 0 if rel is None else len(rel.score)


def reduction(width: int, max_width: int | None = None) -> int:
    """The integer factor a photo ``width`` px wide is matched reduced by (1: as it is;
    see :data:`MATCH_MAX_WIDTH`)."""
    return max(1, -(-int(width) // int(max_width or MATCH_MAX_WIDTH)))


def reduced(photo: np.ndarray, mask: np.ndarray | None, k: int):
    """(photo, mask) reduced by the integer factor ``k``: the means of k x k blocks
    (uint8 photos stay uint8), a block masked where any of its pixels is; the last W % k
    columns and H % k rows are left out, so a reduced pixel's centre u' is the photo's
    (u' + 0.5) k - 0.5 (glmono.register_position.scaled_camera)."""
    img = np.asarray(photo)
    h, w = img.shape[0] // k, img.shape[1] // k
    img = img[:h * k, :w * k]
    small = img.reshape(h, k, w, k, *img.shape[2:]).mean(axis=(1, 3))
    if img.dtype == np.uint8:
        small = small.round().astype(np.uint8)
    small_mask = None if mask is None else \
        np.asarray(mask, bool)[:h * k, :w * k].reshape(h, k, w, k).any(axis=(1, 3))
    return small, small_mask


def spread(photo_uv: np.ndarray, size, count: int) -> np.ndarray:
    """Indices of at most ``count`` of the points (n, 2), one per cell of a grid over
    the frame ``size`` (W, H), so that automatic GCPs cover it evenly."""
    W, H = size
    if len(photo_uv) <= count:
        return np.arange(len(photo_uv))
    return one_per_cell(photo_uv, max(8, int(math.sqrt(W * H / count))))
