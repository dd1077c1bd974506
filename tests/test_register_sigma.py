"""The σ of a registration (glmono.register_sigma): the delete-one-block jackknife over
regions of the photo, checked by a Monte Carlo against GCPs whose errors share a bias
within each region (what matches of one synthetic view do on a real photo)."""

from __future__ import annotations

import numpy as np
import pytest

from glmono.calibrate import calibrate, points_at
from glmono.camera import PARAMETER_NAMES, Camera
from glmono.gcps import GcpTable
from glmono.register_sigma import (
    consider_covariance,
    held_priors,
    jackknife_covariance,
    registration_sigma,
    spatial_blocks,
)

SIZE = (800, 600)
FREE = ("x", "y", "z", "pan", "tilt", "roll", "f")
N = 120
DRAWS = 30


def test_spatial_blocks_are_compact_and_about_equal():
    rng = np.random.default_rng(1)
    uv = rng.uniform((0, 0), SIZE, (200, 2))
    blocks = spatial_blocks(uv, 10)
    assert len(blocks) == 10
    assert sorted(np.concatenate(blocks).tolist()) == list(range(200))
    sizes = [len(b) for b in blocks]
    assert min(sizes) == max(sizes) == 20
    # compact: a block spans far less of the frame than the whole (median splits)
    assert all(np.ptp(uv[b], axis=0).prod() < 0.25 * np.prod(SIZE) for b in blocks)


def test_jackknife_covariance_of_a_mean_is_its_variance():
    """For the mean of n values in groups, the delete-a-group jackknife gives back the
    classical variance of the mean of the group means (equal groups: exactly s²/g of
    the group means), and the unequal-group formula reduces to it."""
    rng = np.random.default_rng(2)
    x = rng.normal(size=60)
    groups = np.split(np.arange(60), 6)
    left = np.array([[np.mean(np.delete(x, g))] for g in groups])
    cov = jackknife_covariance(np.array([x.mean()]), left, np.array([10] * 6))
    means = np.array([x[g].mean() for g in groups])
    assert cov[0, 0] == pytest.approx(means.var(ddof=1) / 6, rel=1e-12)


def _scene():
    truth = Camera(image_size=SIZE, position=(1000.0, 2000.0, 1500.0), pan=40.0,
                   tilt=-6.0, roll=1.0, f=700.0, crs="EPSG:32632")
    rng = np.random.default_rng(3)
    uv = np.column_stack([rng.uniform(20, SIZE[0] - 20, N), rng.uniform(300, 580, N)])
    distance = np.exp(rng.uniform(np.log(30.0), np.log(3000.0), N))
    xyz = np.vstack([points_at(truth, p[None], d)
                     for p, d in zip(uv, distance, strict=True)])
    return truth, uv, xyz, distance


def test_sigma_holds_errors_shared_by_the_matches_at_one_range():
    """Monte Carlo: 120 GCPs 30-3000 m away of sigma_px 1, each with independent noise
    (1 px) plus the bias shared by the GCPs of its range (eight bands of distance, 1.5
    px per axis: on the Finse webcam the near matches sit ~8 px off together), the
    position free under a 5 m prior (measured: old pooled 1.48, pan 1.89, tilt 2.42, z
    1.99; new pooled 0.97, at most 1.40). The old rule (the matches counted as at most 50
    independent ones, x1.55 on the calibration's own σ) is too small: the bands' biases
    do not average out over 120 points. The distance-band jackknife's is right: RMS of
    (found − true) / σ near 1 over the draws, pooled, and under 1.6 for every free
    parameter. (With four wider bands, fewer groups than the jackknife's, it measured
    pan 2.3 and tilt 1.6: errors shared over a wider range are seen only in part.)"""
    truth, uv, xyz, distance = _scene()
    rng = np.random.default_rng(4)
    band = np.digitize(np.log(distance), np.linspace(np.log(30), np.log(3000), 9)[1:-1])
    idx = [PARAMETER_NAMES.index(n) for n in FREE]
    prior = (*truth.position, 5.0)
    z_new, z_old = [], []
    for _ in range(DRAWS):
        bias = rng.normal(0.0, 1.5, (8, 2))
        obs = truth.project(xyz) + bias[band] + rng.normal(0.0, 1.0, uv.shape)
        table = GcpTable.from_arrays(obs, xyz, sigma_px=np.ones(N))
        res = calibrate(table, SIZE, free=FREE, initial=truth, loo=False,
                        priors={"position": prior})
        d = res.camera.to_vector()[idx] - truth.to_vector()[idx]
        # the principal point and k2 sit at the defaults the fit holds them at: their
        # consider covariance is left out (test_sigma_holds_the_errors_of_the_held_lens_terms)
        old = registration_sigma(res, effective=50, blocks=0, consider={})
        new = registration_sigma(res, prior=prior, consider={})
        assert new.camera.calibration["sigma_jackknife_blocks"] == 10
        z_old.append(d / np.array([old.sigma[n] for n in FREE]))
        z_new.append(d / np.array([new.sigma[n] for n in FREE]))
    rms_old = np.sqrt(np.mean(np.square(z_old), axis=0))
    rms_new = np.sqrt(np.mean(np.square(z_new), axis=0))
    pooled_old, pooled_new = (float(np.sqrt(np.mean(np.square(z)))) for z in (z_old, z_new))
    assert pooled_old > 1.3 and rms_old.max() > 2.0, rms_old
    assert 0.7 < pooled_new < 1.3 and rms_new.max() < 1.6, rms_new


def test_sigma_holds_the_errors_of_the_held_lens_terms():
    """Monte Carlo of the consider covariance: each draw's true principal point and k2
    are drawn from the priors register_sigma.held_priors gives them (each coordinate
    N(centre, 1.5 % of the width), k2 N(0, 0.03)), the calibration holds them at the
    centre and 0 (pan, tilt, roll, f, position free; 1 px independent noise, so the
    jackknife and floor are left out: ``blocks=0``, no count limit). With the held terms'
    errors propagated, RMS of (found − true) / σ is near 1 for every free parameter;
    taken as known (``consider={}``) the σ of pan and tilt are far too small (a principal
    point 12 px off turns the camera by 12 / 700 rad = 1°, 120 GCPs of 1 px fix it to
    0.02°). Measured: pooled 0.87 (x 0.62, y 0.71: the true position is the prior's
    centre; z 1.01, pan 0.97, tilt 0.95, roll 0.96, f 0.78); without: pan 60, tilt 60,
    roll 7.7, f 5.0."""
    truth, uv, xyz, _ = _scene()
    rng = np.random.default_rng(5)
    held = held_priors(SIZE[0], FREE)
    assert set(held) == {"cx", "cy", "k2"} and held["cx"] == pytest.approx(12.0)
    # k2's prior: calibrate's 0.03, or k1² (the division model's k2) for a strong lens
    assert held["k2"] == 0.03 and held_priors(800, FREE, -0.35)["k2"] == pytest.approx(0.1225)
    assert held_priors(800, FREE + ("cx", "cy", "k2")) == {}
    idx = [PARAMETER_NAMES.index(n) for n in FREE]
    prior = (*truth.position, 5.0)
    z_with, z_without = [], []
    for _ in range(DRAWS):
        e = rng.normal(0.0, 1.0, 3) * [held["cx"], held["cy"], held["k2"]]
        true = truth.replace(cx=truth.cx + e[0], cy=truth.cy + e[1], k2=e[2])
        obs = true.project(xyz) + rng.normal(0.0, 1.0, uv.shape)
        inside = np.all((obs >= 0) & (obs <= np.array(SIZE) - 1), axis=1)
        table = GcpTable.from_arrays(obs[inside], xyz[inside],
                                     sigma_px=np.ones(int(inside.sum())))
        res = calibrate(table, SIZE, free=FREE, initial=truth, loo=False,
                        priors={"position": prior})
        d = res.camera.to_vector()[idx] - true.to_vector()[idx]
        kw = dict(prior=prior, blocks=0, effective=10 ** 9)
        new = registration_sigma(res, **kw)
        assert new.camera.calibration["sigma_held_prior"] == held
        assert new.camera.calibration["covariance_params"] == [*FREE, "cx", "cy", "k2"]
        z_with.append(d / np.array([new.sigma[n] for n in FREE]))
        cond = registration_sigma(res, consider={}, **kw)
        z_without.append(d / np.array([cond.sigma[n] for n in FREE]))
    rms_with = np.sqrt(np.mean(np.square(z_with), axis=0))
    rms_without = np.sqrt(np.mean(np.square(z_without), axis=0))
    pooled = float(np.sqrt(np.mean(np.square(z_with))))
    assert 0.75 < pooled < 1.3 and rms_with.max() < 1.6, rms_with
    assert rms_without[FREE.index("pan")] > 3.0 and rms_without[FREE.index("tilt")] > 3.0, \
        rms_without


def test_consider_covariance_of_a_linear_model():
    """For y = A θ + B h + noise fitted for θ with h held at 0 while its truth has
    covariance Σ_h, θ's error from h is S h with S = (AᵀA)⁻¹AᵀB: the consider
    covariance's blocks are S Σ_h Sᵀ, −S Σ_h and Σ_h (an independent least squares)."""
    rng = np.random.default_rng(6)
    A, B = rng.normal(size=(40, 3)), rng.normal(size=(40, 2))
    sh = np.array([[4.0, 1.0], [1.0, 2.0]])
    c = consider_covariance(A, B, sh)
    S = np.linalg.solve(A.T @ A, A.T @ B)
    assert np.allclose(c[:3, :3], S @ sh @ S.T) and np.allclose(c[:3, 3:], -S @ sh)
    assert np.allclose(c[3:, 3:], sh)


def _coarse_dem_draw(seed: int, factor: int, knoll: float):
    """One draw of :func:`test_sigma_holds_the_errors_of_a_coarse_dem`: (z with the DEM's
    term, z without it, the DEM term's σ and the true error of the GCPs' heights)."""
    from register_scenes import ORIGIN, alpine_heights, block_mean

    from glmono.lookup import pixel_to_world
    from glmono.register_sigma import dem_ground_sigma
    from glmono.terrain import Terrain

    rng = np.random.default_rng(seed)
    rows, cell = 200, 25.0
    fine = Terrain(alpine_heights(rows, rows, seed, knoll=knoll), ORIGIN[0], ORIGIN[1],
                   cell, cell, "EPSG:32632", "the terrain the photo shows")
    dem = block_mean(fine, factor)
    x, y = ORIGIN[0] + rows / 2 * cell, ORIGIN[1] - rows / 2 * cell
    ground = float(fine.height_at(np.array([x]), np.array([y]))[0])
    truth = Camera(image_size=SIZE, position=(x, y, ground + 3.0), pan=rng.uniform(0, 360),
                   tilt=-3.0, roll=1.0, f=400 / np.tan(np.radians(30)), crs="EPSG:32632")
    uu, vv = np.meshgrid(np.linspace(20, 780, 16), np.linspace(20, 590, 20))
    uv = np.column_stack([uu.ravel(), vv.ravel()]) + rng.uniform(-15, 15, (320, 2))
    uv = np.clip(uv, 2.0, np.array(SIZE) - 3.0)
    seen = pixel_to_world(truth, fine, uv)[:, :3]
    seen = seen[np.all(np.isfinite(seen), axis=1)]
    z_dem = dem.height_at(seen[:, 0], seen[:, 1])
    seen, z_dem = seen[np.isfinite(z_dem)], z_dem[np.isfinite(z_dem)]
    looked_up = np.column_stack([seen[:, :2], z_dem])
    obs = truth.project(seen) + rng.normal(0.0, 0.5, (len(seen), 2))
    table = GcpTable.from_arrays(obs, looked_up, sigma_px=np.ones(len(seen)))
    prior = (*(np.asarray(truth.position) + rng.normal(0.0, 5.0, 3)), 5.0)
    res = calibrate(table, SIZE, free=FREE, initial=truth, loo=False,
                    priors={"position": prior}, terrain=dem)
    idx = [PARAMETER_NAMES.index(n) for n in FREE]
    d = res.camera.to_vector()[idx] - truth.to_vector()[idx]
    gs = dem_ground_sigma(dem, looked_up)
    kw = dict(prior=prior, terrain=dem, consider={}, blocks=0)
    with_dem = registration_sigma(res, ground_sigma=gs, **kw)
    without = registration_sigma(res, **kw)
    return (d / np.array([with_dem.sigma[n] for n in FREE]),
            d / np.array([without.sigma[n] for n in FREE]), gs[:, 2], z_dem - seen[:, 2])


def test_sigma_holds_the_errors_of_a_coarse_dem():
    """Monte Carlo over terrains: the photo shows the 25 m alpine terrain of
    tests/register_scenes.py (a camera 3 m over the valley floor or over a rounded
    summit, every heading, 800 x 600, f 693 px), the calibration is given that terrain
    averaged over 2 x 2 or 4 x 4 cells (50, 100 m): each GCP is the photo pixel of a
    point the camera sees (0.5 px noise) and the point at its x, y on the coarse DEM
    (as a match on an orthophoto draped on it is), 5-20 m of error at the near ground,
    shared by neighbouring points; the position free under a 5 m prior drawn about the
    truth. Without the DEM's term the σ is far too small (the residuals see the DEM's
    errors, not that they do not average out): measured RMS of (found − true) / σ 36
    pooled. With it (register_sigma.dem_ground_sigma, dem_covariance) the RMS is under
    1.3 pooled and for the height, and not under 0.3 pooled; measured pooled 0.67 (x
    0.59, y 0.48, z 1.07, pan 0.36, tilt 0.73, roll 0.52, f 0.68): the σ errs on the
    large side, as the DEM's estimated height error is 1.1-2.2 times the true one at
    the points seen (it takes relief below the cell that the synthetic terrain, smooth
    below its 25 m, does not have). The
    jackknife is left out (``blocks=0``; it is checked above)."""
    z_dem, z_old, ratios = [], [], []
    for k in range(12):
        a, b, model, true = _coarse_dem_draw(300 + k, (2, 4)[k % 2], (0.0, 250.0)[k // 6])
        z_dem.append(a)
        z_old.append(b)
        ratios.append(np.sqrt(np.mean(model ** 2) / np.mean(true ** 2)))
    rms_dem = np.sqrt(np.mean(np.square(z_dem), axis=0))
    pooled_dem = float(np.sqrt(np.mean(np.square(z_dem))))
    pooled_old = float(np.sqrt(np.mean(np.square(z_old))))
    print("DEM term", rms_dem.round(2), pooled_dem, "without", pooled_old,
          "model / true height error", np.round(ratios, 2))
    assert pooled_old > 5.0, pooled_old
    assert 0.3 < pooled_dem < 1.3, rms_dem
    assert rms_dem[FREE.index("z")] < 1.3 and rms_dem.max() < 2.0, rms_dem
    assert all(0.8 < r < 2.5 for r in ratios), ratios


def test_the_dem_height_error_of_a_plane_is_nil_and_grows_with_the_relief():
    """register_sigma.dem_height_sigma: a plane is kept exactly by any averaging of its
    cells (σ 0 to rounding); relief k times as high has k times the σ (the estimate
    is linear in the heights' deviations from a plane, q a ratio of them)."""
    from register_scenes import ORIGIN, alpine_heights

    from glmono.register_sigma import dem_height_sigma
    from glmono.terrain import Terrain

    yy, xx = np.mgrid[0:64, 0:64]
    plane = Terrain(900.0 + 3.0 * xx - 2.0 * yy, ORIGIN[0], ORIGIN[1], 10.0, 10.0,
                    "EPSG:32632", "a plane")
    rng = np.random.default_rng(7)
    x = ORIGIN[0] + rng.uniform(20, 620, 200)
    y = ORIGIN[1] - rng.uniform(20, 620, 200)
    assert np.max(dem_height_sigma(plane, x, y)) < 1e-9
    h = alpine_heights(64, 64, 3)
    one = dem_height_sigma(Terrain(h, ORIGIN[0], ORIGIN[1], 10.0, 10.0, None, ""), x, y)
    tilted = plane.heights + 2.5 * h
    two = dem_height_sigma(Terrain(tilted, ORIGIN[0], ORIGIN[1], 10.0, 10.0, None, ""), x, y)
    assert np.all(one > 0) and np.allclose(two, 2.5 * one, rtol=1e-9)


def _skyline_draw(truth: Camera, rng, noise_px: float, correlation_cols: float):
    """Silhouette points of a skyline 0.3-6 km away across the frame of ``truth``, and
    the photo's skyline (glmono.skyline.Skyline) they make through ``truth``, with
    noise of ``noise_px`` correlated over ``correlation_cols`` columns (a detection
    follows the same edge for a while)."""
    from scipy.ndimage import gaussian_filter1d

    from glmono.skyline import Skyline

    W, H = truth.image_size
    cols = 640
    scale = W / cols
    u = (np.arange(cols) + 0.5) * scale - 0.5
    x = u / W
    v = H * (0.35 + 0.08 * np.sin(7.0 * x) + 0.05 * np.sin(23.0 * x + 1.0)
             - 0.06 * np.exp(-((x - 0.6) / 0.07) ** 2))
    distance = np.exp(np.interp(x, [0, 0.3, 0.55, 0.8, 1], np.log([3e3, 6e2, 3e2, 6e3,
                                                                      1.2e3])))
    xyz = np.vstack([points_at(truth, p[None], d)
                     for p, d in zip(np.column_stack([u, v]), distance, strict=True)])
    e = gaussian_filter1d(rng.normal(size=cols), correlation_cols)
    seen = truth.project(xyz)[:, 1] + noise_px * e / e.std()
    return xyz, Skyline(u=u, v=seen, image_size=truth.image_size, scale=scale)


def test_skyline_only_sigma_holds_the_position_the_lens_and_the_detection():
    """A camera fitted to the skyline alone (register's skyline fit, the position held
    at its prior, the principal point at the frame's centre and k2 at k1²): over draws of
    the prior's error (σ 10 m on each axis), of the true principal point and k2 (from the
    held terms' priors) and of the detected skyline's correlated noise, the errors of
    pan, tilt, roll, f and k1 over the σ that skyline_sigma reports have an RMS within
    35 % of 1 (measured 0.86-1.11 over five seeds of the draws); with the position's
    part or the lens terms' left out it is above 1 (1.72-2.17 and 1.18-1.73; both
    left out, 20-30 for pan and tilt)."""
    from glmono.register import FIT_NAMES, K1_PRIOR_SIGMA, SKYLINE_EFFECTIVE_POINTS
    from glmono.register import _fit_skyline as fit_skyline
    from glmono.register_sigma import skyline_sigma

    rng = np.random.default_rng(7)
    sigma_p = 10.0
    base = Camera(image_size=SIZE, position=(1000.0, 2000.0, 1500.0), pan=40.0,
                  tilt=-2.0, roll=1.0, f=700.0, k1=-0.05, crs="EPSG:32632")
    held = held_priors(SIZE[0], FIT_NAMES, base.k1)
    z = {"all": [], "no position": [], "no lens": []}
    for _ in range(24):
        truth = base.replace(cx=base.cx + rng.normal(0, held["cx"]),
                             cy=base.cy + rng.normal(0, held["cy"]),
                             k2=rng.normal(0, held["k2"]))
        xyz, sky = _skyline_draw(truth, rng, noise_px=0.8, correlation_cols=6.0)
        prior = truth.center + rng.normal(0, sigma_p, 3)
        start = base.replace(position=tuple(prior), pan=base.pan + 0.3, tilt=base.tilt - 0.2)
        fit = fit_skyline(start, xyz, sky, 4.0, (15.0, 110.0), k2_tied=True)
        fit = fit_skyline(fit, xyz, sky, 4.0, (15.0, 110.0), k2_tied=True)
        est = skyline_sigma(fit, xyz, sky, FIT_NAMES, position_sigma=sigma_p, tol_px=4.0,
                            effective_points=SKYLINE_EFFECTIVE_POINTS,
                            priors={"k1": K1_PRIOR_SIGMA}, k2_tied=True)
        assert est is not None and set(est.held) == {"x", "y", "z", "cx", "cy", "k2"}
        for n in FIT_NAMES:
            i = PARAMETER_NAMES.index(n)
            err = fit.to_vector()[i] - truth.to_vector()[i]
            p = est.parts
            z["all"].append(err / est.sigma[n])
            z["no position"].append(err / np.hypot(p["residuals"][n], p["lens"][n]))
            z["no lens"].append(err / np.hypot(p["residuals"][n], p["position"][n]))
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in z.items()}
    assert 0.65 < rms["all"] < 1.35, rms
    assert rms["no position"] > 1.4 and rms["no lens"] > 1.1, rms


def test_skyline_fit_of_a_strong_barrel_lens_stays_one_to_one():
    """The Finse webcam's lens (1920 x 1080, f 1442 px, k1 -0.348, k2 0.119, calibrated
    from its 45 surveyed GCPs) seen through an exact skyline: register's skyline fit
    with k2 held at 0 keeps the lens one-to-one over the frame (k1 -0.24, f 1418 px;
    without calibrate's fold penalty k1 -0.27 at f 1427 px, folding: k1 alone that strong
    folds the corners: at k1 -0.25, k2 0 and f 1410 px, register's fit on the Finse
    webcam with a 25 m DEM, they have no ray), and with k2 following k1
    as k1² (the division model, as for a camera that stays the skyline's alone) it comes
    back within 0.02 of the true k1 and 0.5 % of f."""
    from glmono.register import _fit_skyline as fit_skyline

    truth = Camera(image_size=(1920, 1080), position=(1000.0, 2000.0, 1500.0), pan=63.5,
                   tilt=-7.5, roll=-0.7, f=1442.0, k1=-0.348, k2=0.119, crs="EPSG:32632")
    assert not truth.replace(k1=-0.25, k2=0.0, f=1410.0).is_one_to_one()
    xyz, sky = _skyline_draw(truth, np.random.default_rng(0), noise_px=0.3,
                             correlation_cols=3.0)
    start = truth.replace(k1=-0.15, k2=0.0, f=1400.0, pan=63.8, tilt=-7.3)
    held = fit_skyline(fit_skyline(start, xyz, sky, 4.0, (15.0, 110.0)), xyz, sky, 4.0,
                       (15.0, 110.0))
    assert held.k2 == 0.0 and held.is_one_to_one()
    tied = start
    for _ in range(3):
        tied = fit_skyline(tied, xyz, sky, 4.0, (15.0, 110.0), k2_tied=True)
    assert tied.is_one_to_one() and tied.k2 == pytest.approx(tied.k1 ** 2)
    assert abs(tied.k1 - truth.k1) < 0.02 and abs(tied.f / truth.f - 1) < 0.005, (
        tied.k1, tied.f)
