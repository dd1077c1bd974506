"""The ray caster (glmono/gl/raycast.py): exact first hits of arbitrary rays, checked
against a brute-force float64 intersection with every triangle of the mesh."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import hills, hills_camera

from glmono.gl.passes import EDGE_JUMP, Scene, depth_jumps
from glmono.gl.raycast import RayCaster, block_maxima, camera_rays
from glmono.lookup import compute_lut


def brute_force(terrain, origins, dirs, curv):
    """(n, 4) nearest hits (x, y, TRUE z, t) of rays on every triangle, float64."""
    V, T, _ = terrain.mesh()
    out = np.full((len(origins), 4), np.nan)
    for i, (C, d) in enumerate(zip(origins, dirs, strict=True)):
        if not np.isfinite(d).all():
            continue
        Va = V - C
        Va[:, 2] -= curv * (Va[:, 0] ** 2 + Va[:, 1] ** 2)
        a, b, c = Va[T[:, 0]], Va[T[:, 1]], Va[T[:, 2]]
        e1, e2 = b - a, c - a
        p = np.cross(d, e2)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / np.einsum("ij,ij->i", e1, p)
            u = np.einsum("ij,ij->i", -a, p) * inv
            q = np.cross(-a, e1)
            v = (q @ d) * inv
            t = np.einsum("ij,ij->i", e2, q) * inv
        ok = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        if ok.any():
            k = np.argmin(np.where(ok, t, np.inf))
            P = t[k] * d
            out[i] = [*(P[:2] + C[:2]), P[2] + C[2] + curv * (P[0] ** 2 + P[1] ** 2), t[k]]
    return out


def test_block_maxima_bound_every_vertex_of_their_blocks():
    h = np.random.default_rng(0).normal(0, 10, (21, 38))
    h[3, 5] = np.nan
    top = block_maxima(h, 3)
    assert top.shape == (3, 5) and top.dtype == np.float32
    for r in range(20):
        for c in range(37):  # each cell's 4 vertices lie under its block's maximum
            quad = h[r:r + 2, c:c + 2]
            assert np.nanmax(quad) <= top[r // 8, c // 8]
    assert np.isneginf(block_maxima(np.full((5, 5), np.nan), 3)).all()


def test_rays_hit_what_brute_force_hits():
    # 61 x 75 cells (not a multiple of the 8-cell blocks), a hole, curvature on;
    # rays of a distorted camera (sub-pixel positions, some past the frame = sky or far)
    # and rays from outside the grid, upwards, and straight down
    terrain = hills(61, 75, 10.0)
    terrain.heights[30:33, 40:44] = np.nan
    cam = hills_camera(image_size=(240, 160), f=190.0)
    rng = np.random.default_rng(2)
    uv = rng.uniform([-0.5, -0.5], [239.5, 159.5], (600, 2))
    o, d = camera_rays(cam, uv)
    o = np.array(o)
    left, bottom, right, top = terrain.bounds
    far = np.array([[left - 500.0, bottom + 300.0, 1300.0]] * 50)
    d_far = np.column_stack([np.ones(50), rng.uniform(-0.2, 0.6, 50), rng.uniform(-0.4, 0.1, 50)])
    down = np.array([[left + 123.4, top - 234.5, 1500.0]])
    o = np.concatenate([o, far, down])
    d = np.concatenate([d, d_far, [[0.0, 0.0, -1.0]]])
    d[-51:-1] /= np.linalg.norm(d[-51:-1], axis=1, keepdims=True)
    curv = cam.curvature_coefficient
    with Scene.create(terrain, origin=cam.center) as scene, RayCaster(scene) as rc:
        got = rc.cast(o, d, curv)
    ref = brute_force(terrain, o, d, curv)
    np.testing.assert_array_equal(np.isnan(got[:, 0]), np.isnan(ref[:, 0]))
    hit = np.isfinite(ref[:, 0])
    assert 200 < hit.sum() < len(o) and np.isfinite(got[-1, 0])
    assert np.abs(got[hit] - ref[hit]).max() < 1e-6  # metres


def test_pixel_centres_agree_with_the_lut():
    """At pixel centres the LUT (view pass + refine + the edge recast) and the ray caster
    are two exact routes to the same intersection (before the edge recast, 5 of 47,000
    hit pixels here took the terrain behind a sliver triangle missed under strong
    distortion; where they differ, the ray caster must be right by brute force)."""
    terrain = hills(200, 200, 5.0)
    cam = hills_camera()
    W, H = cam.image_size
    uv = np.stack(np.meshgrid(np.arange(W), np.arange(H)), -1).reshape(-1, 2).astype(float)
    lut = compute_lut(cam, terrain).data.reshape(-1, 4)
    with Scene.create(terrain, origin=cam.center) as scene, RayCaster(scene) as rc:
        got = rc.cast(*camera_rays(cam, uv), cam.curvature_coefficient)
    both = np.isfinite(lut[:, 0]) & np.isfinite(got[:, 0])
    differ = (np.isnan(lut[:, 0]) != np.isnan(got[:, 0]))
    differ[both] |= np.abs(lut[both, :3] - got[both, :3]).max(axis=1) > 1e-6
    assert both.sum() > 40000
    assert differ.sum() <= 2, differ.sum()
    bad = np.flatnonzero(differ)
    if bad.size:  # where they differ the ray caster has the nearer (true) hit
        ref = brute_force(terrain, np.broadcast_to(cam.center, (bad.size, 3)),
                          cam.rays(uv[bad]), cam.curvature_coefficient)
        np.testing.assert_allclose(got[bad, :3], ref[:, :3], atol=1e-6)


def test_depth_jumps_marks_both_pixels_of_every_jump():
    """ViewPass.recast_edges' seeds: both pixels of each 4-neighbour pair whose depths
    differ by more than EDGE_JUMP of the nearer, or of which one has no terrain (none
    where both have none)."""
    rng = np.random.default_rng(3)
    d = 100 * np.exp(rng.normal(0, 0.004, (60, 70)))
    d[rng.random(d.shape) < 0.03] = np.nan
    d[20:30, 20:30] = np.nan
    ref = np.zeros(d.shape, bool)
    for a, b in (((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
                 ((slice(1, None), slice(None)), (slice(None, -1), slice(None)))):
        fa, fb = np.isfinite(d[a]), np.isfinite(d[b])
        with np.errstate(invalid="ignore"):
            rel = np.abs(d[a] - d[b]) / np.fmin(d[a], d[b])
        jump = (fa != fb) | (rel > EDGE_JUMP)
        ref[a] |= jump
        ref[b] |= jump
    got = depth_jumps(d)
    assert 0.2 < ref.mean() < 0.8
    assert not got[20:30, 20:30][2:-2, 2:-2].any()
    np.testing.assert_array_equal(got, ref)


@pytest.mark.finse
def test_finse_lut_agrees_with_the_ray_caster(finse_camera):
    """On the real Finse camera (k1 -0.35, k2 0.12) and DSM, the LUT of every pixel
    against the ray caster's first hits: before the edge recast (ViewPass.recast_edges)
    5,117 of the 1.7 M pixels on terrain (0.30 %) took the terrain behind (up to 294 m
    farther in depth) or none, where the straight rasterised edges of large near
    triangles sag far from their true, distorted images; now at most 1e-5 of them may
    differ by more than 1 cm (measured: 8, far slivers under 1 % of the depth apart,
    which no depth jump of the LUT marks), and those by under 1 % of the depth."""
    from conftest import FINSE_CRS, FINSE_DSM

    from glmono.dem import load_dem
    from glmono.frustum import camera_view_bounds

    cam = finse_camera
    dem = load_dem(FINSE_DSM, dem_crs=FINSE_CRS)
    terrain = dem.window(camera_view_bounds(cam, dem.bounds))
    W, H = cam.image_size
    uv = np.stack(np.meshgrid(np.arange(W), np.arange(H)), -1).reshape(-1, 2).astype(float)
    lut = compute_lut(cam, terrain).data.reshape(-1, 4)
    with Scene.create(terrain, origin=cam.center) as scene, RayCaster(scene) as rc:
        origins, dirs = camera_rays(cam, uv)
        got = rc.cast(origins, dirs, cam.curvature_coefficient, scene.clearance(cam))
    got[:, 3] *= dirs @ cam.R[2]  # ray parameter -> depth
    both = np.isfinite(lut[:, 0]) & np.isfinite(got[:, 0])
    assert both.sum() > 1.5e6
    differ = np.isnan(lut[:, 0]) != np.isnan(got[:, 0])
    far = np.linalg.norm(lut[both, :3] - got[both, :3], axis=1) > 0.01
    differ[both] |= far
    assert differ.sum() <= 1e-5 * both.sum(), f"{differ.sum()} of {both.sum()} pixels differ"
    rel = np.abs(lut[both, 3] - got[both, 3])[far] / got[both, 3][far]
    assert rel.max(initial=0.0) < 0.01, rel.max()
