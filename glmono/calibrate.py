"""Camera calibration from GCPs: least squares on the collinearity equations.

The observation equations are the camera model's projection (:meth:`Camera.project`,
curvature and refraction included when on): for each used GCP i,

    r_i = (project(X_i) - uv_i) / sigma_px_i          (two rows, unitless)

plus one row (p - p_prior) / sigma_prior for each prior. Any of the 15 parameters
(:data:`~glmono.camera.PARAMETER_NAMES`: x, y, z in metres, pan, tilt, roll in degrees,
f, cx, cy in pixels, k1, k2, k3, p1, p2 unitless, fy in pixels) may be free or fixed;
fy (non-square pixels) is free only when named: while it is fixed and was not given,
the pixels are square (fy follows f). The optimiser
(:func:`scipy.optimize.least_squares`) works on scaled parameters
(p - p_start) / scale, so every unknown is of order one; its Jacobian is a forward
difference on those scaled values.

Without initial values the start is found automatically (:mod:`glmono.initial`): the DLT
when there are 6 or more non-coplanar GCPs, and P3P poses over a sweep of focal lengths
(horizontal field of view 5°–120°), which include both members of mirrored pose pairs.
Candidates are refined in stages (pose, then f, then the rest of the free set) and the
one with the lowest cost wins among those that put every GCP in front of the camera and,
with a DEM, the camera not far under the terrain around it.

The distortion is kept one-to-one over the frame by a penalty row that grows when the
radial function's maximum r·s(r) (at the fold radius) comes within 1 % of the frame's
farthest corner.

Uncertainty: cov = sigma0² (JᵀJ)⁻¹ over the free parameters, J the Jacobian of the
weighted rows (GCPs + priors) in the parameters' own units, sigma0² = weighted sum of
squared residuals / redundancy (redundancy = rows - free parameters).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from . import initial as init
from .camera import DEFAULT_REFRACTION, PARAMETER_NAMES, Camera, angles_from_rotation
from .errors import CalibrationError, CameraError, GcpError
from .gcps import GcpTable, check_geometry, check_in_frame, spread_ratio

POSE = ("x", "y", "z", "pan", "tilt", "roll")
#: aliases accepted wherever parameter names are
GROUPS = {"position": ("x", "y", "z"), "orientation": ("pan", "tilt", "roll"),
          "pose": POSE, "principal_point": ("cx", "cy"),
          "distortion": ("k1", "k2", "k3", "p1", "p2"),
          # the seed paper's 14; fy (non-square pixels) is freed only by name
          "all": tuple(n for n in PARAMETER_NAMES if n != "fy")}
INDEX = {n: i for i, n in enumerate(PARAMETER_NAMES)}

#: used-GCP counts at which more parameters are freed by default (see default_free)
DEFAULT_FREE_STEPS = ((4, POSE + ("f",)), (8, ("k1",)), (12, ("k2",)))
PRINCIPAL_POINT_MIN_GCPS = 20
PRINCIPAL_POINT_MIN_FOV_DEG = 40.0
#: groups of terms the default calibration may free beyond pose + f, in the order they
#: are offered (a group needs the one named after it to be free already), and the fewest
#: used GCPs for each to be considered at all; the data then decide (see select_free)
SELECTABLE = (("k1", ("k1",), None, 6), ("k2", ("k2",), "k1", 8),
              ("principal_point", ("cx", "cy"), None, 10), ("k3", ("k3",), "k2", 15),
              ("tangential", ("p1", "p2"), "k1", 15))
#: a camera this far (m) under the lowest terrain within UNDERGROUND_RADIUS is rejected
UNDERGROUND_TOLERANCE_M = 5.0
UNDERGROUND_RADIUS_M = 25.0
#: correlation above which a warning is given
CORRELATION_WARNING = 0.95
#: family-wise false-alarm rate of the outlier test (see _Fitter.robust)
OUTLIER_ALPHA = 0.05
#: horizontal field of view range (degrees) swept for the automatic start
FOV_RANGE_DEG = (5.0, 120.0)
FOV_STEPS = 14
#: penalty weight (in sigma units per unit of normalized radius) for a folding lens
FOLD_WEIGHT = 1e4
FOLD_MARGIN = 0.01
#: residual (sigma units) given to a GCP behind the camera during the iterations
BEHIND_RESIDUAL = 1e3


@dataclass(frozen=True)
class CalibrationResult:
    """Outcome of :func:`calibrate`.

    camera : the fitted Camera; its ``calibration`` dict holds the record of DESIGN.md.
    gcps : the table as fitted (``use`` = True for the GCPs in the adjustment).
    residuals_px : (n, 2) projected minus measured pixel position (du, dv), all GCPs.
    residuals_m : (n,) metres: distance between the GCP and the point at the GCP's range
        on the ray of its measured pixel (a cross-range error, not the along-ground one).
    outlier : (n,) bool, flagged by the robust step (never fitted).
    check : (n,) bool, check points (use = 0 in the table).
    free : names of the free parameters, in covariance order.
    covariance : (k, k) in metres, degrees, pixels, unitless (PARAMETER_NAMES units).
    sigma : standard deviation of each free parameter.
    sigma0 : a-posteriori standard deviation of unit weight (1 = sigma_px right).
    rmse_px, check_rmse_px, loo_rmse_px : root mean square of |r| in pixels over the
        fitted GCPs, the check points (None if none), and the leave-one-out predictions
        (None when not computed).
    warnings : human-readable warnings.
    """

    camera: Camera
    gcps: GcpTable
    residuals_px: np.ndarray
    residuals_m: np.ndarray
    outlier: np.ndarray
    check: np.ndarray
    free: tuple[str, ...]
    covariance: np.ndarray
    sigma: dict
    sigma0: float
    rmse_px: float
    check_rmse_px: float | None
    loo_rmse_px: float | None
    redundancy: int
    start_method: str
    warnings: list = field(default_factory=list)


# ---------------------------------------------------------------------- names
def expand_names(names: Iterable[str] | str | None) -> tuple[str, ...]:
    """Parameter names and group aliases ("position", "distortion", ...) → names."""
    if names is None:
        return ()
    if isinstance(names, str):
        names = [s for s in names.replace(" ", ",").split(",") if s]
    out: list[str] = []
    for name in names:
        for n in GROUPS.get(name, (name,)):
            if n not in INDEX:
                raise GcpError(f"unknown parameter '{name}' (parameters: "
                               f"{', '.join(PARAMETER_NAMES)}; groups: {', '.join(GROUPS)})")
            if n not in out:
                out.append(n)
    return tuple(sorted(out, key=INDEX.get))


def default_free(n_used: int, fov_deg: float | None = None) -> tuple[str, ...]:
    """Default free set from the number of used GCPs (and the horizontal field of view).

    pose + f from 4 GCPs; + k1 from 8; + k2 from 12 (so k1 can be strong without the
    lens folding); + principal point (cx, cy) from 20 GCPs when the horizontal field of
    view is at least PRINCIPAL_POINT_MIN_FOV_DEG (with narrower lenses the principal
    point is all but inseparable from pan and tilt and only spoils the position). Fewer
    than 4 GCPs: pose only.
    """
    free: list[str] = list(POSE)
    for n_min, names in DEFAULT_FREE_STEPS:
        if n_used >= n_min:
            free += [n for n in names if n not in free]
    if n_used >= PRINCIPAL_POINT_MIN_GCPS and fov_deg is not None \
            and fov_deg >= PRINCIPAL_POINT_MIN_FOV_DEG:
        free += ["cx", "cy"]
    return tuple(sorted(free, key=INDEX.get))


def _group_label(names: Iterable[str]) -> list[str]:
    names = list(names)
    if all(n in names for n in GROUPS["position"]):
        i = names.index("x")
        names = [n for n in names if n not in GROUPS["position"]]
        names.insert(i, "position")
    return names


# ---------------------------------------------------------------------- the problem
class _Problem:
    """Weighted residual rows for a set of free parameters around a start vector."""

    def __init__(self, base: Camera, free_idx: np.ndarray, uv, xyz, sigma_px,
                 priors: dict[int, tuple[float, float]], constrain_fold: bool):
        self.base = base
        self.v0 = base.to_vector()
        self.idx = np.asarray(free_idx, int)
        self.uv, self.xyz, self.w = uv, xyz, 1.0 / np.repeat(sigma_px, 2)
        self.priors = priors
        self.constrain_fold = constrain_fold
        dist = float(np.mean(np.linalg.norm(xyz - base.center, axis=1))) if len(xyz) else 1.0
        scale = np.array([0.01 * dist] * 3 + [1.0] * 3 + [0.01 * base.f]
                         + [0.01 * base.width] * 2 + [0.01] * 3 + [0.001] * 2
                         + [0.01 * base.f])
        self.scale = np.maximum(scale, 1e-6)[self.idx]

    def vector(self, p) -> np.ndarray:
        v = self.v0.copy()
        v[self.idx] += np.asarray(p) * self.scale
        return v

    def camera(self, p) -> Camera:
        return self.base.with_vector(self.vector(p))

    def gcp_rows(self, cam: Camera) -> np.ndarray:
        r = (cam.project(self.xyz) - self.uv).ravel() * self.w
        return np.where(np.isfinite(r), r, BEHIND_RESIDUAL)

    def prior_rows(self, v) -> np.ndarray:
        rows = []
        for i, (value, sigma) in self.priors.items():
            d = v[i] - value
            if i == INDEX["pan"]:
                d = (d + 180.0) % 360.0 - 180.0
            rows.append(d / sigma)
        return np.array(rows)

    def fold_row(self, cam: Camera) -> np.ndarray:
        if not self.constrain_fold:
            return np.zeros(0)
        rf = cam.fold_radius
        if not math.isfinite(rf):
            return np.zeros(1)
        reach = rf * (1.0 + rf * rf * (cam.k1 + rf * rf * (cam.k2 + rf * rf * cam.k3)))
        gap = (1.0 + FOLD_MARGIN) * cam.frame_radius() - reach
        return np.array([FOLD_WEIGHT * max(gap, 0.0)])

    def rows(self, p) -> np.ndarray:
        v = self.vector(p)
        try:
            cam = self.base.with_vector(v)
        except CameraError:  # f <= 0: far from any solution
            n = 2 * len(self.uv) + len(self.priors) + int(self.constrain_fold)
            return np.full(n, BEHIND_RESIDUAL)
        return np.concatenate([self.gcp_rows(cam), self.prior_rows(v), self.fold_row(cam)])

    def solve(self, loss="linear", max_nfev=None, tol=1e-12):
        from scipy.optimize import least_squares  # imported here: a slow import

        p0 = np.zeros(len(self.idx))
        if loss == "linear" and len(self.rows(p0)) >= len(p0):
            sol = least_squares(self.rows, p0, method="lm", xtol=tol, ftol=tol, gtol=tol,
                                max_nfev=max_nfev)
        else:
            sol = least_squares(self.rows, p0, method="trf", loss=loss, f_scale=2.0,
                                xtol=tol, ftol=tol, gtol=tol, max_nfev=max_nfev)
        cam = self.camera(sol.x)
        return cam, float(np.sum(self.rows(sol.x) ** 2))

    def jacobian(self, cam: Camera) -> np.ndarray:
        """Central-difference Jacobian of GCP and prior rows in parameter units."""
        base = _Problem(cam, self.idx, self.uv, self.xyz, 1.0 / self.w[::2], self.priors,
                        False)
        cols = []
        for j in range(len(self.idx)):
            h = np.zeros(len(self.idx))
            h[j] = 1e-4
            cols.append((base.rows(h) - base.rows(-h)) / (2e-4 * base.scale[j]))
        return np.column_stack(cols) if cols else np.zeros((len(base.rows([])), 0))


# ---------------------------------------------------------------------- public entry
def calibrate(gcps: GcpTable, image_size, *, free=None, fixed=None,
              initial: Mapping | Camera | None = None, priors: Mapping | None = None,
              robust: bool = False, terrain=None, curvature: bool = True,
              refraction: float = DEFAULT_REFRACTION, crs: str | None = None,
              loo: bool = True) -> CalibrationResult:
    """Fit a camera to GCPs.

    Parameters
    ----------
    gcps : the table; its z must be filled (see :func:`glmono.gcps.fill_heights`).
    image_size : (W, H) pixels.
    free, fixed : parameter names or groups (position, orientation, pose,
        principal_point, distortion, all). Default free set: :func:`default_free`;
        ``fixed`` removes names from it (or from ``free``).
    initial : start (and fixed) values, a Camera or a dict of parameter names (and
        "position": (x, y, z)). Fixed parameters not given take f -> required, cx, cy ->
        the image centre, distortion -> 0; fixed pose parameters must be given.
    priors : {name: (value, sigma)}, and "position": (x, y, z, sigma); units as
        PARAMETER_NAMES. Each enters as a weighted pseudo-observation.
    robust : start from a soft-L1 fit, then flag outlier GCPs one at a time (worst
        |r| / sigma0 above sqrt(2 ln(n / 0.05)), about 3.7 for 45 GCPs; sigma0 from the
        remaining GCPs) and refit without them.
    terrain : object with ``height_at(x, y)``; rejects starts far under the terrain.
    curvature, refraction : Earth curvature and refraction in the projection.
    crs : the world CRS recorded in the camera.
    loo : compute the leave-one-out RMSE (one refit per used GCP).
    """
    W, H = (int(s) for s in image_size)
    check_in_frame(gcps, (W, H))
    if not np.all(np.isfinite(gcps.xyz)):
        bad = gcps.ids[~np.all(np.isfinite(gcps.xyz), axis=1)]
        raise GcpError(f"{gcps.source}: GCP(s) {', '.join(bad)} have no z (give a DEM)")
    start = _initial_values(initial)
    prior_idx = _prior_values(priors)
    free_names = expand_names(free) if free is not None else default_free(gcps.n_used)
    fixed_names = expand_names(fixed)
    free_names = tuple(n for n in free_names if n not in fixed_names)
    check_geometry(gcps, len(free_names), len(prior_idx), free_names)
    for n in PARAMETER_NAMES:
        if n not in free_names and n not in start and n in POSE + ("f",):
            if free is None and gcps.n_used < 4:
                raise GcpError(f"{gcps.source}: too few GCPs: {gcps.n_used} with use=1, "
                               "at least 4 are needed to fit the pose and f (or give "
                               f"an initial {n!r} value)", input="initial")
            raise GcpError(f"{gcps.source}: '{n}' is fixed but has no value: give an "
                           "initial value or free it", input="initial")
    template = Camera(image_size=(W, H), position=(0.0, 0.0, 0.0), pan=0.0, tilt=0.0,
                      roll=0.0, f=float(max(W, H)), curvature=curvature,
                      refraction=refraction, crs=crs)
    vec = template.to_vector()
    for n, value in start.items():
        vec[INDEX[n]] = value
    template = template.with_vector(vec)

    fitter = _Fitter(gcps, template, free_names, start, prior_idx, terrain)
    use = gcps.use.copy()
    loss = "soft_l1" if robust else "linear"
    cam, method = fitter.best_start(use, loss)
    outlier = np.zeros(len(gcps), bool)
    if robust:
        cam, outlier = fitter.robust(cam, use)
        use &= ~outlier
    selection: list[dict] = []
    if free is None:
        fitter.free_before_selection = fitter.free
        cam, selection = select_free(fitter, cam, use, fixed_names)
    cam, _ = fitter.fit(cam, use, fitter.free)
    if not cam.is_one_to_one():
        raise CalibrationError(f"{gcps.source}: the fitted distortion folds inside the "
                               "frame; fix k1/k2 or add GCPs near the image corners")
    return _result(fitter, cam, use, outlier, method, loo, selection)


# ---------------------------------------------------------------------- free set
def select_free(fitter: _Fitter, cam: Camera, use, fixed=()) -> tuple[Camera, list[dict]]:
    """Choose the default free set from the data; (camera fitted with it, the record).

    From pose + f, groups of lens terms (:data:`SELECTABLE`) are offered one step at a
    time (with the groups they need, so k1 + k2 can come in together where k1 alone
    cannot fit a strong lens); each trial is fitted from ``cam`` (the start's fit).
    The criterion is each GCP's leave-one-out residual, e_i = (I - H_ii)⁻¹ r_i
    (H_ii the GCP's 2x2 block of the hat matrix J (JᵀJ)⁻¹ Jᵀ: the PRESS residual, the
    linearised leave-one-out prediction, within a few % of real refits). A step frees
    the group whose paired change of |e_i|² is most negative, and only when its mean
    is below minus one standard error of that mean (the one-standard-error rule): a
    term that does not predict held-out GCPs better, beyond the scatter of that
    estimate, stays fixed. The steps stop at the first group that fails.

    Each record entry: {"group", "terms", "freed", "loo_px" (the leave-one-out RMS
    with the group free), "loo_before_px", "se_px2", "reason"}.
    """
    n_used = int(np.count_nonzero(use))
    names = [n for n in POSE + ("f",) if n not in fixed]
    fitter.free = tuple(names)
    cur, _ = fitter.fit(fitter.reset(cam, names), use, names)
    if not fitter.valid(cur, use):  # the simple model lost the view: start from the lens
        names = list(fitter.free_before_selection)
        fitter.free = tuple(names)
        cur = cam
    e_cur = _press(fitter, cur, use, names)
    record: list[dict] = []
    offered = [g for g in SELECTABLE if n_used >= g[3] and not set(g[1]) & set(fixed)]
    while True:
        best = None
        for group in offered:
            label, terms = _with_needs(group[0], names)
            if not terms:
                continue
            trial_names = sorted(names + list(terms), key=INDEX.get)
            if 2 * n_used + len(fitter.prior_idx) - len(trial_names) < 4:
                continue
            fitter.free = tuple(trial_names)
            try:
                trial, _ = fitter.fit(fitter.reset(cam, trial_names), use, trial_names)
            except (CameraError, ValueError, np.linalg.LinAlgError):
                continue
            if not (trial.is_one_to_one() and fitter.valid(trial, use)):
                continue
            e = _press(fitter, trial, use, trial_names)
            d = e - e_cur
            se = float(np.std(d, ddof=1) / math.sqrt(len(d))) if len(d) > 1 else math.inf
            score = float(np.mean(d)) + se
            if best is None or score < best[0]:
                best = (score, label, terms, trial, trial_names, e, se)
        if best is None:
            break
        score, label, terms, trial, trial_names, e, se = best
        freed = bool(score < 0)
        before, after = math.sqrt(np.mean(e_cur)), math.sqrt(np.mean(e))
        reason = (f"leave-one-out {before:.3f} -> {after:.3f} (sigma units), "
                  + ("better by more than one standard error" if freed else
                     "not better by more than one standard error"))
        record.append({"group": label, "terms": list(terms), "freed": freed,
                       "loo_before": before, "loo_after": after, "se": se,
                       "reason": reason})
        if not freed:
            break
        names, cur, e_cur = trial_names, trial, e
    fitter.free = tuple(names)
    return cur, record


def _with_needs(label: str, names) -> tuple[str, list[str]]:
    """("k1+k2"-style label, terms) of group ``label`` with the groups it needs that
    are not in ``names`` yet."""
    groups = {g[0]: g for g in SELECTABLE}
    labels: list[str] = []
    terms: list[str] = []
    while label is not None:
        _, own, needs, _ = groups[label]
        if not set(own) <= set(names):
            terms = [t for t in own if t not in names] + terms
            labels.insert(0, label)
        label = needs
    return "+".join(labels), terms


def _press(fitter: _Fitter, cam: Camera, use, names) -> np.ndarray:
    """(n_used,) squared leave-one-out residuals |e_i|² (sigma units) of a fitted camera.

    e_i = (I - H_ii)⁻¹ r_i over the GCP's two weighted rows; H from the QR factor of
    the weighted Jacobian (GCP and prior rows).
    """
    prob = fitter.problem(cam, use, names)
    J = prob.jacobian(cam)
    r = prob.rows(np.zeros(len(prob.idx)))[:J.shape[0]]
    Q, _ = np.linalg.qr(J)
    n = int(np.count_nonzero(use))
    Qi = Q[:2 * n].reshape(n, 2, -1)
    H = np.einsum("nak,nbk->nab", Qi, Qi)
    e = np.linalg.solve(np.eye(2) - H, r[:2 * n].reshape(n, 2, 1))[..., 0]
    return np.sum(e * e, axis=1)


# ---------------------------------------------------------------------- inputs
def _initial_values(initial) -> dict[str, float]:
    if initial is None:
        return {}
    if isinstance(initial, Camera):
        return camera_values(initial)
    out = {}
    for key, value in initial.items():
        if value is None:
            continue
        if key == "position":
            out.update(zip("xyz", (float(v) for v in value), strict=True))
        elif key in INDEX:
            out[key] = float(value)
        else:
            raise GcpError(f"initial values: unknown parameter '{key}'")
    return out


def camera_values(cam: Camera) -> dict[str, float]:
    """{name: value} of a camera's parameters; fy only when its pixels are not square."""
    values = dict(zip(PARAMETER_NAMES, cam.to_vector().tolist(), strict=True))
    if cam.fy is None:
        del values["fy"]
    return values


def _prior_values(priors) -> dict[int, tuple[float, float]]:
    out: dict[int, tuple[float, float]] = {}
    for key, value in (priors or {}).items():
        if key == "position":
            x, y, z, s = (float(v) for v in value)
            items = [("x", x, s), ("y", y, s), ("z", z, s)]
        elif key in INDEX:
            v, s = (float(t) for t in value)
            items = [(key, v, s)]
        else:
            raise GcpError(f"priors: unknown parameter '{key}'")
        for name, v, s in items:
            if not s > 0:
                raise GcpError(f"priors: sigma of '{name}' must be positive, got {s}")
            out[INDEX[name]] = (v, s)
    return out


# ---------------------------------------------------------------------- fitting
class _Fitter:
    """Holds the data and the choices of one calibration; fits subsets of it."""

    def __init__(self, gcps, template, free_names, start, prior_idx, terrain):
        self.gcps, self.template, self.free = gcps, template, tuple(free_names)
        self.start, self.prior_idx, self.terrain = start, prior_idx, terrain

    def problem(self, cam: Camera, use, names, constrain_fold=False) -> _Problem:
        idx = np.array([INDEX[n] for n in names if n in self.free], int)
        g = self.gcps
        priors = {i: p for i, p in self.prior_idx.items() if i in idx}
        return _Problem(cam, idx, g.uv[use], g.xyz[use], g.sigma_px[use], priors,
                        constrain_fold)

    def fit(self, cam, use, names, loss="linear", max_nfev=None):
        """Fit ``names`` (those free) from ``cam``; (camera, cost).

        The fit runs without the fold penalty first; only when its lens folds inside
        the frame is it refitted from there with the penalty, which pulls the
        distortion back to the one-to-one limit.
        """
        new, cost = self.problem(cam, use, names).solve(loss, max_nfev)
        radial = {"k1", "k2", "k3"} & set(names) & set(self.free)
        if radial and not new.is_one_to_one():
            back = cam if cam.is_one_to_one() else new
            new, cost = self.problem(back, use, names, True).solve(loss, max_nfev)
        return _tidy(new), cost

    free_before_selection: tuple[str, ...] = ()

    def reset(self, cam: Camera, names) -> Camera:
        """``cam`` with the parameters outside ``names`` back at their start values."""
        vec, ref = cam.to_vector(), self.template.to_vector()
        for n in PARAMETER_NAMES:
            if n not in names and n != "fy":
                vec[INDEX[n]] = ref[INDEX[n]]
        return cam.with_vector(vec)

    def valid(self, cam: Camera, use) -> bool:
        _, depth = cam.project(self.gcps.xyz[use], return_depth=True)
        if not np.all(depth > 0):
            return False
        return not _under_terrain(cam, self.terrain)

    # -- the automatic start
    def pinhole_starts(self, use, sweep=None) -> list[init.Pose]:
        """Pinhole candidates: user values, Wahba (known position), DLT and P3P sweep."""
        uv, xyz = self.gcps.uv[use], self.gcps.xyz[use]
        t = self.template
        W = t.width
        s, cx, cy = self.start, t.cx, t.cy
        if "f" in s:
            fs = np.array([s["f"]])
        else:
            fov = np.radians(np.geomspace(*FOV_RANGE_DEG, FOV_STEPS))
            fs = (W / 2.0) / np.tan(fov / 2.0)
        poses: list[init.Pose] = []
        if all(n in s for n in POSE + ("f",)):  # a full start: trust it (and the DLT)
            poses.append(init.Pose(t.center, t.R, t.f, cx, cy, "initial values"))
            sweep_needed = bool(sweep)
        else:
            sweep_needed = sweep is not False
        if all(n in s for n in "xyz"):
            for f in fs:
                R = init.rotation_from_bearings(uv, xyz, t.center, f, cx, cy)
                poses.append(init.Pose(t.center, R, f, cx, cy, "known position"))
        if len(uv) >= 6 and _noncoplanar(xyz):
            sol = init.dlt(uv, xyz)
            if sol is not None:
                C, R, K = sol
                f = float(np.sqrt(abs(K[0, 0] * K[1, 1])))
                poses.append(init.Pose(C, R, f if "f" not in s else s["f"], cx, cy, "DLT"))
        rng = np.random.default_rng(0)
        triplets = init.spread_triplets(uv, 4, rng) if sweep_needed else []
        sweep = []
        for f in fs:
            b = init.bearings(uv, f, cx, cy)
            for tri in triplets:
                for C, R in init.p3p(b[list(tri)], xyz[list(tri)], samples=1000):
                    sweep.append(init.Pose(C, R, f, cx, cy, "P3P sweep"))
        if sweep:
            Cs = np.array([p.C for p in sweep])
            Rs = np.array([p.R for p in sweep])
            fv = np.array([p.f for p in sweep])
            err = init.pinhole_project(Cs, Rs, fv, cx, cy, xyz) - uv
            cost = np.nanmedian(np.where(np.isfinite(err), err, 1e6) ** 2, axis=(1, 2))
            for i in np.argsort(cost)[:8]:
                poses.append(sweep[i])
        return poses

    def camera_from_pose(self, pose: init.Pose) -> Camera:
        pan, tilt, roll = angles_from_rotation(pose.R)
        vec = self.template.to_vector()
        new = dict(zip(POSE, [*pose.C, pan, tilt, roll], strict=True))
        new["f"] = pose.f
        if "fy" in self.free:
            new["fy"] = pose.f
        for n, value in new.items():
            if n in self.free or n not in self.start:
                vec[INDEX[n]] = value
        cam = self.template.with_vector(vec)
        # a free fy is the camera's own (else with_vector would tie it to f again)
        return cam.replace(fy=cam.focal_y) if "fy" in self.free else cam

    def refine_starts(self, starts, use, loss) -> list:
        """(cost, method, camera) of each start refined in stages (pose, then + f)."""
        stages = [POSE, POSE + ("f", "fy")]
        refined = []
        for pose in starts:
            cam = self.camera_from_pose(pose)
            try:
                for names in stages:
                    cam, cost = self.fit(cam, use, names, loss, max_nfev=200)
            except (CameraError, ValueError, np.linalg.LinAlgError):
                continue
            if self.valid(cam, use):
                refined.append((cost, pose.method, cam))
        return refined

    def best_start(self, use, loss="linear") -> tuple[Camera, str]:
        """Refine all candidates in stages; the lowest-cost valid one, with its method."""
        starts = self.pinhole_starts(use)
        refined = self.refine_starts(starts, use, loss)
        if not refined and starts and starts[0].method == "initial values":
            # the given start was rejected (GCPs behind it, under the terrain): search
            refined = self.refine_starts(self.pinhole_starts(use, sweep=True)[1:], use, loss)
        if not refined:
            raise CalibrationError(f"{self.gcps.source}: no camera found that sees all GCPs "
                                   "in front of it (check the GCPs, or give initial "
                                   "values of the position and f)", input="initial")
        refined.sort(key=lambda t: t[0])
        best = None
        for cost, method, cam in refined[:3]:
            cam, cost = self.fit(cam, use, self.free, loss, max_nfev=2000)
            if self.valid(cam, use) and (best is None or cost < best[0]):
                best = (cost, method, cam)
        if best is None:
            raise CalibrationError(f"{self.gcps.source}: the adjustment left GCPs behind the "
                                   "camera or the camera under the terrain")
        return best[2], best[1]

    def robust(self, cam, use) -> tuple[Camera, np.ndarray]:
        """Flag outlier GCPs one at a time (data snooping) after a soft-L1 fit.

        From the soft-L1 solution, refit plainly on the inliers, estimate sigma0 from
        them, and flag the worst GCP when |r_i| / (sigma_px_i sigma0) exceeds
        sqrt(2 ln(n / alpha)) (the Rayleigh law of a 2-D normal residual's length with a
        Bonferroni correction over the n GCPs, alpha = OUTLIER_ALPHA); repeat.
        """
        outlier = np.zeros(len(self.gcps), bool)
        cam, _ = self.fit(cam, use, self.free, "soft_l1")
        g = self.gcps
        while True:
            inl = use & ~outlier
            n = int(np.count_nonzero(inl))
            cam, cost = self.fit(cam, inl, self.free)
            redundancy = 2 * n + len(self.prior_idx) - len(self.free)
            if redundancy < 4 or n - 1 < max(3, (len(self.free) + 1) / 2):
                break
            sigma0 = math.sqrt(cost / redundancy)
            r = np.linalg.norm((cam.project(g.xyz) - g.uv) / g.sigma_px[:, None], axis=1)
            r = np.where(inl, r / sigma0, -np.inf)
            worst = int(np.argmax(r))
            if r[worst] <= math.sqrt(2.0 * math.log(n / OUTLIER_ALPHA)):
                break
            outlier[worst] = True
        if np.count_nonzero(use & ~outlier) < np.count_nonzero(use) / 2:
            raise CalibrationError(f"{g.source}: the robust fit rejects more than half the "
                                   "GCPs; the data do not fit one camera")
        return cam, outlier


def _tidy(cam: Camera) -> Camera:
    """Pan in [0, 360), roll in (-180, 180]."""
    roll = (cam.roll + 180.0) % 360.0 - 180.0
    return cam.replace(pan=cam.pan % 360.0, roll=roll if roll != -180.0 else 180.0)


def _noncoplanar(xyz) -> bool:
    p = np.asarray(xyz, float)
    s = np.linalg.svd(p - p.mean(0), compute_uv=False)
    return bool(s[0] > 0 and s[2] / s[0] > 0.01)


def _under_terrain(cam: Camera, terrain) -> bool:
    """True when the camera is far (tolerance) under the lowest terrain around it."""
    if terrain is None:
        return False
    r = UNDERGROUND_RADIUS_M
    g = np.linspace(-r, r, 11)
    dx, dy = np.meshgrid(g, g)
    h = np.asarray(terrain.height_at(cam.center[0] + dx.ravel(), cam.center[1] + dy.ravel()),
                   dtype=float)
    h = h[np.isfinite(h)]
    return bool(len(h) and cam.center[2] < h.min() - UNDERGROUND_TOLERANCE_M)


# ---------------------------------------------------------------------- diagnostics
def residuals_m(cam: Camera, uv, xyz) -> np.ndarray:
    """(n,) metres between each GCP and the point at its range on its pixel's ray.

    Computed in the camera's apparent space (curvature applied to the GCP), so it is
    the error across the line of sight at the GCP's distance.
    """
    app = np.column_stack([xyz[:, 0], xyz[:, 1], cam.apparent_height(xyz)])
    rel = app - cam.center
    rng = np.linalg.norm(rel, axis=1)
    return np.linalg.norm(cam.center + rng[:, None] * cam.rays(uv) - app, axis=1)


def _rms(r) -> float | None:
    r = np.asarray(r)
    return float(np.sqrt(np.mean(np.sum(r * r, axis=-1)))) if len(r) else None


def _result(fitter: _Fitter, cam: Camera, use, outlier, method, loo,
            selection=()) -> CalibrationResult:
    g = fitter.gcps
    free = fitter.free
    warnings: list[str] = []
    prob = fitter.problem(cam, use, free, constrain_fold=True)
    J = prob.jacobian(cam)
    rows = prob.rows(np.zeros(len(free)))[:J.shape[0]]
    redundancy = J.shape[0] - len(free)
    ssr = float(rows @ rows)
    sigma0 = math.sqrt(ssr / redundancy) if redundancy > 0 else math.nan
    try:
        cov = np.linalg.inv(J.T @ J) * (sigma0 ** 2)
    except np.linalg.LinAlgError:
        cov = np.full((len(free), len(free)), np.nan)
        warnings.append("the normal matrix is singular: some free parameters are not "
                        "determined by these GCPs (fix them)")
    if redundancy <= 0:
        warnings.append(f"no redundancy ({J.shape[0]} observations for {len(free)} free "
                        "parameters): uncertainties cannot be estimated; add GCPs")
    elif redundancy < 6:
        warnings.append(f"few GCPs: redundancy {redundancy}; residuals and sigmas are "
                        "weak guides to the true accuracy")
    sig = np.sqrt(np.abs(np.diag(cov)))
    sigma = {n: float(s) for n, s in zip(free, sig, strict=True)}
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sig, sig)
    for i in range(len(free)):
        for j in range(i + 1, len(free)):
            if abs(corr[i, j]) > CORRELATION_WARNING:
                warnings.append(f"{free[i]} and {free[j]} are strongly correlated "
                                f"(rho = {corr[i, j]:+.3f}): the GCPs hardly separate them")
    warnings += _spread_warnings(g.subset(use), cam)
    if prob.constrain_fold and prob.fold_row(cam)[0] > 0:
        warnings.append("the distortion is held at the one-to-one limit of the frame")

    ground = _ground(cam, fitter.terrain)
    if ground is not None and ground.doubtful:
        warnings.append(ground.warning())
    res_px = cam.project(g.xyz) - g.uv
    res_m = residuals_m(cam, g.uv, g.xyz)
    check = ~g.use
    loo_rmse = _leave_one_out(fitter, cam, use) if loo else None
    rmse = _rms(res_px[use])
    check_rmse = _rms(res_px[check]) if check.any() else None
    record = {
        "rmse_px": rmse, "check_rmse_px": check_rmse, "loo_rmse_px": loo_rmse,
        "sigma0": sigma0, "redundancy": redundancy, "start": method,
        "n_used": int(np.count_nonzero(use)), "n_check": int(np.count_nonzero(check)),
        "gcps": [{"id": str(i), "residual_px": [float(a), float(b)],
                  "residual_m": float(m), "used": bool(u), "outlier": bool(o),
                  "check": bool(c)}
                 for i, (a, b), m, u, o, c in zip(g.ids, res_px, res_m, use, outlier, check,
                                                   strict=True)],
        "free": _group_label(free), "sigma": sigma, "covariance": cov.tolist(),
        "covariance_params": list(free), "warnings": warnings,
        "selection": list(selection),
    }
    if ground is not None:
        record["ground"] = ground.to_dict()
    return CalibrationResult(camera=cam.replace(calibration=record), gcps=g.with_use(use),
                             residuals_px=res_px, residuals_m=res_m, outlier=outlier,
                             check=check, free=free, covariance=cov, sigma=sigma,
                             sigma0=sigma0, rmse_px=rmse, check_rmse_px=check_rmse,
                             loo_rmse_px=loo_rmse, redundancy=redundancy,
                             start_method=method, warnings=warnings)


def _ground(cam: Camera, terrain):
    """The DEM surface at the camera (terrain.GroundAtCamera) when the terrain is a DEM
    grid or sampler, else None."""
    from .terrain import camera_ground

    return camera_ground(terrain, cam) if terrain is not None else None


def _spread_warnings(used: GcpTable, cam: Camera) -> list[str]:
    out = []
    W, H = cam.image_size
    from scipy.spatial import ConvexHull, QhullError

    try:
        area = ConvexHull(used.uv).volume / (W * H)
    except (QhullError, ValueError):
        area = 0.0
    if area < 0.15:
        out.append(f"the GCPs cover only {100 * area:.0f} % of the frame (convex hull): "
                   "the lens parameters and the fit away from them are poorly constrained")
    if spread_ratio(used.xyz) < 0.05:
        out.append("the GCPs lie close to one line in the world")
    depth = np.linalg.norm(used.xyz - cam.center, axis=1)
    if len(depth) and depth.max() < 1.2 * depth.min():
        out.append("the GCPs are all at about the same distance: f and the distance to "
                   "them are hard to separate")
    return out


def _leave_one_out(fitter: _Fitter, cam: Camera, use) -> float | None:
    """RMS of each used GCP's residual when the camera is fitted without it."""
    idx = np.nonzero(use)[0]
    try:
        check_geometry(fitter.gcps.subset(np.setdiff1d(idx, idx[:1])), len(fitter.free),
                       len(fitter.prior_idx))
    except GcpError:
        return None
    g = fitter.gcps
    preds = []
    for i in idx:
        sub = use.copy()
        sub[i] = False
        c, _ = fitter.fit(cam, sub, fitter.free, max_nfev=200)
        preds.append(c.project(g.xyz[i:i + 1])[0] - g.uv[i])
    return _rms(np.array(preds))
