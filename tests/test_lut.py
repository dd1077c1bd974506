"""The view pass and LUT against analytic answers and an independent exact ray caster."""

import numpy as np
import pytest
from scenes import X0, Y0, depth_edges, grid, hills, hills_camera, reference_lut

from glmono.camera import Camera
from glmono.lookup import compute_lut, pixel_to_world, read_lut, visible_pixels, write_lut


def plane_camera(**kw):
    base = dict(image_size=(400, 300), position=(X0 + 600.0, Y0 - 900.0, 180.0), pan=20.0,
                tilt=-25.0, roll=3.0, f=330.0, k1=-0.28, k2=0.07, p1=1e-3, p2=-6e-4,
                curvature=False)
    base.update(kw)
    return Camera(**base)


def analytic_plane_hits(camera, a, b, c, terrain):
    """Exact intersection of every pixel ray with z = a (x - X0) + b (y - Y0) + c."""
    W, H = camera.image_size
    v, u = np.mgrid[0:H, 0:W]
    d = camera.rays(np.stack([u.ravel(), v.ravel()], 1).astype(float))
    C = camera.center
    # plane: a x' + b y' - z + c = 0 with x' = x - X0, y' = y - Y0
    nrm = np.array([a, b, -1.0])
    t = -(nrm @ (C - [X0, Y0, 0]) + c) / (d @ nrm)
    P = C + t[:, None] * d
    left, bottom, right, top = terrain.surface_bounds
    inside = (t > 0) & (P[:, 0] > left) & (P[:, 0] < right) & (P[:, 1] > bottom) \
        & (P[:, 1] < top)
    P[~inside] = np.nan
    return P.reshape(H, W, 3), inside.reshape(H, W)


@pytest.mark.parametrize("slope", [(0.0, 0.0), (0.3, -0.2)])
@pytest.mark.parametrize("distorted", [False, True])
def test_plane_is_exact(slope, distorted):
    a, b = slope
    terrain = grid(250, 300, 4.0, lambda x, y: a * (x - X0) + b * (y - Y0) + 100.0)
    z_cam = a * 600.0 + b * -900.0 + 180.0  # 80 m above the plane
    cam = plane_camera(position=(X0 + 600.0, Y0 - 900.0, z_cam))
    if not distorted:
        cam = cam.replace(k1=0, k2=0, p1=0, p2=0)
    P, inside = analytic_plane_hits(cam, a, b, 100.0, terrain)
    assert inside.mean() > 0.3
    lut = compute_lut(cam, terrain)
    # hit / no hit agrees away from the mesh border (1 px band)
    edge = depth_edges(np.where(inside, 1.0, np.nan))
    agree = (lut.hit == inside)[~edge]
    assert agree.mean() == 1.0
    err = np.linalg.norm(lut.xyz - P, axis=-1)[inside & lut.hit]
    assert err.max() < 1e-6  # metres: float64 exactness, far below 1 cm
    # depth is z_cam
    zc = (lut.xyz[lut.hit] - cam.center) @ cam.R[2]
    np.testing.assert_allclose(lut.depth[lut.hit], zc, atol=1e-6)


def test_cpu_projection_agrees_with_gl_pass():
    terrain = hills()
    cam = hills_camera()
    lut = compute_lut(cam, terrain)
    hit = lut.hit
    assert hit.mean() > 0.5
    v, u = np.nonzero(hit)
    uv = cam.project(lut.xyz[hit])
    # each pixel's world point projects back onto that pixel's centre
    assert np.abs(uv - np.stack([u, v], 1)).max() < 1e-6


def test_exact_against_embree_reference_with_occlusion_and_curvature():
    pytest.importorskip("embreex")
    terrain = hills()
    cam = hills_camera()
    lut = compute_lut(cam, terrain)
    ref = reference_lut(cam, terrain)
    ref_hit = np.isfinite(ref[..., 3])
    edges = depth_edges(ref[..., 3]) | depth_edges(lut.depth)
    core = ~edges
    assert core.mean() > 0.8
    agree = (lut.hit == ref_hit)[core]
    assert agree.mean() >= 0.999
    both = core & lut.hit & ref_hit
    err = np.linalg.norm(lut.xyz[both] - ref[both][:, :3], axis=1)
    assert np.percentile(err, 99) <= 0.01  # the 1 cm bar at the 99th percentile
    assert np.median(err) < 1e-3
    # occlusion is real: the ridge hides terrain, so some rays are much longer than others
    assert np.nanmax(lut.depth) > 3 * np.nanmin(lut.depth)


def test_tiles_give_identical_results():
    terrain = hills(120, 120, 10.0)
    cam = hills_camera(image_size=(200, 150), f=170.0)
    from glmono.gl.passes import Scene, ViewPass

    W, H = cam.image_size
    with Scene.create(terrain, origin=cam.center) as scene, ViewPass(scene) as vp:
        whole = np.empty((H, W, 4))
        vp.lookup(cam, whole)
        tiled = np.empty((H, W, 4))
        vp.lookup(cam, tiled, lut_tile=64)
    np.testing.assert_array_equal(np.isnan(whole), np.isnan(tiled))
    ok = np.isfinite(whole)
    assert np.abs(whole[ok] - tiled[ok]).max() < 1e-9


def test_a_scene_that_keeps_luts_returns_the_same_read_only_lut_per_camera():
    """Scene.luts (register's): the LUT of a camera asked for again is the one computed
    before (read-only, equal to a fresh one); another camera gets its own; the oldest go
    once KEPT_LUT_BYTES would be exceeded."""
    from glmono import lookup
    from glmono.gl.passes import Scene

    terrain = hills(120, 120, 10.0)
    cam = hills_camera(image_size=(200, 150), f=170.0)
    other = cam.replace(pan=cam.pan + 2.0)
    fresh = compute_lut(cam, terrain)
    with Scene.create(terrain, origin=cam.center) as scene:
        scene.luts = {}
        first = compute_lut(cam, terrain, scene=scene)
        again = compute_lut(cam.replace(calibration={"note": "ignored"}), terrain, scene=scene)
        assert again is first and not first.data.flags.writeable
        np.testing.assert_array_equal(first.data, fresh.data)
        assert compute_lut(other, terrain, scene=scene) is not first
        assert len(scene.luts) == 2
        saved = lookup.KEPT_LUT_BYTES
        try:
            lookup.KEPT_LUT_BYTES = 2 * first.data.nbytes  # room for two
            third = compute_lut(cam.replace(tilt=cam.tilt + 1.0), terrain, scene=scene)
            kept = list(scene.luts.values())
            assert len(kept) == 2 and any(v is third for v in kept)
            assert not any(v is first for v in kept)  # the oldest went
        finally:
            lookup.KEPT_LUT_BYTES = saved


def test_a_scoring_lut_differs_from_the_exact_one_only_at_silhouettes():
    """compute_lut(exact_edges=False), register's LUT for counting relief matches: the
    view pass and refine without the edge recast (ViewPass.recast_edges). Under this
    distortion it differs from the exact LUT in a few pixels (measured 5 of 47,000), all
    within 1 px of a depth jump of the exact LUT; a kept exact LUT serves it."""
    from glmono.gl.passes import Scene

    terrain = hills(200, 200, 5.0)
    cam = hills_camera()
    exact = compute_lut(cam, terrain).data
    rough = compute_lut(cam, terrain, exact_edges=False).data
    differ = np.isnan(exact[..., 0]) != np.isnan(rough[..., 0])
    both = np.isfinite(exact[..., 0]) & np.isfinite(rough[..., 0])
    differ[both] |= np.abs(exact[both, :3] - rough[both, :3]).max(axis=1) > 1e-6
    assert 1 <= differ.sum() <= 50, differ.sum()
    assert not (differ & ~depth_edges(exact[..., 3])).any()
    with Scene.create(terrain, origin=cam.center) as scene:
        scene.luts = {}
        kept = compute_lut(cam, terrain, scene=scene)
        assert compute_lut(cam, terrain, scene=scene, exact_edges=False) is kept
        assert len(scene.luts) == 1


def test_camera_just_above_a_surface_sees_the_ground_under_it():
    # a camera 1.5 m above a flat roof, looking steeply down with a wide lens: the cells
    # right under the camera must be there (no near-plane hole), exact.
    terrain = grid(200, 200, 4.0, lambda x, y: np.full_like(x, 1200.0))
    cam = plane_camera(position=(X0 + 400.0, Y0 - 400.0, 1201.5), tilt=-70.0, f=150.0,
                       k1=-0.2, k2=0.03)
    lut = compute_lut(cam, terrain)
    P, inside = analytic_plane_hits(cam, 0.0, 0.0, 1200.0, terrain)
    assert inside.all() and lut.hit.all()
    assert np.linalg.norm(lut.xyz - P, axis=-1).max() < 1e-6
    assert np.nanmin(lut.depth) < 2.0


def test_holes_have_no_surface():
    def f(x, y):
        z = np.full_like(x, 100.0)
        z[(np.abs(x - X0 - 600) < 60) & (np.abs(Y0 - y - 500) < 60)] = np.nan
        return z
    terrain = grid(250, 300, 4.0, f)
    cam = plane_camera(k1=0, k2=0, p1=0, p2=0)
    lut = compute_lut(cam, terrain)
    P, inside = analytic_plane_hits(cam, 0, 0, 100.0, terrain)
    # pixels whose analytic hit is deep inside the hole see nothing
    in_hole = inside & (np.abs(P[..., 0] - X0 - 600) < 50) & (np.abs(Y0 - P[..., 1] - 500) < 50)
    assert in_hole.sum() > 100
    assert not lut.hit[in_hole].any()


def test_pixel_to_world_subpixel_points():
    terrain = grid(250, 300, 4.0, lambda x, y: 0.3 * (x - X0) - 0.2 * (y - Y0) + 100.0)
    cam = plane_camera(position=(X0 + 600.0, Y0 - 900.0, 540.0))
    rng = np.random.default_rng(3)
    uv = rng.uniform([-0.5, -0.5], [399.5, 299.5], size=(3000, 2))
    pw = pixel_to_world(cam, terrain, uv)
    ok = np.isfinite(pw[:, 0])
    assert ok.mean() > 0.5
    back = cam.project(pw[ok, :3])
    assert np.abs(back - uv[ok]).max() < 1e-6
    z_plane = 0.3 * (pw[ok, 0] - X0) - 0.2 * (pw[ok, 1] - Y0) + 100.0
    assert np.abs(pw[ok, 2] - z_plane).max() < 1e-6
    # outside the frame: NaN
    assert np.isnan(pixel_to_world(cam, terrain, [[-5.0, 10.0]])).all()


def test_visible_pixels_hides_what_is_behind_the_ridge():
    terrain = hills()
    cam = hills_camera()
    lut = compute_lut(cam, terrain)
    seen = lut.xyz[lut.hit][::50]
    _, vis = visible_pixels(cam, lut, seen)
    assert vis.mean() > 0.99
    # points pushed 30 m along their ray beyond the seen surface are hidden by it
    beyond = cam.center + (seen - cam.center) * (1 + 30 / np.linalg.norm(seen - cam.center,
                                                                          axis=1))[:, None]
    _, vis2 = visible_pixels(cam.replace(curvature=False), lut, beyond)
    assert vis2.mean() < 0.01


@pytest.mark.parametrize("ext", [".npz", ".tif"])
def test_lut_files_round_trip(tmp_path, ext):
    terrain = hills(100, 100, 10.0)
    cam = hills_camera(image_size=(64, 48), f=60.0)
    lut = compute_lut(cam, terrain)
    path = tmp_path / f"lut{ext}"
    write_lut(path, lut)
    back = read_lut(path)
    np.testing.assert_array_equal(back.xyz, lut.xyz)
    assert "32632" in back.crs_wkt or "UTM zone 32N" in back.crs_wkt
    if ext == ".npz":
        np.testing.assert_array_equal(back.depth, lut.depth)
    assert not list(tmp_path.glob(".*tmp*"))


def test_a_folding_lens_is_warned_about_unless_the_lut_is_a_search_trial():
    """A camera whose distortion folds inside the frame (k1 -0.6 at f 330 px: the model
    reaches at most a radius of 0.50, the corners lie at 0.76) has NaN pixels past the
    fold, and compute_lut says
    so; a search's trial LUT (glmono.register) says nothing (warn_fold=False): on the
    Finse webcam the registration's trial cameras at the fold limit had printed it
    twice although the camera found does not fold."""
    import logging

    terrain = grid(250, 300, 4.0, lambda x, y: 100.0 + 0.0 * x)
    cam = plane_camera(k1=-0.6, k2=0.0, p1=0.0, p2=0.0)
    assert not cam.is_one_to_one()
    seen: list[str] = []
    handler = logging.Handler()
    handler.emit = lambda record: seen.append(record.getMessage())
    log = logging.getLogger("glmono")
    log.addHandler(handler)
    try:
        lut = compute_lut(cam, terrain)
        assert sum("folds inside the frame" in m for m in seen) == 1
        assert np.isnan(lut.data[0, 0]).all()  # the corner lies past the fold
        seen.clear()
        compute_lut(cam, terrain, warn_fold=False)
        one_to_one = cam.replace(k1=-0.1)
        assert one_to_one.is_one_to_one()
        compute_lut(one_to_one, terrain)  # nothing to say
        assert not any("folds" in m for m in seen), seen
    finally:
        log.removeHandler(handler)
