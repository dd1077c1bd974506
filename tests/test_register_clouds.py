"""glmono register with clouds in the photo (tests/cloud_scenes.py): a cloud sitting on a
peak under an overcast sky, hiding about a fifth of the skyline, and cumulus in the sky
above it, painted into a synthetic scene by the true camera's depth
(benchmarks/bench_register_clouds.py, scene 1)."""

from __future__ import annotations

import numpy as np
import pytest
from cloud_scenes import add_clouds, depth_map
from PIL import Image
from register_scenes import make_register_scene, terrain_point_errors

from glmono.register import AMBIGUITY_LIMIT, dem_skyline, register_photo
from glmono.skyline import detect_skyline

SIZE = (800, 600)
#: the issue's 1.5 px at 1600 x 1200, scaled to SIZE
BOUND_PX = 1.5 * SIZE[0] / 1600
#: scene 1 of bench_register_clouds.py (bench_register.py's first draw of seed 100)
PARAMS = dict(pan=300.5933869807232, tilt=-0.8413516763853526, roll=-1.2668205498527785,
              hfov=36.718062827768456, k1=-0.021580736293627154, seed=947)


@pytest.fixture(scope="module")
def clear(tmp_path_factory):
    """The scene, its photo without clouds, the true camera's depth and DEM skyline."""
    sc = make_register_scene(tmp_path_factory.mktemp("clouds"), image_size=SIZE, **PARAMS)
    photo = np.asarray(Image.open(sc.photo).convert("RGB"))
    uv, _ = dem_skyline(sc.truth, sc.terrain)
    return sc, photo, depth_map(sc.truth, sc.terrain), uv


@pytest.fixture(scope="module")
def cloudy(clear):
    sc, photo, depth, uv = clear
    out, covered = add_clouds(photo, depth, uv, "overcast+peak", seed=101)
    return sc, out, covered, uv


def test_the_cloud_hides_part_of_the_skyline_and_is_not_taken_for_it(cloudy):
    """The cloud's top against the grey sky fades over ~18 px, a silhouette's step over
    1-5: the old detector trusted the cloud's top as the skyline in 42 % of its trusted
    columns (30-58 px above the true one); now no trusted point lies on it."""
    sc, photo, covered, uv = cloudy
    H, W = photo.shape[:2]
    r = np.clip(np.round(uv[:, 1] + 1).astype(int), 0, H - 1)
    c = np.clip(np.round(uv[:, 0]).astype(int), 0, W - 1)
    hidden = covered[np.clip(r - 2, 0, H - 1), c]
    assert 0.1 < hidden.mean() < 0.3, hidden.mean()  # the stand-in is what it says
    sky = detect_skyline(photo)
    d = sky.row_at(uv[:, 0]) - uv[:, 1]  # photo minus DEM row (px)
    ok = np.isfinite(d)
    assert ok.mean() > 0.4, ok.mean()
    # above the true skyline (the cloud's top, or ground where the DEM has sky): none;
    # below it (a hazy far ridge passed over for a nearer one): the fit allows for it
    assert np.max(-d[ok]) < 4.0, np.sort(-d[ok])[-5:]
    assert np.median(np.abs(d[ok])) < 1.0


def test_the_skyline_under_cumulus_is_trusted(clear):
    """Three cumulus in the sky, over 57 % of the columns (seed 100): the edges of a cloud
    above the skyline are soft (skyline._clouds_above), so they no longer take the
    columns under it out of the trusted skyline; measured 35 % of those columns trusted
    (0 % before: every one failed the edge-above check), 55 % of all (35 %), none more
    than 3 px off the true DEM skyline."""
    sc, photo, depth, uv = clear
    out, covered = add_clouds(photo, depth, uv, "cumulus", seed=100)
    c = np.clip(np.round(uv[:, 0]).astype(int), 0, SIZE[0] - 1)
    under = covered.any(axis=0)[c]  # a cloud in the sky above the column
    assert 0.4 < under.mean() < 0.7, under.mean()  # the stand-in is what it says
    sky = detect_skyline(out)
    d = sky.row_at(uv[:, 0]) - uv[:, 1]
    ok = np.isfinite(d)
    assert ok[under].mean() > 0.25, ok[under].mean()
    assert ok.mean() > 0.45, ok.mean()
    assert np.max(np.abs(d[ok])) < 4.0, np.sort(np.abs(d[ok]))[-5:]
    assert np.median(np.abs(d[ok])) < 1.0


@pytest.mark.slow
def test_register_with_a_cloud_on_a_peak_under_an_overcast_sky(cloudy):
    """Registered within the issue's bound (measured 0.10 px median; 2.2 px before: the
    cloud's top pulled the skyline fit to k1 -0.59 and the joint fit won on it)."""
    sc, photo, _, _ = cloudy
    reg = register_photo(photo, sc.terrain, sc.truth.position, position_sigma=10.0,
                         drape_path=sc.texture, crs=sc.truth.crs)
    cam = reg.result.camera
    assert reg.ambiguity < AMBIGUITY_LIMIT
    err = terrain_point_errors(cam, sc.truth, sc.terrain, step=10)
    assert np.median(err) < BOUND_PX, np.median(err)
    assert abs(cam.k1 - sc.truth.k1) < 0.05, cam.k1
    assert np.linalg.norm(cam.center - sc.truth.center) < 0.5
