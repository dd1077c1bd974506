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
        old = registration_sigma(res, effective=50, blocks=0)
        new = registration_sigma(res, prior=prior)
        assert new.camera.calibration["sigma_jackknife_blocks"] == 10
        z_old.append(d / np.array([old.sigma[n] for n in FREE]))
        z_new.append(d / np.array([new.sigma[n] for n in FREE]))
    rms_old = np.sqrt(np.mean(np.square(z_old), axis=0))
    rms_new = np.sqrt(np.mean(np.square(z_new), axis=0))
    pooled_old, pooled_new = (float(np.sqrt(np.mean(np.square(z)))) for z in (z_old, z_new))
    assert pooled_old > 1.3 and rms_old.max() > 2.0, rms_old
    assert 0.7 < pooled_new < 1.3 and rms_new.max() < 1.6, rms_new
