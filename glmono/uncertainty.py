"""Ground position uncertainty of monoplotted points: the linear propagation.

The exact checks of the linearisation are in :mod:`glmono.uncertainty_exact`, the
per-pixel error map of a photo in :mod:`glmono.errormap`.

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
:func:`glmono.uncertainty_exact.linear_check` (the exact intersection at ±1σ along each
input's principal axes compared with the linear σ_h, 15 %) and the map band
``linear_ok`` (1 where it agrees), and ``method``: ``linear`` (default, fast),
``sampled`` (a Monte Carlo of the EXACT intersection at the stride samples, with its own
standard error in ``sigma_h_se``) and ``auto`` (sampled where ``linear_ok`` is 0). The
±1σ check is necessary, not sufficient:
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

import logging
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


def propagate(camera: Camera, terrain: Terrain, xyz, *, covariance="camera",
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
        first = propagate(camera, terrain, xyz,
                          covariance=(names, sig_t) if len(names) else None,
                          pixel_sigma=pixel_sigma, dem_sigma=dem_sigma, method=method)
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


def ground_sigma_at(camera: Camera, terrain: Terrain, uv, *, covariance="camera",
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


def vertex_sigma(camera: Camera, terrain: Terrain, uv, *, covariance="camera",
                 pixel_sigma=1.0, dem_sigma=0.0, scene=None) -> dict:
    """Per-vertex σ columns for monoplotted vectors: {name: (n,) float64}.

    uv : (n, 2) vertex pixels. The keys are those of :meth:`GroundUncertainty.columns`
    (sigma_h is the headline, sqrt(trace) of the horizontal covariance, metres). Each
    vertex is treated on its own (the camera component is correlated between vertices;
    this gives marginal σ, not the σ of lengths or areas).
    """
    return ground_sigma_at(camera, terrain, uv, covariance=covariance,
                           pixel_sigma=pixel_sigma, dem_sigma=dem_sigma,
                           scene=scene).columns()
