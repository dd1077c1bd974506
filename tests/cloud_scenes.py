"""Clouds painted into a photo whose true camera and depth are known.

A cloud here is a soft-edged shape in the image (a union of round puffs whose edge is
frayed by smooth noise) standing at one distance D (m) from the camera: it hides the sky
and every terrain pixel farther than D, and the terrain nearer than D stays in front of
it. Its colour is white at the top and a grey base below, with a little texture; its
opacity ramps from 0 at the edge to ``opacity`` inside over a few percent of the frame.

Kinds (:data:`KINDS`), placed from the true DEM skyline (``skyline_uv`` (m, 2), photo px)
and the true camera's depth (``depth`` (H, W) m, inf = sky):

* ``cumulus``: two or three puffy clouds in the sky, their bases well above the skyline
  (not touching it);
* ``peak``: a cloud sitting on the skyline's highest stretch, hiding ``share`` (default
  20 %) of the skyline's columns, just in front of the terrain there;
* ``bank``: a low cloud bank across the mountain flanks below the skyline (a band
  10-25 % of H under it, most of the width), at the middle distance of the terrain it
  covers, so nearer ridges stay in front;
* ``overcast``: the sky one flat grey (low contrast with snow and rock) with faint
  texture;
* ``fog``: fog in the valley: terrain lower than a level fades into white with distance.
"""

from __future__ import annotations

import numpy as np

KINDS = ("cumulus", "peak", "bank", "overcast", "fog")


def depth_map(camera, terrain) -> np.ndarray:
    """(H, W) distance (m) from ``camera`` to the terrain each pixel sees, inf = sky
    (the exact LUT)."""
    from glmono.lookup import compute_lut

    lut = compute_lut(camera, terrain, warn_fold=False)
    d = np.linalg.norm(lut.xyz - np.asarray(camera.center), axis=-1)
    return np.where(lut.hit & np.isfinite(d), d, np.inf)


def _noise(shape, sigma, rng) -> np.ndarray:
    from scipy.ndimage import gaussian_filter

    n = gaussian_filter(rng.standard_normal(shape), sigma)
    return n / (n.std() + 1e-12)


def cloud_alpha(shape, centre, radii, rng, puffs: int = 9, soft: float = 0.03,
                opacity: float = 0.97) -> np.ndarray:
    """(H, W) opacity in [0, 1] of one cloud: ``puffs`` discs (radii 35-70 % of the
    half-sizes ``radii`` (rx, ry) px, centres spread over the ellipse about ``centre``
    (u, v) px), the edge frayed by smooth noise and softened over ``soft`` x H px."""
    H, W = shape
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    field = np.full((H, W), -np.inf)
    rx, ry = radii
    for _ in range(puffs):
        a = rng.uniform(0, 2 * np.pi)
        r = np.sqrt(rng.uniform(0, 1))
        cu = centre[0] + 0.6 * rx * r * np.cos(a)
        cv = centre[1] + 0.5 * ry * r * np.sin(a)
        s = rng.uniform(0.35, 0.7)
        pr = s * max(rx, ry) * np.array([1.0, ry / max(rx, ry) * 1.4])
        d = 1.0 - np.hypot((xx - cu) / pr[0], (yy - cv) / min(pr[1], pr[0]))
        field = np.maximum(field, d * min(pr[0], pr[1]))  # px inside the puff's edge
    field += 0.04 * H * _noise((H, W), 0.02 * H, rng) * 0.5
    return opacity * np.clip(field / (soft * H), 0.0, 1.0)


def _cloud_colour(alpha: np.ndarray, rng, top=(250, 250, 252), base=(178, 182, 190),
                  texture: float = 6.0) -> np.ndarray:
    """(H, W, 3) colour of a cloud with opacity ``alpha``: ``top`` where it is thick
    and high, ``base`` at its lower edge (lit from above), with ``texture`` grey levels
    of smooth noise."""
    H, W = alpha.shape
    rows = np.where(alpha > 0.05)[0]
    if not len(rows):
        return np.zeros((H, W, 3))
    r0, r1 = rows.min(), rows.max() + 1
    t = np.clip((np.arange(H) - r0) / max(r1 - r0, 1), 0, 1)[:, None, None]
    col = np.asarray(top, float) * (1 - t) + np.asarray(base, float) * t
    col = col + texture * _noise((H, W), 0.01 * H, rng)[..., None]
    return np.broadcast_to(col, (H, W, 3))


def paint(photo: np.ndarray, depth: np.ndarray, alpha: np.ndarray, distance_m: float,
          colour: np.ndarray) -> np.ndarray:
    """``photo`` (H, W, 3) uint8 with a cloud of opacity ``alpha`` (H, W) and
    ``colour`` (H, W, 3) at ``distance_m``: it covers the pixels whose terrain lies
    farther (and the sky); the nearer terrain stays in front. Returns the new photo."""
    a = np.where((depth > distance_m) | np.isinf(depth), alpha, 0.0)[..., None]
    return np.clip(photo * (1 - a) + colour * a, 0, 255).round().astype(np.uint8)


def skyline_rows(skyline_uv: np.ndarray, W: int) -> np.ndarray:
    """(W,) the true skyline's row at each photo column (interpolated)."""
    return np.interp(np.arange(W), skyline_uv[:, 0], skyline_uv[:, 1])


def add_clouds(photo: np.ndarray, depth: np.ndarray, skyline_uv: np.ndarray, kind: str,
               seed: int = 0, share: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """``photo`` (H, W, 3) uint8 with clouds of ``kind`` (:data:`KINDS`, or several
    joined by "+", painted in that order, e.g. "overcast+peak"). Returns
    (photo, covered): covered (H, W) bool = the pixels the clouds hide at more than
    half opacity (for checks; register is never given it)."""
    if "+" in kind:  # several kinds, painted in turn
        covered = np.zeros(photo.shape[:2], bool)
        for i, part in enumerate(kind.split("+")):
            photo, c = add_clouds(photo, depth, skyline_uv, part, seed + i, share)
            covered |= c
        return photo, covered
    rng = np.random.default_rng(seed)
    H, W = photo.shape[:2]
    sky_v = skyline_rows(skyline_uv, W)
    out = photo.copy()
    covered = np.zeros((H, W), bool)
    if kind == "cumulus":
        for fu in (0.2, 0.5, 0.8):
            cu = (fu + rng.uniform(-0.05, 0.05)) * W
            rx = 0.09 * W
            lo, hi = int(max(0, cu - 1.2 * rx)), int(min(W, cu + 1.2 * rx))
            base = float(np.min(sky_v[lo:hi]))  # the skyline's top under it
            # in the sky's upper part, its base a good way above the skyline
            ry = 0.3 * base
            a = cloud_alpha((H, W), (cu, 0.4 * base), (rx, ry), rng)
            # the cloud must not reach the skyline: faded out 5 % of H above it
            a *= np.clip((sky_v[None, :] - 0.05 * H - np.arange(H)[:, None]) /
                         (0.02 * H), 0, 1)
            out = paint(out, depth, a, np.inf, _cloud_colour(a, rng))
            covered |= a > 0.5
    elif kind == "peak":
        # the stretch of `share` of the columns whose skyline is highest
        n = max(2, int(round(share * W)))
        run = np.convolve(sky_v, np.ones(n) / n, mode="valid")
        c0 = int(np.argmin(run))
        # sitting on the summit: from a little above to well below the skyline
        cu, cv = c0 + n / 2.0, float(np.median(sky_v[c0:c0 + n])) + 0.04 * H
        rx, ry = 0.55 * n, 0.09 * H
        a = cloud_alpha((H, W), (cu, cv), (rx, ry), rng, puffs=12)
        cols = slice(c0, c0 + n)
        # its distance: a little in front of the skyline's terrain there
        r = np.clip(np.round(sky_v[cols] + 1).astype(int), 0, H - 1)
        d_sky = depth[r, np.arange(c0, c0 + n)]
        D = 0.9 * float(np.median(d_sky[np.isfinite(d_sky)]))
        out = paint(out, depth, a, D, _cloud_colour(a, rng))
        covered |= (a > 0.5) & (depth > D)
    elif kind == "bank":
        band_top = sky_v + 0.08 * H
        band_bot = sky_v + 0.25 * H
        yy = np.arange(H)[:, None]
        u0, u1 = int(0.1 * W), int(0.9 * W)
        inside = (yy > band_top[None, :]) & (yy < band_bot[None, :])
        inside[:, :u0] = inside[:, u1:] = False
        d_in = depth[inside & np.isfinite(depth)]
        if not len(d_in):
            return out, covered
        D = float(np.percentile(d_in, 40))
        mid = 0.5 * (band_top + band_bot)
        half = 0.5 * (band_bot - band_top)
        f = 1.0 - np.abs(yy - mid[None, :]) / half[None, :]
        f += 0.25 * _noise((H, W), 0.02 * H, rng)
        xs = np.arange(W)[None, :]
        f = np.minimum(f, np.minimum(xs - u0, u1 - xs) / (0.05 * W))
        a = 0.95 * np.clip(f / 0.35, 0, 1)
        out = paint(out, depth, a, D, _cloud_colour(a, rng, top=(236, 238, 242),
                                                    base=(200, 204, 212)))
        covered |= (a > 0.5) & (depth > D)
    elif kind == "overcast":
        sky = ~np.isfinite(depth)
        grey = np.array([186.0, 188.0, 192.0])
        t = np.linspace(-1, 1, H)[:, None, None]
        col = grey + 8.0 * t + 3.0 * _noise((H, W), 0.05 * H, rng)[..., None]
        out[sky] = np.clip(col, 0, 255).astype(np.uint8)[sky]
        # an overcast day: the terrain dull, its far part fades into the grey
        d = np.where(sky, 0.0, depth)
        a = np.clip(d / 14000.0, 0, 0.55)[..., None]
        dull = out * 0.85 + 0.15 * grey
        out = np.where(sky[..., None], out, np.clip(dull * (1 - a) + grey * a, 0, 255)
                       ).round().astype(np.uint8)
    elif kind == "fog":
        # fog in the valley: terrain in the lower part of the frame's depth, fading in
        # with distance below a level of the rows under the skyline
        yy = np.arange(H)[:, None]
        below = np.clip((yy - (sky_v[None, :] + 0.12 * H)) / (0.08 * H), 0, 1)
        d = np.where(np.isfinite(depth), depth, 0.0)
        a = 0.9 * below * np.clip((d - 300.0) / 1500.0, 0, 1)
        fog = np.array([225.0, 228.0, 232.0])
        out = np.clip(out * (1 - a[..., None]) + fog * a[..., None], 0, 255
                      ).round().astype(np.uint8)
        covered |= a > 0.5
    else:
        raise ValueError(f"unknown cloud kind {kind!r}; one of {KINDS}")
    return out, covered
