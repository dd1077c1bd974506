"""The one visibility rule (glmono.visibility) and the products that share it."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from scenes import hills, hills_camera

from glmono.visibility import VISIBILITY, Visibility


def test_the_rule_on_a_depth_image():
    """Reference depth: the nearest pixel's, or the bilinear one when larger and no sky
    around; sky at the nearest pixel = seen; tolerance 0.5 cell + 0.2 % of z_cam."""
    img = np.array([[100.0, 100.0, np.nan],
                    [100.0, 140.0, 100.0],
                    [-1.0, 100.0, 100.0]])          # NaN and negative: sky
    uv = np.array([[0.2, 0.2],     # nearest (0, 0) = 100; bilinear 106.4 is larger
                   [0.6, 0.6],     # nearest (1, 1) = 140
                   [1.6, 0.2],     # nearest (2, 0) is sky
                   [1.2, 0.2],     # nearest (1, 0) = 100; sky among the 4: no bilinear
                   [0.2, 1.7]])    # nearest (0, 2) is sky (negative)
    ref, sky = VISIBILITY.reference(img, uv)
    bil = (100 * 0.8 + 100 * 0.2) * 0.8 + (100 * 0.8 + 140 * 0.2) * 0.2
    assert ref[0] == pytest.approx(bil) and ref[1] == 140.0 and ref[3] == 100.0
    assert sky.tolist() == [False, False, True, False, True]
    tol = VISIBILITY.tolerance(4.0, 100.0)
    assert tol == pytest.approx(0.5 * 4.0 + 0.002 * 100.0)
    depth = np.array([bil + 2.19, 140 + 2.28, 1e6, 100 + 2.21, 1e6])
    seen = VISIBILITY.seen_behind(depth, ref, sky, 4.0)
    assert seen.tolist() == [True, True, True, False, True]
    # the tolerances are the dataclass's: a stricter rule hides the first point
    assert not Visibility(cell_factor=0.0).seen_behind(depth[:1], ref[:1], sky[:1], 4.0)[0]


@pytest.fixture(scope="module")
def ridge_scene():
    """The hills scene (a ridge and a 60 m cliff, 300 x 300 cells of 5 m) and its
    distorted, tilted camera; every DEM cell centre as a world point."""
    terrain, camera = hills(), hills_camera()
    xs, ys = terrain.cell_centres()
    X, Y = np.meshgrid(xs, ys)
    xyz = np.column_stack([X.ravel(), Y.ravel(), terrain.heights.ravel()])
    return terrain, camera, xyz


def test_products_agree_on_what_is_seen(ridge_scene):
    """On the DEM's cell centres, the orthophoto's alpha, the viewshed, ``project`` of
    the points, the LUT look-up (visible_pixels) and the error map on the DEM grid name
    the same cells seen. Measured: 0 of the 15,799 cells seen by any of them disagree
    (the four rules before glmono.visibility: 3,018 for the LUT look-up, 390 for
    project); allowed: 0.1 % of them."""
    from glmono.errormap import error_map, ortho_values
    from glmono.lookup import compute_lut, visible_pixels
    from glmono.ortho import orthorectify
    from glmono.photo import Photo
    from glmono.vectors import project
    from glmono.viewshed import viewshed

    terrain, camera, xyz = ridge_scene
    W, H = camera.image_size
    photo = Photo(np.full((H, W, 1), 200, np.uint8), ("gray",), "flat")
    ortho = orthorectify(camera, terrain, photo, res=terrain.dx, bounds=terrain.bounds)
    assert ortho.alpha.shape == terrain.shape  # the ortho's cells are the DEM's
    seen = {"viewshed": viewshed(camera, terrain) == 1, "ortho alpha": ortho.alpha}
    lut = compute_lut(camera, terrain)
    seen["LUT"] = visible_pixels(camera, lut, xyz)[1].reshape(terrain.shape)
    mapped = project(camera, terrain, shapely.points(xyz), lut=lut).geometry
    seen["project"] = np.array([g is not None for g in mapped]).reshape(terrain.shape)
    emap = error_map(camera, terrain, stride=4, check=False, covariance=None)
    seen["error map"] = np.isfinite(ortho_values(camera, terrain, emap)[0])
    union = np.logical_or.reduce(list(seen.values()))
    every = np.logical_and.reduce(list(seen.values()))
    assert union.sum() > 10_000 and (~union).sum() > 50_000  # ridges and cliffs hide
    disagree = union & ~every
    assert disagree.sum() <= 0.001 * union.sum(), {
        k: int((v != seen["viewshed"]).sum()) for k, v in seen.items()}


def test_the_rule_against_exact_lines_of_sight(ridge_scene):
    """An independent check of the rule itself: Embree's first hit along each cell
    centre's line of sight (tests/ortho_truth.exact_visibility, the same tolerance).
    Measured: 217 of 15,806 cells (1.4 %) differ, at silhouettes where the photo's pixel
    sampling and the exact line of sight part; allowed: 2 %."""
    pytest.importorskip("embreex")
    from ortho_truth import exact_visibility

    from glmono.viewshed import viewshed

    terrain, camera, xyz = ridge_scene
    exact = exact_visibility(camera, terrain, xyz, terrain.dx).reshape(terrain.shape)
    seen = viewshed(camera, terrain) == 1
    assert (exact != seen).sum() <= 0.02 * (exact | seen).sum()
