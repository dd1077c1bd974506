"""The σ and covariance that ``glmono register`` reports for its camera.

The final calibration on the automatic GCPs takes each match as an independent
measurement of its nominal ``sigma_px``. They are not: the matches of one synthetic view
share its errors (the DEM against the real surface, the rendering against the photo),
and on a real photo the matches at one range share one bias (on the Finse webcam the
near-ground ones, 20-250 m away, sit about 8 px off where the camera calibrated from
the 45 surveyed GCPs puts them, the far ones 1-2 px). Its covariance is therefore too
small, by a factor that depends on the photo, and :func:`registration_sigma` measures
it on the data with a delete-one-block jackknife:

* the used automatic GCPs are cut into bands of distance from the camera, of equal
  count (:func:`spatial_blocks` on the log distance): the position and the focal length
  rest on the parallax between near and far matches, which is what a shared error
  of one range moves;
* the final calibration is refitted with each band left out (the same free parameters
  from the fitted camera, the held ones at their fitted values, the same position
  prior: :func:`glmono.calibrate.refit`; no new matching, so each refit is one
  least-squares fit from a good start: all of them take about 0.2-1 s);
* the spread of the refitted parameters gives their covariance (the delete-a-group
  jackknife for unequal groups, Busing, Meijer & van der Leeden 1999, Sociological
  Methodology 29); as the cut is arbitrary and a jackknife over few groups is noisy, the
  covariance is the mean of those over :data:`MIN_BLOCKS` ... :data:`JACKKNIFE_BLOCKS`
  bands (fewer where the GCPs are too few for bands of :data:`MIN_BLOCK_GCPS`).

The data's part of the σ of each free parameter is the larger of the jackknife's and a
floor: the calibration's own σ conditional on the held terms, σ0² (JᵀJ)⁻¹ over the free
set, with the automatic GCPs counted as at most :data:`SIGMA_EFFECTIVE_COUNT`
independent ones; that covariance is scaled by those per-parameter factors on both
sides (its correlations kept). With fewer than :data:`MIN_BLOCKS` x
:data:`MIN_BLOCK_GCPS` automatic GCPs, or where a refit fails, the floor alone is
reported. Hand-picked GCPs stay in every refit and count in full.

Neither resampling nor the residuals see an error that all the matches share alike, such
as a lens term held at its default that is not there: a principal point held at the
frame's centre turns the camera by its offset / f (the Finse webcam's, 33 px right of
the centre, turns pan by 1.3°; the jackknife gave 0.06°). The lens terms the
registration holds get a prior instead (:func:`held_priors`: the principal point, each
coordinate :data:`PRINCIPAL_POINT_PRIOR_FRACTION` of the width, and k2) and their
errors are propagated to the free parameters (:func:`consider_covariance`), added to
the data's part; they follow the free ones in the covariance. This replaces the
calibration's model average over the held lens groups, which is taken with each match
independent and which, on synthetic scenes whose held terms are exactly at their
defaults, gave σ 1.4-5 times too large (pan, k1; benchmarks/bench_register_sigma.py).
Two more parts are added, neither scaled by the jackknife's factors:

* **The position prior's own error.** The calibration weights its GCP rows by their
  sigma_px and the prior's by its stated σ; σ0² (JᵀJ)⁻¹ scales both by the GCPs' σ0.
  The covariance of that estimate is N Jᵀ diag(σ0², 1) J N, N = (JᵀJ)⁻¹: the prior's
  rows at their stated σ. On the Finse webcam with the DSM averaged to 10 m, σ0 is 0.2
  (the relief matches' sigma_px hold half a cell of the DEM as error), the prior's 2 m
  pulls the height by a quarter of the prior's error (0.7 of the 1.5 m), and σ0 scaled
  that to a 0.4 m σ.
* **The DEM's height error at the automatic GCPs** (their world points were looked
  up on it; the residuals hardly show its error, which neighbouring GCPs share):
  estimated from the DEM itself by how its relief grows with scale
  (:func:`dem_height_sigma`), correlated between GCPs as a "Mexican hat" over
  :data:`DEM_CORRELATION_CELLS` cells (an averaged DEM's mean over a cell is right)
  and propagated through the fit (:func:`dem_covariance`).

The σ stays conditional on whatever else is held (the position when the χ² test holds
it, k3 and the tangential terms, the DEM's horizontal errors, a shift of the DEM as a
whole). The figures measured with it are in the README ("What σ means") and
docs/MEASUREMENTS.md.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np

from .calibrate import K2_PRIOR_SIGMA, CalibrationResult, jacobian, refit
from .camera import PARAMETER_NAMES
from .errors import CameraError

log = logging.getLogger(__name__)

#: the floor counts the automatic GCPs as at most this many independent ones
SIGMA_EFFECTIVE_COUNT = 100
#: the jackknife over MIN_BLOCKS ... JACKKNIFE_BLOCKS distance bands (at most: fewer where
#: the automatic GCPs are too few for bands of MIN_BLOCK_GCPS; none under MIN_BLOCKS)
JACKKNIFE_BLOCKS = 10
MIN_BLOCK_GCPS = 4
MIN_BLOCKS = 5
#: σ of each coordinate of a principal point a registration holds at the frame's centre,
#: as a fraction of the frame's width (see :func:`held_priors`): the Finse webcam's,
#: calibrated from 45 surveyed GCPs, sits 33 px (1.7 %) right of the centre of its
#: 1920 px frame and 9 px (0.5 %) below it; real cameras' within a few % of the frame
PRINCIPAL_POINT_PRIOR_FRACTION = 0.015
#: the length ℓ (in cells of the DEM) of the correlation of its errors at two automatic
#: GCPs (see :func:`dem_covariance`): √2 / π, so that the errors' spectrum peaks at a
#: wavelength of two cells, the shortest the grid holds (what it leaves out is shorter)
DEM_CORRELATION_CELLS = math.sqrt(2.0) / math.pi
#: the range of the ratio q of a DEM's error from one halving of its cell to the next
#: that :func:`dem_height_sigma` takes: q = 2^-H, the Hurst exponent H from 1/2
#: (Brownian relief, rough at every scale) to 2 (smooth: a quadratic surface's error
#: falls with the square of the cell)
DEM_Q_MIN, DEM_Q_MAX = 0.25, math.sqrt(0.5)


@dataclasses.dataclass(frozen=True)
class SigmaCorrection:
    """How the registration's σ was made from the calibration's.

    names : the parameters of ``factors`` (the covariance's order).
    factors : (k,) the factor on each σ against the calibration's own.
    floor : the floor's factor on σ (the count of :data:`SIGMA_EFFECTIVE_COUNT`).
    blocks : the most distance bands of the jackknife (0: none, the floor alone).
    jackknife_sigma : {name: σ} of the free parameters from the jackknife.
    held : {name: σ} the held terms' prior σ, propagated (consider covariance).
    dem_sigma : {name: σ} of the free parameters from the DEM's errors at the automatic
        GCPs (:func:`dem_covariance`; empty when not given).
    prior : whether a position prior's own error is in the covariance.
    """

    names: tuple[str, ...]
    factors: np.ndarray
    floor: float
    blocks: int
    jackknife_sigma: dict
    held: dict = dataclasses.field(default_factory=dict)
    dem_sigma: dict = dataclasses.field(default_factory=dict)
    prior: bool = False

    def note(self, n_auto: int) -> str:
        """The ``sigma_note`` of the camera's record."""
        free = ", ".join(f"{n} x{f:.2f}" for n, f in zip(self.names, self.factors,
                                                         strict=True))
        if not self.blocks:
            how = (f"the {n_auto} automatic GCPs counted as at most "
                   f"{SIGMA_EFFECTIVE_COUNT} independent ones")
        else:
            how = (f"the larger of a jackknife over {MIN_BLOCKS}-{self.blocks} distance "
                   f"bands of the {n_auto} automatic GCPs (each band left out in turn) and "
                   f"the GCPs counted as at most {SIGMA_EFFECTIVE_COUNT} independent ones")
        held = ", ".join(f"{n} {s:.3g}" for n, s in self.held.items())
        consider = (f"; plus the errors of the held terms (sigma {held}) propagated to "
                    "the free ones (consider covariance)") if held else ""
        dem = ("; plus the DEM's height errors at the automatic GCPs (estimated from "
               "how its relief grows with scale, correlated over "
               f"{DEM_CORRELATION_CELLS:.2f} cell) propagated to the free ones") \
            if self.dem_sigma else ""
        prior = "; plus the position prior's own error" if self.prior else ""
        return (f"sigma and covariance: {how}; factors on the calibration's own sigma "
                f"(conditional on the held terms and the position prior): {free}"
                f"{prior}{consider}{dem}; conditional on whatever else is held fixed")


def spatial_blocks(points: np.ndarray, k: int) -> list[np.ndarray]:
    """``points`` (n, m) (pixels (u, v), a log distance, ...) cut into ``k`` compact
    blocks of about equal size (within one point): the points are sorted along their
    widest coordinate and cut in two, in the ratio of floor(k/2) to the rest, and each
    part is cut again the same way; a list of index arrays into ``points``."""
    uv = np.asarray(points, dtype=float)

    def cut(b: np.ndarray, k: int) -> list[np.ndarray]:
        if k <= 1 or len(b) < 2:
            return [b]
        axis = int(np.argmax(np.ptp(uv[b], axis=0)))
        order = b[np.argsort(uv[b, axis], kind="stable")]
        at = round(len(order) * (k // 2) / k)
        return cut(order[:at], k // 2) + cut(order[at:], k - k // 2)

    return cut(np.arange(len(uv)), k)


def jackknife_covariance(estimate: np.ndarray, left_out: np.ndarray,
                         sizes: np.ndarray) -> np.ndarray:
    """The delete-a-group jackknife covariance (k, k) for groups of unequal size:
    ``estimate`` (k,) from all n observations, ``left_out`` (g, k) the estimates with
    each group left out, ``sizes`` (g,) the groups' sizes (Busing et al. 1999): with
    h_j = n / m_j, pseudo-values t_j = h_j θ − (h_j − 1) θ_(j), the jackknife estimate
    θ_J = g θ − Σ (1 − m_j / n) θ_(j), and covariance (1/g) Σ (t_j − θ_J)(t_j − θ_J)ᵀ /
    (h_j − 1); for equal groups this is (g − 1)/g Σ (θ_(j) − mean)(θ_(j) − mean)ᵀ."""
    theta = np.asarray(estimate, dtype=float)
    parts = np.asarray(left_out, dtype=float)
    m = np.asarray(sizes, dtype=float)
    g, n = len(m), float(np.sum(m))
    h = n / m
    pseudo = h[:, None] * theta - (h - 1.0)[:, None] * parts
    theta_j = g * theta - np.sum((1.0 - m / n)[:, None] * parts, axis=0)
    d = pseudo - theta_j
    return np.einsum("j,ja,jb->ab", 1.0 / (h - 1.0), d, d) / g


def held_priors(width: float, free, k1: float = 0.0) -> dict[str, float]:
    """{name: σ} of the lens terms a registration of a photo ``width`` pixels wide holds
    (not in ``free``) that its σ must consider: the principal point (each coordinate
    :data:`PRINCIPAL_POINT_PRIOR_FRACTION` of the frame's width about the centre) and
    k2: calibrate's own prior (:data:`glmono.calibrate.K2_PRIOR_SIGMA`) or k1² when
    larger (``k1`` the fitted one: the one-parameter division model, Fitzgibbon 2001,
    CVPR, 1 / (1 + λ r²) = 1 − λ r² + λ² r⁴ − ..., has k2 = k1²; the Finse webcam's lens,
    calibrated from 45 GCPs, k1 −0.35, k2 0.12)."""
    out = {}
    for name in ("cx", "cy"):
        if name not in free:
            out[name] = PRINCIPAL_POINT_PRIOR_FRACTION * width
    if "k2" not in free:
        out["k2"] = max(K2_PRIOR_SIGMA, float(k1) ** 2)
    return out


def consider_covariance(j_free: np.ndarray, j_held: np.ndarray,
                        held_cov: np.ndarray) -> np.ndarray:
    """(k + h, k + h) the covariance over the free then the held parameters that the
    held ones' errors cause (the "consider covariance" of orbit determination, Tapley,
    Schutz & Born 2004, Statistical Orbit Determination, sec. 6.3): ``j_free`` (m, k)
    and ``j_held`` (m, h) the weighted rows' Jacobian, ``held_cov`` (h, h) the held
    values' error covariance. A held error e moves the least-squares estimate of the
    free ones by S e, S = (J_fᵀ J_f)⁻¹ J_fᵀ J_h; so the free block is S Σ_h Sᵀ, the
    cross block S (−Σ_h) (the held value's error is −e) and the held block Σ_h. Add it
    to the free parameters' own (data) covariance."""
    jf, jh = np.asarray(j_free, float), np.asarray(j_held, float)
    sh = np.asarray(held_cov, float)
    S = np.linalg.lstsq(jf, jh, rcond=None)[0]
    top = S @ sh
    return np.block([[top @ S.T, -top], [-top.T, sh]])


def registration_sigma(result: CalibrationResult, n_given: int = 0, *, prior=None,
                       terrain=None, effective: int | None = None,
                       blocks: int | None = None, consider=None,
                       ground_sigma=None, correlation_m: float | None = None
                       ) -> CalibrationResult:
    """``result`` (the final calibration of a registration; its first ``n_given`` GCPs
    hand-picked, the others automatic) with the σ and covariance of the module
    docstring, in the result and in the camera's record (``sigma_inflation``: the largest
    factor on σ; ``sigma_factors``: each one; ``sigma_held_prior``: the held terms'
    σ; ``sigma_dem``: the DEM's part of each free parameter's σ; ``sigma_note``: how
    they were made). ``prior`` (x, y, z, σ) is the position prior of the calibration
    when its position is free, ``terrain`` its DEM; ``blocks`` 0 gives the floor alone;
    ``consider`` {name: σ} the held terms considered (default :func:`held_priors`; {}
    none); ``ground_sigma`` (n, 3) the σ (m; east, north, up) of each GCP's world point
    from the DEM (:func:`dem_ground_sigma`; rows of ``result.gcps``, 0 for hand-picked
    ones), correlated over ``correlation_m`` (default :data:`DEM_CORRELATION_CELLS`
    cells of ``terrain``): :func:`dem_covariance`, added; None: none. Unchanged without
    a covariance (a camera from the skyline alone)."""
    effective = SIGMA_EFFECTIVE_COUNT if effective is None else effective
    blocks = JACKKNIFE_BLOCKS if blocks is None else blocks
    cov_ma = np.asarray(result.covariance, dtype=float)
    if not len(result.gcps) or not cov_ma.size or not np.isfinite(cov_ma).all():
        return result
    used = np.asarray(result.gcps.use, bool) & ~np.asarray(result.outlier, bool)
    n_user, n_auto = int(used[:n_given].sum()), int(used[n_given:].sum())
    if n_user + n_auto == 0:
        return result
    floor = math.sqrt((n_user + n_auto) / (n_user + min(n_auto, effective)))
    free = tuple(result.free)
    cam = result.camera
    held = held_priors(cam.width, free, cam.k1) if consider is None else dict(consider)
    held = {n: float(s) for n, s in held.items() if n not in free and s > 0}
    names = free + tuple(held)
    priors = None
    if prior is not None and {"x", "y", "z"} & set(free):
        priors = {"position": tuple(map(float, prior))}
    # the free parameters' covariance, conditional on the held terms (the calibration's
    # model average of them is replaced by the consider covariance), of the estimate the
    # calibration made: its GCP rows weighted by their sigma_px, whose errors are σ0
    # times that, and its prior rows (the position prior, a terrain prior), whose
    # errors are their stated σ: N Jᵀ diag(σ0², 1) J N, N = (JᵀJ)⁻¹ (σ0² N would scale
    # the prior's σ by σ0 too: on the Finse webcam with a 10 m DEM σ0 is 0.2, and the
    # prior's 2 m, which pulls the height by a quarter of its error, counted as 0.4 m)
    J = jacobian(result.gcps.with_use(used), cam, names, priors=priors, terrain=terrain)
    jf = J[:, :len(free)]
    rows = 2 * int(used.sum())
    try:
        N = np.linalg.inv(jf.T @ jf)
    except np.linalg.LinAlgError:
        return result
    jg, jp = jf[:rows], jf[rows:]
    cov = N @ jg.T @ jg @ N * result.sigma0 ** 2
    cov_prior = N @ jp.T @ jp @ N
    factors = np.full(len(free), floor)
    jack: dict = {}
    k = min(blocks, n_auto // MIN_BLOCK_GCPS)
    cov_j = None
    if k >= MIN_BLOCKS:
        parts = [_block_jackknife(result, used, n_given, kk, prior, terrain)
                 for kk in range(MIN_BLOCKS, k + 1)]
        if all(c is not None for c in parts):
            cov_j = sum(parts) / len(parts)
    if cov_j is not None:
        sj = np.sqrt(np.abs(np.diag(cov_j)))
        jack = {n: float(s) for n, s in zip(free, sj, strict=True)}
        raw = np.sqrt(np.abs(np.diag(cov)))
        for i, n in enumerate(free):
            if raw[i] > 0:
                factors[i] = max(floor, jack[n] / raw[i])
    cov_dem = None
    if ground_sigma is not None and terrain is not None:
        L = (DEM_CORRELATION_CELLS * max(terrain.dx, terrain.dy) if correlation_m is None
             else float(correlation_m))
        g = result.gcps
        cov_dem = dem_covariance(cam, g.xyz[used], g.sigma_px[used],
                                 np.asarray(ground_sigma, float)[used], N @ jg.T, L)
    dem_sigma = {} if cov_dem is None else {
        n: float(s) for n, s in zip(free, np.sqrt(np.abs(np.diag(cov_dem))), strict=True)}
    corr = SigmaCorrection(names=free, factors=factors, floor=floor,
                           blocks=k if cov_j is not None else 0, jackknife_sigma=jack,
                           held=held, dem_sigma=dem_sigma, prior=len(jp) > 0)
    log.info("sigma: %s", corr.note(n_auto))
    scaled = np.zeros((len(names), len(names)))
    scaled[:len(free), :len(free)] = cov * np.outer(factors, factors) + cov_prior
    if cov_dem is not None:
        scaled[:len(free), :len(free)] += cov_dem
    if held:
        scaled += consider_covariance(jf, J[:, len(free):], np.diag(np.square(
            list(held.values()))))
    sigma = {n: float(s) for n, s in zip(names, np.sqrt(np.abs(np.diag(scaled))),
                                         strict=True)}
    record = dict(cam.calibration or {})
    record["covariance"] = scaled.tolist()
    record["covariance_params"] = list(names)
    record["held"] = list(held)
    record["sigma"] = dict(sigma)
    record["sigma_inflation"] = float(np.max(factors))
    record["sigma_factors"] = {n: float(f) for n, f in zip(free, factors, strict=True)}
    record["sigma_held_prior"] = dict(held)
    record["sigma_dem"] = dict(dem_sigma)
    record["sigma_jackknife_blocks"] = corr.blocks
    record["sigma_note"] = corr.note(n_auto)
    return dataclasses.replace(result, covariance=scaled, sigma=sigma, held=tuple(held),
                               camera=cam.replace(calibration=record))


def dem_covariance(camera, xyz: np.ndarray, sigma_px: np.ndarray, ground_sigma: np.ndarray,
                   gain: np.ndarray, correlation_m: float) -> np.ndarray:
    """(k, k) the covariance of k fitted parameters from errors of the GCPs' world
    points (a DEM's, which the residuals hardly show: neighbouring GCPs share them, and
    the fit follows a shared error where it can). ``xyz`` (n, 3) the GCPs' world points
    seen by ``camera``, ``sigma_px`` (n,) their weights' σ, ``ground_sigma`` (n, 3) the
    σ (m) of each point's east, north and up error, each component correlated between
    two points at a horizontal distance r (m) as R = (1 − ρ²/2) exp(−ρ²/2), ρ = r /
    ``correlation_m`` (ℓ), and independent of the other components. R is the 2-D
    "Mexican hat", whose integral over the plane is zero: an error of no power at
    wavelengths much longer than ℓ, as of a DEM averaged from finer heights, whose mean
    over each cell is right (its spectrum is ∝ k²ℓ⁴ exp(−k²ℓ²/2), peaked at the
    wavelength π ℓ √2); ``gain`` (k, 2n) the linear map from the
    weighted GCP rows (u, v per GCP, residual / sigma_px) to the parameters
    ((JᵀJ)⁻¹Jᵀ of the fit, its GCP columns). An error e_i of point i moves its row by
    P_i e_i / sigma_px_i, P_i = ∂(u, v)/∂(x, y, z) (px/m, central differences at 10⁻³
    of its distance), and the parameters by −gain of that: Σ = Σ_c A_c R A_cᵀ over the
    components c, A_c[:, i] = gain_i P_i[:, c] σ_ic / sigma_px_i, R_ij the correlation."""
    X = np.asarray(xyz, float)
    s = np.asarray(ground_sigma, float)
    k = gain.shape[0]
    if not len(X) or not np.any(s > 0):
        return np.zeros((k, k))
    h = 1e-3 * np.linalg.norm(X - camera.center, axis=1)
    R = mexican_hat(X, correlation_m)
    out = np.zeros((k, k))
    w = 1.0 / np.asarray(sigma_px, float)
    for c in range(3):
        if not np.any(s[:, c] > 0):
            continue
        d = np.zeros_like(X)
        d[:, c] = h
        P = (camera.project(X + d) - camera.project(X - d)) / (2.0 * h)[:, None]
        P = np.where(np.isfinite(P), P, 0.0)
        A = (gain[:, 0::2] * P[:, 0] + gain[:, 1::2] * P[:, 1]) * (w * s[:, c])
        out += A @ R @ A.T
    return out


def mexican_hat(xyz: np.ndarray, correlation_m: float) -> np.ndarray:
    """(n, n) the correlation R = (1 − ρ²/2) exp(−ρ²/2), ρ = r / ``correlation_m``, of a
    DEM's errors at the points ``xyz`` (n, 3) a horizontal distance r (m) apart (see
    :func:`dem_covariance`)."""
    X = np.asarray(xyz, float)
    r = np.hypot(*(X[:, None, :2] - X[None, :, :2]).T)
    u = np.square(r / max(correlation_m, 1e-9)) / 2.0
    return (1.0 - u) * np.exp(-u)


def dem_height_sigma(terrain, x, y) -> np.ndarray:
    """σ (m) of the height error of ``terrain``'s surface at world (x, y) (arrays of
    one shape; the same shape out), from the DEM itself, by how its relief grows with
    scale. e₁ = the DEM minus its own mean over 2 x 2 blocks (interpolated back), the
    error a DEM of twice the cell size makes against this one; e₂ the same of that
    coarser DEM against the one of four times the cell size (interpolated back). For
    self-affine relief of Hurst exponent H each halving of the cell leaves q = 2^-H of
    the error of the one above, and this DEM's error against the ground, the sum of all
    the halvings below it (independent), is e₁'s times q / √(1 − q²) (1 for Brownian
    relief, H = ½; 0.26 for H = 2, a smooth summit). Both are taken locally: e₁'s RMS
    over 5 x 5 cells about the point, q the ratio of that to e₂'s over 5 x 5 of its
    cells, clipped to [:data:`DEM_Q_MIN`, :data:`DEM_Q_MAX`]. Measured on the synthetic
    alpine terrains of tests/register_scenes.py (25 m cells) averaged to 50 and 100 m:
    1.1-1.3 times the RMS of the true error over the grid, 1.2-2 times at the points a
    camera sees (tests/test_register_sigma.py)."""
    from scipy.ndimage import map_coordinates

    fc = (np.asarray(x, float) - terrain.x0) / terrain.dx - 0.5
    fr = (terrain.y0 - np.asarray(y, float)) / terrain.dy - 0.5
    # the window of the grid about the points (8 cells round them, even offsets so that
    # its 2 x 2 and 4 x 4 blocks are the whole grid's)
    rows, cols = terrain.shape
    ok = np.isfinite(fr) & np.isfinite(fc)
    if not ok.any():
        return np.zeros(np.shape(x))
    r0 = max(0, int(np.floor(np.nanmin(fr[ok]))) - 8) // 4 * 4
    c0 = max(0, int(np.floor(np.nanmin(fc[ok]))) - 8) // 4 * 4
    r1 = min(rows, int(np.ceil(np.nanmax(fr[ok]))) + 9)
    c1 = min(cols, int(np.ceil(np.nanmax(fc[ok]))) + 9)
    z = np.asarray(terrain.heights[r0:r1, c0:c1], float)
    if min(z.shape) < 8:
        return np.zeros(np.shape(x))
    e1 = z - _coarser_back(z)
    half = _block_mean2(z)
    e2 = half - _coarser_back(half)
    local1 = _local_rms(e1)
    with np.errstate(all="ignore"):
        q = np.clip(np.nan_to_num(local1 / _back(_local_rms(e2), z.shape), nan=DEM_Q_MAX),
                    DEM_Q_MIN, DEM_Q_MAX)
    sigma = local1 * q / np.sqrt(1.0 - q * q)
    out = map_coordinates(sigma, [np.ravel(fr) - r0, np.ravel(fc) - c0], order=1,
                          mode="nearest")
    return out.reshape(np.shape(x))


def _block_mean2(z: np.ndarray) -> np.ndarray:
    """(rows // 2, cols // 2) the mean of ``z`` over 2 x 2 blocks (NaN ignored)."""
    import warnings

    rows, cols = (n // 2 * 2 for n in z.shape)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a block all NaN stays NaN
        return np.nanmean(z[:rows, :cols].reshape(rows // 2, 2, cols // 2, 2), axis=(1, 3))


def _coarser_back(z: np.ndarray) -> np.ndarray:
    """``z``'s 2 x 2 block mean interpolated (bilinear) back at ``z``'s cell centres."""
    return _back(_block_mean2(z), z.shape)


def _back(half: np.ndarray, shape) -> np.ndarray:
    """A grid of cells twice as large, ``half``, interpolated (bilinear) at the cell
    centres of a grid of ``shape`` with the same top-left corner; NaN where a coarse
    cell about the centre is NaN or the centre lies outside the coarse centres."""
    from scipy.ndimage import map_coordinates

    ok = np.isfinite(half)
    half = np.where(ok, half, np.nanmean(half) if ok.any() else 0.0)
    rr, cc = np.mgrid[0:shape[0], 0:shape[1]].astype(float)
    fr, fc = (rr + 0.5) / 2 - 0.5, (cc + 0.5) / 2 - 0.5
    out = map_coordinates(half, [fr, fc], order=1, mode="nearest")
    # the outermost cells lie past the coarse grid's centres: no interpolation, NaN
    past = (fr < 0) | (fc < 0) | (fr > half.shape[0] - 1) | (fc > half.shape[1] - 1)
    return np.where(past | ~_back_ok(ok, fr, fc), np.nan, out)


def _back_ok(ok: np.ndarray, fr: np.ndarray, fc: np.ndarray) -> np.ndarray:
    """Whether all four coarse cells about each (fr, fc) hold heights."""
    r = np.clip(np.floor(fr).astype(int), 0, ok.shape[0] - 1)
    c = np.clip(np.floor(fc).astype(int), 0, ok.shape[1] - 1)
    r1, c1 = np.minimum(r + 1, ok.shape[0] - 1), np.minimum(c + 1, ok.shape[1] - 1)
    return ok[r, c] & ok[r1, c] & ok[r, c1] & ok[r1, c1]


def _local_rms(e: np.ndarray, size: int = 5) -> np.ndarray:
    """The RMS of ``e`` over ``size`` x ``size`` cells about each cell (NaN left out)."""
    from scipy.ndimage import uniform_filter

    e2 = np.square(e)
    ok = np.isfinite(e2)
    mean = uniform_filter(np.where(ok, e2, 0.0), size) / np.maximum(
        uniform_filter(ok.astype(float), size), 1e-12)
    return np.sqrt(np.maximum(mean, 0.0))  # the filter's rounding can dip below 0


def dem_ground_sigma(terrain, xyz: np.ndarray, horizontal_cells=0.0) -> np.ndarray:
    """(n, 3) σ (m; east, north, up) of the world points ``xyz`` (n, 3) that a lookup
    through ``terrain`` gave automatic GCPs: up, the DEM's height error there
    (:func:`dem_height_sigma`); east and north, ``horizontal_cells`` (scalar or (n,))
    of a cell (where a match placed the photo's pattern on the DEM's relief, which is
    smooth below its cell: glmono.register.RELIEF_CELL_SIGMA for relief matches; 0 where
    the pattern is an orthophoto's, placed by the orthophoto)."""
    X = np.asarray(xyz, float)
    out = np.zeros((len(X), 3))
    if not len(X):
        return out
    out[:, 2] = dem_height_sigma(terrain, X[:, 0], X[:, 1])
    hc = np.broadcast_to(np.asarray(horizontal_cells, float), (len(X),))
    out[:, 0] = out[:, 1] = hc * max(terrain.dx, terrain.dy)
    return out


def _block_jackknife(result: CalibrationResult, used, n_given, k, prior, terrain):
    """The jackknife covariance (free parameters, result.free order) of the final
    calibration over ``k`` bands of distance from the camera (equal counts of its used
    automatic GCPs), or None when a refit fails."""
    g, cam = result.gcps, result.camera
    auto = np.flatnonzero(used & (np.arange(len(g)) >= n_given))
    free = tuple(result.free)
    idx = [PARAMETER_NAMES.index(n) for n in free]
    theta = cam.to_vector()[idx]
    priors = None
    if prior is not None and {"x", "y", "z"} & set(free):
        priors = {"position": tuple(map(float, prior))}
    parts, sizes = [], []
    log_distance = np.log(np.linalg.norm(g.xyz[auto] - cam.center, axis=1))
    for block in spatial_blocks(log_distance[:, None], k):
        use = used.copy()
        use[auto[block]] = False
        try:
            v = refit(g.with_use(use), cam, free, priors=priors,
                      terrain=terrain).to_vector()[idx]
        except (CameraError, ValueError, np.linalg.LinAlgError) as exc:
            log.info("sigma: a jackknife refit failed (%s): the floor alone", exc)
            return None
        if not np.isfinite(v).all():
            return None
        if "pan" in free:  # the same turn as the estimate's
            j = free.index("pan")
            v[j] = theta[j] + ((v[j] - theta[j] + 180.0) % 360.0 - 180.0)
        parts.append(v)
        sizes.append(len(block))
    return jackknife_covariance(theta, np.array(parts), np.array(sizes))


# ---------------------------------------------------------------------- skyline alone
#: steps of the skyline fit's numerical Jacobian, per parameter (degrees, px, m, ...)
_SKYLINE_STEPS = {"x": 0.05, "y": 0.05, "z": 0.05, "pan": 1e-3, "tilt": 1e-3,
                  "roll": 1e-3, "cx": 0.1, "cy": 0.1, "k1": 1e-4, "k2": 1e-4}


@dataclasses.dataclass(frozen=True)
class SkylineSigma:
    """The covariance of a camera fitted to the skyline alone (:func:`skyline_sigma`).

    names : the free then the held parameters of ``covariance`` (k + h, k + h).
    parts : {part: {name: σ}} of the free parameters: "residuals" (the larger of the
        jackknife's and the floor's), "position" (the prior's), "lens" (the held lens
        terms'), "dem" (the DEM's silhouette heights).
    held : {name: σ} the held terms' σ (the position's and the lens terms').
    points : the skyline points used. blocks : the jackknife's column blocks.
    """

    names: tuple[str, ...]
    covariance: np.ndarray
    parts: dict
    held: dict
    points: int
    blocks: int

    @property
    def sigma(self) -> dict:
        return {n: float(s) for n, s in zip(self.names, np.sqrt(np.abs(np.diag(
            self.covariance))), strict=True)}

    def note(self) -> str:
        held = ", ".join(f"{n} {s:.3g}" for n, s in self.held.items())
        return (f"sigma and covariance of a camera fitted to the skyline alone: its "
                f"{self.points} skyline points' residuals (the larger of a jackknife over "
                f"{self.blocks} blocks of columns and the fit's own weighting), plus the "
                f"errors of the held terms (sigma {held}) and of the DEM's silhouette "
                "heights (estimated from how its relief grows with scale; a coarse DEM "
                "flattens every crest alike, so besides a part correlated over "
                f"{DEM_CORRELATION_CELLS:.2f} cell one fully shared by all the points) "
                "propagated to the free ones; conditional on whatever else is held fixed")


def skyline_sigma(camera, xyz: np.ndarray, sky, free, *, position_sigma: float,
                  tol_px: float, effective_points: int, priors=None, terrain=None,
                  blocks: int = JACKKNIFE_BLOCKS, consider=None,
                  k2_tied: bool = False) -> SkylineSigma | None:
    """The covariance of ``camera``'s ``free`` parameters fitted to the photo's skyline
    ``sky`` (glmono.skyline.Skyline) through the DEM's silhouette points ``xyz`` (m, 3;
    true heights) with the position held at a prior of ``position_sigma`` (m, each
    axis), or None when too few points fit.

    The rows are the points' residuals (projected row minus photo row, px) within
    3 ``tol_px``; ``priors`` {name: σ} the fit's priors N(0, σ) on free parameters
    (k1's); ``k2_tied``: the fit's k2 follows its k1 as k1² (a held k2 is then its
    departure from that). Parts:

    * **residuals**: the fit weights the skyline as at most ``effective_points``
      independent points (its residuals are correlated along it), of the residuals' RMS:
      the floor, σ² (JᵀJ)⁻¹ of those rows; a delete-a-group jackknife over ``blocks``
      runs of neighbouring columns (linearised: leaving block b out moves the estimate
      by (J₋ᵦᵀJ₋ᵦ)⁻¹ Jᵦᵀ rᵦ) sees what the residuals share over a run; the larger of the
      two per parameter, the floor's correlations kept;
    * **held terms** (consider covariance): the position (its prior's σ), and the lens
      terms of :func:`held_priors` (``consider`` overrides);
    * **the DEM's silhouette**: each point's height error σₕ (:func:`dem_height_sigma`
      of ``terrain``), correlated as a Mexican hat over :data:`DEM_CORRELATION_CELLS`
      cells, as at automatic GCPs, plus a part σₕσₕᵀ shared by all the points: a coarse
      DEM's silhouette is not its cells' mean but their crests', and averaging lowers
      every crest alike, which no mean-zero error holds.
    """
    from .camera import PARAMETER_NAMES

    X = np.asarray(xyz, float)
    free = tuple(free)
    priors = dict(priors or {})
    held = {n: float(position_sigma) for n in ("x", "y", "z")}
    held.update(held_priors(camera.width, free, camera.k1) if consider is None
                else dict(consider))
    held = {n: s for n, s in held.items() if n not in free and s > 0}
    names = free + tuple(held)
    v0 = camera.to_vector()

    def resid(cam, pts=X):
        uv = cam.project(pts)
        return uv[:, 1] - sky.row_at(uv[:, 0])

    r = resid(camera)
    use = np.isfinite(r) & (np.abs(r) < 3.0 * tol_px)
    if use.sum() < max(10, 2 * len(free)):
        return None
    X, r = X[use], r[use]
    cols = []
    for n in names:
        i = PARAMETER_NAMES.index(n)
        h = _SKYLINE_STEPS.get(n, 1e-4 * max(abs(v0[i]), 1.0))
        if n == "f":
            h = 1e-3 * camera.f
        vp, vm = v0.copy(), v0.copy()
        vp[i] += h
        vm[i] -= h
        if k2_tied and n == "k1":
            k2 = PARAMETER_NAMES.index("k2")
            vp[k2], vm[k2] = vp[i] ** 2, vm[i] ** 2
        cols.append((resid(camera.with_vector(vp), X) - resid(camera.with_vector(vm), X))
                    / (2.0 * h))
    J = np.column_stack(cols)
    ok = np.all(np.isfinite(J), axis=1)
    X, r, J = X[ok], r[ok], J[ok]
    n = len(r)
    if n < max(10, 2 * len(free)):
        return None
    s_r = max(float(np.sqrt(np.mean(r * r))), 0.1)
    w = math.sqrt(min(1.0, effective_points / n)) / s_r
    priors = {nm: s for nm, s in priors.items() if nm in free}
    prior_rows = np.zeros((len(priors), len(names)))
    for k, (nm, s) in enumerate(priors.items()):
        prior_rows[k, names.index(nm)] = 1.0 / s
    A = np.vstack([J * w, prior_rows])
    jf, jh = A[:, :len(free)], A[:, len(free):]
    try:
        N = np.linalg.inv(jf.T @ jf)
    except np.linalg.LinAlgError:
        return None
    floor = N @ jf[:n].T @ jf[:n] @ N
    # the linearised delete-a-group jackknife over runs of neighbouring points: the
    # Gauss-Newton step from the fitted camera without run b, less the one with all the
    # rows (about 0 at the fit's solution, up to its robust loss)
    a = np.concatenate([r * w, [v0[PARAMETER_NAMES.index(nm)] / s
                                for nm, s in priors.items()]])
    step_all = -N @ (jf.T @ a)
    uv = camera.project(X)
    order = np.argsort(uv[:, 0], kind="stable")
    runs = [b for b in np.array_split(order, min(blocks, n // 5)) if len(b)]
    theta = np.zeros(len(free))
    parts_ = []
    for b in runs:
        jb = jf[b]
        try:
            d = -np.linalg.solve(jf.T @ jf - jb.T @ jb, jf.T @ a - jb.T @ a[b])
        except np.linalg.LinAlgError:
            parts_ = []
            break
        parts_.append(d - step_all)
    factors = np.ones(len(free))
    if len(parts_) >= MIN_BLOCKS:
        cov_j = jackknife_covariance(theta, np.array(parts_), np.array([len(b)
                                                                         for b in runs]))
        sj, sf = np.sqrt(np.abs(np.diag(cov_j))), np.sqrt(np.abs(np.diag(floor)))
        factors = np.maximum(1.0, np.where(sf > 0, sj / np.where(sf > 0, sf, 1.0), 1.0))
    cov_res = floor * np.outer(factors, factors)
    cov = np.zeros((len(names), len(names)))
    cov[:len(free), :len(free)] = cov_res
    parts = {"residuals": np.sqrt(np.diag(cov_res))}
    if held:
        hl = list(held)
        pos = [hl.index(c) for c in ("x", "y", "z") if c in held]
        lens = [i for i in range(len(hl)) if i not in pos]
        for label, sel in (("position", pos), ("lens", lens)):
            if sel:
                c = consider_covariance(jf, jh[:, sel], np.diag(np.square(
                    [held[hl[i]] for i in sel])))
                parts[label] = np.sqrt(np.diag(c[:len(free), :len(free)]))
                idx = list(range(len(free))) + [len(free) + i for i in sel]
                cov[np.ix_(idx, idx)] += c
    if terrain is not None:
        sh = np.nan_to_num(np.asarray(dem_height_sigma(terrain, X[:, 0], X[:, 1]), float))
        if np.any(sh > 0):
            # each point's row moves by ∂r/∂z σₕ (weighted), the estimate by −N jfᵀ that
            dz = np.zeros_like(X)
            hz = 1e-3 * np.linalg.norm(X - camera.center, axis=1)
            dz[:, 2] = hz
            P = (resid(camera, X + dz) - resid(camera, X - dz)) / (2.0 * hz)
            G = N @ jf[:n].T * (np.nan_to_num(P) * w * sh)
            # the Mexican hat plus a part every point shares (see the docstring)
            R = mexican_hat(X, DEM_CORRELATION_CELLS * max(terrain.dx, terrain.dy)) + 1.0
            c = G @ R @ G.T
            parts["dem"] = np.sqrt(np.diag(c))
            cov[:len(free), :len(free)] += c
    return SkylineSigma(names=names, covariance=cov,
                        parts={k: {nm: float(s) for nm, s in zip(free, v, strict=True)}
                               for k, v in parts.items()},
                        held=held, points=n, blocks=len(parts_))
