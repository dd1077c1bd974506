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
one with the lowest cost wins among those that put every GCP in front of the camera.
With a DEM the cost holds one more row, a soft one-sided prior that keeps the camera from
standing far under the DEM's surface, "far" measured by that surface's own uncertainty
at the camera (:class:`_Ground`); it weighs candidates and the final adjustment alike and
never rejects a camera.

The distortion is kept one-to-one over the frame by a penalty row that grows when the
radial function's maximum r·s(r) (at the fold radius) comes within 1 % of the frame's
farthest corner.

Uncertainty: cov = sigma0² (JᵀJ)⁻¹ over the free parameters, J the Jacobian of the
weighted rows (GCPs, priors, and the terrain prior's row where it acts) in the
parameters' own units, sigma0² = weighted sum of squared residuals / redundancy
(redundancy = rows - free parameters). After the default free-set selection, the lens
groups it kept fixed join the covariance as a model average (:func:`_covariance`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from . import initial as init
from .camera import DEFAULT_REFRACTION, PARAMETER_NAMES, Camera, angles_from_rotation
from .errors import CalibrationError, CameraError, GcpError
from .gcps import GcpTable, check_geometry, check_in_frame, independent_rows, spread_ratio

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
#: are offered: (label, terms, the group it needs free first, the fewest used GCPs for it
#: to be offered, the narrowest horizontal field of view (deg) for it to be offered, and
#: how many standard errors its leave-one-out gain must reach); the data then decide
#: (see select_free). k1 is freed unless it loses more than one standard error (most
#: lenses have radial distortion, and one GCP whose leave-one-out jumps cannot drop it
#: alone). The principal point is offered only where it can be told from pan
#: and tilt (wide enough lenses, enough GCPs); k2 must gain one standard error (the
#: one-standard-error rule: a higher-order term whose gain is within the noise of the
#: leave-one-out estimate stays fixed, see select_free); k3 and p1/p2, rarely needed and
#: the worst to extrapolate, must show a clear gain (two).
SELECTABLE = (("k1", ("k1",), None, 6, 0.0, -1.0), ("k2", ("k2",), "k1", 8, 0.0, 1.0),
              ("principal_point", ("cx", "cy"), None, PRINCIPAL_POINT_MIN_GCPS,
               PRINCIPAL_POINT_MIN_FOV_DEG, 0.0),
              ("k3", ("k3",), "k2", 20, 0.0, 2.0), ("tangential", ("p1", "p2"), "k1", 20, 0.0, 2.0))
#: up to this many used GCPs, k1 is free under a normal prior about its start value,
#: and k2 (with k1) under one of K2_PRIOR_SIGMA, rather than chosen by leave-one-out
#: (see select_free and _under_prior); k1's sigma is K1_PRIOR_CORNER / r_c², r_c the
#: frame's corner radius (normalized): the prior is on k1's share of the radial
#: distortion at the corner (a lens sheet's "distortion %"), 5 %, whatever the focal length
LENS_PRIOR_MAX_GCPS = 15
K1_PRIOR_CORNER = 0.05
K2_PRIOR_SIGMA = 0.03
#: the surface's uncertainty at a camera is never taken below this (m): the DEM's own
#: height error, a camera on a mast
GROUND_SIGMA_MIN_M = 2.0
#: spacing (m) of the 3x3 relief sample of a terrain that is no grid (an analytic height_at)
GROUND_SAMPLE_M = 25.0
#: the DEM window cached around a camera by the terrain prior, cells each way
GROUND_WINDOW_CELLS = 24
#: false-alarm rate of the test that a user's free set leaves a needed lens group at
#: its default (see _fixed_lens_warnings)
FIXED_LENS_ALPHA = 0.01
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


def fold_penalty(cam: Camera) -> float:
    """The penalty row (sigma units) that keeps ``cam``'s distortion one-to-one over its
    frame: 0 while the radial function's maximum r·s(r) (at the fold radius) lies beyond
    the frame's farthest corner by FOLD_MARGIN, else FOLD_WEIGHT times the gap."""
    rf = cam.fold_radius
    if not math.isfinite(rf):
        return 0.0
    reach = rf * (1.0 + rf * rf * (cam.k1 + rf * rf * (cam.k2 + rf * rf * cam.k3)))
    return FOLD_WEIGHT * max((1.0 + FOLD_MARGIN) * cam.frame_radius() - reach, 0.0)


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
    covariance : (k, k) in metres, degrees, pixels, unitless (PARAMETER_NAMES units),
        over ``free`` then ``held``.
    sigma : standard deviation of each free (and held) parameter.
    sigma0 : a-posteriori standard deviation of unit weight (1 = sigma_px right).
    rmse_px, check_rmse_px, loo_rmse_px : root mean square of |r| in pixels over the
        fitted GCPs, the check points (None if none), and the leave-one-out predictions
        (None when not computed): the leave-one-out figure is the headline one, what a
        new point picked in the photo can expect (the RMSE flatters the fit).
    loo_residuals_px : (n, 2) each fitted GCP's residual when the camera is fitted
        without it (NaN for the others, or all NaN when not computed).
    warnings : human-readable warnings.
    held : lens terms the free-set selection kept at their defaults; they follow the
        free ones in ``covariance`` and ``sigma`` (see :func:`_covariance`).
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
    loo_residuals_px: np.ndarray | None = None
    held: tuple[str, ...] = ()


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
                 priors: dict[int, tuple[float, float]], constrain_fold: bool,
                 ground: _Ground | None = None):
        self.base = base
        self.ground = ground
        # the surface's uncertainty is taken once, at the start camera of the solve
        self.ground_sigma = ground.at(base.center)[1] if ground is not None else math.nan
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
        return np.array([fold_penalty(cam)])

    def ground_row(self, cam: Camera) -> np.ndarray:
        if self.ground is None:
            return np.zeros(0)
        return np.array([self.ground.row(cam.center, self.ground_sigma)])

    def rows(self, p) -> np.ndarray:
        v = self.vector(p)
        try:
            cam = self.base.with_vector(v)
        except CameraError:  # f <= 0: far from any solution
            n = (2 * len(self.uv) + len(self.priors) + int(self.constrain_fold)
                 + int(self.ground is not None))
            return np.full(n, BEHIND_RESIDUAL)
        return np.concatenate([self.gcp_rows(cam), self.prior_rows(v), self.fold_row(cam),
                               self.ground_row(cam)])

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

    def linearised(self, cam: Camera) -> tuple[np.ndarray, np.ndarray]:
        """(J, r) at ``cam``: the rows the covariance is made of and their central-
        difference Jacobian in parameter units.

        The rows: the GCPs', the priors' and, where it acts at ``cam`` (the camera
        deeper under the surface than its uncertainty), the terrain prior's; there it is
        a normal prior on the depth like any other. (A one-sided row at zero holds no
        information; the fold row is a limit, not an observation.)
        """
        acts = self.ground is not None and self.ground_row(cam)[0] > 0
        base = _Problem(cam, self.idx, self.uv, self.xyz, 1.0 / self.w[::2], self.priors,
                        False, self.ground if acts else None)
        base.ground_sigma = self.ground_sigma
        cols = []
        for j in range(len(self.idx)):
            h = np.zeros(len(self.idx))
            h[j] = 1e-4
            cols.append((base.rows(h) - base.rows(-h)) / (2e-4 * base.scale[j]))
        r = base.rows(np.zeros(len(self.idx)))
        return (np.column_stack(cols) if cols else np.zeros((len(r), 0))), r


# ---------------------------------------------------------------------- public entry
def calibrate(gcps: GcpTable, image_size, *, free=None, fixed=None,
              initial: Mapping | Camera | None = None, priors: Mapping | None = None,
              robust: bool = False, terrain=None, curvature: bool = True,
              refraction: float = DEFAULT_REFRACTION, crs: str | None = None,
              loo: bool = True, min_gain_se: float | None = None,
              user_free: bool = True) -> CalibrationResult:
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
    terrain : a DEM (:class:`~glmono.terrain.Terrain`, :class:`~glmono.dem.DemSampler`
        or any object with ``height_at(x, y)``): a soft one-sided prior keeps the camera
        from standing far under its surface (see :class:`_Ground`); it never rejects a
        camera, and ``calibration.terrain_prior`` records whether it acted.
    curvature, refraction : Earth curvature and refraction in the projection.
    crs : the world CRS recorded in the camera.
    loo : compute the leave-one-out RMSE (one refit per used GCP).
    min_gain_se : the default selection frees a lens group only when its leave-one-out
        gain reaches at least this many standard errors (None: each group's own margin,
        :data:`SELECTABLE`; see :func:`select_free`).
    user_free : ``free`` is the user's choice: a lens group it leaves at its default that
        the GCPs reject is named in a warning (:func:`_fixed_lens_warnings`). False for
        a free set a caller picks itself (glmono.register's fallback): the advice is
        about a choice the user never made.
    """
    W, H = (int(s) for s in image_size)
    check_in_frame(gcps, (W, H))
    if not np.all(np.isfinite(gcps.xyz)):
        bad = gcps.ids[~np.all(np.isfinite(gcps.xyz), axis=1)]
        raise GcpError(f"{gcps.source}: GCP(s) {', '.join(bad)} have no z (give a DEM)")
    start = _initial_values(initial)
    prior_idx = _prior_values(priors)
    free_names = expand_names(free) if free is not None else \
        default_free(int(np.count_nonzero(independent_rows(gcps))))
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
        # relief matches overlap (GcpTable.patch_px): the choice, a leave-one-out that
        # takes each GCP as independent, sees one per patch cell; all are then fitted
        # (chosen on all 165 of the Finse webcam's, it freed cx, cy, k1, k2, k3 where
        # the ~40 independent ones free k1, k2)
        cam, selection = select_free(fitter, cam, use & independent_rows(gcps, use),
                                     fixed_names, min_gain_se)
    cam, _ = fitter.fit(cam, use, fitter.free)
    if not cam.is_one_to_one():
        raise CalibrationError(f"{gcps.source}: the fitted distortion folds inside the "
                               "frame; fix k1/k2 or add GCPs near the image corners")
    return _result(fitter, cam, use, outlier, method, loo, selection,
                   user_free=free is not None and user_free, fixed=fixed_names)


# ---------------------------------------------------------------------- free set
def select_free(fitter: _Fitter, cam: Camera, use, fixed=(),
                min_gain_se: float | None = None) -> tuple[Camera, list[dict]]:
    """Choose the default free set from the data; (camera fitted with it, the record).

    From pose + f (those of them in the start's free set), groups of lens terms
    (:data:`SELECTABLE`) are offered one step at a time, with the groups they need when
    those bring no gain on their own (k1 + k2 come in together where k1 alone cannot fit
    a strong lens without folding, or fits it so badly that its leave-one-out grows).
    Each trial is fitted from the last step's camera or from ``cam`` (the start's fit),
    whichever fits the trial's GCPs better to begin with.

    The criterion is each GCP's leave-one-out residual, e_i = (I - H_ii)⁻¹ r_i
    (H_ii the GCP's 2x2 block of the hat matrix J (JᵀJ)⁻¹ Jᵀ: the PRESS residual, the
    linearised leave-one-out prediction, within a few % of real refits). A step frees
    the group that lowers the mean of |e_i|² most (less one standard error of that
    mean for k1), and only when it lowers it (the principal point), lowers it by more
    than one standard error (k2) or by more than two (k3, p1/p2), or, for k1, does not
    raise it by more than one standard error: a term that does not predict held-out
    GCPs better stays fixed, and k1 is dropped only on a clear loss. The steps stop at
    the first group that fails. (k1's margin: on ~10 GCPs the selection dropped k1 in
    single folds whose held-out GCP lay where the distortion is extrapolated: the
    photochrom stand-in's seed 9, tests/field_scenes.photochrom_summit, had one fold
    12.7 px off with pose + f against 1.9 px with k1, a whole-pipeline leave-one-out of
    5.04 px against 3.30 px with the margin and 3.60 px for a plain pinhole + k1, k2
    fit; over seeds 0-9 of the four stand-ins, benchmarks/bench_field_seeds.py, 7
    scenes rather than 8 of 40 end more than 0.5 % above that plain fit, the worst
    1.35 rather than 1.40 times it. A single GCP whose leave-one-out jumps adds as
    much to the standard error as to the mean, so it cannot drop k1 alone.) (k2 without the
    standard error: on a near-horizontal view with 11-12 GCPs in a band of the frame
    (tests/field_scenes.tidewater) its gains are a few % of the leave-one-out, within
    the estimate's noise, and in each fold where it was freed the held-out GCP came out
    worse than with k1 alone: a whole-pipeline leave-one-out of 3.49 px against 3.44 px
    with the rule and 3.45 px for a plain pinhole + k1, k2 fit. On Finse k2 gains 3.4
    standard errors. The one-standard-error rule for the principal point makes it flip
    from fold to fold on real photos: on Finse it gives a whole-pipeline leave-one-out
    of 4.44 px against 4.24 px without it and 4.28 px for the plain fit.)

    ``min_gain_se`` raises every group's margin to at least that many standard errors
    (each group freed only on a gain beyond it): for GCPs whose paired changes
    understate the noise (the web app's automatic GCPs, dense matches whose errors are
    not independent), where a principal point was freed on a gain of 0.088 +- 0.106.

    On up to LENS_PRIOR_MAX_GCPS used GCPs the radial terms are freed under normal priors
    about their starts whatever their steps decided (see _under_prior): k1 (from 6 GCPs,
    :func:`k1_prior_sigma`; not when ``min_gain_se`` asks for caution), then k2 (from 8,
    K2_PRIOR_SIGMA). There the leave-one-out choice flipped from fold to fold and held a
    term at 0 in the folds whose held-out GCP needed it: k2 on the stand-in camera high
    above its GCPs (true k2 0.02: a whole-pipeline leave-one-out up to 1.23 times the
    plain fit's, worse than k1 alone or k1 + k2 in every fold); k1 on the time-lapse
    camera with 7 GCPs a fold and in single folds of the photochrom and near-horizontal
    stand-ins (a held-out GCP 19.3 px off with pose + f, 14.5 px with k1; README,
    "Calibration").

    The groups the last step tried and kept fixed are left in ``fitter.held`` (they
    enter the covariance, see :func:`_covariance`).

    Each record entry: {"group", "terms", "freed", "loo_before", "loo_after" (the
    leave-one-out RMS without and with the group, sigma units), "se" (standard error of
    the mean paired change, sigma units²), "reason"}.
    """
    n_used = int(np.count_nonzero(use))
    start_free = fitter.free
    names = [n for n in fitter.free if n in POSE + ("f",) and n not in fixed]
    fitter.free = tuple(names)
    cur, _ = fitter.fit(fitter.reset(cam, names), use, names)
    if not fitter.valid(cur, use):  # the simple model lost the view: start from the lens
        names = list(start_free)
        fitter.free = tuple(names)
        cur = cam
    e_cur = _press(fitter, cur, use, names)
    record: list[dict] = []
    offered = [g for g in SELECTABLE if n_used >= g[3] and not set(g[1]) & set(fixed)]
    while True:
        best, failed, tried = None, set(), []
        for group in offered:
            label, terms = _with_needs(group[0], names)
            if not terms or (len(terms) > len(group[1]) and group[2] not in failed):
                continue  # nothing new, or it needs a group that fits on its own first
            if math.degrees(2.0 * math.atan(cur.width / (2.0 * cur.f))) < group[4]:
                continue
            failed.add(group[0])
            trial_names = sorted(names + list(terms), key=INDEX.get)
            if 2 * n_used + len(fitter.prior_idx) - len(trial_names) < 4:
                continue
            fitter.free = tuple(trial_names)
            try:
                trial, _ = fitter.fit(fitter.nearer(cur, fitter.reset(cam, trial_names), use,
                                                    trial_names), use, trial_names)
            except (CameraError, ValueError, np.linalg.LinAlgError):
                continue
            if not (trial.is_one_to_one() and fitter.valid(trial, use)):
                continue
            tried.append(tuple(terms))
            e = _press(fitter, trial, use, trial_names)
            d = e - e_cur
            se = float(np.std(d, ddof=1) / math.sqrt(len(d))) if len(d) > 1 else math.inf
            z = group[5] if min_gain_se is None else max(group[5], min_gain_se)
            score = float(np.mean(d)) + z * se
            if max(score, float(np.mean(d))) < 0:  # a gain on its own (k1's margin
                failed.discard(group[0])  # is none): the groups needing it wait for it
            if best is None or score < best[0]:
                best = (score, label, terms, trial, trial_names, e, se, z)
        if best is None:
            break
        score, label, terms, trial, trial_names, e, se, z = best
        freed = bool(score < 0)
        before, after = math.sqrt(np.mean(e_cur)), math.sqrt(np.mean(e))
        need = (f"below {-z:+g} standard error{'s' if abs(z) != 1 else ''}" if z
                else "below 0")
        reason = (f"leave-one-out {before:.3f} -> {after:.3f} (sigma units); mean paired "
                  f"change {score - z * se:+.3f} +- {se:.3f}, {'' if freed else 'not '}"
                  f"{need}")
        record.append({"group": label, "terms": list(terms), "freed": freed,
                       "loo_before": before, "loo_after": after,
                       "se": se if math.isfinite(se) else None,
                       "reason": reason})
        if not freed:
            break
        names, cur, e_cur = trial_names, trial, e
    fitter.free = tuple(names)
    if "k1" not in names and n_used <= LENS_PRIOR_MAX_GCPS and min_gain_se is None:
        cur, names, e_cur, entry = _under_prior(fitter, cur, use, names, e_cur, fixed, "k1",
                                                k1_prior_sigma(cur))
        record += entry
    if "k1" in names and n_used <= LENS_PRIOR_MAX_GCPS:
        cur, names, e_cur, entry = _under_prior(fitter, cur, use, names, e_cur, fixed, "k2",
                                                K2_PRIOR_SIGMA)
        record += entry
    # the groups the last round tried and kept fixed: the data cannot tell them from
    # their defaults, so they stay in the covariance (see _covariance)
    fitter.held = tuple(g for g in tried if not set(g) & set(names))
    return cur, record


def k1_prior_sigma(cam: Camera) -> float:
    """The sigma of k1's prior on few GCPs (see LENS_PRIOR_MAX_GCPS): K1_PRIOR_CORNER /
    r_c², r_c the frame's corner radius in normalized units (0.1 for r_c 0.71, a 1600 x
    1200 frame with f 1400 px; a 16° lens, r_c 0.19, gets 1.4: hardly a prior)."""
    return K1_PRIOR_CORNER / cam.frame_radius() ** 2


def _under_prior(fitter: _Fitter, cam: Camera, use, names, e_cur, fixed, term: str,
                 sigma: float):
    """Lens term ``term`` freed under a normal prior (its start value, ``sigma``) on few
    GCPs: (camera, free names, its squared leave-one-out residuals, record entries);
    unchanged where the term is fixed, has a prior already, its group needs more GCPs
    (SELECTABLE) or the fit loses the view.

    On up to LENS_PRIOR_MAX_GCPS GCPs the leave-one-out choice of a radial term is
    noisier than what the term is worth: it flips from fold to fold, and the folds that
    leave it at 0 are those whose held-out GCP (near a corner, or where the others do
    not reach) would have shown it. A prior gives the compromise between the model
    without the term and with it freely, continuously, by how well the GCPs determine
    it (the prior's weight against the data's). (Exact-refit leave-one-out scores are
    within 0.1 % of the linearised ones there: choosing by them changes nothing.) Over
    seeds 0-9 of the four stand-ins (benchmarks/bench_field_seeds.py), see the README's
    "Calibration"."""
    i = INDEX[term]
    fewest = next(g[3] for g in SELECTABLE if g[0] == term)
    if term in fixed or i in fitter.prior_idx or np.count_nonzero(use) < fewest:
        return cam, names, e_cur, []
    saved = fitter.prior_idx
    fitter.prior_idx = {**saved, i: (float(fitter.template.to_vector()[i]), sigma)}
    trial_names = sorted(set(names) | {term}, key=INDEX.get)
    fitter.free = tuple(trial_names)
    trial, _ = fitter.fit(cam, use, trial_names)
    if not (trial.is_one_to_one() and fitter.valid(trial, use)):
        fitter.prior_idx, fitter.free = saved, tuple(names)
        return cam, names, e_cur, []
    fitter.lens_prior += (term,)
    e = _press(fitter, trial, use, trial_names)
    before, after = math.sqrt(np.mean(e_cur)), math.sqrt(np.mean(e))
    reason = (f"{'kept free' if term in names else 'freed'} under a prior of sigma "
              f"{sigma:g} about its start (at most "
              f"{LENS_PRIOR_MAX_GCPS} GCPs: too few to choose it by leave-one-out); "
              f"leave-one-out {before:.3f} -> {after:.3f} (sigma units)")
    return trial, trial_names, e, [{"group": term, "terms": [term], "freed": True,
                                    "loo_before": before, "loo_after": after, "se": None,
                                    "reason": reason}]


def _with_needs(label: str, names) -> tuple[str, list[str]]:
    """("k1+k2"-style label, terms) of group ``label`` with the groups it needs that
    are not in ``names`` yet."""
    groups = {g[0]: g for g in SELECTABLE}
    labels: list[str] = []
    terms: list[str] = []
    while label is not None:
        own, needs = groups[label][1:3]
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
    J, r = fitter.problem(cam, use, names).linearised(cam)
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
        self.ground = _Ground(terrain) if terrain is not None else None
        #: groups of lens terms the free-set selection tried last and kept fixed; they
        #: are in the covariance (see _covariance)
        self.held: tuple[tuple[str, ...], ...] = ()
        #: lens terms the free-set selection freed under a prior of its own (not the
        #: user's); averaged in the covariance with the model without it
        self.lens_prior: tuple[str, ...] = ()

    def problem(self, cam: Camera, use, names, constrain_fold=False,
                only_free=True) -> _Problem:
        """The problem of ``names`` (those free, unless ``only_free`` is False)."""
        idx = np.array([INDEX[n] for n in names if n in self.free or not only_free], int)
        g = self.gcps
        priors = {i: p for i, p in self.prior_idx.items() if i in idx}
        return _Problem(cam, idx, g.uv[use], g.xyz[use], g.sigma_px[use], priors,
                        constrain_fold, self.ground)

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

    def reset(self, cam: Camera, names) -> Camera:
        """``cam`` with the parameters outside ``names`` back at their start values."""
        vec, ref = cam.to_vector(), self.template.to_vector()
        for n in PARAMETER_NAMES:
            if n not in names and n != "fy":
                vec[INDEX[n]] = ref[INDEX[n]]
        return cam.with_vector(vec)

    def nearer(self, a: Camera, b: Camera, use, names) -> Camera:
        """Of two starts, the one with the lower cost for ``names`` (before fitting)."""
        probs = [self.problem(c, use, names) for c in (a, b)]
        cost = [float(np.sum(p.rows(np.zeros(len(p.idx))) ** 2)) for p in probs]
        return a if cost[0] <= cost[1] else b

    def valid(self, cam: Camera, use) -> bool:
        """Every used GCP in front of the camera (the terrain only weighs, see _Ground)."""
        _, depth = cam.project(self.gcps.xyz[use], return_depth=True)
        return bool(np.all(depth > 0))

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
            # the given start was rejected (GCPs behind it): search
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
                                   "camera")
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
            # beside relief matches (GcpTable.patch_px) sigma0 is theirs: a point measured
            # by hand is judged at no less than its own sigma_px (on the Finse webcam,
            # sigma0 0.25 of the matches' pessimistic sigma_px flagged a surveyed GCP 1.9 px
            # off as an outlier, 7.5 of that: the point a user adds where the
            # registration is off would be dropped for being off)
            relief = g.patches > 0
            scale = np.where(relief, sigma0, max(sigma0, 1.0)) if relief.any() else sigma0
            r = np.linalg.norm((cam.project(g.xyz) - g.uv) / g.sigma_px[:, None], axis=1)
            r = np.where(inl, r / scale, -np.inf)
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


class _Ground:
    """The terrain as a soft, one-sided prior on the camera's height.

    At a camera position C: the surface s(C) and its own uncertainty there, sigma_s =
    max(half the relief of the 3x3 cell centres around C (:func:`glmono.terrain.
    ground_at_camera`: a coarse DEM's summit cell can stand tens of metres above the
    real viewpoint, a DSM roof a metre or two), GROUND_SIGMA_MIN_M). The camera's depth
    under the surface b = s(C) - z_C enters as one row, max(0, b - sigma_s) / sigma_s:
    nothing while the camera is above the surface or under it by no more than the
    surface's own uncertainty, then a normal prior of that scale. No camera is ever
    rejected for it; the data can overrule it (and :func:`calibrate` then warns).

    A terrain that is no grid (only ``height_at``) gets its relief from a 3x3 sample
    GROUND_SAMPLE_M apart.
    """

    def __init__(self, terrain):
        self.terrain = terrain
        self._window = None  # (Terrain or None, x, y, reach) around the last camera
        self._surface: dict = {}  # surface() of the last (x, y) asked for

    def _grid(self, x: float, y: float):
        """A Terrain grid holding (x, y) (a cached window of a DemSampler), or None."""
        from .dem import DemSampler
        from .terrain import Terrain

        t = self.terrain
        if isinstance(t, Terrain):
            return t
        if not isinstance(t, DemSampler):
            return None
        w = self._window
        if w is None or max(abs(x - w[1]), abs(y - w[2])) > w[3]:
            grid = t.window_at(x, y, GROUND_WINDOW_CELLS)
            # reused while the camera stays this far from where it was read (an empty
            # window too: no data there)
            reach = (GROUND_WINDOW_CELLS - 4) * (max(grid.dx, grid.dy) if grid else
                                                 max(t.cell_size))
            self._window = w = (grid, x, y, reach)
        return w[0]

    def surface(self, C) -> float:
        """The surface height (m) at C's (x, y); NaN off the DEM. The last one is kept
        (a fit with the position held, or the numerical Jacobian's steps in the other
        parameters, ask for it at the same place every time)."""
        x, y = float(C[0]), float(C[1])
        if (x, y) in self._surface:
            return self._surface[(x, y)]
        grid = self._grid(x, y)
        if grid is None and self._window is not None:  # a DEM with no data there
            s = math.nan
        else:
            src = grid if grid is not None else self.terrain
            s = float(np.asarray(src.height_at(np.array([x]), np.array([y])), float)[0])
        self._surface = {(x, y): s}
        return s

    def at(self, C) -> tuple[float, float]:
        """(surface, sigma_s) in metres at C; (NaN, NaN) off the DEM."""
        from .ground import ground_at_camera

        x, y = float(C[0]), float(C[1])
        grid = self._grid(x, y)
        if grid is not None:
            g = ground_at_camera(grid, (x, y, float(C[2])))
            surface, sigma = g.surface, g.uncertainty
        else:
            d = GROUND_SAMPLE_M * np.array([-1.0, 0.0, 1.0])
            gx, gy = np.meshgrid(x + d, y + d)
            h = np.asarray(self.terrain.height_at(gx.ravel(), gy.ravel()), float)
            surface = float(h[4])
            h = h[np.isfinite(h)]
            sigma = 0.5 * float(np.ptp(h)) if len(h) else math.nan
        if not math.isfinite(surface):
            return math.nan, math.nan
        return surface, max(sigma if math.isfinite(sigma) else 0.0, GROUND_SIGMA_MIN_M)

    def row(self, C, sigma: float) -> float:
        """The prior's weighted row at C with the surface uncertainty ``sigma``."""
        s = self.surface(C)
        if not (math.isfinite(s) and math.isfinite(sigma)):
            return 0.0
        return max(0.0, s - float(C[2]) - sigma) / sigma

    def report(self, cam: Camera) -> dict:
        """calibration.terrain_prior: the surface (m), its sigma (m), the camera's depth
        under it (m, negative above), whether the prior acts (depth beyond sigma)."""
        surface, sigma = self.at(cam.center)
        if not math.isfinite(surface):
            return {"on_dem": False, "active": False}
        under = surface - float(cam.center[2])
        return {"on_dem": True, "surface_m": surface, "sigma_m": sigma, "under_m": under,
                "active": bool(under > sigma)}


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


def _result(fitter: _Fitter, cam: Camera, use, outlier, method, loo, selection=(),
            user_free=False, fixed=()) -> CalibrationResult:
    g = fitter.gcps
    free = fitter.free
    warnings: list[str] = []
    prob = fitter.problem(cam, use, free, constrain_fold=True)
    J, rows = prob.linearised(cam)
    redundancy = J.shape[0] - len(free)
    ssr = float(rows @ rows)
    sigma0 = math.sqrt(ssr / redundancy) if redundancy > 0 else math.nan
    # relief matches whose patches share their pixels (GcpTable.patch_px) share their
    # errors: m of them carry about the information of one, which least squares takes
    # as m, so σ0² (JᵀJ)⁻¹ is m times too small (σ0 from the residuals, which the
    # duplicates leave as they are). They count as the independent ones among them:
    # σ0 sqrt(overlap) (the covariances, and the Wald chi² of the held groups' model
    # average, follow); overlap 1 for point measurements alone
    independent = int(np.count_nonzero(independent_rows(g, use)))
    overlap = np.count_nonzero(use) / independent if independent else 1.0
    s0 = sigma0 * math.sqrt(overlap)
    try:
        own = np.linalg.inv(J.T @ J) * s0 ** 2  # the free set's own covariance
        names, cov = _covariance(fitter, cam, use, own, s0)
    except np.linalg.LinAlgError:
        own = cov = np.full((len(free), len(free)), np.nan)
        names = free
        warnings.append("the normal matrix is singular: some free parameters are not "
                        "determined by these GCPs (fix them)")
    if user_free and redundancy > 0:
        warnings += _fixed_lens_warnings(fitter, cam, use, s0, fixed)
    if redundancy <= 0:
        warnings.append(f"no redundancy ({J.shape[0]} observations for {len(free)} free "
                        "parameters): uncertainties cannot be estimated; add GCPs")
    elif redundancy < 6:
        warnings.append(f"few GCPs: redundancy {redundancy}; residuals and sigmas are "
                        "weak guides to the true accuracy")
    sigma = {n: float(s) for n, s in zip(names, np.sqrt(np.abs(np.diag(cov))), strict=True)}
    sig = np.sqrt(np.abs(np.diag(own)))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = own / np.outer(sig, sig)  # what the GCPs separate: the free set's own
    for i in range(len(free)):
        for j in range(i + 1, len(free)):
            if abs(corr[i, j]) > CORRELATION_WARNING:
                warnings.append(f"{free[i]} and {free[j]} are strongly correlated "
                                f"(rho = {corr[i, j]:+.3f}): the GCPs hardly separate them")
    hull = gcp_hull(g.uv[use])
    warnings += _spread_warnings(g.subset(use), cam, hull)
    depth = float(np.median(np.linalg.norm(g.xyz[use] - cam.center, axis=1)))
    corner_err = predicted_error_px(cam, names, cov, points_at(cam, frame_corners(cam), depth))
    predicted = predicted_error_px(cam, names, cov, g.xyz)
    warnings += _coverage_warnings(hull, g.uv[~g.use], g.ids[~g.use], cam, free,
                                   predicted[~g.use], corner_err, predicted[use])
    if prob.constrain_fold and prob.fold_row(cam)[0] > 0:
        warnings.append("the distortion is held at the one-to-one limit of the frame")
    prior = fitter.ground.report(cam) if fitter.ground is not None else None
    held = ("more than expected: the terrain prior pulled it up and the GCPs held it "
            "there (check the GCP heights and the DEM's vertical datum)")
    ground = _ground(cam, fitter.terrain)
    if ground is not None and ground.doubtful:
        warnings.append(ground.warning() + ("; " + held if prior["active"] else ""))
    elif prior is not None and prior["active"]:  # a terrain that is no grid
        warnings.append(f"the camera is {prior['under_m']:.1f} m under the DEM's surface "
                        f"at its position (surface {prior['surface_m']:.1f} m, uncertain "
                        f"there by ~{prior['sigma_m']:.1f} m); {held}")
    res_px = cam.project(g.xyz) - g.uv
    res_m = residuals_m(cam, g.uv, g.xyz)
    check = ~g.use
    loo_res = _leave_one_out(fitter, cam, use) if loo else None
    loo_rmse = _rms(loo_res[use]) if loo_res is not None else None
    if loo_res is None:
        loo_res = np.full((len(g), 2), np.nan)
    rmse = _rms(res_px[use])
    check_rmse = _rms(res_px[check]) if check.any() else None
    record = {
        "rmse_px": rmse, "check_rmse_px": check_rmse, "loo_rmse_px": loo_rmse,
        "sigma0": sigma0, "redundancy": redundancy, "start": method,
        "n_used": int(np.count_nonzero(use)), "n_check": int(np.count_nonzero(check)),
        "gcps": [{"id": str(i), "residual_px": [float(a), float(b)],
                  "loo_residual_px": [float(x), float(y)] if np.isfinite(x) else None,
                  "predicted_px": _finite(e), "residual_m": float(m), "used": bool(u),
                  "outlier": bool(o), "check": bool(c)}
                 for i, (a, b), (x, y), e, m, u, o, c in zip(g.ids, res_px, loo_res,
                                                             predicted, res_m, use, outlier,
                                                             check, strict=True)],
        "free": _group_label(free), "sigma": sigma, "covariance": cov.tolist(),
        "covariance_params": list(names), "held": list(names[len(free):]),
        "warnings": warnings,
        "selection": list(selection), "terrain_prior": prior,
        "independent_gcps": independent, "overlap_factor": overlap,
        "gcp_hull_px": hull.tolist(), "corner_error_px": [_finite(e) for e in corner_err],
    }
    if ground is not None:
        record["ground"] = ground.to_dict()
    return CalibrationResult(camera=cam.replace(calibration=record), gcps=g.with_use(use),
                             residuals_px=res_px, residuals_m=res_m, outlier=outlier,
                             check=check, free=free, covariance=cov, sigma=sigma,
                             sigma0=sigma0, rmse_px=rmse, check_rmse_px=check_rmse,
                             loo_rmse_px=loo_rmse, redundancy=redundancy,
                             start_method=method, warnings=warnings,
                             loo_residuals_px=loo_res, held=names[len(free):])


def _covariance(fitter: _Fitter, cam: Camera, use, cov0, sigma0) -> tuple[tuple, np.ndarray]:
    """(names, covariance) over the free parameters and then the lens terms the free-set
    selection kept fixed (``fitter.held``), in PARAMETER_NAMES units.

    With nothing held: ``cov0``, the free set's own sigma0² (JᵀJ)⁻¹. A held group sits
    at its default because freeing it did not predict held-out GCPs better, not because
    it is known, and what it truly is moves the free parameters (a k2 held at 0 moves
    k1; held tangential terms move the principal point and the angles). So the
    covariance is a model-averaged mean squared error (the unconditional variance of
    Buckland, Burnham & Augustin 1997, Biometrics 53, taken about the fitted camera
    rather than the average) over the fitted model m0 and, for each held group g, the
    model m_g with g free too: linearised at the fitted
    camera, m_g's Gauss-Newton step delta_g (its lens terms' estimate and the free
    parameters' shift) and covariance C_g; its Wald chi² lambda_g = ĉ_gᵀ C_g,cc⁻¹ ĉ_g
    (k_g terms); Akaike weights w_g ∝ exp((lambda_g - 2 k_g) / 2), w_0 ∝ 1; and

        covariance = w_0 C_0 + sum_g w_g (C_g + delta_g delta_gᵀ)

    (each C embedded with zeros for the terms its model holds). The held terms' sigmas
    say how far from their defaults they may be, and their correlations carry that
    into any prediction made with the covariance (glmono.uncertainty). A Monte Carlo
    with the selection in the loop (README, "Calibration"; tests/test_calibrate.py)
    found the sigmas of sigma0² (JᵀJ)⁻¹ alone 1.1-4 times too small. A group whose
    model is singular is left out of the average.
    """
    free = fitter.free
    k = len(free)
    held = [g for g in fitter.held if g]
    names = free + tuple(n for n in PARAMETER_NAMES if any(n in g for g in held))
    models = [(1.0, np.zeros(len(names)), _embed(cov0, range(k), len(names)))]
    for g in held:
        model = _freed_model(fitter, cam, use, g, sigma0)
        if model is None:
            continue
        lam, step, cov_g = model
        where = list(range(k)) + [names.index(n) for n in g]
        delta = np.zeros(len(names))
        delta[where] = step
        models.append((math.exp(min(0.5 * (lam - 2 * len(g)), 50.0)), delta,
                       _embed(cov_g, where, len(names))))
    for term in fitter.lens_prior:
        model = _unprior_model(fitter, cam, use, term, sigma0)
        if model is not None:
            lam, step, cov_t = model
            models.append((math.exp(min(0.5 * (lam - 2), 50.0)),
                           np.concatenate([step, np.zeros(len(names) - k)]),
                           _embed(cov_t, range(k), len(names))))
    total = sum(m[0] for m in models)
    cov = sum(w / total * (C + np.outer(d, d)) for w, d, C in models)
    return names, cov


def _freed_model(fitter: _Fitter, cam: Camera, use, group, sigma0):
    """The model with the lens terms ``group`` freed too, linearised at ``cam`` (fitted
    with ``fitter.free``): (Wald chi² of the group's terms against their defaults, the
    Gauss-Newton step over free + group, that model's covariance), or None where it is
    singular."""
    k = len(fitter.free)
    return _gauss_newton(fitter.problem(cam, use, fitter.free + tuple(group),
                                        only_free=False), cam, sigma0, range(k, k + len(group)))


def _unprior_model(fitter: _Fitter, cam: Camera, use, term, sigma0):
    """The model without the selection's prior on ``term`` (fitter.lens_prior),
    linearised at ``cam``: (Wald chi² of ``term``'s step, the Gauss-Newton step over
    the free set, that model's covariance), or None where it is singular. In the
    covariance it is averaged with the fitted model as a held group's freed model is
    (see _covariance): the prior pulls the estimate towards 0 by an amount its own
    covariance does not hold (the demo's lens with k2 0.03, 12 GCPs, 0.5 px noise: RMS
    of k1's error / sigma 1.97 with the fitted model's covariance alone, 0.91 with
    the average; tests/test_calibrate.py)."""
    saved = fitter.prior_idx
    fitter.prior_idx = {i: p for i, p in saved.items() if i != INDEX[term]}
    try:
        problem = fitter.problem(cam, use, fitter.free)
    finally:
        fitter.prior_idx = saved
    j = fitter.free.index(term)
    return _gauss_newton(problem, cam, sigma0, [j])


def _gauss_newton(problem: _Problem, cam: Camera, sigma0, terms):
    """(Wald chi² of the Gauss-Newton step's ``terms`` (indices) against 0, the step,
    the covariance sigma0² (JᵀJ)⁻¹) of ``problem`` linearised at ``cam``; None where
    it is singular."""
    J, r = problem.linearised(cam)
    try:
        n_inv = np.linalg.inv(J.T @ J)
        step = -n_inv @ (J.T @ r)
        cov = n_inv * sigma0 ** 2
        t = np.asarray(list(terms), int)
        lam = float(step[t] @ np.linalg.solve(cov[np.ix_(t, t)], step[t]))
    except np.linalg.LinAlgError:
        return None
    return (lam, step, cov) if math.isfinite(lam) else None


def _fixed_lens_warnings(fitter: _Fitter, cam: Camera, use, sigma0, fixed=()) -> list[str]:
    """Under a user's free set: the lens groups (SELECTABLE) it leaves at their defaults
    (no value given, no prior, not named in ``fixed``) that the GCPs reject, each as a
    warning.

    A free set the user names is taken as a statement that the other parameters are
    known: the covariance is conditional on them (nothing is model-averaged, unlike the
    default selection's held groups, see :func:`_covariance`). A term left at its default
    is not known, though, so each such group whose freeing the data ask for (Wald chi²
    of its terms against their defaults above the chi² quantile of FIXED_LENS_ALPHA) is
    named: there the sigmas are too small and the fit biased."""
    from scipy.stats import chi2

    free = set(fitter.free)
    given = set(fitter.start) | {PARAMETER_NAMES[i] for i in fitter.prior_idx} | set(fixed)
    groups = {g[0]: g[1] for g in SELECTABLE}
    out = []
    for _label, terms, needs, *_ in SELECTABLE:
        if set(terms) & (free | given) or (needs is not None
                                            and not set(groups[needs]) <= free):
            continue
        model = _freed_model(fitter, cam, use, terms, sigma0)
        if model is None or model[0] <= chi2.ppf(1.0 - FIXED_LENS_ALPHA, len(terms)):
            continue
        one = len(terms) == 1
        out.append(f"{', '.join(terms)} {'is' if one else 'are'} fixed at "
                   f"{'its default' if one else 'their defaults'} but the GCPs reject "
                   f"that (Wald chi² {model[0]:.1f} on {len(terms)} "
                   f"term{'' if one else 's'}, above the {100 * FIXED_LENS_ALPHA:g} % "
                   f"level): the sigmas assume {'it is' if one else 'they are'} known; "
                   f"free {'it' if one else 'them'}, give "
                   f"{'a value' if one else 'values'}, or let the default selection "
                   "choose")
    return out


def _embed(cov, where, n) -> np.ndarray:
    """(n, n) zeros with ``cov`` at the rows/columns ``where``."""
    out = np.zeros((n, n))
    idx = np.asarray(list(where), int)
    out[np.ix_(idx, idx)] = cov
    return out


def _ground(cam: Camera, terrain):
    """The DEM surface at the camera (ground.GroundAtCamera) when the terrain is a DEM
    grid or sampler, else None."""
    from .ground import camera_ground

    return camera_ground(cam, terrain) if terrain is not None else None


def _spread_warnings(used: GcpTable, cam: Camera, hull) -> list[str]:
    out = []
    W, H = cam.image_size
    area = _polygon_area(hull) / (W * H)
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


def gcp_hull(uv) -> np.ndarray:
    """(k, 2) the convex hull of the pixels (counter-clockwise vertices; fewer than 3
    points or a degenerate set: the points themselves)."""
    from scipy.spatial import ConvexHull, QhullError

    uv = np.asarray(uv, float).reshape(-1, 2)
    try:
        return uv[ConvexHull(uv).vertices]
    except (QhullError, ValueError):
        return uv


def inside_hull(hull, uv) -> np.ndarray:
    """(n,) True for pixels inside (or on) the convex polygon ``hull`` (k, 2)."""
    uv = np.asarray(uv, float).reshape(-1, 2)
    if len(hull) < 3:
        return np.zeros(len(uv), bool)
    a, b = hull, np.roll(hull, -1, axis=0)
    cross = ((b[:, 0] - a[:, 0])[None] * (uv[:, 1:2] - a[:, 1][None])
             - (b[:, 1] - a[:, 1])[None] * (uv[:, 0:1] - a[:, 0][None]))
    tol = 1e-9 * float(np.ptp(hull))
    return np.all(cross >= -tol, axis=1) | np.all(cross <= tol, axis=1)


def frame_corners(cam: Camera) -> np.ndarray:
    """(4, 2) the frame's outer corners in pixels: top-left, top-right, bottom-right,
    bottom-left (pixel centres are integers, so the frame runs from -0.5 to W - 0.5)."""
    W, H = cam.image_size
    return np.array([[-0.5, -0.5], [W - 0.5, -0.5], [W - 0.5, H - 0.5], [-0.5, H - 0.5]])


def points_at(cam: Camera, uv, distance: float) -> np.ndarray:
    """(n, 3) world points (true heights) ``distance`` metres along the rays of pixels
    ``uv`` (n, 2); NaN where a pixel has no ray (past the fold of the lens)."""
    app = cam.center + distance * cam.rays(np.asarray(uv, float).reshape(-1, 2))
    xyz = app.copy()
    xyz[:, 2] += cam.curvature_coefficient * np.sum((app[:, :2] - cam.center[:2]) ** 2, 1)
    return xyz


def predicted_error_px(cam: Camera, free, cov, xyz) -> np.ndarray:
    """(n,) the fitted camera's predicted error (px) at world points ``xyz`` (n, 3, true
    heights): sqrt(trace(J cov Jᵀ)), J = ∂(u, v)/∂θ (2, k) over the parameters ``free``
    of the covariance (:func:`glmono.uncertainty.projection_jacobians`; the free ones
    and those the selection held, see :func:`_covariance`), cov their (k, k) covariance.

    It is the 1-sigma length of the 2-D error of where the camera puts the point: the
    camera model's own error, which grows where the lens terms are extrapolated (outside
    the GCPs' hull). A measured point (a check point) adds its own sigma_px on each axis.
    NaN where the point is not in front of the camera or the covariance is unknown.
    """
    from .uncertainty import projection_jacobians

    xyz = np.asarray(xyz, float).reshape(-1, 3)
    out = np.full(len(xyz), np.nan)
    ok = np.all(np.isfinite(xyz), axis=1)
    if not free or not ok.any() or not np.all(np.isfinite(cov)):
        return out
    with np.errstate(invalid="ignore"):
        _, J = projection_jacobians(cam, xyz[ok], tuple(free))  # (m, 2, k)
        var = np.einsum("nak,kl,nal->n", J, cov, J)
    out[ok] = np.sqrt(np.where(var >= 0, var, np.nan))
    return out


def _finite(x) -> float | None:
    return float(x) if np.isfinite(x) else None


def _coverage_warnings(hull, check_uv, check_ids, cam: Camera, free, check_err,
                       corner_err, gcp_err) -> list[str]:
    """Check points, and (with lens terms free) frame corners, outside the GCPs' hull,
    with the camera's predicted error there (px, :func:`predicted_error_px`: check_err
    (n_check,), corner_err (4,) at :func:`frame_corners`, gcp_err at the used GCPs)."""
    out = []
    at_gcps = float(np.nanmedian(gcp_err)) if np.isfinite(gcp_err).any() else math.nan
    versus = (f", against a median {at_gcps:.2f} px at the GCPs" if math.isfinite(at_gcps)
              else "")
    outside = ~inside_hull(hull, check_uv)
    if outside.any():
        errs = check_err[outside]
        pred = (f" (the camera's predicted error there: {', '.join(f'{e:.1f}' for e in errs)}"
                f" px, 1 sigma from the covariance{versus})" if np.isfinite(errs).all()
                else "")
        out.append(f"check point(s) {', '.join(map(str, check_ids[outside]))} lie outside "
                   "the region the GCPs cover (their convex hull): there the camera model "
                   f"is extrapolated{pred}, so their residuals test the extrapolation")
    lens = {"k1", "k2", "k3", "p1", "p2", "cx", "cy", "fy"} & set(free)
    W, H = cam.image_size
    corners = ~inside_hull(hull, frame_corners(cam))
    n_out = int(np.count_nonzero(corners))
    if lens and n_out:
        area = _polygon_area(hull) / (W * H)
        worst = np.max(corner_err[corners]) if np.isfinite(corner_err[corners]).all() \
            else math.nan
        pred = (f": the camera's predicted error reaches {worst:.1f} px at a corner (1 "
                f"sigma from the covariance{versus})" if math.isfinite(worst) else "")
        out.append(f"{n_out} of the frame's 4 corners lie outside the GCPs' hull (it covers "
                   f"{100 * area:.0f} % of the frame): the lens terms "
                   f"({', '.join(sorted(lens, key=INDEX.get))}) are extrapolated there"
                   f"{pred}; add GCPs near the corners if they matter")
    return out


def _polygon_area(p) -> float:
    if len(p) < 3:
        return 0.0
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _leave_one_out(fitter: _Fitter, cam: Camera, use) -> np.ndarray | None:
    """(n, 2) each used GCP's residual (px) when the camera is fitted without it, NaN
    for the others; None when one GCP fewer cannot hold the free set. A relief match
    (``patch_px`` > 0) is left out with every match whose patch overlaps its own (less
    than a side apart in u and v): they share its errors, and with them in, the
    held-out match is partly fitted (each GCP measured 4 times in one patch:
    tests/test_calibrate.py). On the Finse webcam's 162 matches it moves the
    leave-one-out from 3.04 to 3.16 px (their fit 2.92 px); the 45 surveyed GCPs are
    6.1 px off: an error the matches share over whole ranges of distance (the
    synthetic view's) is beyond any leave-one-out of them."""
    idx = np.nonzero(use)[0]
    side = fitter.gcps.patches
    uv = fitter.gcps.uv
    try:
        check_geometry(fitter.gcps.subset(np.setdiff1d(idx, idx[:1])), len(fitter.free),
                       len(fitter.prior_idx))
    except GcpError:
        return None
    g = fitter.gcps
    out = np.full((len(g), 2), np.nan)
    for i in idx:
        sub = use.copy()
        sub[i] = False
        if side[i] > 0:
            sub &= ~((side > 0) & np.all(np.abs(uv - uv[i]) < side[i], axis=1))
        c, _ = fitter.fit(cam, sub, fitter.free, max_nfev=200)
        out[i] = c.project(g.xyz[i:i + 1])[0] - g.uv[i]
    return out


def refit(gcps: GcpTable, camera: Camera, free, *, priors: Mapping | None = None,
          terrain=None) -> Camera:
    """``camera`` refitted to the used ``gcps``: the parameters ``free`` move from their
    values in it, the others stay at them; ``priors`` and ``terrain`` as in
    :func:`calibrate`. One least-squares fit from that start: no search for a start, no
    free-set selection, no outlier flagging (for resampling a calibration, e.g.
    glmono.register_sigma's jackknife). CameraError / ValueError where it fails."""
    fitter = _Fitter(gcps, camera, expand_names(free), camera_values(camera),
                     _prior_values(priors), terrain)
    return fitter.fit(camera, np.asarray(gcps.use, bool).copy(), fitter.free)[0]


def jacobian(gcps: GcpTable, camera: Camera, names, *, priors: Mapping | None = None,
             terrain=None) -> np.ndarray:
    """(rows, len(names)) the central-difference Jacobian, in PARAMETER_NAMES units, of
    the weighted rows of a calibration at ``camera`` over ``names`` (free or held alike):
    the used ``gcps``' residuals over their sigma_px (u, v per GCP) and the rows of
    ``priors`` on them, as the covariance σ0² (JᵀJ)⁻¹ is made of (for propagating the
    uncertainty of held parameters, e.g. glmono.register_sigma's consider covariance)."""
    names = tuple(names)
    fitter = _Fitter(gcps, camera, names, camera_values(camera), _prior_values(priors),
                     terrain)
    return fitter.problem(camera, np.asarray(gcps.use, bool), names).linearised(camera)[0]
