"""Re-orientation of a time-lapse frame against a calibrated reference frame.

A webcam on a mast turns by tenths of a degree over a season; it does not move its
projection centre or change its lens. A frame then differs from the reference frame by a
pure rotation Q of the camera frame, and the two photos alone determine it:

    x_cam,frame = Q x_cam,ref,   R_frame = Q R_ref,

so a ray with undistorted bearing b (unit vector in the reference camera's frame) shows
in the frame at ``pixel(Q b)`` (same f, principal point, distortion). No DEM is needed.

Steps (:func:`reorient`):

1. both photos to grey, stretched between their 0.5 and 99.5 percentiles and contrast-
   limited adaptive histogram equalised (CLAHE), so exposure, gamma and colour casts
   change little of what SIFT sees;
2. SIFT features (OpenCV; photos over :data:`FEATURE_PIXELS` searched at a reduced
   scale) outside the ``mask`` (0 = ignore: a timestamp overlay), matched
   by nearest neighbour with Lowe's ratio test;
3. matched pixels -> undistorted bearings through the camera model (:class:`Camera`);
4. RANSAC over rotations from 2 matches (Kabsch), inliers by the reprojection error in
   pixels (clouds, people and vehicles move and fall out here);
5. least-squares refinement of the rotation vector on the inliers' reprojection errors in
   pixels (a soft-L1 loss, then plain least squares on the final inliers); with a DEM the
   reference pixels that see no terrain (sky, clouds) are dropped and near ground is
   down-weighted (w = D / (D + D_median): a mast that sways a few centimetres moves near
   ground by parallax, distant terrain not).

The reference's features (and DEM weights) can be prepared once for many frames
(:meth:`Reference.prepare`), as ``glmono batch`` does per worker.

The frame is refused (:class:`~glmono.errors.CalibrationError`, one line) when it cannot
be aligned: fewer than :data:`MIN_INLIERS` inliers, an inlier share below
:data:`MIN_INLIER_SHARE`, inliers covering too little of the frame, or a rotation whose
standard deviation from the fit (times f) exceeds :data:`MAX_SIGMA_PX` pixels.

Rotation reported two ways (both relative to the reference):

* ``rotation_deg``: the change of the user's angles (DESIGN.md), frame minus reference:
  pan (about the vertical, clockwise from above positive), tilt (about the camera's
  horizontal right axis, up positive) and roll (about the optical axis, clockwise as seen
  from behind positive);
* ``rotation_vector_deg``: Q as a rotation vector (axis times angle, degrees) about the
  reference camera's own axes x (right), y (down), z (forward).
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass, field

import numpy as np

from .camera import Camera, angles_from_rotation
from .errors import CalibrationError, InputError

log = logging.getLogger("glmono")

#: SIFT features kept per photo (the strongest)
N_FEATURES = 8000
#: photos larger than this many pixels are searched for features at a reduced scale
#: (Finse's 1920 x 1080 at 0.54: 4x less work, the rotation still within 0.001°)
FEATURE_PIXELS = 600_000
#: Lowe's ratio test of the nearest-neighbour matches
RATIO = 0.8
#: RANSAC inlier threshold: reprojection error in pixels
RANSAC_PX = 3.0
RANSAC_ITERATIONS = 400
#: the final inliers: reprojection error below this many robust standard deviations
#: (per axis) of the refined fit, and at most RANSAC_PX
FINAL_SIGMAS = 3.0
#: refusal: fewer inliers than this
MIN_INLIERS = 40
#: refusal: fewer than this share of the ratio-tested matches are inliers
MIN_INLIER_SHARE = 0.25
#: refusal: the inliers' bounding box covers less than this share of the frame
MIN_COVER = 0.05
#: refusal: the fit's standard deviation (:func:`sigma_px`) above this many pixels
MAX_SIGMA_PX = 0.25
#: CLAHE settings (OpenCV): clip limit and tiles across the shorter side
CLAHE_CLIP = 2.0
CLAHE_TILES = 8


@dataclass(frozen=True)
class ReorientResult:
    """Outcome of :func:`reorient` (the same shape as calibrate's: ``camera`` first).

    camera : the frame's camera: the reference's position, lens and curvature, its own
        pan, tilt, roll; ``camera.calibration`` holds the record (``"method": "reorient"``).
    rotation : Q (3, 3), x_cam,frame = Q x_cam,ref.
    rotation_deg : (dpan, dtilt, droll) degrees, frame minus reference (module docstring).
    rotation_vector_deg : (3,) Q's axis times angle in degrees, reference camera axes
        x right, y down, z forward.
    angle_deg : the rotation angle |Q| in degrees.
    shift_px : the largest displacement in pixels that Q gives a point of the frame.
    rmse_px : root mean square reprojection error of the inliers, pixels.
    inlier_share : inliers / ratio-tested matches.
    n_matches, n_inliers : counts.
    sigma_px : f times the standard deviation of the rotation along its least-determined
        axis, pixels (:func:`sigma_px`, from the fit's covariance: the matches' noise
        only; systematic errors such as parallax from a moved mast are not in it).
    warnings : human-readable warnings.
    """

    camera: Camera
    rotation: np.ndarray
    rotation_deg: tuple[float, float, float]
    rotation_vector_deg: np.ndarray
    angle_deg: float
    shift_px: float
    rmse_px: float
    inlier_share: float
    n_matches: int
    n_inliers: int
    sigma_px: float
    warnings: list = field(default_factory=list)


# ----------------------------------------------------------------------------- rotations

def _hat(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def rotation_from_vector(w) -> np.ndarray:
    """Rodrigues: rotation vector (3,) in radians -> (3, 3)."""
    w = np.asarray(w, dtype=float)
    theta = float(np.linalg.norm(w))
    if theta < 1e-15:
        return np.eye(3) + _hat(w)
    K = _hat(w / theta)
    return np.eye(3) + math.sin(theta) * K + (1.0 - math.cos(theta)) * K @ K


def vector_from_rotation(Q: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rotation_from_vector` (angles below 180°), radians."""
    c = max(-1.0, min(1.0, (np.trace(Q) - 1.0) / 2.0))
    theta = math.acos(c)
    v = np.array([Q[2, 1] - Q[1, 2], Q[0, 2] - Q[2, 0], Q[1, 0] - Q[0, 1]])
    s = math.sin(theta)
    if s < 1e-12:
        return 0.5 * v
    return v * (theta / (2.0 * s))


def kabsch(a: np.ndarray, b: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """Rotations Q minimising sum w |Q a - b|², batched.

    a, b : (..., n, 3) unit vectors; w : (..., n) weights or None. Returns (..., 3, 3).
    """
    if w is not None:
        a = a * w[..., None]
    H = np.swapaxes(a, -1, -2) @ b  # sum a b^T
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.swapaxes(Vt, -1, -2) @ np.swapaxes(U, -1, -2)))
    D = np.zeros(H.shape)
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = d
    return np.swapaxes(Vt, -1, -2) @ D @ np.swapaxes(U, -1, -2)


# ----------------------------------------------------------------------------- camera model

def bearings(camera: Camera, uv: np.ndarray) -> np.ndarray:
    """Pixels (n, 2) -> unit undistorted bearings (n, 3) in the camera frame (NaN: no ray)."""
    xn, yn = camera.normalized_rays(uv)
    b = np.stack([xn, yn, np.ones_like(xn)], axis=-1)
    return b / np.linalg.norm(b, axis=-1, keepdims=True)


def pixels(camera: Camera, b: np.ndarray) -> np.ndarray:
    """Camera-frame directions (..., 3) -> pixels (..., 2) (NaN behind the camera)."""
    z = b[..., 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        zs = np.where(z > 1e-9, z, np.nan)
        xd, yd = camera.distort(b[..., 0] / zs, b[..., 1] / zs)
    return np.stack([camera.f * xd + camera.cx, camera.focal_y * yd + camera.cy], axis=-1)


def frame_samples(camera: Camera, n: int = 9) -> np.ndarray:
    """(m, 2) pixels: an n x n grid over the frame and its edge (shift measurements)."""
    W, H = camera.image_size
    u, v = np.meshgrid(np.linspace(-0.5, W - 0.5, n), np.linspace(-0.5, H - 0.5, n))
    return np.vstack([np.column_stack([u.ravel(), v.ravel()]), camera.frame_edge(2 * n, n)])


def rotation_shift_px(camera: Camera, Q: np.ndarray) -> float:
    """Largest pixel displacement of :func:`frame_samples` under the rotation Q."""
    uv = frame_samples(camera)
    b = bearings(camera, uv)
    ok = np.all(np.isfinite(b), axis=1)
    moved = pixels(camera, b[ok] @ Q.T)
    return float(np.nanmax(np.hypot(*(moved - uv[ok]).T), initial=0.0))


# ----------------------------------------------------------------------------- images

def grey_for_features(array: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """(H, W, bands) photo -> (H, W) uint8 grey for feature detection.

    The mean of the colour bands, stretched between its 0.5 and 99.5 percentiles (inside
    ``mask`` when given), then CLAHE.
    """
    import cv2

    bands = array.shape[2] if array.ndim == 3 else 1
    a = array.reshape(array.shape[0], array.shape[1], bands).astype(np.float32)
    if bands in (2, 4):  # drop alpha
        a = a[..., :bands - 1]
    g = a.mean(axis=2)
    sample = g[mask] if mask is not None and mask.any() else g
    lo, hi = np.percentile(sample[::max(1, sample.size // 200000)], [0.5, 99.5])
    g = np.clip((g - lo) * (255.0 / max(hi - lo, 1e-6)), 0, 255).astype(np.uint8)
    tiles = max(1, int(round(CLAHE_TILES * max(g.shape) / min(g.shape))))
    clahe = cv2.createCLAHE(clipLimit=CLAHE_CLIP, tileGridSize=(tiles, CLAHE_TILES)
                            if g.shape[1] >= g.shape[0] else (CLAHE_TILES, tiles))
    return clahe.apply(g)


def _features(grey: np.ndarray, mask: np.ndarray | None):
    """SIFT keypoints (n, 2) in the photo's pixels and descriptors (n, 128); photos over
    :data:`FEATURE_PIXELS` are searched at a reduced scale (keypoints mapped back)."""
    import cv2

    H, W = grey.shape
    s = min(1.0, math.sqrt(FEATURE_PIXELS / (W * H)))
    m = None if mask is None else mask.astype(np.uint8) * 255
    if s < 1.0:
        size = (max(1, round(W * s)), max(1, round(H * s)))
        grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
        if m is not None:
            m = cv2.resize(m, size, interpolation=cv2.INTER_NEAREST)
    sift = cv2.SIFT_create(nfeatures=N_FEATURES)
    kps, desc = sift.detectAndCompute(grey, m)
    uv = np.array([k.pt for k in kps], dtype=float).reshape(-1, 2)
    if s < 1.0:  # pixel centres: u = (u_small + 0.5) W / W_small - 0.5
        uv = (uv + 0.5) * np.array([W / grey.shape[1], H / grey.shape[0]]) - 0.5
    return uv, desc


def _match(desc_a, desc_b) -> np.ndarray:
    """(k, 2) index pairs passing the ratio test and mutual nearest neighbours."""
    import cv2

    if desc_a is None or desc_b is None or len(desc_a) < 2 or len(desc_b) < 2:
        return np.zeros((0, 2), int)
    flann = cv2.FlannBasedMatcher({"algorithm": 1, "trees": 4}, {"checks": 64})
    knn = flann.knnMatch(desc_a, desc_b, k=2)
    pairs = [(m[0].queryIdx, m[0].trainIdx) for m in knn
             if len(m) == 2 and m[0].distance < RATIO * m[1].distance]
    if not pairs:
        return np.zeros((0, 2), int)
    pairs = np.array(pairs, int)
    # one match per frame feature: keep the first (ties are rare and ambiguous anyway)
    _, first = np.unique(pairs[:, 1], return_index=True)
    return pairs[np.sort(first)]


# ----------------------------------------------------------------------------- fitting

def _reprojection(camera, Q, b_ref, uv):
    """(n,) pixel errors of the matches under Q (inf where not projectable)."""
    err = np.hypot(*(pixels(camera, b_ref @ Q.T) - uv).T)
    return np.where(np.isfinite(err), err, np.inf)


def _ransac(camera, b_ref, b_frm, uv_frm, rng) -> np.ndarray:
    """Boolean inliers (n,) of the best 2-match rotation (batched hypotheses)."""
    n = len(b_ref)
    i = rng.integers(0, n, RANSAC_ITERATIONS)
    j = rng.integers(0, n, RANSAC_ITERATIONS)
    sep = np.linalg.norm(np.cross(b_ref[i], b_ref[j]), axis=1)
    keep = sep > 10.0 / camera.f  # the two bearings at least ~10 px apart
    i, j = i[keep], j[keep]
    if len(i) == 0:
        return np.zeros(n, bool)
    Qs = kabsch(np.stack([b_ref[i], b_ref[j]], 1), np.stack([b_frm[i], b_frm[j]], 1))
    best, best_count = None, -1
    for chunk in range(0, len(Qs), 50):  # (50, n) errors at a time
        pred = pixels(camera, np.einsum("kab,nb->kna", Qs[chunk:chunk + 50], b_ref))
        err = np.hypot(*np.moveaxis(pred - uv_frm, -1, 0))
        counts = np.sum(err < RANSAC_PX, axis=1)
        k = int(np.argmax(counts))
        if counts[k] > best_count:
            best_count, best = int(counts[k]), err[k] < RANSAC_PX
    return best


def _refine(camera, Q0, b_ref, uv, w, loss):
    """Q refined on pixel reprojection errors: (Q, J (2n, 3) at the solution in px/rad)."""
    from scipy.optimize import least_squares

    sw = np.sqrt(w)

    def resid(x):
        Q = rotation_from_vector(x) @ Q0
        return ((pixels(camera, b_ref @ Q.T) - uv) * sw[:, None]).ravel()

    sol = least_squares(resid, np.zeros(3), loss=loss, f_scale=0.5, x_scale=1.0 / camera.f,
                        xtol=1e-14, ftol=1e-14, gtol=1e-14, method="trf")
    return rotation_from_vector(sol.x) @ Q0, sol.jac


def rotation_covariance(J: np.ndarray, r_w: np.ndarray) -> np.ndarray:
    """Covariance (3, 3) in rad² of the fitted rotation vector (the left perturbation of
    :func:`_refine`): s² (JᵀJ)⁻¹, J (2n, 3) and r_w (2n,) the weighted residuals (px),
    s² their sum of squares over 2n - 3; inf when singular."""
    dof = max(1, len(r_w) - 3)
    s2 = float(r_w @ r_w) / dof
    try:
        return s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return np.full((3, 3), np.inf)


def sigma_px(camera: Camera, cov: np.ndarray) -> float:
    """f times the standard deviation of the rotation along its least-determined axis:
    the pixel shift's standard deviation at the principal point for an axis in the image
    plane (about f·dθ), and about the optical axis a bound over the frame when its
    half-diagonal is under f."""
    if not np.all(np.isfinite(cov)):
        return math.inf
    return math.sqrt(max(float(np.max(np.linalg.eigvalsh(cov))), 0.0)) * camera.f


# ----------------------------------------------------------------------------- public

def _as_array(photo, what: str) -> tuple[np.ndarray, str]:
    from .photo import Photo, read_photo

    if isinstance(photo, Photo):
        return photo.array, photo.path or what
    if isinstance(photo, np.ndarray):
        return photo, what
    return read_photo(photo).array, os.fspath(photo)


def read_mask(mask, size: tuple[int, int]) -> np.ndarray | None:
    """A feature mask (H, W) bool, True = use, from a path, an array or None.

    An image file of the photo's size: 0 (black) = ignore (a timestamp, a logo, the
    mast), anything else = use; its first band counts.
    """
    if mask is None:
        return None
    arr, name = _as_array(mask, "mask")
    if arr.ndim == 3:
        arr = arr[..., 0]
    if (arr.shape[1], arr.shape[0]) != tuple(size):
        raise InputError(f"{name}: the mask is {arr.shape[1]}x{arr.shape[0]} pixels but the "
                         f"photo is {size[0]}x{size[1]}", input="mask")
    m = arr != 0
    if not m.any():
        raise InputError(f"{name}: the mask leaves no pixel to use (all 0)", input="mask")
    return m


def _distance_weights(camera: Camera, terrain, uv: np.ndarray) -> np.ndarray:
    """D / (D + median D) per reference pixel (D its depth along the optical axis, m), 0
    where it sees no terrain (sky, clouds)."""
    from .lookup import pixel_to_world

    d = pixel_to_world(camera, terrain, uv)[:, 3]  # z_cam, metres (NaN: no terrain)
    hit = np.isfinite(d)
    if not hit.any():
        return np.zeros(len(uv))
    med = float(np.median(d[hit]))
    return np.where(hit, d / (d + med), 0.0)


@dataclass(frozen=True)
class Reference:
    """A reference frame prepared once for many frames (:meth:`prepare`).

    camera : the reference Camera. uv : (n, 2) its SIFT keypoints' pixels; descriptors :
    (n, 128) float32; bearings : (n, 3) their undistorted unit bearings; weights : (n,)
    1, or with a DEM D / (D + median D) (0 = sees no terrain: such keypoints are dropped);
    mask : (H, W) bool feature mask or None; name, camera_path : for the record.
    """

    camera: Camera
    uv: np.ndarray
    descriptors: np.ndarray | None
    bearings: np.ndarray
    weights: np.ndarray
    mask: np.ndarray | None
    name: str
    camera_path: str | None = None

    @classmethod
    def prepare(cls, reference_photo, reference_camera, mask=None,
                terrain=None) -> Reference:
        """Features of the reference photo (arguments as :func:`reorient`'s)."""
        cam = reference_camera if isinstance(reference_camera, Camera) else \
            Camera.load(reference_camera)
        cam_path = None if isinstance(reference_camera, Camera) else \
            os.fspath(reference_camera)
        ref, name = _as_array(reference_photo, "reference photo")
        _check_size(ref, name, cam)
        use = read_mask(mask, cam.image_size)
        uv, desc = _features(grey_for_features(ref, use), use)
        b = bearings(cam, uv)
        keep = np.all(np.isfinite(b), axis=1)
        w = np.ones(len(uv))
        if terrain is not None and keep.any():
            w[keep] = _distance_weights(cam, terrain, uv[keep])
            keep &= w > 0
        return cls(cam, uv[keep], None if desc is None else desc[keep], b[keep], w[keep],
                   use, name, cam_path)


def _check_size(arr: np.ndarray, name: str, cam: Camera) -> None:
    if (arr.shape[1], arr.shape[0]) != cam.image_size:
        raise InputError(f"{name}: the photo is {arr.shape[1]}x{arr.shape[0]} pixels but the "
                         f"reference camera's image_size is {cam.image_size[0]}x"
                         f"{cam.image_size[1]}")


def reorient(photo, reference_photo, reference_camera=None, *, mask=None, terrain=None,
             seed: int = 0) -> ReorientResult:
    """The frame's camera: the reference's position and lens, the frame's own rotation.

    photo, reference_photo : paths, :class:`~glmono.photo.Photo` or (H, W[, bands])
        arrays of the same size as ``reference_camera.image_size``; reference_photo may
        also be a :class:`Reference` prepared once for many frames (then
        reference_camera, mask and terrain are the Reference's and must be None).
    reference_camera : the calibrated reference :class:`Camera` or its camera.json path.
    mask : features are used only where it is nonzero (path, array (H, W) or None); the
        same mask applies to both photos (a timestamp overlay, the mast).
    terrain : optional :class:`~glmono.terrain.Terrain` seen by the reference camera:
        drops features that see no terrain, down-weights near ground.
    seed : RANSAC's random seed (results are reproducible).

    Raises CalibrationError (one line) when the frame cannot be aligned, InputError for
    inputs of the wrong size.
    """
    if isinstance(reference_photo, Reference):
        if reference_camera is not None or mask is not None or terrain is not None:
            raise InputError("reorient: a prepared Reference carries its camera, mask and "
                             "terrain (give them to Reference.prepare)")
        ref = reference_photo
    else:
        if reference_camera is None:
            raise InputError("reorient: the reference camera is missing")
        ref = Reference.prepare(reference_photo, reference_camera, mask, terrain)
    cam = ref.camera
    frame, name = _as_array(photo, "photo")
    _check_size(frame, name, cam)
    uv_f, d_f = _features(grey_for_features(frame, ref.mask), ref.mask)
    pairs = _match(ref.descriptors, d_f)
    uv_f = uv_f[pairs[:, 1]]
    b_r, w = ref.bearings[pairs[:, 0]], ref.weights[pairs[:, 0]]
    b_f = bearings(cam, uv_f)
    ok = np.all(np.isfinite(b_f), axis=1)
    uv_f, b_r, b_f, w = uv_f[ok], b_r[ok], b_f[ok], w[ok]
    n_matches = len(uv_f)
    if n_matches < MIN_INLIERS:
        raise CalibrationError(f"{name}: cannot align with the reference: only {n_matches} "
                               f"feature matches (fog, a covered lens or another scene?)")

    inl = _ransac(cam, b_r, b_f, uv_f, np.random.default_rng(seed))
    if inl.sum() < 3:
        raise CalibrationError(f"{name}: cannot align with the reference: no consistent "
                               f"rotation among {n_matches} matches")
    Q = kabsch(b_r[inl], b_f[inl], w[inl])
    Q, _ = _refine(cam, Q, b_r[inl], uv_f[inl], w[inl], "soft_l1")
    err = _reprojection(cam, Q, b_r, uv_f)
    J = None
    for _ in range(2):  # final inliers from the robust scale of the refined fit
        near = err < RANSAC_PX
        # sigma per axis from the median error length (Rayleigh: median = 1.1774 sigma)
        sigma = float(np.median(err[near])) / 1.1774 if near.any() else RANSAC_PX
        inl = err < min(RANSAC_PX, max(FINAL_SIGMAS * sigma, 0.5))
        if inl.sum() < MIN_INLIERS:
            break
        Q, J = _refine(cam, Q, b_r[inl], uv_f[inl], w[inl], "linear")
        err = _reprojection(cam, Q, b_r, uv_f)
    n_inl = int(inl.sum())
    share = n_inl / n_matches
    if n_inl < MIN_INLIERS or J is None:
        raise CalibrationError(f"{name}: cannot align with the reference: {n_inl} consistent "
                               f"matches of {n_matches} (at least {MIN_INLIERS} needed; fog, "
                               f"a covered lens or another scene?)")
    if share < MIN_INLIER_SHARE:
        raise CalibrationError(f"{name}: cannot align with the reference: only "
                               f"{100 * share:.0f} % of {n_matches} matches agree on one "
                               f"rotation (at least {100 * MIN_INLIER_SHARE:.0f} % needed)")
    W, H = cam.image_size
    span = np.ptp(uv_f[inl], axis=0)
    cover = float(span[0] * span[1]) / (W * H)
    if cover < MIN_COVER:
        raise CalibrationError(f"{name}: cannot align with the reference: the matches cover "
                               f"only {100 * cover:.1f} % of the frame")
    r = (pixels(cam, b_r[inl] @ Q.T) - uv_f[inl])
    r_w = (r * np.sqrt(w[inl])[:, None]).ravel()
    sigma = sigma_px(cam, rotation_covariance(J, r_w))
    if not sigma <= MAX_SIGMA_PX:
        raise CalibrationError(f"{name}: cannot align with the reference: the rotation is "
                               f"ill-determined (standard deviation {sigma:.2f} px)")
    rmse = float(np.sqrt(np.mean(np.sum(r * r, axis=1))))

    R = Q @ cam.R
    pan, tilt, roll = angles_from_rotation(R)
    rvec = np.degrees(vector_from_rotation(Q))
    def wrapped(a):  # degrees into [-180, 180)
        return (a + 180.0) % 360.0 - 180.0

    delta = (wrapped(pan - cam.pan), tilt - cam.tilt, wrapped(roll - cam.roll))
    shift = rotation_shift_px(cam, Q)
    warnings = []
    if shift > 0.1 * min(W, H):
        warnings.append(f"the frame is turned by {shift:.0f} px against the reference: "
                        "check that it is the same camera")
    record = {
        "method": "reorient",
        "reference": {"photo": ref.name, "camera": ref.camera_path},
        "rotation_deg": {"pan": delta[0], "tilt": delta[1], "roll": delta[2]},
        "rotation_vector_deg": rvec.tolist(),
        "rotation_axes": "rotation_deg: frame minus reference pan (about the vertical), tilt "
                         "(about the camera's horizontal right axis), roll (about the optical "
                         "axis); rotation_vector_deg: axis*angle about the reference camera's "
                         "x (right), y (down), z (forward)",
        "angle_deg": float(np.linalg.norm(rvec)), "shift_px": shift, "rmse_px": rmse,
        "inlier_share": share, "n_matches": n_matches, "n_inliers": n_inl,
        "sigma_px": sigma,
        "warnings": warnings,
    }
    out = cam.replace(pan=pan, tilt=tilt, roll=roll, calibration=record)
    return ReorientResult(camera=out, rotation=Q, rotation_deg=delta, rotation_vector_deg=rvec,
                          angle_deg=float(np.linalg.norm(rvec)), shift_px=shift, rmse_px=rmse,
                          inlier_share=share, n_matches=n_matches, n_inliers=n_inl,
                          sigma_px=sigma, warnings=warnings)
