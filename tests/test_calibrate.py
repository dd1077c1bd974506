"""Calibration: synthetic recovery, sigma coverage, robustness, mirrored views, Finse."""

import json
import math

import numpy as np
import pytest
from conftest import FINSE_CRS, FINSE_DSM, FINSE_GCPS, need_finse
from synthetic import HillTerrain, random_terrain_scene, scene, true_camera

from glmono.calibrate import _Fitter, _Ground, _press, calibrate, default_free
from glmono.camera import PARAMETER_NAMES, Camera
from glmono.errors import GcpError
from glmono.gcps import GcpTable, read_gcps

MEASURED = np.array([419169.2, 6718421.3, 1212.47])


def assert_recovered(cam: Camera, truth: Camera, tol=1e-6):
    """Every parameter within tol relative to max(|true value|, 1)."""
    for name, got, want in zip(PARAMETER_NAMES, cam.to_vector(), truth.to_vector(),
                               strict=True):
        d = got - want
        if name in ("pan", "roll"):
            d = (d + 180.0) % 360.0 - 180.0
        assert abs(d) <= tol * max(abs(want), 1.0), (name, got, want)


@pytest.mark.parametrize("kw", [
    {},  # Finse-like: all 14 parameters away from defaults
    # upside-down (roll ~ 180), looking just west of north (pan wraps at 360), looking up
    dict(pan=357.0, tilt=4.0, roll=179.0, f=900.0, k1=-0.05, k2=0.01, k3=0.0),
    dict(pan=181.0, tilt=-25.0, roll=-8.0, f=4200.0, cx=940.0, cy=560.0),
])
def test_noise_free_recovery_of_all_14_parameters(kw):
    truth = true_camera(**kw)
    gcps = scene(truth, 60, np.random.default_rng(0))
    res = calibrate(gcps, truth.image_size, free="all", loo=False)
    assert_recovered(res.camera, truth)
    assert res.rmse_px < 1e-6
    assert res.camera.is_one_to_one()


def test_reported_sigma_covers_the_errors_under_noise():
    """0.5 px noise, 40 trials: |error| <= 3 sigma in >= 95 % of (trial, parameter).

    For a correct covariance the rate is 99.7 %; 95 % leaves room for the sampling
    spread of sigma0 and for non-linearity.
    """
    truth = true_camera()
    rng = np.random.default_rng(42)
    inside = []
    for _ in range(40):
        gcps = scene(truth, 50, rng, noise_px=0.5)
        res = calibrate(gcps, truth.image_size, free="all", initial=truth, loo=False)
        err = res.camera.to_vector() - truth.to_vector()
        for name in res.free:
            i = PARAMETER_NAMES.index(name)
            inside.append(abs(err[i]) <= 3.0 * res.sigma[name])
        assert 0.3 < res.sigma0 < 0.7  # sigma_px = 1 given, true noise 0.5 px
    assert np.mean(inside) >= 0.95, np.mean(inside)


def test_random_scenes_converge_without_initial_values():
    """60 random terrain views (f 800-6000 px, k1 -0.3..0.1, 8-40 GCPs, 0.5 px noise):
    >= 97 % with position error < 1 % of the mean range and check RMSE < 2 px."""
    # Seed 2: 60/60 here. The 300-scene study (benchmarks/bench_calibrate.py) gives 98 %;
    # the failures there are weak geometries (8 GCPs through a 17 deg lens), so another
    # seed can land on 58/60 and this test would then fail on sampling alone.
    rng = np.random.default_rng(2)
    ok, total = 0, 0
    while total < 60:
        sc = random_terrain_scene(rng, int(rng.integers(8, 41)))
        if sc is None:
            continue
        cam, _, gcps = sc
        total += 1
        res = calibrate(gcps, cam.image_size, loo=False)
        dist = np.mean(np.linalg.norm(gcps.xyz[gcps.use] - cam.center, axis=1))
        err = np.linalg.norm(res.camera.center - cam.center) / dist
        ok += err < 0.01 and res.check_rmse_px < 2.0
    assert ok / total >= 0.97, (ok, total)


def test_default_free_set_grows_with_the_gcps():
    assert default_free(3) == ("x", "y", "z", "pan", "tilt", "roll")
    assert default_free(6)[-1] == "f"
    assert "k1" in default_free(8) and "k2" not in default_free(8)
    assert "k2" in default_free(12)
    assert "cx" not in default_free(30, fov_deg=20.0)
    assert "cx" in default_free(30, fov_deg=60.0)


def test_fixed_parameters_priors_and_partial_initial_values():
    truth = true_camera(k2=0.0, k3=0.0, p1=0.0, p2=0.0, cx=None, cy=None)
    gcps = scene(truth, 30, np.random.default_rng(3), noise_px=0.5)
    fixed = calibrate(gcps, truth.image_size, free="pose,f", initial={"f": 1400.0},
                      fixed="f", loo=False)
    assert fixed.camera.f == 1400.0 and "f" not in fixed.free
    # a tight prior on the position holds it; the fit is still decent elsewhere
    target = truth.center + [3.0, -2.0, 1.0]
    held = calibrate(gcps, truth.image_size, priors={"position": (*target, 0.01)},
                     loo=False)
    np.testing.assert_allclose(held.camera.center, target, atol=0.05)
    # the position alone as an initial value
    pos = calibrate(gcps, truth.image_size, initial={"position": truth.position}, loo=False)
    assert np.linalg.norm(pos.camera.center - truth.center) < 1.0
    with pytest.raises(GcpError, match="'f' is fixed but has no value"):
        calibrate(gcps, truth.image_size, free="pose", loo=False)


def test_a_wrong_initial_camera_behind_the_gcps_is_replaced_by_the_search():
    truth = true_camera()
    gcps = scene(truth, 40, np.random.default_rng(5))
    mirrored = truth.replace(pan=(truth.pan + 180.0) % 360.0)  # looking away
    res = calibrate(gcps, truth.image_size, initial=mirrored, free="all", loo=False)
    assert res.start_method != "initial values"
    assert_recovered(res.camera, truth)


def test_the_terrain_prior_weighs_a_camera_far_under_it_but_not_one_on_a_roof():
    class Roof(HillTerrain):  # a 12 m building around the origin
        def height_at(self, x, y):
            z = super().height_at(x, y)
            on = (np.abs(np.asarray(x)) < 8) & (np.abs(np.asarray(y)) < 8)
            return np.where(on, z + 12.0, z)

    ground = _Ground(Roof(seed=1))
    roof = ground.surface((0.0, 0.0))
    surface, sigma = ground.at((0.0, 0.0, roof))
    assert surface == roof and sigma >= 6.0  # the roof's 12 m step is within the sample
    assert ground.row((0.0, 0.0, roof - 1.8), sigma) == 0.0  # 1.8 m below the roof cell
    row = ground.row((0.0, 0.0, roof - 40.0), sigma)
    assert row == pytest.approx((40.0 - sigma) / sigma)
    assert ground.row((1e6, 0.0, 0.0), sigma) == 0.0  # off the DEM


def test_too_few_gcps_and_collinear_gcps_fail_clearly():
    truth = true_camera()
    gcps = scene(truth, 3, np.random.default_rng(1))
    with pytest.raises(GcpError, match="need at least 4 GCPs"):
        calibrate(gcps, truth.image_size, free="pose,f")
    xyz = np.column_stack([np.linspace(0, 100, 8), np.linspace(0, 50, 8), np.zeros(8)])
    line = GcpTable.from_arrays(np.column_stack([np.arange(8) * 10.0, np.arange(8) * 5.0]),
                                xyz + truth.center + [0, 500, -20])
    with pytest.raises(GcpError, match="one line"):
        calibrate(line, truth.image_size)


# ---------------------------------------------------------------------- Finse (real data)
@pytest.fixture(scope="module")
def finse_gcps():
    need_finse(FINSE_GCPS)
    return read_gcps(FINSE_GCPS)


@pytest.fixture(scope="module")
def finse_fit(finse_gcps):
    return calibrate(finse_gcps, (1920, 1080), crs="EPSG:32632")


@pytest.mark.finse
def test_finse_default_fit(finse_fit):
    """Baselines from a plain scipy fit: RMS 3.7 px, leave-one-out 4.3 px."""
    res = finse_fit
    assert res.gcps.n_used == 42
    assert res.rmse_px < 3.7
    assert res.loo_rmse_px < 4.3
    assert res.camera.is_one_to_one()
    # measured: 2.9 m from the surveyed position, 2.8 m above it (the original tool's
    # solutions were ~3 m above too); bound with a margin
    d = res.camera.center - MEASURED
    assert np.linalg.norm(d) < 5.0 and abs(d[2]) < 4.0
    assert 1380 < res.camera.f < 1500 and res.camera.k1 < -0.2
    assert 50 < res.camera.pan < 75 and -12 < res.camera.tilt < -3
    cal = res.camera.calibration
    assert len(cal["covariance"]) == len(cal["covariance_params"])
    assert cal["covariance_params"] == list(res.free + res.held) == list(res.sigma)
    assert cal["held"] == list(res.held)
    assert {g["id"] for g in cal["gcps"] if g["check"]} == {"p11", "p17", "s28"}
    assert cal["check_rmse_px"] == pytest.approx(res.check_rmse_px)


@pytest.mark.finse
def test_finse_robust_flags_p11_and_s28(finse_gcps):
    every = finse_gcps.with_use(np.ones(len(finse_gcps), bool))
    res = calibrate(every, (1920, 1080), robust=True, loo=False)
    assert set(every.ids[res.outlier]) == {"p11", "s28"}
    assert not res.gcps.use[res.outlier].any()
    assert res.rmse_px < 4.0


@pytest.mark.finse
def test_finse_dsm_keeps_the_camera_on_the_roof(finse_gcps, finse_fit):
    from glmono.dem import load_dem

    ter = load_dem(FINSE_DSM, dem_crs=FINSE_CRS)
    res = calibrate(finse_gcps, (1920, 1080), terrain=ter, loo=False)
    np.testing.assert_allclose(res.camera.center, finse_fit.camera.center, atol=1e-3)
    roof = float(ter.height_at(MEASURED[0], MEASURED[1]))
    assert math.isfinite(roof)


# ---------------------------------------------------------------------- fy, the free set
def test_fy_frees_non_square_pixels_with_an_honest_sigma():
    """Truth fy = 1.015 f; fy free: within 2 sigma in >= 17 of 20 noisy trials (95 % for a
    right sigma); square pixels by default; the OpenCV block and the JSON carry fy."""
    truth = true_camera(fy=1428.0 * 1.015, k3=0.0, p1=0.0, p2=0.0)
    rng = np.random.default_rng(7)
    inside = 0
    for _ in range(20):
        gcps = scene(truth, 40, rng, noise_px=0.5)
        res = calibrate(gcps, truth.image_size, free="pose,f,fy,k1,k2,cx,cy",
                        initial=truth.replace(fy=None), loo=False)
        inside += abs(res.camera.fy - truth.fy) <= 2.0 * res.sigma["fy"]
    assert inside >= 17, inside
    assert "fy" in res.camera.calibration["covariance_params"]
    assert res.camera.opencv()["K"][1][1] == res.camera.fy
    back = Camera.from_dict(json.loads(res.camera.to_json()))
    assert back.fy == res.camera.fy
    square = calibrate(gcps, truth.image_size, free="pose,f,k1,k2,cx,cy", loo=False)
    assert square.camera.fy is None and square.rmse_px > 3 * res.rmse_px


def test_the_default_free_set_follows_leave_one_out():
    """A lens with k1 only and the principal point at the centre: k1 freed, the rest
    not; a lens with k1, k2 and a principal point 40 px off: all three groups freed.
    The linearised leave-one-out of the selection matches real refits to 5 %."""
    plain = true_camera(k1=-0.12, k2=0.0, k3=0.0, p1=0.0, p2=0.0, cx=None, cy=None)
    gcps = scene(plain, 30, np.random.default_rng(4), noise_px=0.5)
    res = calibrate(gcps, plain.image_size)
    assert "k1" in res.free and not {"k2", "cx", "k3", "p1"} & set(res.free)
    sel = res.camera.calibration["selection"]
    assert sel[0]["group"] == "k1" and sel[0]["freed"] and not sel[-1]["freed"]
    assert all(s["reason"] for s in sel)
    # the groups the last step kept fixed stay in the covariance, marked in the table
    from glmono.report import residual_table

    assert "k2" in res.held and res.camera.calibration["held"] == list(res.held)
    assert res.sigma["k2"] > 0 and len(res.covariance) == len(res.free + res.held)
    table = residual_table(res).splitlines()
    k2 = [line for line in table if line.startswith("  k2 ")]
    assert len(k2) == 1 and " +- " in k2[0] and "(held at its default)" in k2[0]
    assert sum("(held at its default)" in line for line in table) == len(res.held)
    strong = true_camera(k3=0.0, p1=0.0, p2=0.0, cx=1000.0, cy=500.0)
    gcps = scene(strong, 40, np.random.default_rng(5), noise_px=0.5)
    res = calibrate(gcps, strong.image_size)
    assert {"k1", "k2", "cx", "cy"} <= set(res.free)
    fitter = _Fitter(res.gcps, res.camera, res.free, {}, {}, None)
    use = res.gcps.use
    press = np.sqrt(np.mean(_press(fitter, res.camera, use, res.free)))
    assert press == pytest.approx(res.loo_rmse_px, rel=0.05)


def test_k2_on_few_gcps_is_free_under_its_prior():
    """On up to LENS_PRIOR_MAX_GCPS GCPs, once k1 is free, k2 is freed under a normal prior
    N(0, K2_PRIOR_SIGMA) rather than chosen by leave-one-out. A lens with k2 = 0.05, 12
    GCPs, 1 px noise: the estimate is the ridge compromise of the fit with k2 free and
    no prior, k2_free * s_p² / (s_p² + s_d²), s_d its sigma there in the GCPs' own
    weights (exact for a linear model; measured within 0.1 %, 2 % allowed): 0.0137
    against 0.0405 without the prior. The record says so and the
    redundancy counts the prior. On 16 GCPs, or with k2 fixed, there is no prior."""
    from glmono.calibrate import K2_PRIOR_SIGMA, LENS_PRIOR_MAX_GCPS

    truth = true_camera(k3=0.0, p1=0.0, p2=0.0, cx=None, cy=None, k2=0.05)
    gcps = scene(truth, 12, np.random.default_rng(2), noise_px=1.0)
    res = calibrate(gcps, truth.image_size, loo=False)
    assert 12 <= LENS_PRIOR_MAX_GCPS and {"k1", "k2"} <= set(res.free)
    step = res.camera.calibration["selection"][-1]
    assert step["group"] == "k2" and step["freed"] and "prior" in step["reason"]
    assert res.redundancy == 2 * 12 + 1 - len(res.free)
    plain = calibrate(gcps, truth.image_size, free=res.free, initial=res.camera, loo=False)
    i = list(plain.free).index("k2")
    var_d = plain.covariance[i][i] / plain.sigma0 ** 2
    ridge = plain.camera.k2 * K2_PRIOR_SIGMA ** 2 / (K2_PRIOR_SIGMA ** 2 + var_d)
    assert abs(plain.camera.k2 - ridge) > 0.2 * abs(ridge)  # the prior matters here
    assert res.camera.k2 == pytest.approx(ridge, rel=0.02), (res.camera.k2, ridge)
    many = calibrate(scene(truth, 16, np.random.default_rng(2), noise_px=1.0),
                     truth.image_size, loo=False)
    assert not any("prior" in s["reason"] for s in many.camera.calibration["selection"])
    fixed = calibrate(gcps, truth.image_size, fixed="k2", loo=False)
    assert "k2" not in fixed.free and fixed.camera.k2 == 0.0


def test_k1_on_few_gcps_is_never_dropped_but_held_under_a_prior():
    """On up to LENS_PRIOR_MAX_GCPS GCPs, where the leave-one-out step would drop k1,
    k1 is freed under a normal prior N(0, calibrate.k1_prior_sigma: K1_PRIOR_CORNER / r_c²,
    5 % of radial distortion at the frame's corner) instead (and k2 then under its own).
    The photochrom stand-in's seed 5 without its GCP g8 (tests/field_scenes.py: 10 GCPs,
    2 px noise, heights 3-28 m off): the k1 step loses one standard error and stops
    (pose + f before). Now the k1 estimate is the ridge compromise of the fit with k1
    free and no prior on it (k2's prior kept), k1_free * s_p² / (s_p² + s_d²), exact for a
    linear model (-0.02360 against -0.02362, 0.5 % allowed; -0.02425 without the prior),
    and the held-out GCP comes closer: measured 19.25 px with
    pose + f, now 13.74 px (the plain scipy fit 10.84 px)."""
    import field_scenes

    from glmono.calibrate import K2_PRIOR_SIGMA, k1_prior_sigma

    sc = field_scenes.photochrom_summit(5)
    g, size = sc.gcps, sc.truth.image_size
    use = np.arange(len(g)) != 7
    res = calibrate(g.with_use(use), size, terrain=sc.terrain, loo=False)
    sel = res.camera.calibration["selection"]
    assert sel[0]["group"] == "k1" and not sel[0]["freed"]
    assert [s["group"] for s in sel[1:]] == ["k1", "k2"] and "prior" in sel[1]["reason"]
    assert {"k1", "k2"} <= set(res.free)
    s_p = k1_prior_sigma(res.camera)
    assert 0.09 < s_p < 0.11  # r_c 0.72
    plain = calibrate(g.with_use(use), size, terrain=sc.terrain, free=res.free,
                      initial=res.camera, loo=False, priors={"k2": (0.0, K2_PRIOR_SIGMA)})
    i = list(plain.free).index("k1")
    var_d = plain.covariance[i][i] / plain.sigma0 ** 2
    ridge = plain.camera.k1 * s_p ** 2 / (s_p ** 2 + var_d)
    assert abs(plain.camera.k1 - ridge) > 0.02 * abs(ridge)  # the prior acts (2.6 %)
    assert res.camera.k1 == pytest.approx(ridge, rel=0.005), (res.camera.k1, ridge)
    err = float(np.hypot(*(res.camera.project(g.xyz[7:8])[0] - g.uv[7])))
    assert err < 15.0, err


def test_k1_and_k2_come_in_together_where_k1_alone_predicts_worse():
    """A wide-angle frame (6000x4000 px, f 2386 px, k1 -0.128, k2 0.0098; 39 GCPs, 0.5 px
    noise) where the best k1-only fit predicts held-out GCPs worse than pose + f (its
    leave-one-out grows from 267 to 272 sigma units): k1 + k2 are offered as one step and
    freed (before: the selection stopped at k1 and left a 195 px fit, 1265 px at the
    check points); the fit reaches the noise (RMSE 0.5 sqrt(2) ~ 0.7 px less the free
    parameters' share) and the true error at the check points stays within 2.5x their
    predicted error."""
    from synthetic import wide_angle_scene

    rng = np.random.default_rng(11)
    for _ in range(42):  # the 42nd frame of this seed is the case
        truth, gcps = wide_angle_scene(rng)
    start = {"position": truth.position, "pan": truth.pan, "tilt": truth.tilt,
             "roll": truth.roll, "f": truth.f}
    res = calibrate(gcps, truth.image_size, initial=start, loo=False)
    sel = res.camera.calibration["selection"]
    assert sel[0]["group"] == "k1+k2" and sel[0]["freed"], sel[0]
    assert {"k1", "k2"} <= set(res.free)
    assert res.rmse_px < 0.7
    check = ~gcps.use
    err = np.linalg.norm(res.camera.project(gcps.xyz[check]) - truth.project(gcps.xyz[check]),
                         axis=1)
    pred = np.array([g["predicted_px"] for g in res.camera.calibration["gcps"] if g["check"]])
    assert np.all(err < 2.5 * pred), (err, pred)


# ---------------------------------------------------------------------- the terrain prior
def _summit_dem(cell=25.0, n=41, top=3000.0, slope=0.7):
    """A sharp cone on a coarse grid: top - slope * distance from the centre cell's centre."""
    from scenes import X0, Y0, grid

    cx, cy = X0 + (n // 2 + 0.5) * cell, Y0 - (n // 2 + 0.5) * cell
    return grid(n, n, cell, lambda x, y: top - slope * np.hypot(x - cx, y - cy)), (cx, cy)


def test_a_camera_under_a_coarse_summit_cell_comes_back_with_a_warning(tmp_path):
    """The viewpoint stands 40 m under the summit cell of a 25 m DEM (the 3x3 cells span
    24.7 m of relief there, so 12.4 m is expected); exact GCPs. With the DEM (in memory,
    and read by windows from a GeoTIFF) the camera comes back, and
    a warning says it is under the surface by more than expected. (The prior, which
    asks for 27.6 m more height, moves it by less than 0.5 m: the GCPs hold it.)"""
    import rasterio
    from rasterio.transform import from_origin

    from glmono.dem import DemSampler

    dem, (cx, cy) = _summit_dem()
    truth = true_camera(position=(cx, cy, 2960.0), k3=0.0, p1=0.0, p2=0.0, cx=None,
                        cy=None)
    gcps = scene(truth, 20, np.random.default_rng(8), ranges=(400.0, 4000.0))
    bare = calibrate(gcps, truth.image_size, loo=False)
    assert np.linalg.norm(bare.camera.center - truth.center) < 1e-3
    path = tmp_path / "summit.tif"
    with rasterio.open(path, "w", driver="GTiff", width=41, height=41, count=1,
                       dtype="float64", crs=dem.crs.to_wkt(),
                       transform=from_origin(dem.x0, dem.y0, 25.0, 25.0)) as dst:
        dst.write(dem.heights, 1)
    for terrain in (dem, DemSampler(path)):
        res = calibrate(gcps, truth.image_size, terrain=terrain, loo=False)
        assert np.linalg.norm(res.camera.center - truth.center) < 0.5
        assert abs(res.camera.center[2] - truth.center[2]) < 0.05
        rec = res.camera.calibration["terrain_prior"]
        assert rec["active"] and rec["under_m"] == pytest.approx(40.0, abs=0.5)
        assert rec["sigma_m"] == pytest.approx(0.35 * 25.0 * math.sqrt(2), abs=1e-6)
        warning = [w for w in res.warnings if "under the DEM's surface" in w]
        assert len(warning) == 1 and f"{rec['under_m']:.1f} m under" in warning[0]
        assert "more than expected" in warning[0]
        assert res.camera.calibration["ground"]["above"] == pytest.approx(-rec["under_m"], abs=1e-3)
    assert bare.camera.calibration["terrain_prior"] is None


def test_check_points_and_corners_outside_the_gcps_hull_are_warned_about():
    """GCPs in the middle half of the frame, check points at two corners and one in the
    middle: the corner ones and the frame's 4 corners are named, the middle one not;
    the hull is recorded and equals scipy's."""
    from scipy.spatial import ConvexHull

    from glmono.calibrate import gcp_hull, inside_hull

    truth = true_camera(k2=0.0, k3=0.0, p1=0.0, p2=0.0, cx=None, cy=None)
    rng = np.random.default_rng(9)
    uv = np.column_stack([rng.uniform(480, 1440, 30), rng.uniform(270, 810, 30)])
    uv = np.vstack([uv, [[40.0, 30.0], [1880.0, 1050.0], [960.0, 540.0]]])
    t = rng.uniform(300.0, 3000.0, len(uv))
    app = truth.center + t[:, None] * truth.rays(uv)
    xyz = app.copy()
    xyz[:, 2] += truth.curvature_coefficient * np.sum((app[:, :2] - truth.center[:2]) ** 2, 1)
    ids = [f"g{i}" for i in range(30)] + ["c1", "c2", "mid"]
    gcps = GcpTable.from_arrays(truth.project(xyz), xyz, ids=ids,
                                use=np.arange(33) < 30)
    res = calibrate(gcps, truth.image_size, loo=False)
    text = " ".join(res.warnings)
    assert "check point(s) c1, c2 lie outside" in text and "mid" not in text
    assert "4 of the frame's 4 corners lie outside the GCPs' hull" in text
    hull = np.array(res.camera.calibration["gcp_hull_px"])
    ref = ConvexHull(uv[:30])
    assert len(hull) == len(ref.vertices)
    np.testing.assert_allclose(np.sort(hull, axis=0), np.sort(uv[ref.vertices], axis=0))
    np.testing.assert_array_equal(inside_hull(gcp_hull(uv[:30]), uv[30:]),
                                  [False, False, True])
    # the warnings carry the predicted error there (the record's figures)
    rec = res.camera.calibration
    pred = {g["id"]: g["predicted_px"] for g in rec["gcps"]}
    assert f"predicted error there: {pred['c1']:.1f}, {pred['c2']:.1f} px" in text
    assert f"reaches {max(rec['corner_error_px']):.1f} px at a corner" in text
    median = np.median([g["predicted_px"] for g in rec["gcps"] if g["used"]])
    assert f"against a median {median:.2f} px at the GCPs" in text
    assert min(rec["corner_error_px"]) > 2 * median  # extrapolated: worse than inside


def test_predicted_error_matches_cameras_drawn_from_the_covariance():
    """predicted_error_px, sqrt(trace(J cov Jᵀ)) from the analytic Jacobian, against the
    RMS displacement of a point's projection under 2000 cameras drawn from N(θ, cov)
    (Camera.project only; sampling error ~2 %): within 6 % at the corners and the centre
    of the frame and at a GCP, the GCPs in its middle half."""
    from glmono.calibrate import frame_corners, points_at, predicted_error_px

    truth = true_camera(k3=0.0, p1=0.0, p2=0.0, cx=None, cy=None)
    rng = np.random.default_rng(5)
    gcps = scene(truth, 40, rng, noise_px=0.5, margin=0.2)
    res = calibrate(gcps, truth.image_size, free="pose,f,k1,k2", initial=truth, loo=False)
    cam = res.camera
    uv = np.vstack([frame_corners(cam), [[960.0, 540.0]]])
    xyz = np.vstack([points_at(cam, uv, 800.0), gcps.xyz[:1]])
    names = res.free + res.held  # the covariance's parameters (nothing held here)
    pred = predicted_error_px(cam, names, res.covariance, xyz)
    idx = [PARAMETER_NAMES.index(n) for n in names]
    draws = rng.multivariate_normal(np.zeros(len(idx)), res.covariance, 2000)
    v0, p0 = cam.to_vector(), cam.project(xyz)
    moved = []
    for d in draws:
        v = v0.copy()
        v[idx] += d
        moved.append(cam.with_vector(v).project(xyz) - p0)
    mc = np.sqrt(np.mean(np.sum(np.square(moved), axis=2), axis=0))
    np.testing.assert_allclose(pred, mc, rtol=0.06)
    assert pred[:4].min() > 3 * pred[4]  # GCPs in the middle: the corners extrapolate


@pytest.mark.slow
def test_predicted_error_on_wide_angle_frames_is_honest():
    """20 wide-angle frames (tests/synthetic.wide_angle_scene: 6000x4000 px, f ~2200 px,
    k1 ~-0.14, 39 GCPs over the frame, 0.5 px noise, 5 check points near the corners;
    pose and f given as a start, the lens terms chosen by the default selection): the
    camera's true error at the check points (fitted minus true projection, no noise)
    against calibration.gcps[].predicted_px. The covariance holds the lens terms the
    selection kept fixed (their model average, see calibrate._covariance); in these
    frames they are truly 0 (principal point at the centre, no k3), so the prediction
    may be conservative but not optimistic: the mean square ratio error²/predicted² is
    within 0.2-1.1 (0.32 here; 0.86 with the free terms' covariance alone, 1 for a
    covariance that knew which terms are 0) and >= 90 % of the points lie within twice
    the prediction (96 % here; 95-98 % for a normal law)."""
    from synthetic import wide_angle_scene

    rng = np.random.default_rng(3)
    err, pred = [], []
    for _ in range(20):
        truth, gcps = wide_angle_scene(rng)
        start = {"position": truth.position, "pan": truth.pan, "tilt": truth.tilt,
                 "roll": truth.roll, "f": truth.f}
        res = calibrate(gcps, truth.image_size, initial=start, loo=False)
        check = ~gcps.use
        err += list(np.linalg.norm(res.camera.project(gcps.xyz[check])
                                   - truth.project(gcps.xyz[check]), axis=1))
        pred += [g["predicted_px"] for g in res.camera.calibration["gcps"] if g["check"]]
    err, pred = np.array(err), np.array(pred)
    assert 0.2 < np.mean(err ** 2) / np.mean(pred ** 2) < 1.1
    assert np.mean(err <= 2 * pred) >= 0.90


@pytest.mark.finse
@pytest.mark.slow
def test_finse_leave_one_out_with_the_dsm_beats_a_plain_scipy_fit(finse_gcps):
    """With the DSM and the defaults: leave-one-out no worse than a plain scipy pinhole +
    k1, k2 fit (principal point at the centre, tests/peer_calibration.py) on the same 42
    folds; and the whole pipeline, started from nothing, returns a camera on every 7th
    fold (benchmarks/bench_calibrate.py --finse runs them all)."""
    import peer_calibration

    from glmono.dem import DemSampler

    dem = DemSampler(FINSE_DSM, dem_crs=FINSE_CRS)
    res = calibrate(finse_gcps, (1920, 1080), terrain=dem, crs="EPSG:32632")
    used = finse_gcps.subset(finse_gcps.use)
    start = (*MEASURED, 62.0, -7.0, 0.0, 1484.0)  # camera_pos, WebCamInfo.txt
    peer = peer_calibration.leave_one_out(used.uv, used.xyz, (1920, 1080), start)
    peer_rms = float(np.sqrt(np.mean(np.sum(peer ** 2, axis=1))))
    assert 4.2 < peer_rms < 4.4  # the plain fit's own figure (4.28 px)
    assert res.loo_rmse_px <= peer_rms
    np.testing.assert_allclose(res.loo_rmse_px, np.sqrt(np.nanmean(
        np.sum(res.loo_residuals_px ** 2, axis=1))), rtol=1e-12)
    for i in np.nonzero(finse_gcps.use)[0][::7]:
        use = finse_gcps.use.copy()
        use[i] = False
        fold = calibrate(finse_gcps.with_use(use), (1920, 1080), terrain=dem, loo=False)
        assert np.linalg.norm(fold.camera.center - MEASURED) < 6.0


# ---------------------------------------------------------------------- honest sigma
@pytest.mark.slow
def test_the_terrain_prior_is_in_the_covariance_when_it_acts():
    """A flat DEM (the surface uncertain by GROUND_SIGMA_MIN_M = 2 m at the camera), the
    true camera on it, 8 GCPs 3-8 km away that fix its height only to ~4.5 m (1 px
    noise, sigma_px = 1): in about a quarter of 30 draws the data put the camera more
    than 2 m under the surface and the prior acts. Then the normal matrix holds the
    prior's row exactly (analytic: 1/sigma_s² more on z, nothing else), and over all
    draws the RMS of (z error / reported sigma_z) is within 25 % of 1. Without the row
    sigma_z is too large where the prior acts (measured: 0.61 over the draws)."""
    from scenes import X0, Y0, grid

    from glmono.calibrate import GROUND_SIGMA_MIN_M, INDEX

    truth = true_camera(position=(X0 + 5000.0, Y0 - 5000.0, 1000.0), k2=0.0, k3=0.0,
                        p1=0.0, p2=0.0, cx=None, cy=None)
    dem = grid(400, 400, 25.0, lambda x, y: np.full_like(x, 1000.0))
    rng = np.random.default_rng(1)
    base = scene(truth, 8, rng, ranges=(3000.0, 8000.0))
    z, active = [], []
    for _ in range(30):
        gcps = GcpTable.from_arrays(base.uv + rng.normal(0.0, 1.0, base.uv.shape),
                                    base.xyz, source="synthetic")
        res = calibrate(gcps, truth.image_size, free="pose,f,k1", initial=truth,
                        terrain=dem, loo=False)
        z.append((res.camera.center[2] - truth.center[2]) / res.sigma["z"])
        active.append(res.camera.calibration["terrain_prior"]["active"])
        if active[-1] and sum(active) == 1:  # the normal matrix, against the data's own
            data = _Fitter(res.gcps, res.camera, res.free, {}, {}, None)
            J, _ = data.problem(res.camera, res.gcps.use, res.free).linearised(res.camera)
            N = J.T @ J
            extra = np.linalg.inv(res.covariance) * res.sigma0 ** 2 - N
            iz = res.free.index("z")
            extra[iz, iz] -= 1.0 / GROUND_SIGMA_MIN_M ** 2
            scale = np.sqrt(np.outer(np.diag(N), np.diag(N)))
            assert np.all(np.abs(extra) < 1e-6 * scale)
            assert res.redundancy == 2 * 8 + 1 - len(res.free) and INDEX["z"] == 2
    assert 4 <= sum(active) <= 15, sum(active)
    assert 0.75 < np.sqrt(np.mean(np.square(z))) < 1.25, np.sqrt(np.mean(np.square(z)))


@pytest.mark.slow
def test_reported_sigma_with_the_lens_selection_in_the_loop():
    """The demo's lens (k1 -0.12, k2 0.03, tangential 4e-4 / -3e-4, principal point 6 and
    4 px off), 25 GCPs at 200-4000 m, 0.5 px noise, the default calibration (terms chosen
    by leave-one-out) in each of 30 draws. The selection holds k2 in 18 draws and the
    tangential terms in all; held at their defaults they move k1 (by ~4 of its
    sigma_0² (JᵀJ)⁻¹ sigmas), f, pan and cx. With the held groups in the covariance
    (calibrate._covariance): pooled over the pose, f and the principal point the RMS of
    error / sigma is within 25 % of 1 (measured 0.99), and no free parameter's is above
    1.75 (k1: 1.64; 4.64 with the free set's own covariance, computed here too)."""
    truth = Camera(image_size=(1200, 800), position=(416000.0, 6721250.0, 1350.0),
                   pan=95.0, tilt=-6.0, roll=1.2, f=1020.0, cx=605.5, cy=395.5, k1=-0.12,
                   k2=0.03, p1=4e-4, p2=-3e-4, crs="EPSG:32632")
    rng = np.random.default_rng(3)
    base = scene(truth, 25, rng, ranges=(200.0, 4000.0))
    z, z_own = {}, {}
    for _ in range(30):
        gcps = GcpTable.from_arrays(base.uv + rng.normal(0.0, 0.5, base.uv.shape),
                                    base.xyz, source="synthetic")
        res = calibrate(gcps, truth.image_size, loo=False)
        assert res.camera.calibration["covariance_params"] == list(res.free + res.held)
        err = dict(zip(PARAMETER_NAMES, res.camera.to_vector() - truth.to_vector(),
                       strict=True))
        own = _Fitter(res.gcps, res.camera, res.free, {}, {}, None)
        J, _ = own.problem(res.camera, res.gcps.use, res.free).linearised(res.camera)
        sigma_own = np.sqrt(np.diag(np.linalg.inv(J.T @ J))) * res.sigma0
        for name, s in zip(res.free, sigma_own, strict=True):
            z.setdefault(name, []).append(err[name] / res.sigma[name])
            z_own.setdefault(name, []).append(err[name] / s)

    def rms(values):
        return float(np.sqrt(np.mean(np.square(values))))

    pooled = rms([v for n in ("x", "y", "z", "pan", "tilt", "roll", "f", "cx", "cy")
                  for v in z[n]])
    assert 0.75 < pooled < 1.25, pooled
    worst = max(z, key=lambda n: rms(z[n]))
    assert rms(z[worst]) < 1.75, (worst, rms(z[worst]))
    assert rms(z_own["k1"]) > 3.0  # the free set's own covariance: k1 far outside


@pytest.mark.slow
def test_reported_sigma_with_k2_under_its_prior_on_few_gcps():
    """The demo's geometry with 12 GCPs (k1 -0.12, k2 0.03 = the prior's sigma, 0.5 px
    noise), the default calibration in each of 30 draws: k2 is free under its prior
    (calibrate.K2_PRIOR_SIGMA), which pulls it towards 0. The covariance averages the
    fitted model with the one without the prior (calibrate._unprior_model), so the RMS
    of error / sigma stays near 1 for f, k1 and k2 (measured 1.13, 0.93, 0.81; with the
    fitted model's covariance alone 1.43, 1.97, 2.09) and, pooled over the pose and f,
    within 25 % of 1 (1.12)."""
    truth = Camera(image_size=(1200, 800), position=(416000.0, 6721250.0, 1350.0),
                   pan=95.0, tilt=-6.0, roll=1.2, f=1020.0, k1=-0.12, k2=0.03,
                   crs="EPSG:32632")
    rng = np.random.default_rng(3)
    base = scene(truth, 12, rng, ranges=(200.0, 4000.0))
    z = {}
    for _ in range(30):
        gcps = GcpTable.from_arrays(base.uv + rng.normal(0.0, 0.5, base.uv.shape),
                                    base.xyz, source="synthetic")
        res = calibrate(gcps, truth.image_size, loo=False)
        assert "k2" in res.free and "prior" in res.camera.calibration["selection"][-1]["reason"]
        err = dict(zip(PARAMETER_NAMES, res.camera.to_vector() - truth.to_vector(),
                       strict=True))
        for name in res.free:
            z.setdefault(name, []).append(err[name] / res.sigma[name])

    def rms(values):
        return float(np.sqrt(np.mean(np.square(values))))

    for name in ("f", "k1", "k2"):
        assert 0.6 < rms(z[name]) < 1.3, (name, rms(z[name]))
    pooled = rms([v for n in ("x", "y", "z", "pan", "tilt", "roll", "f") for v in z[n]])
    assert 0.75 < pooled < 1.25, pooled


def test_a_free_set_that_leaves_a_needed_lens_term_at_its_default_is_named():
    """Under a user's free set the covariance is conditional on the fixed parameters
    (nothing held is averaged in: the user said they are known), but a lens term left
    at its default is not known: where the GCPs reject the default (its Wald chi² above
    the 1 % level, calibrate._fixed_lens_warnings) a warning names it. The demo's
    geometry (25 GCPs at 200-4000 m, 0.5 px noise), free = pose, f, k1, 10 draws each:
    a lens with k2 = 0.1 is named in >= 6 (measured 9; 16 of 20 draws without initial
    values); with k2 = 0 (the fixed default true) k2 never, and any group at most twice
    (three groups tested at 1 %: 0.3 false alarms expected; measured 0). A value given
    for k2 silences it, the default selection never warns (it frees or holds k2
    itself), and neither does the same free set picked by a caller (user_free=False:
    glmono.register's fallback calibration)."""
    truth = Camera(image_size=(1200, 800), position=(416000.0, 6721250.0, 1350.0),
                   pan=95.0, tilt=-6.0, roll=1.2, f=1020.0, k1=-0.12, crs="EPSG:32632")
    start = {"position": truth.position, "pan": truth.pan, "tilt": truth.tilt,
             "roll": truth.roll, "f": truth.f}
    named = {}
    for k2 in (0.1, 0.0):
        t = truth.replace(k2=k2)
        rng = np.random.default_rng(3)
        base = scene(t, 25, rng, ranges=(200.0, 4000.0))
        for _ in range(10):
            g = GcpTable.from_arrays(base.uv + rng.normal(0.0, 0.5, base.uv.shape), base.xyz,
                                     source="synthetic")
            res = calibrate(g, t.image_size, free="pose,f,k1", initial=start, loo=False)
            assert res.held == () and len(res.covariance) == len(res.free)
            w = [x for x in res.warnings if "the GCPs reject that" in x]
            named.setdefault(k2, []).append(w)
            if k2 and any(x.startswith("k2 is fixed") for x in w) and "given" not in named:
                named["given"] = calibrate(g, t.image_size, free="pose,f,k1",
                                           initial={**start, "k2": 0.0}, loo=False)
                named["default"] = calibrate(g, t.image_size, initial=start, loo=False)
                # the same free set picked by a caller, not the user (glmono.register's
                # fallback): the same fit, without the advice on a choice never made
                named["caller"] = calibrate(g, t.image_size, free="pose,f,k1",
                                            initial=start, loo=False, user_free=False)
                assert np.array_equal(named["caller"].camera.to_vector(),
                                      res.camera.to_vector())
                assert np.array_equal(named["caller"].covariance, res.covariance)
    assert sum(any(x.startswith("k2 is fixed") for x in w) for w in named[0.1]) >= 6
    assert not any(x.startswith("k2") for w in named[0.0] for x in w), named[0.0]
    assert sum(bool(w) for w in named[0.0]) <= 2, named[0.0]
    for key in ("given", "default", "caller"):
        assert not any("the GCPs reject that" in x for x in named[key].warnings)


# ---------------------------------------------------------------------- unseen real photos
@pytest.mark.slow
def test_stand_ins_for_unseen_real_photos_give_a_camera_in_every_fold():
    """The kinds of real photo the issue's hidden sets hold (tests/field_scenes.py: a
    photochrom from a summit with GCP heights from a coarse DEM 3-28 m off and the camera
    45 m under the summit cell; 8 GCPs clustered far away on a glacier; a camera 600 m
    above its GCPs; a near-horizontal view with GCPs at 1-20 km), the default settings,
    the DEM where there is one, no initial values: every leave-one-out fold, each through
    the whole pipeline, returns a camera; in each scene the leave-one-out RMS is no
    worse than the plain scipy pinhole + k1, k2 fit's (tests/peer_calibration.py,
    started at the true pose and f), with a 0.5 % margin for the peer's and the folds'
    convergence tolerances (the time-lapse camera matched it to 0.1 % before k1 had a
    margin, calibrate.SELECTABLE), and
    pooled over the four no worse at all. Measured: 7.06 / 8.89, 2.48 / 2.52,
    2.16 / 2.29, 3.43 / 3.45 px (glmono / peer; 6.99 and 3.44 before k2's prior on few
    GCPs, calibrate.LENS_PRIOR_MAX_GCPS; the time-lapse 2.49 before k1's prior where its
    step would drop it); the near-horizontal one was 3.49 px
    (1 % worse) before k2 needed a gain of one standard error (calibrate.select_free)."""
    import field_scenes
    import peer_calibration

    mine, peers = [], []
    for build in field_scenes.ALL:
        sc = build()
        g, size = sc.gcps, sc.truth.image_size
        loo = np.empty((len(g), 2))
        for i in range(len(g)):
            use = np.arange(len(g)) != i
            fold = calibrate(g.with_use(use), size, terrain=sc.terrain, loo=False)
            loo[i] = fold.camera.project(g.xyz[i:i + 1])[0] - g.uv[i]
        peer = peer_calibration.leave_one_out(g.uv, g.xyz, size, sc.start)
        mine.append(loo)
        peers.append(peer)
        rms, peer_rms = (float(np.sqrt(np.mean(np.sum(a * a, axis=1)))) for a in (loo, peer))
        assert rms <= 1.005 * peer_rms, (sc.name, rms, peer_rms)
    pooled, pooled_peer = (float(np.sqrt(np.mean(np.sum(np.vstack(a) ** 2, axis=1))))
                           for a in (mine, peers))
    assert pooled <= pooled_peer, (pooled, pooled_peer)


@pytest.mark.slow
def test_photochrom_stand_ins_over_more_seeds_give_a_camera_in_every_fold():
    """The summit photochrom (tests/field_scenes.photochrom_summit: the camera 45 m
    under a 25 m DEM's summit cell, GCP heights 3-28 m off, 11 GCPs) drawn with seeds
    1-5, the defaults with the DEM, no initial values: every one of the 55 leave-one-out
    folds returns a camera, and pooled over the five scenes the leave-one-out RMS is no
    worse than the plain scipy pinhole + k1, k2 fit's (tests/peer_calibration.py).
    Measured: 8.10 / 14.32, 8.73 / 11.63, 7.22 / 8.90, 8.11 / 8.45, 10.42 / 10.17 px
    (glmono / peer), pooled 8.58 / 10.90 (8.77 with seed 5 at 11.18 before k1 was held
    under a prior where its step would drop it, calibrate.LENS_PRIOR_MAX_GCPS; 8.76 before
    k2's prior on few GCPs; 8.83 before k1's one-standard-error margin,
    calibrate.SELECTABLE, with seed 4 at 8.46); seed 5 alone is 2 % worse (the peer's lens
    folds inside the frame, outside the GCPs' hull, in 8 of its 11 folds there;
    benchmarks/bench_field_seeds.py prints all four stand-ins over any seeds)."""
    import field_scenes
    import peer_calibration

    mine, peers = [], []
    for seed in range(1, 6):
        sc = field_scenes.photochrom_summit(seed)
        g, size = sc.gcps, sc.truth.image_size
        for i in range(len(g)):
            use = np.arange(len(g)) != i
            fold = calibrate(g.with_use(use), size, terrain=sc.terrain, loo=False)
            mine.append(fold.camera.project(g.xyz[i:i + 1])[0] - g.uv[i])
        peers.append(peer_calibration.leave_one_out(g.uv, g.xyz, size, sc.start))
    pooled, pooled_peer = (float(np.sqrt(np.mean(np.sum(np.vstack(a) ** 2, axis=1))))
                           for a in (mine, peers))
    assert len(mine) == 55 and np.all(np.isfinite(mine))
    assert pooled <= pooled_peer, (pooled, pooled_peer)


def test_overlapping_relief_matches_count_as_the_independent_ones():
    """Each GCP measured 4 times within one relief patch (GcpTable.patch_px): the same
    camera as from the single measurements, and σ those of the singles up to σ0's own
    change, sqrt(4 (2n - p) / (8n - p)) (σ0 from 4x the residuals over 8n - p degrees of
    freedom against 2n - p), not half of them as for 4n independent GCPs; the
    leave-one-out leaves out a GCP's copies with it (the singles' figure); the default
    lens selection sees the singles and frees what it frees for them."""
    from dataclasses import replace

    cam = true_camera(cx=959.5, cy=539.5, k2=0.0, k3=0.0, p1=0.0, p2=0.0)
    single = scene(cam, 20, np.random.default_rng(7), noise_px=0.5)
    rep = np.repeat(np.arange(20), 4)
    from glmono.gcps import independent_rows

    dup = GcpTable.from_arrays(single.uv[rep], single.xyz[rep],
                               ids=[f"{i}_{k}" for k, i in enumerate(rep)],
                               sigma_px=single.sigma_px[rep], patch_px=np.full(80, 8.0))
    assert independent_rows(dup).sum() == 20  # no two of the 20 share an 8 px cell
    free = ("x", "y", "z", "pan", "tilt", "roll", "f", "k1")
    a = calibrate(single, cam.image_size, free=free)
    b = calibrate(dup, cam.image_size, free=free)
    naive = calibrate(replace(dup, patch_px=None), cam.image_size, free=free)
    n, p = 20, len(free)
    ratio = math.sqrt(4 * (2 * n - p) / (8 * n - p))
    np.testing.assert_allclose(b.camera.to_vector(), a.camera.to_vector(), rtol=1e-7,
                               atol=1e-7)
    for name in free:
        assert b.sigma[name] / a.sigma[name] == pytest.approx(ratio, rel=1e-4), name
        assert naive.sigma[name] / a.sigma[name] == pytest.approx(ratio / 2, rel=1e-4)
    # each left out with the copies in its patch: the singles' leave-one-out
    assert b.loo_rmse_px == pytest.approx(a.loo_rmse_px, rel=1e-5)
    assert naive.loo_rmse_px < 0.9 * a.loo_rmse_px  # the copies fit the held-out one (0.87)
    assert b.camera.calibration["independent_gcps"] == 20
    assert b.camera.calibration["overlap_factor"] == pytest.approx(4.0)
    from glmono.report import residual_table

    assert "the 80 GCPs count as 20 independent ones" in residual_table(b)
    assert "independent ones" not in residual_table(a)
    chosen_single = calibrate(single, cam.image_size, loo=False)
    chosen_dup = calibrate(dup, cam.image_size, loo=False)
    assert chosen_dup.free == chosen_single.free
    np.testing.assert_allclose(chosen_dup.camera.to_vector(), chosen_single.camera.to_vector(),
                               rtol=1e-6, atol=1e-6)


def test_a_point_beside_relief_matches_is_judged_at_its_own_sigma():
    """The robust step's sigma0 beside relief matches is theirs: 60 matches whose
    nominal sigma_px (4 px) is pessimistic (their noise 0.3 px: sigma0 0.08-0.16) and 3
    points measured by hand (sigma_px 1). A hand point 1.9 px off is 1.9 of its own
    sigma, under the flagging threshold sqrt(2 ln(63 / 0.05)) = 3.78, and stays; judged
    at the matches' sigma0 it was 12-24 and flagged. One 9 px off is flagged still."""
    cam = true_camera(cx=959.5, cy=539.5, k2=0.0, k3=0.0, p1=0.0, p2=0.0)
    rng = np.random.default_rng(11)
    relief = scene(cam, 60, rng, noise_px=0.3)
    hand = scene(cam, 3, rng)
    uv = hand.uv.copy()
    for shift in (np.array([0.0, 1.9]), np.array([0.0, 9.0])):
        uv[0] = hand.uv[0] + shift
        table = GcpTable.from_arrays(
            np.vstack([uv, relief.uv]), np.vstack([hand.xyz, relief.xyz]),
            ids=[f"h{i}" for i in range(3)] + [f"auto{i}" for i in range(60)],
            sigma_px=np.r_[np.ones(3), np.full(60, 4.0)],
            patch_px=np.r_[np.zeros(3), np.full(60, 8.0)])
        result = calibrate(table, cam.image_size, robust=True, loo=False,
                           free=("x", "y", "z", "pan", "tilt", "roll", "f", "k1"))
        assert result.sigma0 < 0.25  # 1.9 px is then over 7.6 of it
        assert bool(result.outlier[0]) == (shift[1] > 5), shift
        assert not result.outlier[1:3].any()
