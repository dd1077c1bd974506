"""The skyline of a photo: where the sky ends, column by column, by classical image processing.

The photo is reduced to a working width (:data:`WORK_WIDTH` px). Each pixel gets a
texture value t (local mean of the gradient magnitude of the grey image, so smooth sky and
smooth cloud are low, terrain and rock high) and each row boundary an edge value g (colour
change across it, from pixels a few rows above to a few rows below). The skyline is the
path y(u) (one row per column) that minimises

    sum_u [ -g(y, u) / g_scale + LAMBDA_ABOVE * mean(t above y) / t_scale
            - LAMBDA_BELOW * mean(t in a band below y) / t_scale ] + SMOOTH * |y(u) - y(u-1)|

found by dynamic programming over the columns. A column's skyline is trusted when the sky
above it is smooth, different from the ground below and holds no edge nearly as strong
as the boundary's own unless every such edge is soft, a cloud's (see
:func:`_clouds_above`); borders of
one flat colour (a photochrom's white frame), ``mask`` pixels (captions, people,
timestamps) and the rows next to them are left out.

Coordinates: pixels (u, v) of the full photo, (0, 0) = centre of the top-left pixel; the
skyline point of column u is the boundary between the last sky pixel and the first
non-sky pixel (v = row - 0.5).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError

#: working width of the detection (px); the result is scaled back to the photo
WORK_WIDTH = 640
#: weights of the path cost (see the module docstring)
LAMBDA_ABOVE = 1.0
LAMBDA_BELOW = 0.5
SMOOTH = 0.05
LAMBDA_EDGE_ABOVE = 1.5
EDGE_GAP = 5
#: weight of the second pass's sky-colour term, the part of each column's first-pass sky
#: that samples the sky's colours, and how many colours (k-means clusters) it has
LAMBDA_COLOUR = 1.0
SKY_SAMPLE = 0.6
SKY_CLUSTERS = 4
#: the sky-colour check of each column (see _sky_like_above): rows above the boundary
#: left out and sampled, the share of the columns a row's sky model needs, and how far
#: (x the sky's own 90th-percentile spread, plus a slack in grey levels) a column may be
SKY_MARGIN = 2
SKY_BAND = 4
MIN_SKY_COLUMNS = 0.05
SKY_COLOUR_SLACK = 3.0
SKY_COLOUR_FACTOR = 2.0
#: a flat border is a frame (filled in, see detect_skyline) when the photo inside it
#: differs from it by more than this (grey levels)
FRAME_STEP = 10.0
#: a column is not trusted when the sky above its boundary holds an edge this strong
#: against the boundary's own (both capped at the edge scale; see detect_skyline): on
#: Finse and the synthetic scenes, columns on the true skyline reach 0.29 and 0.24
#: (unless every such edge is soft, a cloud's: _clouds_above)
EDGE_ABOVE_TRUST = 0.35
#: largest row step between neighbouring columns of the path (working px)
MAX_STEP = 12
#: a column is trusted when its sky is this much smoother than its ground...
TEXTURE_RATIO = 0.5
#: ...and it has at least this many working rows of sky above the skyline
MIN_SKY_ROWS = 3
#: an object standing against the sky (a person, a cairn, a summit cross): the skyline
#: rises by at least OBJECT_RISE working rows at OBJECT_STEEP x MAX_STEP rows per column
#: or steeper (terrain's skyline is the upper envelope of continuous silhouettes: it
#: rarely climbs at more than ~80°) and falls back as steeply within OBJECT_WIDTH of
#: the columns
#: a skyline point whose colour step takes more than SOFT_FACTOR times the photo's
#: lower quartile of rows and more than SOFT_MIN_PX (photo px; measured over
#: SOFT_REACH / 2 px either side) is a cloud's soft edge, not a silhouette (see
#: _soft_edges): on the Finse webcam the silhouette's steps take 1.4 px (median; 99th
#: percentile 3.3, largest 4.8), on the synthetic scenes 1-5 px; a cloud's top against
#: an overcast sky (its edge fading over 3 % of the frame's height) 6-13 px
SOFT_REACH = 16
SOFT_FACTOR = 3.0
SOFT_MIN_PX = 5.0
OBJECT_RISE = MAX_STEP
OBJECT_STEEP = 0.7
OBJECT_WIDTH = 0.15


@dataclass(frozen=True)
class Skyline:
    """The detected skyline of a photo.

    u : (n,) column positions in photo pixels (the centres of the working columns).
    v : (n,) skyline row in photo pixels (boundary between sky and ground); NaN where
        the column is not trusted.
    image_size : (W, H) of the photo.
    scale : photo pixels per working pixel.
    sky_fraction : fraction of the trusted columns' pixels that are sky.
    """

    u: np.ndarray
    v: np.ndarray
    image_size: tuple[int, int]
    scale: float

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.v)

    @property
    def coverage(self) -> float:
        """Fraction of the columns with a trusted skyline."""
        return float(np.mean(self.valid)) if len(self.v) else 0.0

    def points(self) -> np.ndarray:
        """(m, 2) trusted skyline points (u, v) in photo pixels."""
        ok = self.valid
        return np.column_stack([self.u[ok], self.v[ok]])

    def row_at(self, u) -> np.ndarray:
        """Skyline row (photo px) at columns u (any shape); NaN where not trusted or
        between two columns of which one is not."""
        u = np.asarray(u, dtype=float)
        out = np.interp(u, self.u, np.where(self.valid, self.v, 0.0))
        bad = np.interp(u, self.u, (~self.valid).astype(float)) > 0
        out[bad | (u < self.u[0] - self.scale) | (u > self.u[-1] + self.scale)] = np.nan
        return out


def read_mask(path, image_size) -> np.ndarray:
    """(H, W) bool, True = ignore the pixel: a mask image whose non-zero (white) pixels are
    to be ignored (any size; it is stretched to the photo)."""
    import os

    from PIL import Image

    name = os.fspath(path)
    try:
        im = Image.open(name).convert("L")
    except (OSError, ValueError) as exc:
        raise InputError(f"{name}: cannot read the mask image ({exc})") from None
    W, H = image_size
    if im.size != (W, H):
        im = im.resize((W, H), Image.NEAREST)
    return np.asarray(im) > 127


def _flat_border(grey: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns at the image's edges that are one flat colour (a printed frame),
    grown inwards while they stay flat: (H, W) bool, and the part of it (H, W) bool whose
    run ends in a step of more than :data:`FRAME_STEP` grey levels (a frame's inner edge,
    not a clear sky that fades into the photo)."""
    H, W = grey.shape
    out = np.zeros((H, W), bool)
    framed = np.zeros((H, W), bool)

    def flat(line):
        return line.std() < 4.0 and (line.mean() > 200 or line.mean() < 40)

    for axis, n in ((0, H), (1, W)):
        lines = grey if axis == 0 else grey.T
        for order in (np.arange(n), np.arange(n - 1, -1, -1)):
            run = 0
            while run < n and flat(lines[order[run]]):
                run += 1
            if run == 0:
                continue
            side = order[:run]
            # the line just past the run may blend the two (resampling): the next one
            beyond = order[min(run + 1, n - 1)]
            step = abs(float(lines[beyond].mean()) - float(lines[order[run - 1]].mean()))
            for m in ((out, framed) if step > FRAME_STEP else (out,)):
                if axis == 0:
                    m[side] = True
                else:
                    m[:, side] = True
    return out, framed


def detect_skyline(rgb: np.ndarray, mask: np.ndarray | None = None,
                   work_width: int = WORK_WIDTH) -> Skyline:
    """The skyline of a photo.

    rgb : (H, W, 3) or (H, W) uint8 (or float 0..255) photo. mask : optional (H, W)
    bool, True = pixel to ignore. Returns a :class:`Skyline` (NaN rows where no sky is
    trusted).
    """
    import cv2
    from scipy.ndimage import binary_dilation, distance_transform_edt, uniform_filter

    img = np.asarray(rgb)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    img = img[..., :3].astype(np.float32)
    H, W = img.shape[:2]
    scale = max(1.0, W / float(work_width))
    w, h = int(round(W / scale)), int(round(H / scale))
    small = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    sx, sy = W / w, H / h
    grey = small.mean(axis=2)
    ignore, fill = _flat_border(grey)
    if mask is not None:
        m = cv2.resize(mask.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
        ignore |= m
        fill |= m
    if fill.any() and not (ignore | fill).all():
        # the working pixels along a frame's or a mask's edge blend it with the photo
        # (resampling): they are ignored too; ignored pixels take the colour of the
        # nearest kept one, so that the edge and texture filters see no step where a
        # frame or a caption meets the photo
        fill = binary_dilation(fill)
        ignore |= fill
        near = distance_transform_edt(ignore, return_distances=False, return_indices=True)
        small = small[near[0], near[1]]
        grey = small.mean(axis=2)
    # texture: local mean gradient magnitude of the grey image
    gy, gx = np.gradient(cv2.GaussianBlur(grey, (0, 0), 0.8))
    tex = uniform_filter(np.hypot(gx, gy), 5)
    tex = np.where(ignore, 0.0, tex)
    # edge across a row boundary y (between rows y-1 and y): colour change over 2 rows
    blur = cv2.GaussianBlur(small, (0, 0), 1.0)
    d = 2
    pad = np.pad(blur, ((d, d), (0, 0), (0, 0)), mode="edge")
    above, below = pad[:-2 * d][: h], pad[2 * d:][: h]
    g = np.linalg.norm(above - below, axis=2)  # boundary y at row index y
    g[ignore] = 0.0
    t_scale = max(float(np.percentile(tex[~ignore], 75)) if (~ignore).any() else 1.0, 1e-3)
    g_scale = max(float(np.percentile(g[~ignore], 99)) if (~ignore).any() else 1.0, 1e-3)
    # mean texture above each boundary y (rows 0..y-1, ignoring masked rows)
    valid = (~ignore).astype(float)
    cum_t = np.vstack([np.zeros((1, w)), np.cumsum(tex * valid, axis=0)])
    cum_n = np.vstack([np.zeros((1, w)), np.cumsum(valid, axis=0)])
    above_t = cum_t[:h] / np.maximum(cum_n[:h], 1.0)
    band = max(4, h // 40)
    idx = np.minimum(np.arange(h) + band, h)
    below_t = (cum_t[idx] - cum_t[:h]) / np.maximum(cum_n[idx] - cum_n[:h], 1.0)
    # the strongest edge above each boundary: the sky has none, so a boundary with a
    # faint ridge above it (one faded by haze) is not the skyline
    # (from EDGE_GAP rows above on: the boundary's own edge is a few rows wide)
    max_above = np.vstack([np.zeros((EDGE_GAP, w)), np.maximum.accumulate(
        np.minimum(g / g_scale, 1.0), axis=0)])[:h]
    cost = (-g / g_scale + LAMBDA_ABOVE * above_t / t_scale
            - LAMBDA_BELOW * below_t / t_scale + LAMBDA_EDGE_ABOVE * max_above)
    cost[0] = LAMBDA_ABOVE * 0.0 - LAMBDA_BELOW * below_t[0] / t_scale  # no sky at all
    path = _dp_path(cost, MAX_STEP, SMOOTH)
    # second pass: the sky's own colours (from the upper part of what the first pass
    # calls sky) penalise pixels of other colours above the boundary (snow or a pale
    # slope under a grey sky), and reward them below it
    nonsky = _non_sky_colour(blur, path, ignore)
    if nonsky is not None:
        cum_c = np.vstack([np.zeros((1, w)), np.cumsum(nonsky * valid, axis=0)])
        above_c = cum_c[:h] / np.maximum(cum_n[:h], 1.0)
        below_c = (cum_c[idx] - cum_c[:h]) / np.maximum(cum_n[idx] - cum_n[:h], 1.0)
        cost2 = cost + LAMBDA_COLOUR * (above_c - below_c)
        cost2[0] = cost[0] - LAMBDA_COLOUR * below_c[0]
        path = _dp_path(cost2, MAX_STEP, SMOOTH)
    # trust: smooth sky above, rougher ground below, enough sky rows
    cols = np.arange(w)
    n_above = cum_n[path, cols]
    sky_t = above_t[path, cols]
    ground_t = below_t[path, cols]
    contrast = g[path, cols] / g_scale
    ok = (n_above >= MIN_SKY_ROWS) & (sky_t < TEXTURE_RATIO * np.maximum(ground_t, 1e-6)) \
        & (contrast > 0.1) & (path > 0)
    # a boundary with an edge above it in its "sky" a good part as strong as its own
    # passed a faint skyline over (snow in shade under a white sky, read as a grey
    # cloud: the Finse webcam's path ran 25-35 px low along the first rocks there)
    # ...unless every such edge is soft: a cloud's in the sky (see _clouds_above)
    strong = EDGE_ABOVE_TRUST * np.minimum(contrast, 1.0)
    cloudy = ok & (max_above[path, cols] >= strong)
    ok &= ~cloudy
    # the boundary must not run along masked pixels
    near = np.zeros_like(ok)
    for k in (-2, -1, 0, 1):
        near |= ignore[np.clip(path + k, 0, h - 1), cols]
    ok &= ~near
    sky_like = _sky_like_above(blur, path, ok, ignore)
    ok &= sky_like
    cloudy &= sky_like & ~near
    ok |= cloudy & _clouds_above(img, g / g_scale, path, cloudy, strong, ok, sy)
    v_work = path - 0.5  # boundary between working rows path-1 and path
    v = (v_work + 0.5) * sy - 0.5
    u = (cols + 0.5) * sx - 0.5
    v = np.where(ok, v, np.nan)
    v = _without_objects(_refine_rows(img, u, v, sy), sy)
    # (after the objects: a rise and a fall are found on the path as it is)
    v = np.where(_soft_edges(img, u, v), np.nan, v)
    return Skyline(u=u, v=v, image_size=(W, H), scale=float(sx))


def _edge_widths(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(n,) how many rows (photo px) each skyline point's colour step takes: the
    colour difference between the rows SOFT_REACH/2-SOFT_REACH px above and below the
    boundary (means over 3 columns) over the largest one-row step within SOFT_REACH/2
    of it (central differences); NaN where not known. A silhouette against the sky is
    a step of a pixel or two (the lens's blur); a cloud's edge against the sky fades
    over many."""
    H, W = img.shape[:2]
    out = np.full(len(u), np.nan)
    w = SOFT_REACH // 2
    for i in np.flatnonzero(np.isfinite(v)):
        c = int(np.clip(round(u[i]), 0, W - 1))
        r = int(np.floor(v[i] + 0.5))  # the first row below the boundary
        if r - 2 * w < 0 or r + 2 * w > H:
            continue
        prof = img[r - 2 * w:r + 2 * w, max(0, c - 1):c + 2].mean(axis=1)
        step = np.linalg.norm(prof[:w].mean(axis=0) - prof[-w:].mean(axis=0))
        grad = np.linalg.norm(prof[2:] - prof[:-2], axis=1) / 2.0  # rows 1 .. 4w-2
        out[i] = step / max(float(grad[w - 1:3 * w - 1].max()), 1e-6)
    return out


def _soft_limit(width: np.ndarray) -> float | None:
    """The width (photo px) beyond which a colour step is soft: SOFT_FACTOR x the lower
    quartile of the skyline's known step widths ``width`` (n,), at least SOFT_MIN_PX;
    None when fewer than 10 are known."""
    known = np.isfinite(width)
    if known.sum() < 10:
        return None
    return max(SOFT_FACTOR * float(np.percentile(width[known], 25)), SOFT_MIN_PX)


def _clouds_above(img: np.ndarray, edge: np.ndarray, path: np.ndarray,
                  cloudy: np.ndarray, strong: np.ndarray, ok: np.ndarray,
                  sy: float) -> np.ndarray:
    """(w,) bool: the columns ``cloudy`` whose every strong edge in the "sky" above the
    boundary is soft, a cloud's in the sky and not a faint ridge passed over.

    edge : (h, w) edge value of each working row boundary over the edge scale; path
    (w,) the boundary rows; strong (w,) how strong an edge above counts; ok (w,) the
    columns trusted so far, whose skyline's step widths set what is soft
    (:func:`_soft_limit`); sy photo px per working row. The strong edges are the local
    maxima of ``edge`` along the column from EDGE_GAP rows above the boundary up; each
    one's width is measured at full resolution (:func:`_edge_widths`). A silhouette is a
    step of a pixel or two however faint (haze lowers its contrast, not its
    sharpness; the Finse webcam's faint ridges over snow in shade 0.2-1.6 px); a cloud's
    edge against the sky fades over many (the synthetic cumulus 6-13 px). Measured: on
    the synthetic scenes' cumulus this gives back the columns the edge check took out,
    on the true skyline (see docs/MEASUREMENTS.md, Clouds)."""
    w = edge.shape[1]
    out = np.zeros(w, bool)
    if not cloudy.any():
        return out
    sx = img.shape[1] / w
    limit = _soft_limit(_edge_widths(img, (np.arange(w) + 0.5) * sx - 0.5,
                                     np.where(ok, path * sy - 0.5, np.nan)))
    if limit is None:
        return out
    cols, rows = [], []
    for c in np.flatnonzero(cloudy):
        col = edge[:max(path[c] - EDGE_GAP + 1, 0), c]
        peak = (col >= strong[c]) & (col >= np.r_[0.0, col[:-1]]) & \
            (col >= np.r_[col[1:], 0.0])
        for y in np.flatnonzero(peak):
            cols.append(c)
            rows.append(y)
    if not cols:
        return out
    cols, rows = np.asarray(cols), np.asarray(rows)
    # (the photo's top row repeated above it: a cloud's edge near the frame's top is
    # measured too; a cut-off edge comes out sharper than it is, so not trusted)
    top = np.pad(img, ((SOFT_REACH, 0), (0, 0), (0, 0)), mode="edge")
    width = _edge_widths(top, (cols + 0.5) * sx - 0.5, rows * sy - 0.5 + SOFT_REACH)
    soft = np.isfinite(width) & (width > limit)
    out[np.unique(cols)] = True
    out[cols[~soft]] = False  # one sharp (or unmeasured) strong edge above: not trusted
    return out


def _soft_edges(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(n,) bool: skyline points whose colour step is soft (:func:`_edge_widths` more
    than SOFT_FACTOR times the photo's lower quartile, which clouds over part of the
    skyline hardly move, and more than SOFT_MIN_PX): the path ran
    along the edge of a cloud against the sky (a cloud on a peak, its top taken for
    the ridge) or along fog, not along a silhouette."""
    width = _edge_widths(img, u, v)
    limit = _soft_limit(width)
    if limit is None:
        return np.zeros(len(u), bool)
    return np.isfinite(width) & (width > limit)


def _without_objects(v: np.ndarray, sy: float) -> np.ndarray:
    """The skyline rows (w,) (photo px, NaN = not trusted) with the columns of objects
    standing against the sky set to NaN: a stretch of at most OBJECT_WIDTH of the
    columns between a steep rise and a steep fall (see OBJECT_RISE; ``sy`` photo px per
    working row). People on a summit in the foreground rise above the far skyline: the
    path follows their outline (on a stand-in with two people reaching 110 px above it,
    the camera found from the skyline was 2.2 px off instead of 0.3)."""
    out = v.copy()
    idx = np.flatnonzero(np.isfinite(v))
    if len(idx) < 3:
        return out
    d = np.diff(v[idx]) / sy  # working rows between consecutive trusted columns
    gap = np.diff(idx)
    steep = (np.abs(d) >= OBJECT_RISE) & (np.abs(d) >= OBJECT_STEEP * MAX_STEP * gap)
    rises = np.flatnonzero(steep & (d < 0))  # up in the photo: rows decrease
    falls = np.flatnonzero(steep & (d > 0))
    for k in rises:
        after = falls[falls > k]
        if not len(after):
            continue
        a, b = idx[k + 1], idx[after[0]]  # first and last column of the object
        if b - a + 1 <= OBJECT_WIDTH * len(v):
            out[a:b + 1] = np.nan
    return out


def _sky_like_above(blur: np.ndarray, path: np.ndarray, ok: np.ndarray,
                    ignore: np.ndarray) -> np.ndarray:
    """(w,) bool: the pixels just above each column's boundary have the sky's colour of
    their row. The sky changes slowly across the frame (a gradient from the zenith down),
    so each row's sky colour is the median over the columns ``ok`` so far of their sky
    pixels; a column whose "sky" near the boundary is far from it (bright snow or a pale
    slope taken for sky at the top of the frame) is not trusted. Columns pass when too
    few columns show sky to build the model."""
    h, w = blur.shape[:2]
    rows = np.arange(h)[:, None]
    is_sky = (rows < path[None, :] - SKY_MARGIN) & ok[None, :] & ~ignore
    counts = is_sky.sum(axis=1)
    known = counts >= max(3, int(MIN_SKY_COLUMNS * w))
    if known.sum() < 2:
        return np.ones(w, bool)
    model = np.full((h, 3), np.nan)
    for y in np.flatnonzero(known):
        model[y] = np.median(blur[y][is_sky[y]], axis=0)
    yk = np.flatnonzero(known)
    for c in range(3):  # rows without samples take their nearest known rows' colour
        model[:, c] = np.interp(np.arange(h), yk, model[yk, c])
    dist = np.linalg.norm(blur - model[:, None, :], axis=2)  # (h, w)
    spread = float(np.percentile(dist[is_sky], 90)) + SKY_COLOUR_SLACK
    # the band of rows above each boundary (the rows next to it blur into the ground)
    band = np.zeros(w)
    n = np.zeros(w)
    for k in range(SKY_MARGIN, SKY_MARGIN + SKY_BAND):
        y = path - k
        inside = (y >= 0)
        yy = np.clip(y, 0, h - 1)
        use = inside & ~ignore[yy, np.arange(w)]
        band += np.where(use, dist[yy, np.arange(w)], 0.0)
        n += use
    mean = np.where(n > 0, band / np.maximum(n, 1), 0.0)
    return mean <= SKY_COLOUR_FACTOR * spread


def _non_sky_colour(blur: np.ndarray, path: np.ndarray, ignore: np.ndarray):
    """(h, w) in [0, 1]: how unlike the sky's colours each pixel is, or None when the
    first pass found too little sky. The sky's colours: SKY_CLUSTERS k-means centres of
    the pixels in the upper SKY_SAMPLE part of each column's sky."""
    import cv2

    h, w = blur.shape[:2]
    rows = np.arange(h)[:, None]
    sample = (rows < SKY_SAMPLE * path[None, :]) & ~ignore
    pix = blur[sample].reshape(-1, 3).astype(np.float32)
    if len(pix) < 200:
        return None
    if len(pix) > 20000:
        pix = pix[np.random.default_rng(0).choice(len(pix), 20000, replace=False)]
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 1.0)
    cv2.setRNGSeed(0)  # k-means++ seeding: the same skyline on every run
    k = min(SKY_CLUSTERS, len(pix) // 50)
    _, _, centres = cv2.kmeans(pix, k, None, crit, 2, cv2.KMEANS_PP_CENTERS)
    flat = blur.reshape(-1, 3)
    dist = np.min(np.linalg.norm(flat[:, None, :] - centres[None, :, :], axis=2), axis=1)
    d_sky = np.min(np.linalg.norm(pix[:, None, :] - centres[None, :, :], axis=2), axis=1)
    spread = float(np.percentile(d_sky, 90)) + 3.0
    return np.clip((dist.reshape(h, w) / spread - 1.0) / 2.0, 0.0, 1.0)


def _dp_path(cost: np.ndarray, max_step: int, smooth: float) -> np.ndarray:
    """Row per column (w,) minimising sum cost[y_u, u] + smooth |y_u - y_(u-1)|."""
    h, w = cost.shape
    acc = cost[:, 0].copy()
    back = np.zeros((h, w), np.int32)
    rows = np.arange(h)
    for u in range(1, w):
        best = np.full(h, np.inf)
        arg = rows.copy()
        for s in range(-max_step, max_step + 1):
            src = rows + s
            okr = (src >= 0) & (src < h)
            cand = np.full(h, np.inf)
            cand[okr] = acc[src[okr]] + smooth * abs(s)
            better = cand < best
            best[better] = cand[better]
            arg[better] = src[better]
        acc = best + cost[:, u]
        back[:, u] = arg
    path = np.zeros(w, np.int64)
    path[-1] = int(np.argmin(acc))
    for u in range(w - 1, 0, -1):
        path[u - 1] = back[path[u], u]
    return path


def _refine_rows(img: np.ndarray, u: np.ndarray, v: np.ndarray, sy: float) -> np.ndarray:
    """Sub-pixel skyline rows at full resolution: the largest colour step along the column
    within ±1.5 working rows of the coarse row, refined by a parabola through it."""
    H, W = img.shape[:2]
    out = v.copy()
    reach = int(np.ceil(1.5 * sy)) + 1
    for i in np.flatnonzero(np.isfinite(v)):
        c = int(np.clip(round(u[i]), 0, W - 1))
        c0, c1 = max(0, c - 1), min(W, c + 2)
        r0 = int(np.floor(v[i] + 0.5)) - reach
        r1 = int(np.floor(v[i] + 0.5)) + reach
        if r0 < 1 or r1 > H - 1:
            continue
        prof = img[r0 - 1:r1 + 1, c0:c1].mean(axis=1)  # rows r0-1 .. r1
        step = np.linalg.norm(prof[1:] - prof[:-1], axis=1)  # boundary r0 .. r1
        k = int(np.argmax(step))
        frac = 0.0
        if 0 < k < len(step) - 1:
            a, b, cc = step[k - 1], step[k], step[k + 1]
            den = a - 2 * b + cc
            if den < 0:
                frac = 0.5 * (a - cc) / den
        out[i] = r0 + k + frac - 0.5
    return out
