"""What is not landscape (glmono.print_mask): printed frames and caption strips found by
themselves on stand-ins of old prints, webcam timestamps burnt into a photo, and nothing
at all on plain photos.

The prints are made from a synthetic photo (tests/register_scenes.py) with a known frame
and strip (make_print returns which pixels it printed over), so the tests compare the
mask found with the pixels printed.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FINSE_PHOTO, need_finse
from PIL import Image
from register_scenes import (
    add_people_against_the_sky,
    add_timestamp,
    make_print,
    make_register_scene,
    old_print_colours,
)

from glmono.print_mask import MARGIN_PX, detect_print_mask
from glmono.register import dem_skyline

SIZE = (640, 480)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return make_register_scene(tmp_path_factory.mktemp("print_mask"), image_size=SIZE)


@pytest.fixture(scope="module")
def photo(scene):
    return np.asarray(Image.open(scene.photo).convert("RGB"))


def test_plain_photos_have_no_print_mask(scene, photo):
    """The synthetic photo, in grey, in sepia and with its sky burnt out to a flat white
    or black above the true skyline (a flat neutral band at the top, like a frame, but
    ending at the uneven skyline): nothing is masked."""
    H, W = photo.shape[:2]
    uv, _ = dem_skyline(scene.truth, scene.terrain)
    rows = np.interp(np.arange(W), uv[:, 0], uv[:, 1])
    sky = np.arange(H)[:, None] < rows[None, :] - 1
    white, black = photo.copy(), photo.copy()
    white[sky], black[sky] = 250, 15
    grey = np.repeat(photo.mean(axis=2, keepdims=True), 3, axis=2).astype(np.uint8)
    sepia = old_print_colours(photo)
    for name, im in (("photo", photo), ("grey", grey), ("sepia", sepia),
                     ("white sky", white), ("black sky", black)):
        found = detect_print_mask(im)
        assert not found.bands and not found.mask.any(), (name, found.record())


def test_the_finse_photo_has_only_its_timestamp_masked():
    """The Finse webcam burns "Finse 2019-05-24 Fri 12:00:01" (dark letters outlined in
    white, ~35 px high) into the sky at the top: that line is found and nothing else (no
    frame, no caption). Measured: columns 234-1202, rows 0-70 (3.3 % of the photo)."""
    need_finse(FINSE_PHOTO)
    found = detect_print_mask(np.asarray(Image.open(FINSE_PHOTO).convert("RGB")))
    assert [(b.kind, b.side) for b in found.bands] == [("text", "top")], found.record()
    rows, cols = np.nonzero(found.mask)
    # the letters (read off the photo): columns ~250-1185, rows ~8-55
    assert rows.max() < 80 and cols.min() <= 250 and cols.max() >= 1185, found.record()
    assert cols.min() > 200 and cols.max() < 1240 and found.fraction < 0.04


#: webcam overlays burnt into the synthetic photo (tests/register_scenes.add_timestamp):
#: over the sky at the top, over the (smooth, dark) near ground at the bottom, light and
#: dark letters, with a halo, on a box of their own
TIMESTAMPS = {
    "white over the sky, top left": dict(),
    "dark over the sky, top left": dict(colour=(20, 20, 20)),
    "dark with a white halo (Finse's)": dict(colour=(0, 0, 0), outline=(255, 255, 255)),
    "dark on a pale box, top right": dict(corner="top-right", colour=(0, 0, 0),
                                          box=(200, 200, 200)),
    "yellow on a dark box, top left": dict(colour=(255, 255, 0), box=(40, 40, 40)),
    "white over the ground, bottom right": dict(corner="bottom-right"),
    "white with a dark halo over the ground": dict(corner="bottom-right", outline=(0, 0, 0)),
    "white on a black box over the ground": dict(corner="bottom-right", box=(0, 0, 0)),
    "small letters (2 % of H)": dict(height=0.022),
    "large letters (5 % of H)": dict(height=0.05),
}


@pytest.mark.parametrize("name", TIMESTAMPS)
def test_finds_burnt_in_timestamps(photo, name):
    """Every pixel of the overlay (its strokes and halo, or its box) is masked, as one
    text band on its side, and the mask stays within the overlay's bounding box grown by
    one letter height (the letters' box has half a letter's height round it)."""
    options = TIMESTAMPS[name]
    im, printed = add_timestamp(photo, **options)
    found = detect_print_mask(im)
    side = "top" if options.get("corner", "top").startswith("top") else "bottom"
    assert [(b.kind, b.side) for b in found.bands] == [("text", side)], found.record()
    assert not (printed & ~found.mask).any(), int((printed & ~found.mask).sum())
    rows, cols = np.nonzero(printed)
    grow = round(options.get("height", 0.035) * photo.shape[0]) + MARGIN_PX
    near = np.zeros_like(printed)
    near[max(0, rows.min() - grow):rows.max() + 1 + grow,
         max(0, cols.min() - grow):cols.max() + 1 + grow] = True
    assert not (found.mask & ~near).any(), int((found.mask & ~near).sum())


FRAME4 = [("frame", s) for s in ("top", "bottom", "left", "right")]
PRINTS = {
    # the register test's stand-in: a white frame, a dark strip with white text
    "white frame, dark strip": (dict(strip=(30, 25, 20)),
                                FRAME4 + [("caption", "bottom")]),
    # cream paper with grain, the caption printed in a deeper bottom margin, JPEG
    "cream margin with text": (dict(border=(238, 230, 212), bottom=0.1, margin_text=True,
                                    noise=3.0, jpeg=85),
                               [("frame", "top"), ("caption", "bottom"), ("frame", "left"),
                                ("frame", "right")]),
    # scanned 0.5° askew on a dark scanner bed (wedges of it along every edge)
    "askew on a scanner bed": (dict(strip=(30, 25, 20), skew_deg=0.5, noise=2.0,
                                    bed=(20, 20, 20)), FRAME4 + [("caption", "bottom")]),
    "askew the other way": (dict(strip=(30, 25, 20), skew_deg=-0.8, noise=2.0),
                            FRAME4 + [("caption", "bottom")]),
    "pale strip at the top": (dict(strip=(230, 225, 210), strip_top=True),
                              FRAME4 + [("caption", "top")]),
    "strip without a frame": (dict(width=0.0, strip=(30, 25, 20)), [("caption", "bottom")]),
    "black mount, pale strip": (dict(border=(15, 15, 15), width=0.06,
                                     strip=(200, 190, 170)),
                                FRAME4 + [("caption", "bottom")]),
}


@pytest.mark.parametrize("name", PRINTS)
def test_finds_printed_frames_and_captions(photo, name):
    """Every printed pixel is masked, and of the landscape no more than the margin along
    the bands' inner edges (MARGIN_PX + 1 px for the straight-line fit)."""
    options, expected = PRINTS[name]
    im, printed = make_print(photo, **options)
    found = detect_print_mask(im)
    assert sorted((b.kind, b.side) for b in found.bands) == sorted(expected), found.record()
    assert not (printed & ~found.mask).any(), int((printed & ~found.mask).sum())
    H, W = printed.shape
    # the inner edges: the frame's perimeter and a caption strip's one edge
    edge_px = sum(W if b.side in ("top", "bottom") else H for b in found.bands)
    extra = int((found.mask & ~printed).sum())
    assert extra <= (MARGIN_PX + 1) * edge_px, (extra, edge_px)
    rec = found.record()
    assert abs(rec["fraction"] - printed.mean()) <= (MARGIN_PX + 1) * edge_px / printed.size


def test_relief_matching_leaves_out_chance_matches_on_a_snowless_print(scene, photo):
    """At the TRUE camera, the DEM's relief matched with the snowless photo and with it
    in an old print's colours: without snow the brightness does not follow the relief,
    and both signs found a dozen "consistent" matches by chance (before, at 800 x 600:
    16 and 13 matches, 87 and 50 px median from the truth, that registered the framed
    sepia print 92 px off; benchmarks/bench_register_prints.py). Now none are returned; the
    matches that are kept lie on the truth (any would have to be within 3 px)."""
    from glmono.lookup import compute_lut
    from glmono.register import _grey
    from glmono.register_match import relief_matches

    lut = compute_lut(scene.truth, scene.terrain)
    for im in (photo, old_print_colours(photo)):
        rel = relief_matches(_grey(im), lut, scene.terrain)
        if rel is not None:
            d = np.linalg.norm(rel.photo_uv - rel.view_uv, axis=1)
            assert np.median(d) < 3.0, np.median(d)


def test_people_against_the_sky_are_not_skyline(scene, photo):
    """Two people on the summit in the foreground, their heads and shoulders rising
    ~100 px above the far skyline: the path follows their outline, and those columns are
    left out (a rise and a fall steeper than terrain's skyline climbs, within 15 % of the
    columns); every column kept lies on the true DEM skyline, as on the plain photo."""
    from glmono.skyline import detect_skyline

    out, _ = make_print(photo, strip=(30, 25, 20))
    uv, _ = dem_skyline(scene.truth, scene.terrain)
    people = add_people_against_the_sky(out, uv)
    sky = detect_skyline(out, detect_print_mask(out).mask)
    r = sky.row_at(uv[:, 0]) - uv[:, 1]
    kept = np.isfinite(r)
    assert np.max(np.abs(r[kept])) < 2.5, np.sort(np.abs(r[kept]))[-5:]
    for a, b in people:  # none of their columns is kept
        assert not kept[(uv[:, 0] >= a) & (uv[:, 0] <= b)].any()
    assert kept.mean() > 0.6, kept.mean()


def test_the_picture_centre_is_inside_the_margins_of_a_print(photo):
    """The principal point register starts from (PrintMask.picture_centre): the photo
    mounted on cream paper with uneven margins (24 px at the top and the sides, 70 px at
    the bottom with the title printed in it, as on a photochrom) has its picture's
    centre 23 px above the scan's; a caption strip printed over the picture inside an
    even frame, a plain photo and a burnt-in timestamp leave the scan's centre
    (measured within 0.05 px of each)."""
    import cv2

    H, W = photo.shape[:2]
    top, side, bottom = 24, 24, 70
    mounted = np.empty((H + top + bottom, W + 2 * side, 3), np.uint8)
    mounted[:] = (236, 228, 206)
    mounted[top:top + H, side:side + W] = photo
    cv2.putText(mounted, "Grindelwald. The glacier", (side + 30, top + H + 45),
                cv2.FONT_HERSHEY_SIMPLEX, 0.9, (50, 40, 30), 2, cv2.LINE_AA)
    centre = detect_print_mask(mounted).picture_centre()
    assert centre is not None
    assert np.allclose(centre, (side + (W - 1) / 2, top + (H - 1) / 2), atol=0.5), centre
    strip, _ = make_print(photo, strip=(30, 25, 20))
    assert np.allclose(detect_print_mask(strip).picture_centre(),
                       ((W - 1) / 2, (H - 1) / 2), atol=0.5)
    assert detect_print_mask(photo).picture_centre() is None
    stamped, _ = add_timestamp(photo)
    assert detect_print_mask(stamped).picture_centre() is None
