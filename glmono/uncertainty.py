"""Ground position uncertainty of monoplotted points and per-pixel error maps.

A photo pixel p is turned into a ground point X by intersecting its ray with the DEM
surface (:mod:`glmono.lookup`). Three independent error sources move X; each is
linearised at X and propagated to a 3×3 covariance in world metres, and the covariances
are summed:

1. ``camera`` — the camera parameters θ (a subset of
   :data:`glmono.camera.PARAMETER_NAMES`) with covariance Σθ from the calibration
   (camera.json ``calibration.covariance`` / ``covariance_params``; units metres for
   x, y, z, DEGREES for pan, tilt, roll, pixels for f, cx, cy, unitless for k1..p2).
2. ``pixel`` — the pointing precision of a point drawn on the photo, σ_px pixels,
   isotropic: Σp = σ_px² I₂.
3. ``dem`` — the DEM's vertical error σ_z metres.

Linearisation. Let n be the upward unit normal of the DEM triangle that X lies on and
P(X; θ) the camera's projection (distortion and Earth curvature included). X satisfies

    P(X; θ) = p          (it is seen at p)
    n · (X − X₀) = δz n_z (it lies on the local terrain plane, lifted by δz)

Differentiating gives M dX = [dp − ∂P/∂θ dθ ; n_z δz] with the 3×3 matrix
M = [∂P/∂X ; nᵀ]. With M⁻¹ = [A | b] (A: 3×2, b: 3×1):

* A = dX/dp: how a pixel shift moves the ground point along the tangent plane;
  Σ_pixel = σ_px² A Aᵀ.
* dX/dθ = −A ∂P/∂θ;  Σ_camera = (A ∂P/∂θ) Σθ (A ∂P/∂θ)ᵀ.
* dX/dδz = n_z b; Σ_dem = σ_z² n_z² b bᵀ. Since ∂P/∂X · b = 0, b points along the ray:
  for a straight ray of unit direction d, dX = d · n_z δz / (n · d), so the point moves
  ALONG THE RAY by |δz| cos(slope) / cos(incidence) metres, horizontally by that times
  the cosine of the ray's elevation (on flat ground: δz / tan(grazing angle)).

DEM error model: the map assumes the DEM surface around X is displaced vertically by one
δz ~ N(0, σ_z²) (a rigid vertical shift of the local plane: errors correlated over at
least the footprint of the point's error ellipse). Independent noise at every DEM vertex
would give a smaller σ (σ_z times the root sum of squared barycentric weights).

When the linearisation fails. On rough surface models at grazing rays (a 4 m DSM seen
at 60–86° from the normal) a small perturbation moves the hit to another microrelief
facet: the real spread is heavy-tailed and no tangent plane predicts it. Hence
:func:`linear_check` (the exact intersection at ±1σ along each input's principal axes
compared with the linear σ_h, 15 %) and the map band ``linear_ok`` (1 where it agrees),
and ``method``: ``linear`` (default, fast), ``sampled`` (a Monte Carlo of the EXACT
intersection at the stride samples, with its own standard error in ``sigma_h_se``) and
``auto`` (sampled where ``linear_ok`` is 0). The ±1σ check is necessary, not sufficient:
on the Finse DSM it passes on pixels whose linear σ is still about half the true one.
The exact intersections of the check and of ``sampled`` are cast by
:class:`glmono.gl.raycast.RayCaster` (every draw's rays in one batch, no render per
draw): on Finse 4000 draws at 96 pixels take ~2 s and agree with an independent Embree
Monte Carlo of 16,000 draws within 15 % on 99 % of the pixels (tests/test_uncertainty.py).

Conventions of the outputs (per point or per pixel):

* ``sigma_h`` — the HEADLINE: sqrt(trace) of the 2×2 horizontal covariance
  (sqrt(σx² + σy²), the horizontal radial RMS error, comparable to a check-point RMSE),
  metres.
* ``sigma_h_major`` — the major semi-axis of the horizontal 1σ error ellipse
  (sqrt of the largest eigenvalue), metres; sigma_h_major ≤ sigma_h ≤ √2 sigma_h_major.
* ``sigma_ray`` — 1σ of the component along the viewing ray (sqrt(rᵀ Σ r), r the unit
  ray direction at X), metres.
* ``incidence`` — angle between the ray and the surface normal, degrees (0 = looking
  straight along the normal, 90 = grazing). The grazing angle is 90 − incidence.
* ``distance`` — slant distance from the projection centre to X, metres.

With Earth curvature the "ray direction at X" is the null direction of ∂P/∂X (the
direction X can move without changing its pixel), which is what the intersection sees.
"""

from __future__ import annotations

import contextlib
import logging
import math
from dataclasses import dataclass, field

import numpy as np

from .camera import PARAMETER_NAMES, Camera, rotation_from_angles
from .errors import CameraError, InputError
from .terrain import Terrain

log = logging.getLogger("glmono")

#: the independent sources, in the order of the component bands
COMPONENTS = ("camera", "pixel", "dem")
#: bands of the map, the headline first
BANDS = ("sigma_h", "sigma_h_major", "sigma_ray", "incidence", "distance")
BAND_DESCRIPTIONS = {
    "sigma_h": "horizontal 1-sigma, sqrt(trace) of the horizontal covariance (m)",
    "sigma_h_major": "major semi-axis of the horizontal 1-sigma ellipse (m)",
    "sigma_ray": "1-sigma along the viewing ray (m)",
    "incidence": "angle between the ray and the surface normal (deg, 90 = grazing)",
    "distance": "slant distance from the camera (m)",
    "linear_ok": "1 where the linear sigma agrees with a +-1 sigma exact perturbation "
                 "check within 15 %, 0 where not (trust the map only where 1)",
    "sigma_h_se": "sampling standard error of sigma_h in the sampled method, 0 where linear "
                  "(m)",
}
for _c in COMPONENTS:
    BAND_DESCRIPTIONS[f"sigma_h_{_c}"] = f"horizontal 1-sigma, sqrt(trace), {_c} only (m)"
    BAND_DESCRIPTIONS[f"sigma_ray_{_c}"] = f"1-sigma along the ray, {_c} only (m)"


def component_bands(sources=COMPONENTS) -> tuple[str, ...]:
    """Names of the per-source bands (``--components``) of the given sources."""
    bad = [c for c in sources if c not in COMPONENTS]
    if bad:
        raise InputError(f"unknown error component(s) {bad}; choose from "
                         f"{', '.join(COMPONENTS)}")
    sources = [c for c in COMPONENTS if c in sources]
    return tuple(f"sigma_h_{c}" for c in sources) + tuple(f"sigma_ray_{c}" for c in sources)


# --------------------------------------------------------------------------- covariance
def covariance_from_camera(camera: Camera) -> tuple[tuple[str, ...], np.ndarray]:
    """The calibration covariance of a camera: (names, Σ (k, k) float64).

    Read from ``camera.calibration["covariance"]`` and ``["covariance_params"]`` (names
    from PARAMETER_NAMES; units metres / degrees / pixels / unitless, see the module
    docstring). A camera without them gives ((), an empty (0, 0) array). A malformed
    block (unknown names, wrong shape, not symmetric or not positive semi-definite)
    raises CameraError.
    """
    cal = camera.calibration or {}
    cov = cal.get("covariance")
    names = cal.get("covariance_params")
    if cov is None and names is None:
        return (), np.zeros((0, 0))
    if cov is None or names is None:
        raise CameraError("calibration has only one of 'covariance' and 'covariance_params'")
    try:
        sigma = np.array(cov, dtype=float)
    except (TypeError, ValueError):
        raise CameraError("calibration.covariance is not a square matrix of numbers") from None
    names = tuple(str(n) for n in names)
    unknown = [n for n in names if n not in PARAMETER_NAMES]
    if unknown:
        raise CameraError(f"calibration.covariance_params: unknown parameter(s) {unknown} "
                          f"(expected names from {', '.join(PARAMETER_NAMES)})")
    if len(set(names)) != len(names):
        raise CameraError("calibration.covariance_params: repeated parameter names")
    k = len(names)
    if sigma.shape != (k, k):
        raise CameraError(f"calibration.covariance must be {k}x{k} for {k} covariance_params, "
                          f"got shape {sigma.shape}")
    if not np.all(np.isfinite(sigma)):
        raise CameraError("calibration.covariance holds NaN or inf")
    scale = max(1e-300, float(np.abs(sigma).max()))
    if np.abs(sigma - sigma.T).max() > 1e-8 * scale:
        raise CameraError("calibration.covariance is not symmetric")
    if k and np.linalg.eigvalsh(0.5 * (sigma + sigma.T)).min() < -1e-8 * scale:
        raise CameraError("calibration.covariance is not positive semi-definite")
    return names, 0.5 * (sigma + sigma.T)


def _resolve_covariance(camera, covariance):
    """(names, Σ) from the argument conventions of :func:`propagate`."""
    if covariance is None:
        return (), np.zeros((0, 0))
    if isinstance(covariance, str):
        if covariance != "camera":
            raise InputError(f"covariance must be 'camera', None or (names, matrix), "
                             f"got {covariance!r}")
        return covariance_from_camera(camera)
    names, sigma = covariance
    names = tuple(names)
    sigma = np.asarray(sigma, dtype=float)
    bad = [n for n in names if n not in PARAMETER_NAMES]
    if bad or sigma.shape != (len(names), len(names)):
        raise InputError(f"covariance: names must come from PARAMETER_NAMES and the matrix "
                         f"be {len(names)}x{len(names)}")
    return names, sigma


# --------------------------------------------------------------------------- jacobians
#: central-difference steps of the parameters (their units: m, deg, px, unitless)
FD_STEPS = {"x": 1e-3, "y": 1e-3, "z": 1e-3, "pan": 1e-5, "tilt": 1e-5, "roll": 1e-5,
            "f": 1e-3, "cx": 1e-3, "cy": 1e-3, "k1": 1e-6, "k2": 1e-6, "k3": 1e-6,
            "p1": 1e-7, "p2": 1e-7, "fy": 1e-3}


def projection_jacobians(camera: Camera, xyz, names=PARAMETER_NAMES,
                         method: str = "analytic") -> tuple[np.ndarray, np.ndarray]:
    """Derivatives of the projection P(X; θ) at world points.

    xyz : (n, 3) world points (TRUE heights). names : parameters θ (PARAMETER_NAMES).
    Returns JX (n, 2, 3) = ∂(u, v)/∂(x, y, z) in px/m and Jθ (n, 2, k) = ∂(u, v)/∂θ in
    pixels per parameter unit (m, degree, px, unitless).

    method "analytic": the chain rule through the camera frame (camera.py's equations;
    rotation derivatives by central differences of the 3×3 matrix). method "fd": central
    differences of :meth:`Camera.project` with :meth:`Camera.with_vector` (steps
    :data:`FD_STEPS`) and of the point; slower, kept as the independent check.
    """
    xyz = np.asarray(xyz, dtype=float).reshape(-1, 3)
    names = tuple(names)
    if method == "fd":
        return _jacobians_fd(camera, xyz, names)
    if method != "analytic":
        raise InputError(f"method must be 'analytic' or 'fd', got {method!r}")
    C = camera.center
    R = camera.R
    c = camera.curvature_coefficient
    rel = xyz - C
    app = rel.copy()
    app[:, 2] -= c * (rel[:, 0] ** 2 + rel[:, 1] ** 2)
    pc = app @ R.T
    with np.errstate(invalid="ignore", divide="ignore"):
        zc = np.where(pc[:, 2] > 0, pc[:, 2], np.nan)
        xn, yn = pc[:, 0] / zc, pc[:, 1] / zc
    f, fy = float(camera.f), camera.focal_y
    a, b, cc, d = camera._distortion_jacobian(xn, yn)
    n = len(xyz)
    dPdn = np.empty((n, 2, 2))
    dPdn[:, 0, 0], dPdn[:, 0, 1] = f * a, f * b
    dPdn[:, 1, 0], dPdn[:, 1, 1] = fy * cc, fy * d
    dndpc = np.zeros((n, 2, 3))
    dndpc[:, 0, 0] = dndpc[:, 1, 1] = 1.0 / zc
    dndpc[:, 0, 2] = -xn / zc
    dndpc[:, 1, 2] = -yn / zc
    dPdpc = dPdn @ dndpc  # (n, 2, 3)
    japp = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()  # ∂X_app/∂X
    japp[:, 2, 0] = -2.0 * c * rel[:, 0]
    japp[:, 2, 1] = -2.0 * c * rel[:, 1]
    JX = dPdpc @ (R @ japp)
    xd, yd = camera.distort(xn, yn)
    r2 = xn * xn + yn * yn
    cols = []
    for name in names:
        if name in ("x", "y", "z"):
            col = -JX[:, :, "xyz".index(name)]  # ∂P/∂C = −∂P/∂X (curvature included)
        elif name in ("pan", "tilt", "roll"):
            h = 1e-4
            ang = [camera.pan, camera.tilt, camera.roll]
            i = ("pan", "tilt", "roll").index(name)
            hi, lo = list(ang), list(ang)
            hi[i] += h
            lo[i] -= h
            dR = (rotation_from_angles(*hi) - rotation_from_angles(*lo)) / (2 * h)
            col = np.einsum("nij,nj->ni", dPdpc, app @ dR.T)
        elif name == "f":
            col = np.stack([xd, yd if camera.fy is None else np.zeros_like(yd)], 1)
        elif name == "fy":
            col = np.stack([np.zeros_like(yd), yd], 1)
        elif name == "cx":
            col = np.tile([1.0, 0.0], (n, 1))
        elif name == "cy":
            col = np.tile([0.0, 1.0], (n, 1))
        elif name in ("k1", "k2", "k3"):
            rp = r2 ** ("k1", "k2", "k3").index(name) * r2
            col = np.stack([f * xn * rp, fy * yn * rp], 1)
        elif name == "p1":
            col = np.stack([f * 2 * xn * yn, fy * (r2 + 2 * yn * yn)], 1)
        elif name == "p2":
            col = np.stack([f * (r2 + 2 * xn * xn), fy * 2 * xn * yn], 1)
        else:
            raise InputError(f"unknown camera parameter {name!r}")
        cols.append(col)
    Jt = np.stack(cols, axis=2) if cols else np.zeros((n, 2, 0))
    return JX, Jt


def _jacobians_fd(camera, xyz, names):
    n = len(xyz)
    JX = np.empty((n, 2, 3))
    step = 1e-3 * np.maximum(1.0, np.linalg.norm(xyz - camera.center, axis=1) / 1000.0)
    for j in range(3):
        e = np.zeros((n, 3))
        e[:, j] = step
        JX[:, :, j] = (camera.project(xyz + e) - camera.project(xyz - e)) / (2 * step[:, None])
    vec = camera.to_vector()
    Jt = np.empty((n, 2, len(names)))
    for k, name in enumerate(names):
        i = PARAMETER_NAMES.index(name)
        h = FD_STEPS[name]
        hi, lo = vec.copy(), vec.copy()
        hi[i] += h
        lo[i] -= h
        Jt[:, :, k] = (camera.with_vector(hi).project(xyz)
                       - camera.with_vector(lo).project(xyz)) / (2 * h)
    return JX, Jt


def smoothed_normals(terrain: Terrain, xyz, scale) -> np.ndarray:
    """Upward unit normals (n, 3) of the DEM slope over ±scale metres around (x, y).

    Central differences of :meth:`Terrain.height_at` at x ± scale and y ± scale (scale
    scalar or (n,), at least half a cell): the mean slope over the footprint, not the
    single triangle's. Falls back to the triangle normal where a difference has no DEM.
    """
    xyz = np.asarray(xyz, dtype=float).reshape(-1, 3)
    r = np.maximum(np.broadcast_to(np.asarray(scale, dtype=float), (len(xyz),)),
                   0.5 * max(terrain.dx, terrain.dy))
    x, y = xyz[:, 0], xyz[:, 1]
    zx = (terrain.height_at(x + r, y) - terrain.height_at(x - r, y)) / (2 * r)
    zy = (terrain.height_at(x, y + r) - terrain.height_at(x, y - r)) / (2 * r)
    nrm = np.stack([-zx, -zy, np.ones_like(zx)], 1)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    bad = ~np.all(np.isfinite(nrm), axis=1)
    if bad.any():
        nrm[bad] = triangle_normals(terrain, xyz[bad])
    return nrm


def triangle_normals(terrain: Terrain, xyz) -> np.ndarray:
    """Upward unit normals (n, 3) of the DEM triangles under world points (n, 3).

    Uses the triangulation and half-block rule of :meth:`Terrain.height_at`; NaN rows
    outside the mesh or in holes.
    """
    xyz = np.asarray(xyz, dtype=float).reshape(-1, 3)
    rows, cols = terrain.shape
    fc = (xyz[:, 0] - terrain.x0) / terrain.dx - 0.5
    fr = (terrain.y0 - xyz[:, 1]) / terrain.dy - 0.5
    with np.errstate(invalid="ignore"):
        c = np.floor(fc)
        r = np.floor(fr)
        c = np.where(c == cols - 1, cols - 2, c)
        r = np.where(r == rows - 1, rows - 2, r)
        inside = (c >= 0) & (c <= cols - 2) & (r >= 0) & (r <= rows - 2)
    ci = np.where(inside, c, 0).astype(np.intp)
    ri = np.where(inside, r, 0).astype(np.intp)
    a, b = fc - ci, fr - ri
    H = terrain.heights
    z00, z01 = H[ri, ci], H[ri, ci + 1]
    z10, z11 = H[ri + 1, ci], H[ri + 1, ci + 1]
    lower = b >= a
    zx = np.where(lower, z11 - z10, z01 - z00) / terrain.dx
    zy = -np.where(lower, z10 - z00, z11 - z01) / terrain.dy
    nrm = np.stack([-zx, -zy, np.ones_like(zx)], 1)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    nrm[~inside] = np.nan
    return nrm


# --------------------------------------------------------------------------- propagation
@dataclass(frozen=True)
class GroundUncertainty:
    """Linearised ground uncertainty of n points (see the module docstring).

    xyz : (n, 3) ground points, world metres (NaN rows: no terrain).
    covariance : (n, 3, 3) total covariance of X, m².
    components : {"camera" | "pixel" | "dem": (n, 3, 3)} per-source covariances, m².
    ray : (n, 3) unit ray direction at X, pointing away from the camera.
    normal : (n, 3) upward unit normal of the DEM triangle at X.
    camera_params : the parameters whose covariance was propagated (may be empty).
    """

    xyz: np.ndarray
    covariance: np.ndarray
    components: dict
    ray: np.ndarray
    normal: np.ndarray
    camera_params: tuple = field(default=())
    camera_center: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @staticmethod
    def _sigma_h(cov):
        return np.sqrt(cov[:, 0, 0] + cov[:, 1, 1])

    def _sigma_ray(self, cov):
        return np.sqrt(np.maximum(0.0, np.einsum("ni,nij,nj->n", self.ray, cov, self.ray)))

    @property
    def sigma_h(self) -> np.ndarray:
        """(n,) sqrt(trace) of the horizontal covariance, metres (headline)."""
        return self._sigma_h(self.covariance)

    @property
    def sigma_h_major(self) -> np.ndarray:
        """(n,) major semi-axis of the horizontal 1σ ellipse, metres."""
        c = self.covariance
        sxx, syy, sxy = c[:, 0, 0], c[:, 1, 1], c[:, 0, 1]
        half = 0.5 * (sxx + syy)
        return np.sqrt(half + np.sqrt((0.5 * (sxx - syy)) ** 2 + sxy ** 2))

    @property
    def sigma_h_minor(self) -> np.ndarray:
        """(n,) minor semi-axis of the horizontal 1σ ellipse, metres."""
        c = self.covariance
        sxx, syy, sxy = c[:, 0, 0], c[:, 1, 1], c[:, 0, 1]
        half = 0.5 * (sxx + syy)
        return np.sqrt(np.maximum(0.0, half - np.sqrt((0.5 * (sxx - syy)) ** 2 + sxy ** 2)))

    @property
    def sigma_z(self) -> np.ndarray:
        """(n,) vertical 1σ, metres."""
        return np.sqrt(self.covariance[:, 2, 2])

    @property
    def sigma_ray(self) -> np.ndarray:
        """(n,) 1σ along the viewing ray, metres."""
        return self._sigma_ray(self.covariance)

    @property
    def incidence(self) -> np.ndarray:
        """(n,) angle between the ray and the surface normal, degrees (90 = grazing)."""
        cos = np.abs(np.einsum("ni,ni->n", self.ray, self.normal))
        return np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))

    @property
    def distance(self) -> np.ndarray:
        """(n,) slant distance from the projection centre, metres."""
        return np.linalg.norm(self.xyz - self.camera_center, axis=1)

    def component_sigma_h(self, name: str) -> np.ndarray:
        return self._sigma_h(self.components[name])

    def component_sigma_ray(self, name: str) -> np.ndarray:
        return self._sigma_ray(self.components[name])

    def band(self, name: str) -> np.ndarray:
        """(n,) values of a band named as in :data:`BANDS` or :func:`component_bands`."""
        if name in ("sigma_h", "sigma_h_major", "sigma_ray", "incidence", "distance"):
            return getattr(self, name)
        for prefix in ("sigma_h_", "sigma_ray_"):
            if name.startswith(prefix) and name[len(prefix):] in COMPONENTS:
                cov = self.components[name[len(prefix):]]
                return self._sigma_h(cov) if prefix == "sigma_h_" else self._sigma_ray(cov)
        raise KeyError(name)

    def columns(self) -> dict:
        """Per-point columns for tables: sigma_h, sigma_h_major, sigma_ray, sigma_z,
        incidence, distance and the per-source sigma_h_<source> (metres, degrees)."""
        out = {"sigma_h": self.sigma_h, "sigma_h_major": self.sigma_h_major,
               "sigma_ray": self.sigma_ray, "sigma_z": self.sigma_z,
               "incidence": self.incidence, "distance": self.distance}
        for c in COMPONENTS:
            out[f"sigma_h_{c}"] = self.component_sigma_h(c)
        return out


def propagate(camera: Camera, terrain: Terrain, xyz, covariance="camera",
              pixel_sigma=1.0, dem_sigma=0.0, method: str = "analytic",
              normal_scale=None) -> GroundUncertainty:
    """Linearised ground covariance of ground points seen by ``camera``.

    xyz : (n, 3) points ON the DEM surface (as :func:`glmono.lookup.pixel_to_world`
        returns them); NaN rows give NaN results.
    covariance : "camera" (read it from the camera's calibration; none there → the camera
        component is zero), None (no camera component) or (names, Σ (k, k)).
    pixel_sigma : σ_px in pixels, scalar or (n,). dem_sigma : σ_z in metres, scalar or (n,).
    method : how ∂P/∂θ is computed (see :func:`projection_jacobians`).
    normal_scale : None: the tangent plane is the DEM triangle's (the exact local
        linearisation). A number (metres, scalar or (n,)): the plane's slope is the mean
        slope over ±normal_scale (:func:`smoothed_normals`), for rough DEMs whose error
        footprint spans many cells. "auto": the footprint itself — a first pass with the
        triangle normal gives σ_h, then the slope is taken over ±σ_h.
    """
    xyz = np.asarray(xyz, dtype=float).reshape(-1, 3)
    names, sig_t = _resolve_covariance(camera, covariance)
    n = len(xyz)
    if isinstance(normal_scale, str):
        if normal_scale != "auto":
            raise InputError(f"normal_scale must be None, metres or 'auto', got "
                             f"{normal_scale!r}")
        first = propagate(camera, terrain, xyz, (names, sig_t) if len(names) else None,
                          pixel_sigma, dem_sigma, method)
        normal_scale = np.nan_to_num(first.sigma_h)
    JX, Jt = projection_jacobians(camera, xyz, names, method=method)
    nrm = (triangle_normals(terrain, xyz) if normal_scale is None
           else smoothed_normals(terrain, xyz, normal_scale))
    M = np.concatenate([JX, nrm[:, None, :]], axis=1)  # (n, 3, 3)
    ok = np.all(np.isfinite(M.reshape(n, -1)), axis=1)
    ok[ok] = np.abs(np.linalg.det(M[ok])) > 0
    Minv = np.full((n, 3, 3), np.nan)
    Minv[ok] = np.linalg.inv(M[ok])
    A = Minv[:, :, :2]
    b = Minv[:, :, 2]
    ps = np.broadcast_to(np.asarray(pixel_sigma, dtype=float), (n,))
    ds = np.broadcast_to(np.asarray(dem_sigma, dtype=float), (n,))
    cov_px = (ps ** 2)[:, None, None] * (A @ A.transpose(0, 2, 1))
    bz = b * nrm[:, 2:3]
    cov_dem = (ds ** 2)[:, None, None] * (bz[:, :, None] * bz[:, None, :])
    if len(names):
        G = A @ Jt  # (n, 3, k): −dX/dθ
        cov_cam = G @ sig_t @ G.transpose(0, 2, 1)
    else:
        cov_cam = np.zeros((n, 3, 3))
        cov_cam[~ok] = np.nan
    # the ray at X: null direction of ∂P/∂X, pointing away from the camera
    ray = np.cross(JX[:, 0], JX[:, 1])
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    sign = np.sign(np.einsum("ni,ni->n", ray, xyz - camera.center))
    ray *= sign[:, None]
    total = cov_cam + cov_px + cov_dem
    return GroundUncertainty(xyz, total, {"camera": cov_cam, "pixel": cov_px, "dem": cov_dem},
                             ray, nrm, names, camera.center)


def ground_sigma_at(camera: Camera, terrain: Terrain, uv, covariance="camera",
                    pixel_sigma=1.0, dem_sigma=0.0, scene=None,
                    method: str = "analytic") -> GroundUncertainty:
    """Expected ground error of points picked at photo positions ``uv`` (n, 2).

    For calibration reports (the expected ground error at each GCP and check point: pass
    the GCPs' pixels and their sigma_px as ``pixel_sigma``) and anything else that starts
    from pixels. The ground points are the exact intersections
    (:func:`glmono.lookup.pixel_to_world`); rows without terrain are NaN. See
    :func:`propagate` for the other arguments; ``dem_sigma`` defaults to 0 here.
    """
    from .lookup import pixel_to_world

    pts = pixel_to_world(camera, terrain, np.asarray(uv, dtype=float).reshape(-1, 2),
                         scene=scene)
    return propagate(camera, terrain, pts[:, :3], covariance=covariance,
                     pixel_sigma=pixel_sigma, dem_sigma=dem_sigma, method=method)


def vertex_sigma(camera: Camera, terrain: Terrain, uv, covariance="camera", pixel_sigma=1.0,
                 dem_sigma=0.0, scene=None) -> dict:
    """Per-vertex σ columns for monoplotted vectors: {name: (n,) float64}.

    uv : (n, 2) vertex pixels. The keys are those of :meth:`GroundUncertainty.columns`
    (sigma_h is the headline, sqrt(trace) of the horizontal covariance, metres). Each
    vertex is treated on its own (the camera component is correlated between vertices;
    this gives marginal σ, not the σ of lengths or areas).
    """
    return ground_sigma_at(camera, terrain, uv, covariance=covariance,
                           pixel_sigma=pixel_sigma, dem_sigma=dem_sigma,
                           scene=scene).columns()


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


def ground_sigma_exact(camera: Camera, terrain: Terrain, uv, covariance="camera",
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
            g = propagate(camera, terrain, x0, (names, sig_t) if len(names) else None,
                          pixel_sigma, dem_sigma)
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


# --------------------------------------------------------------------------- the map
@dataclass(frozen=True)
class ErrorMap:
    """Per-pixel uncertainty bands of a photo, sampled every ``stride`` pixels.

    samples : (nb, nv, nu) float32: band values at photo pixels (stride·i, stride·j),
        i < nu, j < nv (the last sample may lie up to stride − 1 px past the frame);
        NaN where the sample sees no terrain.
    band_names : the nb band names (:data:`BANDS`, then :func:`component_bands` if asked).
    hit : (H, W) bool, full resolution: the pixel sees terrain.
    stride : sampling step in pixels. image_size : (W, H).
    crs_wkt : WKT of the world CRS. camera_params : parameters in the camera component.
    pixel_sigma, dem_sigma : the σ used (px, m).
    clearance : the camera's clearance the map was made with (m; Camera.clearance).

    Full resolution values come from bilinear interpolation of the samples (weights of
    samples without terrain dropped and the rest renormalised), NaN where ``hit`` is
    False: see :meth:`rows`, :meth:`band`, :meth:`sample`. Across occlusion edges the
    interpolation mixes near and far values within one stride.
    """

    samples: np.ndarray
    band_names: tuple
    hit: np.ndarray
    stride: int
    image_size: tuple
    crs_wkt: str = ""
    camera_params: tuple = ()
    pixel_sigma: float = 1.0
    dem_sigma: float = 0.0
    clearance: float | None = None

    def _interp_axis(self, arr, pos, axis):
        """Linear interpolation of arr along axis at fractional sample positions pos."""
        n = arr.shape[axis]
        i0 = np.clip(np.floor(pos).astype(np.intp), 0, max(0, n - 2))
        w = (pos - i0).astype(np.float32)
        i1 = np.minimum(i0 + 1, n - 1)
        a0 = np.take(arr, i0, axis=axis)
        a1 = np.take(arr, i1, axis=axis)
        shape = [1] * arr.ndim
        shape[axis] = len(pos)
        w = w.reshape(shape)
        return a0 * (1 - w) + a1 * w

    def rows(self, r0: int, r1: int) -> np.ndarray:
        """Full-resolution values of photo rows r0..r1−1: (nb, r1 − r0, W) float32."""
        W, _ = self.image_size
        s = self.stride
        nv = self.samples.shape[1]
        j0 = min(r0 // s, max(0, nv - 2))  # only the sample rows these photo rows need
        j1 = min(nv, (r1 - 1) // s + 2)
        part = self.samples[:, j0:j1]
        valid = np.isfinite(part[0]).astype(np.float32)
        vals = np.nan_to_num(part) * valid
        fv = np.arange(r0, r1) / s - j0
        fu = np.arange(W) / s
        num = self._interp_axis(self._interp_axis(vals, fv, 1), fu, 2)
        den = self._interp_axis(self._interp_axis(valid[None], fv, 1), fu, 2)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = num / den
        out[:, ~(self.hit[r0:r1] & (den[0] > 1e-6))] = np.nan
        return out.astype(np.float32, copy=False)

    def band(self, name: str) -> np.ndarray:
        """One band at full resolution, (H, W) float32."""
        i = self.band_names.index(name)
        sub = dataclass_replace(self, samples=self.samples[i:i + 1], band_names=(name,))
        return sub.rows(0, self.image_size[1])[0]

    def sample(self, uv) -> np.ndarray:
        """Band values (n, nb) at arbitrary pixel positions (bilinear, as :meth:`rows`);
        positions outside the frame or without terrain in any neighbouring sample are NaN.
        """
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        s = self.stride
        nb, nv, nu = self.samples.shape
        fu, fv = uv[:, 0] / s, uv[:, 1] / s
        W, H = self.image_size
        inside = np.all(np.isfinite(uv), axis=1) & (uv[:, 0] >= -0.5) & (
            uv[:, 0] <= W - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= H - 0.5)
        fu = np.clip(np.nan_to_num(fu), 0, nu - 1)
        fv = np.clip(np.nan_to_num(fv), 0, nv - 1)
        i0 = np.clip(np.floor(fu).astype(np.intp), 0, max(0, nu - 2))
        j0 = np.clip(np.floor(fv).astype(np.intp), 0, max(0, nv - 2))
        i1, j1 = np.minimum(i0 + 1, nu - 1), np.minimum(j0 + 1, nv - 1)
        wu, wv = fu - i0, fv - j0
        num = np.zeros((len(uv), nb))
        den = np.zeros(len(uv))
        for jj, ii, w in ((j0, i0, (1 - wu) * (1 - wv)), (j0, i1, wu * (1 - wv)),
                          (j1, i0, (1 - wu) * wv), (j1, i1, wu * wv)):
            v = self.samples[:, jj, ii].T.astype(float)
            good = np.isfinite(v[:, 0])
            num[good] += w[good, None] * v[good]
            den[good] += w[good]
        with np.errstate(invalid="ignore", divide="ignore"):
            out = num / den[:, None]
        out[~inside | (den <= 1e-9)] = np.nan
        return out


def dataclass_replace(obj, **changes):
    import dataclasses

    return dataclasses.replace(obj, **changes)


def sample_camera(camera: Camera, stride: int) -> Camera:
    """The camera whose pixel (i, j) is ``camera``'s pixel (stride·i, stride·j).

    Same pose and distortion; f, fy, cx, cy divided by stride; image size
    (ceil((W − 1) / stride) + 1, ceil((H − 1) / stride) + 1).
    """
    W, H = camera.image_size
    s = int(stride)
    if s == 1:
        return camera
    nu = math.ceil((W - 1) / s) + 1
    nv = math.ceil((H - 1) / s) + 1
    return camera.replace(image_size=(nu, nv), f=camera.f / s,
                          fy=None if camera.fy is None else camera.fy / s,
                          cx=camera.cx / s, cy=camera.cy / s, calibration=None)


def _sample_grid(nu: int, nv: int) -> np.ndarray:
    """(nv * nu, 2) float64 sample indices (i, j), row-major (the samples' order)."""
    jj, ii = np.mgrid[0:nv, 0:nu]
    return np.stack([ii.ravel(), jj.ravel()], axis=1).astype(float)


def hit_mask(camera: Camera, scene) -> np.ndarray:
    """(H, W) bool at full resolution: the pixel's centre sees a DEM triangle.

    Renders only the triangle-id pass (no refinement), tile by tile.
    """
    from .gl.passes import VIEW_MARGIN, ViewPass, view_tiles

    W, H = camera.image_size
    out = np.zeros((H, W), dtype=bool)
    m = VIEW_MARGIN
    with ViewPass(scene) as vp:
        for u0, v0, w, h in view_tiles(W, H):
            ids, depth = vp.render_ids(camera, u0, v0, w, h, margin=m)
            try:
                a = np.frombuffer(ids.read(), dtype=np.uint32).reshape(h + 2 * m, w + 2 * m)
            finally:
                ids.release()
                depth.release()
            out[v0:v0 + h, u0:u0 + w] = a[m:-m, m:-m] > 0
    return out


def _full_hit(camera, terrain, scene, coarse_hit, stride):
    """Full-resolution hit mask: the id pass, made exact near terrain edges.

    Where all four samples around a pixel see terrain the id pass decides; elsewhere (at
    the horizon, the DEM's border, holes) the pixel is looked up exactly, so the mask is
    the LUT's own.
    """
    from .lookup import pixel_to_world

    mask = hit_mask(camera, scene)
    H, W = mask.shape
    nv, nu = coarse_hit.shape
    allv = coarse_hit[:-1, :-1] & coarse_hit[1:, :-1] & coarse_hit[:-1, 1:] & coarse_hit[1:, 1:]
    if allv.size == 0:
        allv = np.zeros((1, 1), dtype=bool)
    jr = np.minimum(np.arange(H) // stride, allv.shape[0] - 1)
    ic = np.minimum(np.arange(W) // stride, allv.shape[1] - 1)
    check = mask & ~allv[jr][:, ic]
    v, u = np.nonzero(check)
    if v.size:
        pts = pixel_to_world(camera, terrain, np.stack([u, v], 1).astype(float), scene=scene)
        mask[v, u] = np.isfinite(pts[:, 3])
    return mask


def _map_check(camera, terrain, scene, caster, names, sig_t, pixel_sigma, dem_sigma, cov,
               stride, factor, shape):
    """linear_ok (nv, nu) float32 at the map samples from :func:`linear_check` on the grid
    of stride ``stride · factor`` (nearest check point; NaN-free: 0 where unknown).
    caster : a RayCaster of ``scene``."""
    from .lookup import compute_lut

    s = stride * factor
    coarse = compute_lut(sample_camera(camera, s), terrain, scene=scene)
    x0 = coarse.xyz.reshape(-1, 3)
    g = propagate(camera, terrain, x0, covariance=cov, pixel_sigma=pixel_sigma,
                  dem_sigma=dem_sigma)

    uv = s * _sample_grid(*coarse.hit.shape[::-1])
    ok, _ = linear_check(camera, names, sig_t, pixel_sigma, dem_sigma,
                         lambda d: exact_points(camera, names, d, uv, caster, frame=False),
                         x0, g.covariance)
    ok = ok.reshape(coarse.hit.shape).astype(np.float32)
    nv, nu = shape
    jr = np.minimum(np.rint(np.arange(nv) / factor).astype(np.intp), ok.shape[0] - 1)
    ic = np.minimum(np.rint(np.arange(nu) / factor).astype(np.intp), ok.shape[1] - 1)
    return ok[jr][:, ic]


def error_map(camera: Camera, terrain: Terrain, *, pixel_sigma: float = 1.0,
              dem_sigma: float = 0.5, stride: int = 4, components: bool = False,
              covariance="camera", scene=None, chunk: int = 250_000,
              progress=None, method: str = "linear", check: bool = True,
              check_factor: int = 8, draws: int = 200, seed: int = 0) -> ErrorMap:
    """The per-pixel error map of ``camera`` over ``terrain`` (see :class:`ErrorMap`).

    pixel_sigma : pointing σ in pixels. dem_sigma : DEM vertical σ in metres.
    stride : propagate at every stride-th pixel (exact ground points of those pixels),
        interpolate the rest. components : True (all sources), False, or a sequence of
        source names from :data:`COMPONENTS`: add those per-source bands.
    covariance : as in :func:`propagate`. When "camera" and the camera has none, the camera
        component is zero and a notice is logged.
    progress : optional callable(n_samples_done).
    method : "linear" (the linearisation everywhere, fast), "sampled" (the Monte Carlo
        covariance of the EXACT intersection under ``draws`` perturbed inputs, cast by
        the RayCaster, at every sample: ~rays = draws x samples, so for a whole map use
        a large stride) or "auto" (linear where the check passes, sampled elsewhere). The
        sampled modes add the band ``sigma_h_se``, the sampling standard error of σ_h.
    check : add the band ``linear_ok`` (1 where the linearisation agrees with the ±1σ
        exact perturbation of every input within 15 %, 0 where not): :func:`linear_check`
        on a grid ``check_factor`` times coarser than the samples (2 (k + 3) rays cast
        per check point), each sample taking its nearest check point's verdict. "auto"
        always checks.
    """
    if method not in ("linear", "sampled", "auto"):
        raise InputError(f"method must be linear, sampled or auto, got {method!r}")
    from .gl.passes import scene_for
    from .gl.raycast import RayCaster
    from .lookup import compute_lut

    stride = int(stride)
    if stride < 1:
        raise InputError(f"stride must be a positive integer, got {stride}")
    if not (pixel_sigma >= 0 and dem_sigma >= 0):
        raise InputError("pixel_sigma and dem_sigma must be >= 0")
    names, sig_t = _resolve_covariance(camera, covariance)
    if covariance == "camera" and not names:
        log.info("the camera carries no calibration covariance: the camera component of the "
                 "error is zero")
    cov = (names, sig_t) if len(names) else None
    if components is True:
        components = COMPONENTS
    check = bool(check) or method == "auto"
    band_names = BANDS + (component_bands(components) if components else ())
    band_names += (("linear_ok",) if check else ()) + (
        ("sigma_h_se",) if method != "linear" else ())
    small = sample_camera(camera, stride)
    with scene_for(terrain, camera.center, scene) as scene:
        lut = compute_lut(small, terrain, scene=scene)
        hit = lut.hit if stride == 1 else _full_hit(camera, terrain, scene, lut.hit, stride)
        nv, nu = lut.hit.shape
        samples = np.full((len(band_names), nv, nu), np.nan, dtype=np.float32)
        idx = np.flatnonzero(lut.hit.ravel())
        xyz = lut.xyz.reshape(-1, 3)
        flat = samples.reshape(len(band_names), -1)
        for c0 in range(0, idx.size, chunk):
            part = idx[c0:c0 + chunk]
            g = propagate(camera, terrain, xyz[part], covariance=cov,
                          pixel_sigma=pixel_sigma, dem_sigma=dem_sigma)
            for b, name in enumerate(band_names):
                if name in ("linear_ok", "sigma_h_se"):
                    flat[b, part] = 0.0
                else:
                    flat[b, part] = g.band(name)
            if progress is not None:
                progress(part.size)
        # one ray caster for the check and the sampled covariance
        exact = idx.size and (check or method != "linear")
        with RayCaster(scene) if exact else contextlib.nullcontext() as caster:
            if check and idx.size:
                ok = _map_check(camera, terrain, scene, caster, names, sig_t, pixel_sigma,
                                dem_sigma, cov, stride, max(1, int(check_factor)), (nv, nu))
                flat[band_names.index("linear_ok"), idx] = ok.ravel()[idx]
            if method != "linear" and idx.size:
                todo = idx if method == "sampled" else idx[ok.ravel()[idx] < 1]
                if todo.size:
                    uv = stride * _sample_grid(nu, nv)[todo]
                    cov_s, se = sampled_covariance(
                        camera, names, sig_t, pixel_sigma, dem_sigma,
                        lambda d: exact_points(camera, names, d, uv, caster, frame=False),
                        draws, seed)
                    g = propagate(camera, terrain, xyz[todo], covariance=cov,
                                  pixel_sigma=pixel_sigma, dem_sigma=dem_sigma)
                    g = _replace_total(g, cov_s)
                    for name in ("sigma_h", "sigma_h_major", "sigma_ray"):
                        flat[band_names.index(name), todo] = g.band(name)
                    flat[band_names.index("sigma_h_se"), todo] = se
        clearance = scene.clearance(camera)
    return ErrorMap(samples, band_names, hit, stride, camera.image_size, terrain.crs_wkt(),
                    tuple(names), float(pixel_sigma), float(dem_sigma), clearance)
