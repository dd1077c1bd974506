"""The exact checks of the linear ground uncertainty (glmono.uncertainty).

The linear σ of :mod:`glmono.uncertainty` is a tangent-plane approximation. Here the
ray-terrain intersection itself is cast under perturbed inputs by
:class:`glmono.gl.raycast.RayCaster`: :func:`linear_check` (±1σ along each input's
principal axes against the linear σ_h, :data:`LINEAR_TOL`), :func:`sampled_covariance`
(a Monte Carlo of the exact intersection, with its standard error) and
:func:`ground_sigma_exact` (``method`` linear / sampled / auto at given pixels).
"""

from __future__ import annotations

import logging

import numpy as np

from .camera import PARAMETER_NAMES, Camera
from .errors import InputError
from .terrain import Terrain
from .uncertainty import GroundUncertainty, _resolve_covariance, propagate

log = logging.getLogger("glmono")


# --------------------------------------------------------------------------- exact checks
#: relative tolerance of the linearisation check (band ``linear_ok``)
LINEAR_TOL = 0.15


def _input_axes(names, sig_t, pixel_sigma, dem_sigma):
    """1σ principal axes of all inputs: (m, k + 3) rows [dθ (k), du, dv, dz]."""
    k = len(names)
    rows = []
    if k:
        w, vec = np.linalg.eigh(sig_t)
        for i in range(k):
            if w[i] > 0:
                r = np.zeros(k + 3)
                r[:k] = np.sqrt(w[i]) * vec[:, i]
                rows.append(r)
    for j, s in ((k, pixel_sigma), (k + 1, pixel_sigma), (k + 2, dem_sigma)):
        if s > 0:
            r = np.zeros(k + 3)
            r[j] = s
            rows.append(r)
    return np.array(rows).reshape(-1, k + 3)


def _perturbed(camera, names, delta):
    """(camera, dz) for one input perturbation [dθ, du, dv, dz]: the pixel shift (du, dv)
    is the principal point moved by (−du, −dv) (the same ray, distortion included) and a
    DEM lifted by dz is the camera lowered by dz (add dz back to the point's height)."""
    theta = camera.to_vector()
    k = len(names)
    for i, n in enumerate(names):
        theta[PARAMETER_NAMES.index(n)] += delta[i]
    theta[PARAMETER_NAMES.index("cx")] -= delta[k]
    theta[PARAMETER_NAMES.index("cy")] -= delta[k + 1]
    theta[PARAMETER_NAMES.index("z")] -= delta[k + 2]
    return camera.with_vector(theta), float(delta[k + 2])


#: rays cast per RayCaster call (bounded GL buffers and host arrays)
CAST_BATCH = 2_000_000


def exact_points(camera, names, deltas, uv, caster, frame: bool = True) -> np.ndarray:
    """(k, n, 3) exact ground points (TRUE heights) of photo positions uv (n, 2) under
    each of the k input perturbations ``deltas`` (k, len(names) + 3) [dθ, du, dv, dz]
    (:func:`_perturbed`), cast by ``caster`` (glmono.gl.raycast.RayCaster); NaN where a
    ray meets no terrain. frame : positions outside the frame get NaN."""
    from .gl.raycast import camera_rays

    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    deltas = np.atleast_2d(np.asarray(deltas, dtype=float))
    n = len(uv)
    out = np.full((len(deltas), n, 3), np.nan)
    per = max(1, CAST_BATCH // max(1, n))
    clearance = caster.scene.clearance(camera)  # the nominal camera's own ground
    for k0 in range(0, len(deltas), per):
        part = deltas[k0:k0 + per]
        origins, dirs, dz = [], [], []
        for delta in part:
            cam, z = _perturbed(camera, names, delta)
            o, d = camera_rays(cam, uv, frame=frame)
            origins.append(o)
            dirs.append(d)
            dz.append(z)
        hits = caster.cast(np.concatenate(origins), np.concatenate(dirs),
                           camera.curvature_coefficient, clearance)
        xyz = hits[:, :3].reshape(len(part), n, 3)
        xyz[..., 2] += np.asarray(dz)[:, None]
        out[k0:k0 + len(part)] = xyz
    return out


def linear_check(camera, names, sig_t, pixel_sigma, dem_sigma, exact, x0, lin_cov,
                 tol=LINEAR_TOL):
    """Finite-perturbation check of the linearisation at n points.

    The exact intersection (``exact(deltas (k, m)) -> (k, n, 3)``, :func:`exact_points`)
    is evaluated with every input moved by ±1σ along its principal axes; Σ_fd = Σ_i
    ((X₊ᵢ − X₋ᵢ)/2)(…)ᵀ is the covariance the linearisation would give if it were right
    at the 1σ scale. Returns (ok (n,) bool, sigma_h_fd (n,)): ok where both perturbed
    points of every axis exist and sqrt(trace) of the horizontal Σ_fd and of ``lin_cov``
    agree within ``tol`` (relative).
    """
    axes = np.asarray(_input_axes(names, sig_t, pixel_sigma, dem_sigma))
    n = len(x0)
    cov = np.zeros((n, 3, 3))
    if len(axes):
        pts = exact(np.concatenate([axes, -axes]))
        for d in 0.5 * (pts[:len(axes)] - pts[len(axes):]):
            cov += d[:, :, None] * d[:, None, :]
    s_fd = np.sqrt(cov[:, 0, 0] + cov[:, 1, 1])
    s_lin = np.sqrt(lin_cov[:, 0, 0] + lin_cov[:, 1, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = np.abs(s_lin / s_fd - 1.0) < tol
    return ok & np.isfinite(s_fd), s_fd


def sampled_covariance(camera, names, sig_t, pixel_sigma, dem_sigma, exact, draws,
                       seed=0, min_fraction=0.9):
    """Monte Carlo covariance of the EXACT intersection at n points.

    ``draws`` inputs drawn from N(0, Σθ) × N(0, σ_px² I₂) × N(0, σ_z²), evaluated by
    ``exact(deltas (k, m)) -> (k, n, 3)`` (:func:`exact_points`: every draw's rays cast
    in one batch). Returns (cov (n, 3, 3), se_h (n,)): the sample covariance over the
    draws that met terrain (NaN where fewer than ``min_fraction`` did) and the standard
    error of its sqrt(trace) σ_h, sqrt(var(r²) / N) / (2 σ_h²) with r² the squared
    horizontal deviation — the sampling error of the map itself (≈ σ_h / √(2N) for a
    Gaussian spread in one direction, larger for heavy tails).
    """
    rng = np.random.default_rng(seed)
    k = len(names)
    L = np.linalg.cholesky(sig_t + 1e-18 * np.eye(k)) if k else np.zeros((0, 0))
    deltas = []
    for _ in range(int(draws)):  # the same stream as one draw at a time
        deltas.append(np.concatenate([L @ rng.standard_normal(k),
                                      pixel_sigma * rng.standard_normal(2),
                                      [dem_sigma * rng.standard_normal()]]))
    pts = exact(np.array(deltas).reshape(int(draws), k + 3))  # (N, n, 3)
    good = np.isfinite(pts).all(axis=2)
    cnt = good.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.nanmean(np.where(good[..., None], pts, np.nan), axis=0)
        dev = np.where(good[..., None], pts - mean, 0.0)
        cov = np.einsum("kni,knj->nij", dev, dev) / (cnt - 1)[:, None, None]
        r2 = dev[..., 0] ** 2 + dev[..., 1] ** 2
        m2 = r2.sum(0) / cnt
        v2 = (np.where(good, (r2 - m2) ** 2, 0.0)).sum(0) / cnt
        se_h = np.sqrt(v2 / cnt) / (2.0 * m2) * np.sqrt(m2)
    bad = cnt < max(2, min_fraction * draws)
    cov[bad] = np.nan
    se_h[bad] = np.nan
    return cov, se_h


def _replace_total(g: GroundUncertainty, cov) -> GroundUncertainty:
    import dataclasses

    return dataclasses.replace(g, covariance=cov)


def ground_sigma_exact(camera: Camera, terrain: Terrain, uv, *, covariance="camera",
                       pixel_sigma=1.0, dem_sigma=0.0, method: str = "sampled",
                       draws: int = 400, seed: int = 0, scene=None):
    """Ground σ at photo positions uv (n, 2) from the exact intersection.

    method "sampled": the Monte Carlo covariance of :func:`sampled_covariance` (every
    point); "auto": the linear propagation where :func:`linear_check` passes, the sampled
    covariance elsewhere; "linear": :func:`ground_sigma_at`. Returns (GroundUncertainty
    whose ``covariance`` is the chosen total (components stay linear), linear_ok (n,)
    bool, se_h (n,): the sampling standard error of σ_h, 0 where linear).
    """
    from .gl.passes import ViewPass, scene_for
    from .gl.raycast import RayCaster

    if method not in ("linear", "sampled", "auto"):
        raise InputError(f"method must be linear, sampled or auto, got {method!r}")
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    names, sig_t = _resolve_covariance(camera, covariance)
    with scene_for(terrain, camera.center, scene) as scene:
        with ViewPass(scene) as vp, RayCaster(scene) as caster:
            x0 = vp.lookup_points(camera, uv)[:, :3]
            g = propagate(camera, terrain, x0,
                          covariance=(names, sig_t) if len(names) else None,
                          pixel_sigma=pixel_sigma, dem_sigma=dem_sigma)
            ok, _ = linear_check(camera, names, sig_t, pixel_sigma, dem_sigma,
                                 lambda d: exact_points(camera, names, d, uv, caster), x0,
                                 g.covariance)
            se = np.zeros(len(uv))
            todo = np.ones(len(uv), bool) if method == "sampled" else (
                ~ok & np.isfinite(x0).all(axis=1) if method == "auto" else np.zeros(len(uv), bool))
            if todo.any():
                sub = uv[todo]
                cov_s, se_s = sampled_covariance(
                    camera, names, sig_t, pixel_sigma, dem_sigma,
                    lambda d: exact_points(camera, names, d, sub, caster), draws, seed)
                cov = g.covariance.copy()
                cov[todo] = cov_s
                se[todo] = se_s
                g = _replace_total(g, cov)
    return g, ok, se


