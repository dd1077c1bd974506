"""What in a photo is not landscape: a printed frame, a caption strip and burnt-in text (a
webcam's timestamp), found by themselves.

Old prints and postcards (a photochrom, a scanned postcard) carry a border of one flat
colour (white paper, a black mount) and often a caption: a strip of one flat colour with
text, across the bottom or the top of the picture. Their straight edges are the strongest
edges of the photo and the skyline path takes them for the skyline; this module finds
them, so that :func:`glmono.register.register_photo` ignores them as it would a user's
mask.

A *band* is found from one side of the image (or of the picture inside a frame found
before) inwards:

1. the colour c of its first two lines (the median over them) must be flat: most of
   their pixels within :data:`TOL` of c (the first such lines within :data:`SKIP` of the
   side: a print scanned askew shows wedges of the scanner's bed along its edges);
2. the pixels within the tolerance of c are the band's background; holes in it (text
   strokes, letters) are filled, and each line across the side (a column for the bottom
   side) gives the depth to which the filled background reaches from the side;
3. those depths must lie on one straight line (a robust line fit) along
   :data:`MIN_SPAN` of the side, nearly parallel to it, and the colour must jump across
   that line by more than :data:`MIN_STEP` (a sky that fades through the tolerance has
   no such jump);
4. a *frame* is a band at the image's edge of a neutral colour (paper or mount: light or
   dark, unsaturated), at most :data:`MAX_FRAME` of the image deep; a *caption* is a
   band on the top or bottom side at most :data:`MAX_CAPTION` deep whose background holds
   text: at least :data:`MIN_STROKES` small pieces of another colour, covering
   :data:`TEXT_COVER` of it.

Webcams burn a line of text into a corner of every frame (a date and time, a station's
name), often over the sky, where the skyline path takes its letters for the skyline:
such a line in the top or the bottom quarter of the photo is a *text* band (its box;
see :func:`_text_lines`), over the sky, on a box of its own, or over smooth ground.

A plain landscape photo has no band: its bottom is textured ground, its top a sky with a
gradient and an uneven skyline (tests/test_print_mask.py checks the synthetic scenes).

Coordinates: pixels (u, v) of the photo, (0, 0) = centre of the top-left pixel. Depths
are counted in pixels from the side the band grows from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: colour distance (RGB, 0..255) within which a pixel belongs to a band's background;
#: grown to :data:`TOL_NOISE` x the median distance of the first lines (paper grain)
TOL = 15.0
TOL_NOISE = 3.0
#: the first lines are flat when this share of their pixels lies within the tolerance
FLAT_SHARE = 0.8
#: how far past its start a band's first flat lines may lie (share of the image across)
SKIP = 0.02
#: a band's inner edge: the share of the side along which it is straight (within
#: :data:`LINE_TOL_PX`), its largest slope, and the colour jump across it (RGB distance,
#: at least twice the tolerance)
MIN_SPAN = 0.65
LINE_TOL_PX = 2.5
MAX_SLOPE = np.tan(np.radians(2.0))
MIN_STEP = 30.0
#: largest depth of a frame and of a caption strip (share of the image across the side)
MAX_FRAME = 0.15
MAX_CAPTION = 0.2
#: a frame's colour: unsaturated (max - min channel below this) and light or dark
FRAME_CHROMA = 45.0
FRAME_LIGHT = 170.0
FRAME_DARK = 70.0
#: a caption's text: pieces of another colour in its background, and their share of it
MIN_STROKES = 3
TEXT_COVER = (0.005, 0.6)
#: pixels added to every band's depth (the resampled rows blend it with the picture)
MARGIN_PX = 2
#: text burnt in (see _text_lines): where it is looked for (share of H from the top and
#: from the bottom), the hat filter's square (share of H), the strokes' contrast (grey
#: levels), a letter's height (share of H), the letters a line needs (and the most
#: pieces a band may show: more is texture), the smoothness of its background (grey
#: levels per px), how far a box behind it may reach past the line (letter heights),
#: and the width at which the photo is read (px)
TEXT_REGION = 0.25
TEXT_KERNEL = 0.04
TEXT_CONTRAST = 50.0
TEXT_HEIGHT = (0.01, 0.06)
TEXT_MIN_LETTERS = 5
TEXT_MAX_PIECES = 2000
TEXT_SMOOTH = 2.0
BOX_REACH = 2.0
TEXT_WIDTH = 1000
SIDES = ("top", "bottom", "left", "right")


@dataclass(frozen=True)
class Band:
    """One band found: ``kind`` "frame", "caption" or "text" (a line of text burnt in:
    ``start`` and ``depth`` its box's near and far edge from its side, ``span`` its
    columns), ``side`` (one of :data:`SIDES`),
    ``start`` its first line's depth from that side of the image (px; > 0 inside a
    frame), ``depth`` (n,) its inner edge's depth from the image's side along the side
    (px, one per pixel along it, the fitted line plus :data:`MARGIN_PX`, extended over
    the whole side), ``span`` (lo, hi) the pixels along the side it was found on (a
    frame covers the whole side, a caption its span), ``colour`` (3,) its background (RGB),
    ``straight`` the share of the side on its straight edge."""

    kind: str
    side: str
    start: int
    depth: np.ndarray
    span: tuple[int, int]
    colour: tuple[float, float, float]
    straight: float

    def record(self) -> dict:
        d = self.depth[self.span[0]:self.span[1]]
        return {"kind": self.kind, "side": self.side, "from_px": int(self.start),
                "depth_px": [round(float(d.min()), 1), round(float(d.max()), 1)],
                "span_px": [int(self.span[0]), int(self.span[1])],
                "colour": [round(float(c)) for c in self.colour],
                "straight": round(float(self.straight), 3)}


@dataclass(frozen=True)
class PrintMask:
    """The printed parts of a photo. ``mask`` (H, W) bool, True = not landscape (a
    frame, a caption strip, a line of text); ``bands`` what was found, outermost first
    (text lines last)."""

    mask: np.ndarray
    bands: tuple[Band, ...]

    @property
    def fraction(self) -> float:
        """Share of the photo's pixels masked."""
        return float(self.mask.mean()) if self.mask.size else 0.0

    def summary(self) -> str:
        """One line: what was found, e.g. "frame (top, bottom, left, right), caption
        (bottom): 26 % of the photo"."""
        kinds: dict[str, list[str]] = {}
        for b in self.bands:
            kinds.setdefault(b.kind, []).append(b.side)
        parts = [f"{k} ({', '.join(dict.fromkeys(s))})" for k, s in kinds.items()]
        return f"{', '.join(parts)}: {100 * self.fraction:.0f} % of the photo"

    def picture_centre(self) -> tuple[float, float] | None:
        """(u, v) px: the centre of the picture inside the print's margins, where its
        principal point lies; None when it has none. The margins: the frames, and a
        caption that is the outermost band on its side and crosses the picture's whole
        width (the title printed on the margin's paper under the picture); a caption
        strip inside a frame lies over the picture, and text lines burnt into it (a
        timestamp) do not count either. A print's margins are rarely even (the title
        under the picture), so the scan's own centre can lie tens of pixels off."""
        H, W = self.mask.shape
        inner = {side: 0.0 for side in SIDES}
        for b in self.bands:
            wide = b.side in ("top", "bottom")
            lo, hi = b.span
            inside = (W - inner["left"] - inner["right"]) if wide else \
                (H - inner["top"] - inner["bottom"])
            margin = b.kind == "caption" and inner[b.side] == 0 and hi - lo >= 0.9 * inside
            if b.kind == "frame" or margin:
                inner[b.side] = max(inner[b.side], float(b.depth[lo:hi].max()))
        if not any(inner.values()):
            return None
        return ((inner["left"] + W - inner["right"] - 1) / 2.0,
                (inner["top"] + H - inner["bottom"] - 1) / 2.0)

    def record(self) -> dict:
        """The JSON record of the camera's calibration block (``auto_mask``)."""
        return {"fraction": round(self.fraction, 4),
                "bands": [b.record() for b in self.bands]}


def _oriented(img: np.ndarray, side: str) -> np.ndarray:
    """A view of (H, W, ...) whose row 0 is the given side and rows run inwards."""
    if side == "top":
        return img
    if side == "bottom":
        return img[::-1]
    if side == "left":
        return img.swapaxes(0, 1)
    return img.swapaxes(0, 1)[::-1]


def _line_fit(depth: np.ndarray) -> tuple[float, float, np.ndarray] | None:
    """A robust straight line depth = a x + b through the depths (m,) at x = 0..m-1:
    (a, b, inlier (m,) bool), starting from their median and refitted to the points
    within LINE_TOL_PX."""
    x = np.arange(len(depth), dtype=float)
    a, b = 0.0, float(np.median(depth))
    inl = np.abs(depth - b) <= LINE_TOL_PX
    for _ in range(4):
        if inl.sum() < 2:
            return None
        a, b = np.polyfit(x[inl], depth[inl], 1)
        new = np.abs(depth - (a * x + b)) <= LINE_TOL_PX
        if np.array_equal(new, inl):
            break
        inl = new
    return float(a), float(b), inl


def _band(img: np.ndarray, side: str, start: int, span: tuple[int, int],
          max_depth: float) -> tuple[Band, float, int] | None:
    """The band on ``side`` from line ``start`` inwards, over the pixels ``span`` along
    the side, at most ``max_depth`` px deep (see the module docstring, steps 1-3), with
    its text cover and stroke count; None when there is none."""
    from scipy.ndimage import binary_fill_holes, label

    view = _oriented(img, side)
    n, m = view.shape[:2]
    lo, hi = span
    if hi - lo < 16:
        return None
    # the first two flat lines within SKIP of the start (a print scanned a little
    # askew shows the scanner's bed in wedges along its edges)
    for s0 in range(start, min(n - 2, start + max(1, int(SKIP * n)) + 1)):
        first = view[s0:s0 + 2, lo:hi].reshape(-1, 3)
        c = np.median(first, axis=0)
        d_first = np.linalg.norm(first - c, axis=1)
        tol = max(TOL, TOL_NOISE * float(np.median(d_first)))
        if np.mean(d_first <= tol) >= FLAT_SHARE:
            break
    else:
        return None
    reach = min(n, int(start + max_depth) + 4)
    region = view[s0:reach]
    if region.shape[0] < 6:
        return None
    region = region[:, lo:hi]
    dist = np.linalg.norm(region - c, axis=2)
    back = dist <= tol
    filled = binary_fill_holes(back)
    k = region.shape[0]
    run = np.where(filled.all(axis=0), k, np.argmin(filled, axis=0)).astype(float)
    fit = _line_fit(run)
    if fit is None:
        return None
    a, b, inl = fit
    line = a * np.arange(len(run)) + b
    straight = float(inl.mean())
    if (straight < MIN_SPAN or abs(a) > MAX_SLOPE or line.min() < 1.0
            or line.max() > k - 6):
        return None
    # the colour jump across the edge, a few lines past it (past the blended line)
    cols = np.flatnonzero(inl)
    past = np.clip(np.round(line[cols]).astype(int) + 3, 0, k - 1)
    if np.median(dist[past, cols]) < max(MIN_STEP, 2.0 * tol):
        return None
    # text: pieces of other colours inside the filled background, short of the edge
    rows = np.arange(k)[:, None]
    inside = filled & (rows < line[None, :] - 1)
    holes = inside & ~back
    cover = float(holes.sum() / max(inside.sum(), 1))
    strokes = int(label(holes)[1])
    depth = s0 + a * (np.arange(m) - lo) + b + MARGIN_PX
    band = Band(kind="", side=side, start=int(start), depth=depth, span=(int(lo), int(hi)),
                colour=tuple(float(v) for v in c), straight=straight)
    return band, cover, strokes


def _is_frame(band: Band) -> bool:
    c = np.asarray(band.colour)
    neutral = float(c.max() - c.min()) < FRAME_CHROMA
    return neutral and (c.mean() > FRAME_LIGHT or c.mean() < FRAME_DARK)


def detect_print_mask(rgb: np.ndarray) -> PrintMask:
    """The frame, the caption strips and the burnt-in text lines of a photo (see the
    module docstring).

    rgb : (H, W, 3) or (H, W) uint8 (or float 0..255). Returns a :class:`PrintMask`
    (an empty mask when the photo has neither)."""
    import dataclasses

    img = np.asarray(rgb)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    img = img[..., :3].astype(np.float32)
    H, W = img.shape[:2]
    across = {"top": H, "bottom": H, "left": W, "right": W}
    inner = dict.fromkeys(SIDES, 0)  # depth past the bands found on each side (px)
    edge = dict.fromkeys(SIDES, 0)  # depth where they begin to end (px; spans start there)
    done = dict.fromkeys(SIDES, False)
    bands: list[Band] = []
    # from the edges inwards, layer by layer (a scan's dark bed round a white border,
    # then a caption strip inside it): plain neutral bands are frames, bands with text
    # across the bottom or the top captions (the last band on their side)
    for _ in range(3):
        for side in SIDES:
            if done[side]:
                continue
            wide = side in ("top", "bottom")
            span = ((edge["left"], W - edge["right"]) if wide
                    else (edge["top"], H - edge["bottom"]))
            got = _band(img, side, inner[side], span,
                        (MAX_CAPTION if wide else MAX_FRAME) * across[side])
            if got is None:
                done[side] = True
                continue
            band, cover, strokes = got
            depth = float(band.depth.max())
            text = strokes >= MIN_STROKES and TEXT_COVER[0] <= cover <= TEXT_COVER[1]
            if text and wide and depth - inner[side] <= MAX_CAPTION * across[side]:
                kind = "caption"
                done[side] = True
            elif _is_frame(band) and depth <= MAX_FRAME * across[side]:
                kind = "frame"
            else:
                done[side] = True
                continue
            bands.append(dataclasses.replace(band, kind=kind))
            inner[side] = int(np.ceil(depth))
            edge[side] = int(np.floor(band.depth[band.span[0]:band.span[1]].min()
                                      - MARGIN_PX))
    mask = np.zeros((H, W), bool)
    for band in bands:
        view = _oriented(mask, band.side)
        lo, hi = band.span if band.kind == "caption" else (0, view.shape[1])
        rows = np.arange(view.shape[0])[:, None]
        view[:, lo:hi] |= rows < np.ceil(band.depth[None, lo:hi])
    for side, (u0, v0, u1, v1) in _text_lines(img, mask):
        # a line of text burnt in (a webcam's timestamp, a station name): its box
        near, far = (v0, v1) if side == "top" else (H - v1, H - v0)
        bands.append(Band(kind="text", side=side, start=int(near),
                          depth=np.full(W, float(far)), span=(int(u0), int(u1)),
                          colour=(0.0, 0.0, 0.0), straight=1.0))
        mask[v0:v1, u0:u1] = True
    return PrintMask(mask=mask, bands=tuple(bands))


def _text_lines(img: np.ndarray, exclude: np.ndarray) -> list[tuple[str, tuple]]:
    """Lines of text burnt into the top or the bottom :data:`TEXT_REGION` of the photo
    (a webcam's timestamp, its station's name; over the sky, over the ground, on a box
    of their own): [(side, (u0, v0, u1, v1)), ...], the boxes in photo px, end
    exclusive, each with :data:`MARGIN_PX` round it.

    Strokes are the pixels that a top-hat (light text) or black-hat (dark text) with a
    square of :data:`TEXT_KERNEL` x H lifts by more than :data:`TEXT_CONTRAST` grey
    levels; their connected pieces of a letter's size (:data:`TEXT_HEIGHT` x H high, at
    most as wide as the square) that sit side by side on one line (centres within half
    a letter's height, gaps under 1.5 heights) are a line of text when there are
    :data:`TEXT_MIN_LETTERS` of them and the pixels round them are smooth (the sky, a
    cloud, a box behind the text: median gradient under :data:`TEXT_SMOOTH` grey levels
    per px); text straight on textured ground is left alone (terrain's own small bright
    pieces are not taken for it). A line's box is the letters' with half a letter's
    height round them, grown to the box of one flat colour behind the text when there is
    one (see :func:`_box_behind`). The photo is read at most :data:`TEXT_WIDTH` px wide."""
    import cv2

    H, W = img.shape[:2]
    k = max(1, int(np.ceil(W / TEXT_WIDTH)))
    small = img if k == 1 else cv2.resize(img, (W // k, H // k), interpolation=cv2.INTER_AREA)
    ex = exclude if k == 1 else cv2.resize(exclude.astype(np.uint8), (W // k, H // k),
                                           interpolation=cv2.INTER_NEAREST) > 0
    h, w = small.shape[:2]
    sy, sx = H / h, W / w
    reach = int(TEXT_REGION * h)
    found = []
    for side in ("top", "bottom"):
        rows = slice(0, reach) if side == "top" else slice(h - reach, h)
        v_off = 0 if side == "top" else h - reach
        for u0, v0, u1, v1 in _text_boxes(small[rows], ex[rows], h):
            box = (max(0, int(np.floor(u0 * sx)) - MARGIN_PX),
                   max(0, int(np.floor((v0 + v_off) * sy)) - MARGIN_PX),
                   min(W, int(np.ceil(u1 * sx)) + MARGIN_PX),
                   min(H, int(np.ceil((v1 + v_off) * sy)) + MARGIN_PX))
            found.append((side, box))
    return found


def _text_boxes(img: np.ndarray, exclude: np.ndarray, H: int) -> list[tuple]:
    """The text lines of :func:`_text_lines` in ``img`` (h, w, 3), a band of a photo
    ``H`` px high: [(u0, v0, u1, v1), ...] px in ``img``, end exclusive."""
    import cv2
    from scipy.ndimage import binary_dilation

    h, w = img.shape[:2]
    grey = img.mean(axis=2).astype(np.float32)
    k = max(5, int(round(TEXT_KERNEL * H)) | 1)
    se = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
    h_lo, h_hi = TEXT_HEIGHT[0] * H, TEXT_HEIGHT[1] * H
    gy, gx = np.gradient(cv2.GaussianBlur(grey, (0, 0), 1.0))
    rough = np.hypot(gx, gy)
    boxes = []
    for op in (cv2.MORPH_TOPHAT, cv2.MORPH_BLACKHAT):
        lift = cv2.morphologyEx(grey, op, se)
        # half the strongest lift nearby: the sky between the halos of dark letters
        # outlined in light lifts too, less than the letters
        strokes = (lift > np.maximum(TEXT_CONTRAST, 0.5 * cv2.dilate(lift, se))) & ~exclude
        ink = binary_dilation(strokes, iterations=3)
        n, _, stats, _ = cv2.connectedComponentsWithStats(strokes.astype(np.uint8), 8)
        x, y, bw, bh = (stats[1:, i].astype(float) for i in range(4))
        keep = np.flatnonzero((bh >= h_lo) & (bh <= h_hi) & (bw <= k))
        if len(keep) < TEXT_MIN_LETTERS or len(keep) > TEXT_MAX_PIECES:
            continue
        for members in _lines_of(keep, x, y, bw, bh):
            pad = int(np.ceil(0.5 * np.median(bh[members])))
            u0 = max(0, int(x[members].min()) - pad)
            u1 = min(w, int((x[members] + bw[members]).max()) + pad)
            v0 = max(0, int(y[members].min()) - pad)
            v1 = min(h, int((y[members] + bh[members]).max()) + pad)
            back = ~ink[v0:v1, u0:u1]
            if not back.any() or float(np.median(rough[v0:v1, u0:u1][back])) >= TEXT_SMOOTH:
                continue
            boxes.append(_box_behind(img, ink, (u0, v0, u1, v1), pad))
    return _merged(boxes)


def _merged(boxes: list[tuple]) -> list[tuple]:
    """The boxes (u0, v0, u1, v1) with those that overlap joined into one."""
    out = [list(b) for b in boxes]
    joined = True
    while joined:
        joined = False
        for i in range(len(out)):
            for j in range(i + 1, len(out)):
                a, b = out[i], out[j]
                if a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]:
                    out[i] = [min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]),
                              max(a[3], b[3])]
                    del out[j]
                    joined = True
                    break
            if joined:
                break
    return [tuple(b) for b in out]


def _lines_of(keep: np.ndarray, x, y, bw, bh) -> list[np.ndarray]:
    """Groups of the pieces ``keep`` (indices into the boxes x, y, bw, bh, px) that sit
    side by side on one line, of at least :data:`TEXT_MIN_LETTERS` pieces each."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    keep = keep[np.argsort(x[keep])]
    a_idx, b_idx = [], []
    for a in range(len(keep)):
        i = keep[a]
        for b in range(a + 1, len(keep)):
            j = keep[b]
            hh = max(bh[i], bh[j])
            if x[j] - (x[i] + bw[i]) > 1.5 * hh:
                break
            if abs((y[i] + bh[i] / 2) - (y[j] + bh[j] / 2)) < 0.5 * hh:
                a_idx.append(a)
                b_idx.append(b)
    n = len(keep)
    graph = coo_matrix((np.ones(len(a_idx)), (a_idx, b_idx)), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    return [keep[label == g] for g in np.unique(label)
            if (label == g).sum() >= TEXT_MIN_LETTERS]


def _box_behind(img: np.ndarray, ink: np.ndarray, box: tuple, letter: int) -> tuple:
    """The text line's ``box`` (u0, v0, u1, v1) grown to the box of one flat colour the
    text is printed on, if there is one: the pixels round the letters (not ``ink``) of
    one colour (within :data:`TOL`) that stay within ``letter`` x :data:`BOX_REACH` px
    of the line (a sky of that colour reaches farther: then the line's box is kept)."""
    from scipy.ndimage import label

    u0, v0, u1, v1 = box
    h, w = img.shape[:2]
    back = ~ink[v0:v1, u0:u1]
    c = np.median(img[v0:v1, u0:u1][back], axis=0)
    r = int(BOX_REACH * letter)
    U0, V0, U1, V1 = max(0, u0 - r), max(0, v0 - r), min(w, u1 + r), min(h, v1 + r)
    win = img[V0:V1, U0:U1]
    flat = (np.linalg.norm(win - c, axis=2) <= TOL) | ink[V0:V1, U0:U1]
    lab, _ = label(flat)
    ids = np.unique(lab[v0 - V0:v1 - V0, u0 - U0:u1 - U0][back])
    ids = ids[ids > 0]
    if not len(ids):
        return box
    rr, cc = np.nonzero(np.isin(lab, ids))
    b0, b1, a0, a1 = rr.min(), rr.max() + 1, cc.min(), cc.max() + 1
    # the flat colour runs on to the window's edge inside the image: no box of its own
    leaks = ((b0 == 0 and V0 > 0) or (b1 == V1 - V0 and V1 < h)
             or (a0 == 0 and U0 > 0) or (a1 == U1 - U0 and U1 < w))
    if leaks:
        return box
    return (min(u0, U0 + a0), min(v0, V0 + b0), max(u1, U0 + a1), max(v1, V0 + b1))
