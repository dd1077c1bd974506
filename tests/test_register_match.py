"""Relief matching (glmono.register_match) against a photo made of the DEM's relief seen
by a known camera."""

import numpy as np
from pyproj import CRS
from register_scenes import alpine_heights

from glmono.camera import Camera
from glmono.lookup import compute_lut, pixel_to_world
from glmono.register_match import relief_matches, relief_view
from glmono.register_position import scaled_camera
from glmono.terrain import Terrain


def _alpine_terrain():
    """A 240 x 240 alpine DEM of 25 m cells (seed 3), its centre (x, y) and the ground
    height there (m)."""
    rows = cols = 240
    cell = 25.0
    z = alpine_heights(rows, cols, seed=3)
    terrain = Terrain(z, 400000.0, 6706000.0, cell, cell, CRS.from_epsg(32632), "alpine")
    c = (400000.0 + cols * cell / 2, 6706000.0 - rows * cell / 2)
    return terrain, c, float(terrain.height_at(np.array([c[0]]), np.array([c[1]]))[0])


def test_relief_matches_from_a_half_resolution_scoring_lut_find_the_true_pixels():
    """The photo is the relief seen by the true camera; the relief is matched at a
    camera turned 0.6° in pan and 0.3° in tilt. Through the exact full-resolution LUT
    and through the scoring LUT relief_support uses (the camera scaled down by 2,
    ``lut_scale=2``, no edge recast) the matches land where the true
    camera sees the matched point (median 2 px, 90 % within 6 px: measured 1.9 and 5.0 px
    full, 1.8 and 4.7 px scaled), and the two find about as many matches (measured 124
    each)."""
    terrain, c, ground = _alpine_terrain()
    truth = Camera(image_size=(768, 512), position=(c[0], c[1], ground + 30.0), pan=40.0,
                   tilt=-4.0, roll=1.0, f=600.0, k1=-0.12, crs="EPSG:32632")
    rel = relief_view(compute_lut(truth, terrain), terrain)
    lo, hi = np.nanpercentile(rel, [1, 99])
    photo = np.clip(np.nan_to_num((rel - lo) / (hi - lo) * 255, nan=128.0), 0, 255)
    cam = truth.replace(pan=truth.pan + 0.6, tilt=truth.tilt + 0.3)
    counts = []
    for k, exact in ((1, True), (2, False)):
        lut = compute_lut(scaled_camera(cam, k), terrain, exact_edges=exact)
        m = relief_matches(photo, lut, terrain, lut_scale=k)
        assert m is not None and len(m.score) >= 40, k
        xyz = pixel_to_world(cam, terrain, m.view_uv)[:, :3]
        ok = np.all(np.isfinite(xyz), axis=1)
        err = np.linalg.norm(truth.project(xyz[ok]) - m.photo_uv[ok], axis=1)
        # the patches are matched at half resolution (2 px steps); the camera's error
        # alone puts them ~7 px off (0.6° at f 600 px)
        assert ok.mean() > 0.95 and np.median(err) < 2.5 and np.percentile(err, 90) < 6.0, (
            k, np.median(err), np.percentile(err, 90))
        counts.append(len(m.score))
    assert abs(counts[0] - counts[1]) <= 0.2 * counts[0], counts


def test_a_half_size_photo_is_matched_as_its_full_size_original():
    """The relief photo of the test above at 1600 x 1000 px and at half that size (the
    true camera scaled down: a downscaled copy, a scan of a small print), each matched
    at its camera turned 0.6° in pan and 0.3° in tilt. Patches, search window and
    matching scale follow the photo's width below register_match.REFERENCE_WIDTH, so
    the half-size photo is cut into about as many patches (measured 608 each; with the
    full-size 96 px patches at scale 2, 135) and keeps about as many matches (535
    each), which land where the true camera sees the matched points within the same
    share of the frame (median 1.95 and 2.29 full-size px)."""
    terrain, c, ground = _alpine_terrain()
    full = Camera(image_size=(1600, 1000), position=(c[0], c[1], ground + 30.0), pan=40.0,
                  tilt=-4.0, roll=1.0, f=1250.0, k1=-0.12, crs="EPSG:32632")
    found = {}
    for k in (1, 2):
        truth = scaled_camera(full, k)
        rel = relief_view(compute_lut(truth, terrain, exact_edges=False), terrain)
        lo, hi = np.nanpercentile(rel, [1, 99])
        photo = np.clip(np.nan_to_num((rel - lo) / (hi - lo) * 255, nan=128.0), 0, 255)
        cam = truth.replace(pan=truth.pan + 0.6, tilt=truth.tilt + 0.3)
        lut = compute_lut(cam, terrain, exact_edges=False)
        m = relief_matches(photo, lut, terrain)
        assert m is not None, k
        xyz = pixel_to_world(cam, terrain, m.view_uv)[:, :3]
        ok = np.all(np.isfinite(xyz), axis=1)
        err = np.linalg.norm(truth.project(xyz[ok]) - m.photo_uv[ok], axis=1) * k
        found[k] = (m.n_patches, len(m.score), float(np.median(err)))
        if k == 2:  # the full-size patch geometry on the half-size photo
            fixed = relief_matches(photo, lut, terrain, patch_px=96, search_px=96, scale=2)
            found["fixed"] = (0 if fixed is None else fixed.n_patches,)
    (n1, m1, e1), (n2, m2, e2) = found[1], found[2]
    assert abs(n2 - n1) <= 0.15 * n1 and found["fixed"][0] < 0.4 * n1, found
    assert m1 >= 40 and abs(m2 - m1) <= 0.3 * m1, found
    # errors in full-size pixels (the half-size photo's doubled): median within 3 px
    assert e1 < 3.0 and e2 < 3.0, found
