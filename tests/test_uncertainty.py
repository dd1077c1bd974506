"""Ground uncertainty against analytic answers, finite differences and Monte Carlo.

Monte Carlo model (the one the map assumes): camera parameters drawn from the calibration
covariance, the pixel moved by isotropic Gaussian noise of σ_px, and the whole DEM
shifted vertically by one Gaussian constant δz (σ_z) per draw. The shifted terrain is
simulated exactly by translation invariance: the intersection of a camera with the
terrain + δz equals the intersection of the camera moved by −δz with the terrain, plus
δz (curvature depends on horizontal distance only).

Exclusion rule for the Monte Carlo comparison, stated once: sample pixels within 5 px of
a depth edge (a relative depth jump > 2 % between neighbouring pixels, or a terrain/no
terrain edge) or with a grazing angle under 3° are left out, and so are pixels where any
draw lost the terrain.
"""

import numpy as np
import pytest
from conftest import FINSE_CRS, FINSE_DSM
from scenes import (
    UTM32,
    X0,
    Y0,
    depth_edges,
    embree_hits,
    embree_mesh,
    grid,
    hills,
    hills_camera,
)

from glmono.camera import PARAMETER_NAMES, Camera
from glmono.errormap import error_map
from glmono.errors import CameraError
from glmono.gl.passes import Scene
from glmono.lookup import compute_lut, pixel_to_world
from glmono.uncertainty import (
    covariance_from_camera,
    ground_sigma_at,
    projection_jacobians,
    propagate,
    vertex_sigma,
)

FREE = ("x", "y", "z", "pan", "tilt", "roll", "f", "k1", "k2")


def flat_camera(**kw):
    base = dict(image_size=(401, 301), position=(X0 + 600.0, Y0 - 900.0, 180.0), pan=20.0,
                tilt=-25.0, roll=0.0, f=330.0, curvature=False)
    base.update(kw)
    return Camera(**base)


def flat_terrain(z=100.0):
    return grid(250, 300, 4.0, lambda x, y: np.full_like(x, z))


def synthetic_covariance(camera, terrain, n=30, sigma0=1.0, seed=1):
    """Σθ = σ0² (JᵀJ)⁻¹ of a fit to n GCPs spread over the photo (the free FREE set)."""
    rng = np.random.default_rng(seed)
    lut = compute_lut(camera, terrain)
    v, u = np.nonzero(lut.hit & ~depth_edges(lut.depth))
    pick = rng.choice(len(u), n, replace=False)
    xyz = lut.xyz[v[pick], u[pick]]
    _, Jt = projection_jacobians(camera, xyz, FREE)
    J = Jt.reshape(-1, len(FREE))
    return sigma0 ** 2 * np.linalg.inv(J.T @ J)


def with_covariance(camera, names, sigma):
    return camera.replace(calibration={"covariance": np.asarray(sigma).tolist(),
                                       "covariance_params": list(names)})


# ----------------------------------------------------------------------------- basics
def test_analytic_jacobians_match_central_differences():
    terrain = hills()
    cam = hills_camera()
    lut = compute_lut(cam, terrain)
    xyz = lut.xyz[lut.hit][::97]
    JX, Jt = projection_jacobians(cam, xyz, PARAMETER_NAMES)
    JXf, Jtf = projection_jacobians(cam, xyz, PARAMETER_NAMES, method="fd")
    assert np.abs(JX - JXf).max() < 1e-5 * np.abs(JX).max()
    for k in range(len(PARAMETER_NAMES)):
        scale = np.abs(Jt[:, :, k]).max()
        assert np.abs(Jt[:, :, k] - Jtf[:, :, k]).max() < 1e-5 * scale, PARAMETER_NAMES[k]


def test_covariance_from_camera_schema():
    cam = flat_camera()
    assert covariance_from_camera(cam)[0] == ()
    names, sig = covariance_from_camera(with_covariance(cam, ["pan", "f"], [[1e-4, 0], [0, 4]]))
    assert names == ("pan", "f") and sig.shape == (2, 2)
    for cal in ({"covariance": [[1.0]], "covariance_params": ["bogus"]},
                {"covariance": [[1.0, 0.0]], "covariance_params": ["f"]},
                {"covariance": [[1.0, 2.0], [2.0, 1.0]], "covariance_params": ["f", "cx"]},
                {"covariance": [[1.0]]}):
        with pytest.raises(CameraError):
            covariance_from_camera(cam.replace(calibration=cal))


# ----------------------------------------------------------------------------- analytic
def test_flat_plane_pixel_pointing_at_principal_point():
    """σ along the view = σ_px D / (f sin g), across = σ_px D / f (g = grazing angle)."""
    cam = flat_camera()
    terrain = flat_terrain()
    g = np.radians(25.0)  # the principal ray's grazing angle on the flat ground
    D = 80.0 / np.sin(g)
    s_px = 1.5
    res = ground_sigma_at(cam, terrain, [[cam.cx, cam.cy]], covariance=None,
                          pixel_sigma=s_px)
    along, across = s_px * D / (cam.f * np.sin(g)), s_px * D / cam.f
    np.testing.assert_allclose(res.distance, D, rtol=1e-9)
    np.testing.assert_allclose(res.sigma_h_major, along, rtol=0.01)
    np.testing.assert_allclose(res.sigma_h_minor, across, rtol=0.01)
    np.testing.assert_allclose(res.sigma_h, np.hypot(along, across), rtol=0.01)
    # the band's incidence is measured from the normal: cos(incidence) = sin(grazing)
    np.testing.assert_allclose(res.incidence, 90.0 - 25.0, atol=1e-6)
    np.testing.assert_allclose(
        res.sigma_h_major, s_px * D / (cam.f * np.cos(np.radians(res.incidence))), rtol=0.01)
    # the along-view direction is the view azimuth (roll 0)
    c = res.covariance[0, :2, :2]
    w, vec = np.linalg.eigh(c)
    az = np.degrees(np.arctan2(vec[0, 1], vec[1, 1])) % 180.0
    assert abs(az - 20.0) < 1e-6
    # DEM shift δz: along the ray δz / sin g, horizontally δz / tan g
    dem = ground_sigma_at(cam, terrain, [[cam.cx, cam.cy]], covariance=None, pixel_sigma=0.0,
                          dem_sigma=0.5)
    np.testing.assert_allclose(dem.sigma_ray, 0.5 / np.sin(g), rtol=1e-6)
    np.testing.assert_allclose(dem.sigma_h, 0.5 / np.tan(g), rtol=1e-6)


@pytest.mark.parametrize("slope", [(0.0, 0.0), (0.3, -0.2)])
def test_pixel_component_matches_finite_differences_over_frame(slope):
    """Σ_pixel = σ² A Aᵀ against A from ±1 px exact intersections, whole frame, 1 %."""
    a, b = slope
    terrain = grid(250, 300, 4.0, lambda x, y: a * (x - X0) + b * (y - Y0) + 100.0)
    zc = a * 600.0 + b * -900.0 + 180.0
    cam = flat_camera(position=(X0 + 600.0, Y0 - 900.0, zc), roll=3.0, k1=-0.28, k2=0.07,
                      p1=1e-3, p2=-6e-4)
    uu, vv = np.meshgrid(np.linspace(2, 398, 23), np.linspace(2, 298, 17))
    uv = np.stack([uu.ravel(), vv.ravel()], 1)
    with Scene.create(terrain, origin=cam.center) as scene:
        res = ground_sigma_at(cam, terrain, uv, covariance=None, pixel_sigma=1.0,
                              scene=scene)
        du = (pixel_to_world(cam, terrain, uv + [1, 0], scene=scene)
              - pixel_to_world(cam, terrain, uv - [1, 0], scene=scene))[:, :3] / 2
        dv = (pixel_to_world(cam, terrain, uv + [0, 1], scene=scene)
              - pixel_to_world(cam, terrain, uv - [0, 1], scene=scene))[:, :3] / 2
    A = np.stack([du, dv], axis=2)
    cov_fd = A @ A.transpose(0, 2, 1)
    ok = np.isfinite(cov_fd).all(axis=(1, 2)) & np.isfinite(res.sigma_h)
    assert ok.mean() > 0.4
    sig_fd = np.sqrt(cov_fd[:, 0, 0] + cov_fd[:, 1, 1])
    np.testing.assert_allclose(res.sigma_h[ok], sig_fd[ok], rtol=0.01)
    np.testing.assert_allclose(res.sigma_h_major[ok],
                               np.sqrt(np.linalg.eigvalsh(cov_fd[ok, :2, :2])[:, 1]),
                               rtol=0.01)
    ray = res.ray[ok]
    sr_fd = np.sqrt(np.einsum("ni,nij,nj->n", ray, cov_fd[ok], ray))
    np.testing.assert_allclose(res.sigma_ray[ok], sr_fd, rtol=0.01)


# ----------------------------------------------------------------------------- Monte Carlo
def perturbed_inputs(camera, uv, names, sigma, pixel_sigma, dem_sigma, draws, seed):
    """Yields (camera_k, uv_k, dz_k) of the draws: parameters from N(0, Σθ), pixels moved
    by N(0, σ_px²) each, the DEM lifted by dz ~ N(0, σ_z²) (as the camera lowered by dz:
    add dz back to the hit's height)."""
    rng = np.random.default_rng(seed)
    idx = [PARAMETER_NAMES.index(n) for n in names]
    theta0 = camera.to_vector()
    L = np.linalg.cholesky(sigma + 1e-18 * np.eye(len(names))) if len(names) else None
    for _ in range(draws):
        theta = theta0.copy()
        if L is not None:
            theta[idx] += L @ rng.standard_normal(len(names))
        dz = dem_sigma * rng.standard_normal()
        theta[2] -= dz  # terrain + dz  ==  camera − dz, then + dz
        yield camera.with_vector(theta), uv + pixel_sigma * rng.standard_normal(uv.shape), dz


def monte_carlo(camera, terrain, uv, names, sigma, pixel_sigma, dem_sigma, draws, seed):
    """(draws, n, 3) ground points of perturbed cameras / pixels / DEM shifts: the exact
    intersections, every draw's rays cast at once by glmono's RayCaster (the same hit as
    pixel_to_world's view pass + refine, test_raycast.py; one view pass per draw cost
    ~0.25 s on the Finse DSM); NaN where a ray leaves the frame or meets no terrain."""
    from glmono.gl.raycast import RayCaster, camera_rays

    origins, dirs, dzs = [], [], []
    for cam_k, uv_k, dz in perturbed_inputs(camera, uv, names, sigma, pixel_sigma,
                                            dem_sigma, draws, seed):
        o, d = camera_rays(cam_k, uv_k)
        origins.append(o)
        dirs.append(d)
        dzs.append(dz)
    with Scene.create(terrain, origin=camera.center) as scene, RayCaster(scene) as caster:
        hits = caster.cast(np.concatenate(origins), np.concatenate(dirs),
                           camera.curvature_coefficient, scene.clearance(camera))
    out = hits[:, :3].reshape(draws, len(uv), 3)
    out[..., 2] += np.asarray(dzs)[:, None]
    return out


def embree_monte_carlo(camera, terrain, uv, names, sigma, pixel_sigma, dem_sigma, draws,
                       seed, batch=400):
    """monte_carlo with an independent engine: Embree ray casting (float32, relative to the
    camera) refined in float64 on the reported triangle. The mesh carries the apparent
    heights seen from the unperturbed camera (a position change of metres moves them by
    ~2 c D δ: millimetres at Finse's 3 km)."""
    scene, rel, faces = embree_mesh(camera, terrain)
    C0 = camera.center
    c = camera.curvature_coefficient
    out = np.full((draws, len(uv), 3), np.nan)
    inputs = perturbed_inputs(camera, uv, names, sigma, pixel_sigma, dem_sigma, draws, seed)
    for b0 in range(0, draws, batch):
        nb = min(batch, draws - b0)
        org, dirs, dzs = [], [], []
        for _ in range(nb):
            cam_k, uv_k, dz = next(inputs)
            d = cam_k.rays(uv_k)
            d[~cam_k.in_frame(uv_k)] = np.nan
            org.append(np.broadcast_to(cam_k.center - C0, d.shape))
            dirs.append(d)
            dzs.append(np.full(len(uv), dz))
        o, d, dz = np.concatenate(org), np.concatenate(dirs), np.concatenate(dzs)
        hit, p = embree_hits(scene, rel, faces, o, d)
        res = np.full((len(o), 3), np.nan)
        res[hit] = p + C0
        res[hit, 2] += c * (p[:, 0] ** 2 + p[:, 1] ** 2) + dz[hit]
        out[b0:b0 + nb] = res.reshape(nb, len(uv), 3)
    return out


def mc_agreement(camera, terrain, uv, names, sigma, pixel_sigma, dem_sigma, draws=200,
                 seed=7, robust=False):
    """Fractions of kept pixels whose predicted σ_h / σ_ray agree with MC within 15 %."""
    lut = compute_lut(camera, terrain)
    edge = depth_edges(lut.depth)
    from scipy.ndimage import binary_dilation

    edge = binary_dilation(edge, iterations=5)
    pred = propagate(camera, terrain, pixel_to_world(camera, terrain, uv)[:, :3],
                     covariance=(names, sigma) if len(names) else None,
                     pixel_sigma=pixel_sigma, dem_sigma=dem_sigma)
    pts = monte_carlo(camera, terrain, uv, names, sigma, pixel_sigma, dem_sigma, draws, seed)
    ui, vi = np.rint(uv).astype(int).T
    keep = (np.isfinite(pred.sigma_h) & ~edge[vi, ui] & (pred.incidence < 87.0)
            & np.isfinite(pts).all(axis=(0, 2)))
    dev = pts - pts.mean(axis=0)
    cov = np.einsum("kni,knj->nij", dev, dev) / (draws - 1)
    mc_h = np.sqrt(cov[:, 0, 0] + cov[:, 1, 1])
    mc_r = np.sqrt(np.einsum("ni,nij,nj->n", pred.ray, cov, pred.ray))
    rel_h = np.abs(pred.sigma_h / mc_h - 1)[keep]
    rel_r = np.abs(pred.sigma_ray / mc_r - 1)[keep]
    out = keep, (rel_h < 0.15).mean(), (rel_r < 0.15).mean(), rel_h
    if robust:  # horizontal spread from the median absolute deviation (Gaussian core)
        mad = 1.4826 * np.median(np.abs(pts - np.median(pts, axis=0)), axis=0)
        ratio = (pred.sigma_h / np.hypot(mad[:, 0], mad[:, 1]))[keep]
        out = out + ((np.abs(ratio - 1) < 0.15).mean(), float(np.median(ratio)))
    return out


def test_monte_carlo_synthetic_hills():
    terrain = hills()
    cam = hills_camera()
    sigma = synthetic_covariance(cam, terrain, sigma0=1.0)
    uu, vv = np.meshgrid(np.linspace(10, 470, 12), np.linspace(150, 310, 8))
    uv = np.stack([uu.ravel(), vv.ravel()], 1)
    keep, frac_h, frac_r, rel = mc_agreement(cam, terrain, uv, FREE, sigma, 1.0, 0.5)
    print(f"synthetic MC: {keep.sum()} pixels kept, within 15 %: sigma_h {frac_h:.3f}, "
          f"sigma_ray {frac_r:.3f}, median |rel| {np.median(rel):.3f}")
    assert keep.sum() >= 50
    assert frac_h >= 0.9 and frac_r >= 0.9


# ----------------------------------------------------------------------------- map
def test_error_map_interpolation_and_components():
    terrain = hills()
    cam = hills_camera()
    sigma = synthetic_covariance(cam, terrain)
    cam = with_covariance(cam, FREE, sigma)
    m1 = error_map(cam, terrain, stride=1, components=True)
    m4 = error_map(cam, terrain, stride=4, components=True)
    lut = compute_lut(cam, terrain)
    # NaN exactly where no terrain (full resolution)
    for m in (m1, m4):
        h = m.band("sigma_h")
        assert np.array_equal(np.isfinite(h), lut.hit) or (
            np.isfinite(h) <= lut.hit).all() and np.isfinite(h).sum() > 0.99 * lut.hit.sum()
    # stride-1 values are the exact propagation at the pixel centres
    v, u = np.nonzero(lut.hit)
    sel = slice(None, None, 53)
    g = propagate(cam, terrain, lut.xyz[v[sel], u[sel]], pixel_sigma=1.0, dem_sigma=0.5)
    np.testing.assert_allclose(m1.band("sigma_h")[v[sel], u[sel]], g.sigma_h, rtol=1e-5)
    # components add up in quadrature (independent sources)
    tot = m1.band("sigma_h") ** 2
    parts = sum(m1.band(f"sigma_h_{c}") ** 2 for c in ("camera", "pixel", "dem"))
    ok = lut.hit
    np.testing.assert_allclose(tot[ok], parts[ok], rtol=1e-4)
    # stride-4 interpolation: close to the exact values away from depth edges
    core = lut.hit & ~depth_edges(lut.depth)
    from scipy.ndimage import binary_erosion

    core = binary_erosion(core, iterations=4)
    r = m4.band("sigma_h")[core] / m1.band("sigma_h")[core]
    assert np.percentile(np.abs(r - 1), 90) < 0.05
    # samples at stride positions equal the stride-1 map there
    np.testing.assert_allclose(m4.sample(np.array([[200.0, 240.0]])),
                               m1.sample(np.array([[200.0, 240.0]])), rtol=1e-5)


def test_no_covariance_gives_zero_camera_component():
    terrain = hills()
    cam = hills_camera()
    m = error_map(cam, terrain, stride=8, components=True)
    cam_band = m.band("sigma_h_camera")
    assert np.nanmax(cam_band) == 0.0
    assert np.nanmin(m.band("sigma_h_pixel")) > 0


def test_vertex_sigma_columns():
    terrain = hills()
    cam = hills_camera()
    cols = vertex_sigma(cam, terrain, [[240.0, 250.0], [5.0, 5.0]], covariance=None,
                        pixel_sigma=2.0)
    assert set(cols) >= {"sigma_h", "sigma_h_major", "sigma_ray", "incidence", "distance"}
    assert np.isfinite(cols["sigma_h"][0]) and cols["sigma_h"][0] > 0


# ----------------------------------------------------------------------------- Finse
@pytest.fixture(scope="module")
def finse_covariance(finse_camera):
    """The conftest Finse camera (glmono.calibrate's default fit), its free parameters and
    their covariance Σθ = σ0² (JᵀJ)⁻¹ from the calibration record, and a terrain window
    of the DSM it sees."""
    from glmono.dem import load_dem
    from glmono.frustum import camera_view_bounds

    names, sigma = covariance_from_camera(finse_camera)
    dem = load_dem(FINSE_DSM, dem_crs=FINSE_CRS)
    assert dem.crs == UTM32
    terrain = dem.window(camera_view_bounds(finse_camera, dem.bounds))
    return finse_camera, names, sigma, terrain


@pytest.fixture(scope="module")
def finse_monte_carlo(finse_covariance):
    """The linear σ of the Finse camera against a Monte Carlo of the exact intersection
    at 96 pixels (mc_agreement, robust spreads too)."""
    cam, names, sigma, terrain = finse_covariance
    s0 = cam.calibration["sigma0"]
    uu, vv = np.meshgrid(np.linspace(20, 1900, 12), np.linspace(380, 1060, 8))
    uv = np.stack([uu.ravel(), vv.ravel()], 1)
    keep, frac_h, frac_r, rel, *robust = mc_agreement(cam, terrain, uv, names, sigma, 1.0,
                                                      0.5, robust=True)
    print(f"Finse fit σ0 {s0:.2f} px; MC: {keep.sum()} pixels kept, within 15 %: "
          f"sigma_h {frac_h:.3f}, sigma_ray {frac_r:.3f}, median |rel| {np.median(rel):.3f}; "
          f"against the robust MC spread (1.4826 MAD): within 15 % {robust[0]:.3f}, median "
          f"ratio {robust[1]:.3f}")
    return keep, frac_h, robust


@pytest.mark.finse
def test_monte_carlo_finse_gaussian_core(finse_monte_carlo):
    """The Gaussian core of the Monte Carlo (1.4826 MAD) is predicted to ~10-15 %."""
    keep, _, robust = finse_monte_carlo
    assert keep.sum() >= 20
    assert 0.75 < robust[1] < 1.25


@pytest.mark.finse
@pytest.mark.xfail(strict=True, reason="known limitation (README, Not supported yet): on "
                   "the rough 4 m DSM at grazing rays the hit jumps between microrelief "
                   "facets, the spread is heavy-tailed and the linear sigma_h is too small "
                   "(--method sampled is the remedy, test_monte_carlo_finse_sampled)")
def test_monte_carlo_finse_linear_sigma(finse_monte_carlo):
    """The goal the synthetic scene meets (test above: 90 % within 15 %), on Finse."""
    _, frac_h, _ = finse_monte_carlo
    assert frac_h >= 0.9


@pytest.mark.finse
@pytest.mark.slow
def test_monte_carlo_finse_sampled(finse_covariance):
    """--method sampled (the mode for rough terrain) against an independent Monte Carlo.

    The map's sampled σ casts every draw's rays with glmono's RayCaster (4000 draws, ~2 s);
    the reference is Embree on the same mesh with its own draws (16000). Sampling error,
    stated: the σ of N draws has a relative standard error sqrt(var(r²)/N)/(2 E r²)
    (1/sqrt(2N) for a Gaussian spread); the facet jumps of the rough DSM make the spread
    heavy-tailed (kurtosis ~10), so N = 300 a side left the comparison's own noise at 0.24
    (90th percentile pixel), over the 0.15 / 1.645 = 0.091 that "90 % within 15 %" allows;
    at these N it is ~0.06. Every sampled pixel with a value on both sides counts.
    (--method auto is NOT enough here: the ±1σ check passes on 65 % of these pixels whose
    linear σ is still ~half the MC σ, the facet jumps coming from larger or combined
    perturbations.)
    """
    from glmono.uncertainty_exact import ground_sigma_exact

    cam, names, sigma, terrain = finse_covariance
    uu, vv = np.meshgrid(np.linspace(20, 1900, 12), np.linspace(380, 1060, 8))
    uv = np.stack([uu.ravel(), vv.ravel()], 1)
    n_map, n_mc = 4000, 16000
    g, ok, se = ground_sigma_exact(cam, terrain, uv, covariance=(names, sigma),
                                   pixel_sigma=1.0, dem_sigma=0.5, method="sampled",
                                   draws=n_map, seed=3)
    pts = embree_monte_carlo(cam, terrain, uv, names, sigma, 1.0, 0.5, n_mc, seed=7)
    good = np.isfinite(pts).all(axis=2)
    cnt = good.sum(axis=0)
    mean = np.nanmean(np.where(good[..., None], pts, np.nan), axis=0)
    dev = np.where(good[..., None], pts - mean, 0.0)
    r2 = dev[..., 0] ** 2 + dev[..., 1] ** 2
    mc = np.sqrt(r2.sum(0) / (cnt - 1))
    mc_se = np.sqrt(np.where(good, (r2 - r2.sum(0) / cnt) ** 2, 0).sum(0) / cnt / cnt) \
        / (2 * mc ** 2) * mc
    keep = np.isfinite(g.sigma_h) & (cnt >= 0.9 * n_mc)
    ratio = (g.sigma_h / mc)[keep]
    frac = (np.abs(ratio - 1) < 0.15).mean()
    comb = np.hypot(se / g.sigma_h, mc_se / mc)[keep]
    print(f"Finse sampled: {keep.sum()} of {len(uv)} pixels, linear_ok {ok[keep].mean():.2f}, "
          f"within 15 % {frac:.3f}, median ratio {np.median(ratio):.3f}; combined relative "
          f"sampling error median {np.median(comb):.3f}, 90th pct {np.percentile(comb, 90):.3f}")
    assert keep.sum() >= 80
    assert 0.9 < np.median(ratio) < 1.1  # unbiased: the sampled σ is the MC σ
    assert np.percentile(comb, 90) < 0.091  # the comparison can resolve the bar
    assert frac >= 0.9


def test_error_map_linear_ok_and_auto_synthetic():
    terrain = hills()
    cam = hills_camera()
    sigma = synthetic_covariance(cam, terrain)
    cam = with_covariance(cam, FREE, sigma)
    lin = error_map(cam, terrain, stride=8, check_factor=2)
    auto = error_map(cam, terrain, stride=8, check_factor=2, method="auto", draws=40)
    assert lin.band_names[-1] == "linear_ok" and auto.band_names[-2:] == ("linear_ok",
                                                                             "sigma_h_se")
    okb = lin.samples[lin.band_names.index("linear_ok")]
    seen = np.isfinite(okb)
    assert set(np.unique(okb[seen])) <= {0.0, 1.0}
    assert okb[seen].mean() > 0.8  # smooth synthetic hills: the linearisation holds
    # auto keeps the linear values where linear_ok and samples the rest
    i = lin.band_names.index("sigma_h")
    one = seen & (okb == 1)
    np.testing.assert_array_equal(auto.samples[i][one], lin.samples[i][one])
    se = auto.samples[auto.band_names.index("sigma_h_se")]
    assert np.all(se[one] == 0)
    zero = seen & (okb == 0) & np.isfinite(auto.samples[i])
    assert zero.any()  # the hills' cliff and ridge give some pixels where linear fails
    assert np.all(se[zero] > 0)
