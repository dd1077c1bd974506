"""The camera model: pose, intrinsics, Brown–Conrady distortion, Earth curvature.

This module is the single source of truth for glmono's geometry. The shaders and the
calibration implement the same equations and the tests hold them against this file.

Conventions (see DESIGN.md):

* World: the DEM's projected CRS in metres, x = easting, y = northing, z = height.
* Pixels (u, v): u right, v down, (0, 0) is the CENTRE of the top-left pixel (OpenCV).
  The image frame spans u in [-0.5, W - 0.5] and v in [-0.5, H - 0.5].
* Camera frame (OpenCV): x right, y down, z forward. x_cam = R (X - C).
* pan: azimuth of the optical axis in degrees clockwise from grid north (90 = east);
  tilt: elevation of the optical axis above the horizontal (negative = looking down);
  roll: rotation about the optical axis, positive = camera turned clockwise as seen
  from behind (the horizon then runs from lower left to upper right in the image).
* Distortion in OpenCV's order and form (k1, k2, p1, p2, k3) on normalized coordinates
  (xn, yn) = (x_cam / z_cam, y_cam / z_cam).
* Curvature and refraction: the camera sees a point at the apparent height
  z' = z - (1 - k) D² / (2 R_E), D = horizontal distance from the camera. Rays are
  straight lines in that apparent space.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import CameraError

EARTH_RADIUS_M = 6371000.0
DEFAULT_REFRACTION = 0.13

#: The adjustable parameters, in the order of :meth:`Camera.to_vector`: the seed paper's
#: 14 and the vertical focal length fy (non-square pixels), last.
PARAMETER_NAMES = ("x", "y", "z", "pan", "tilt", "roll", "f", "cx", "cy",
                   "k1", "k2", "k3", "p1", "p2", "fy")
DISTORTION_NAMES = ("k1", "k2", "k3", "p1", "p2")


def _cross3(a, b) -> np.ndarray:
    """a × b of two 3-vectors, numpy.cross's formula (the same float64 result) without
    its axis handling, which cost ~90 % of rotation_from_angles."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def rotation_from_angles(pan: float, tilt: float, roll: float) -> np.ndarray:
    """World→camera rotation R (3, 3) from pan, tilt, roll in degrees (DESIGN.md)."""
    a, b, g = np.radians([pan, tilt, roll])
    d = np.array([math.sin(a) * math.cos(b), math.cos(a) * math.cos(b), math.sin(b)])
    h = np.array([math.cos(a), -math.sin(a), 0.0])
    up = _cross3(h, d)
    cam_x = math.cos(g) * h - math.sin(g) * up
    cam_y = -(math.sin(g) * h + math.cos(g) * up)
    return np.vstack([cam_x, cam_y, d])


@functools.lru_cache(maxsize=1024)
def _kept_rotation(pan: float, tilt: float, roll: float) -> np.ndarray:
    """:func:`rotation_from_angles`, read-only, kept for the last 1024 orientations (a
    least-squares fit asks for it at every evaluation, its numerical Jacobian mostly
    with the orientation unchanged)."""
    R = rotation_from_angles(pan, tilt, roll)
    R.setflags(write=False)
    return R


@functools.lru_cache(maxsize=1024)
def _frame_radius(W: int, H: int, cx: float, cy: float, f: float, fy: float) -> float:
    """:meth:`Camera.frame_radius` of a frame W x H with these intrinsics (kept)."""
    us = np.array([-0.5, W - 0.5])
    vs = np.array([-0.5, H - 0.5])
    xd = (us - cx) / f
    yd = (vs - cy) / fy
    return float(np.max(np.hypot(*np.meshgrid(xd, yd))))


def angles_from_rotation(R: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`rotation_from_angles`: (pan, tilt, roll) in degrees.

    R must be a proper rotation (det +1). For an optical axis pointing straight up or
    down the pan is undefined; it is then taken from the camera's up direction.
    """
    R = np.asarray(R, dtype=float)
    d = R[2]
    tilt = math.degrees(math.asin(max(-1.0, min(1.0, d[2]))))
    horiz = math.hypot(d[0], d[1])
    if horiz > 1e-12:
        pan = math.degrees(math.atan2(d[0], d[1]))
    else:  # nadir or zenith view: pan from the image's "up" (−camera y), roll = 0
        up = -R[1] if d[2] < 0 else R[1]
        pan = math.degrees(math.atan2(up[0], up[1]))
    a = math.radians(pan)
    h = np.array([math.cos(a), -math.sin(a), 0.0])
    up = _cross3(h, d)
    roll = math.degrees(math.atan2(-float(R[0] @ up), float(R[0] @ h)))
    return pan % 360.0, tilt, roll


@functools.lru_cache(maxsize=256)
def fold_radius(k1: float, k2: float, k3: float) -> float:
    """Undistorted radius where the radial distortion r·s(r) stops growing (inf if never).

    It is the smallest positive root of d/dr [r (1 + k1 r² + k2 r⁴ + k3 r⁶)] =
    1 + 3 k1 r² + 5 k2 r⁴ + 7 k3 r⁶. Past it the model folds back and is not one-to-one.
    """
    coeffs = [7.0 * k3, 5.0 * k2, 3.0 * k1, 1.0]  # polynomial in t = r²
    while coeffs and coeffs[0] == 0.0:
        coeffs.pop(0)
    if len(coeffs) <= 1:
        return math.inf
    roots = np.roots(coeffs)
    t = [r.real for r in roots if abs(r.imag) < 1e-12 * max(1.0, abs(r)) and r.real > 0]
    return math.sqrt(min(t)) if t else math.inf


@dataclass(frozen=True)
class Camera:
    """A calibrated oblique camera.

    Attributes
    ----------
    image_size : (W, H) in pixels.
    position : projection centre (x, y, z) in the world CRS, metres.
    pan, tilt, roll : orientation in degrees. pan = azimuth of the optical axis,
        clockwise from grid north (90 = looking east); tilt = elevation of the optical
        axis above the horizontal (negative = looking down); roll = rotation about the
        optical axis, positive = camera turned clockwise as seen from behind it.
    f : focal length in pixels (horizontal). fy : vertical focal length in pixels for
        non-square pixels; None means fy = f.
    cx, cy : principal point in pixels, (0, 0) = centre of the top-left pixel. None
        means the image centre ((W - 1) / 2, (H - 1) / 2).
    k1, k2, k3, p1, p2 : Brown–Conrady distortion (OpenCV's form).
    curvature : apply Earth curvature and refraction. refraction : coefficient k.
    crs : the world CRS as a string (EPSG code or WKT), or None.
    clearance : horizontal radius in metres around the projection centre inside which
        every render pass ignores the DEM (its vertices there count as holes): the
        camera's own ground, which a coarse DEM can put above a camera on a summit or a
        roof. None (the default) = derived from the DEM by each pass
        (glmono.ground.resolve_clearance: 0 unless the camera stands under the surface
        or within its uncertainty); 0 = none. A setting of the run, not of the camera:
        camera.json does not store it.
    calibration : free-form calibration record (residuals, covariance), or None.
    """

    image_size: tuple[int, int]
    position: tuple[float, float, float]
    pan: float
    tilt: float
    roll: float
    f: float
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    k1: float = 0.0
    k2: float = 0.0
    k3: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    curvature: bool = True
    refraction: float = DEFAULT_REFRACTION
    crs: str | None = None
    clearance: float | None = None
    calibration: dict | None = field(default=None, compare=False, repr=False)

    def __post_init__(self):
        W, H = (int(v) for v in self.image_size)
        object.__setattr__(self, "image_size", (W, H))
        object.__setattr__(self, "position", tuple(float(v) for v in self.position))
        if self.cx is None:
            object.__setattr__(self, "cx", (W - 1) / 2.0)
        if self.cy is None:
            object.__setattr__(self, "cy", (H - 1) / 2.0)
        if W <= 0 or H <= 0:
            raise CameraError(f"image_size must be positive, got {self.image_size}")
        numbers = [*self.position, self.pan, self.tilt, self.roll, self.f, self.cx,
                   self.cy, self.k1, self.k2, self.k3, self.p1, self.p2, self.refraction]
        if self.fy is not None:
            numbers.append(self.fy)
        if not all(math.isfinite(float(v)) for v in numbers):
            raise CameraError("camera parameters must be finite numbers (found NaN or inf)")
        if self.f <= 0 or (self.fy is not None and self.fy <= 0):
            raise CameraError(f"focal length must be positive, got f={self.f}, fy={self.fy}")
        if self.clearance is not None and not (math.isfinite(float(self.clearance))
                                               and self.clearance >= 0):
            raise CameraError(f"the clearance must be a number of metres >= 0, got "
                              f"{self.clearance}")

    # ------------------------------------------------------------------ basics
    @property
    def width(self) -> int:
        return self.image_size[0]

    @property
    def height(self) -> int:
        return self.image_size[1]

    @property
    def focal_y(self) -> float:
        """Vertical focal length in pixels (fy, or f when fy is not set)."""
        return float(self.f if self.fy is None else self.fy)

    @property
    def center(self) -> np.ndarray:
        """Projection centre C, shape (3,), float64, world metres."""
        return np.array(self.position, dtype=float)

    @property
    def R(self) -> np.ndarray:
        """World→camera rotation, shape (3, 3); rows are camera x, y, z in world axes."""
        return _kept_rotation(float(self.pan), float(self.tilt), float(self.roll)).copy()

    @property
    def K(self) -> np.ndarray:
        """OpenCV camera matrix, shape (3, 3)."""
        return np.array([[self.f, 0.0, self.cx], [0.0, self.focal_y, self.cy], [0, 0, 1.0]])

    @property
    def curvature_coefficient(self) -> float:
        """c in z' = z - c D² (1/m); 0 when curvature is off."""
        if not self.curvature:
            return 0.0
        return (1.0 - self.refraction) / (2.0 * EARTH_RADIUS_M)

    def replace(self, **changes) -> Camera:
        """A copy with some fields changed (dataclasses.replace)."""
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ distortion
    @property
    def has_distortion(self) -> bool:
        return any(getattr(self, n) != 0.0 for n in DISTORTION_NAMES)

    @property
    def fold_radius(self) -> float:
        """Undistorted normalized radius past which the radial model folds (inf if never)."""
        return fold_radius(self.k1, self.k2, self.k3)

    def distort(self, xn, yn):
        """Normalized undistorted → normalized distorted coordinates (arrays, any shape)."""
        xn = np.asarray(xn, dtype=float)
        yn = np.asarray(yn, dtype=float)
        r2 = xn * xn + yn * yn
        s = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        xd = xn * s + 2.0 * self.p1 * xn * yn + self.p2 * (r2 + 2.0 * xn * xn)
        yd = yn * s + self.p1 * (r2 + 2.0 * yn * yn) + 2.0 * self.p2 * xn * yn
        return xd, yd

    def _distortion_jacobian(self, xn, yn):
        r2 = xn * xn + yn * yn
        s = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        sp = self.k1 + r2 * (2.0 * self.k2 + 3.0 * self.k3 * r2)  # ds / d(r²)
        a = s + 2.0 * xn * xn * sp + 2.0 * self.p1 * yn + 6.0 * self.p2 * xn
        b = 2.0 * xn * yn * sp + 2.0 * self.p1 * xn + 2.0 * self.p2 * yn
        d = s + 2.0 * yn * yn * sp + 6.0 * self.p1 * yn + 2.0 * self.p2 * xn
        return a, b, b, d

    def undistort(self, xd, yd):
        """Normalized distorted → normalized undistorted coordinates.

        Accurate to ~1e-12 in normalized units (far below 1e-6 px). Points that the model
        cannot reach (past the fold of the radial function) come back as NaN.
        """
        xd = np.asarray(xd, dtype=float)
        yd = np.asarray(yd, dtype=float)
        if not self.has_distortion:
            return xd.copy(), yd.copy()
        rfold = self.fold_radius
        k1, k2, k3 = self.k1, self.k2, self.k3

        def radial(r):
            r2 = r * r
            return r * (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3)))

        def radial_slope(r):
            r2 = r * r
            return 1.0 + r2 * (3.0 * k1 + r2 * (5.0 * k2 + r2 * 7.0 * k3))

        # 1) radial part alone: solve r·s(r) = rd on [0, rfold) by safeguarded Newton.
        rd = np.hypot(xd, yd)
        hi_val = radial(rfold) if math.isfinite(rfold) else math.inf
        hi = np.full(rd.shape, rfold if math.isfinite(rfold) else 1.0)
        if not math.isfinite(rfold):  # grow the bracket until it holds rd
            for _ in range(60):
                small = radial(hi) < rd
                if not small.any():
                    break
                hi = np.where(small, hi * 2.0, hi)
        reachable = rd <= hi_val
        lo = np.zeros_like(rd)
        r = np.clip(rd, 0.0, hi)
        for _ in range(60):
            fr = radial(r) - rd
            lo = np.where(fr < 0, r, lo)
            hi = np.where(fr > 0, r, hi)
            with np.errstate(divide="ignore", invalid="ignore"):
                r_new = r - fr / radial_slope(r)
            bad = ~((r_new > lo) & (r_new < hi))
            r_new = np.where(bad, 0.5 * (lo + hi), r_new)
            if np.all(np.abs(r_new - r) <= 1e-15 * np.maximum(1.0, r)):
                r = r_new
                break
            r = r_new
        with np.errstate(invalid="ignore", divide="ignore"):
            scale = np.where(rd > 0, r / rd, 1.0)
        xn, yn = xd * scale, yd * scale
        # 2) full model with tangential terms: 2-D Newton from the radial solution.
        if self.p1 != 0.0 or self.p2 != 0.0:
            for _ in range(20):
                ex, ey = self.distort(xn, yn)
                ex, ey = ex - xd, ey - yd
                a, b, c, d = self._distortion_jacobian(xn, yn)
                det = a * d - b * c
                dx = (d * ex - b * ey) / det
                dy = (a * ey - c * ex) / det
                xn, yn = xn - dx, yn - dy
                if np.nanmax(np.abs(dx) + np.abs(dy), initial=0.0) < 1e-15:
                    break
        ex, ey = self.distort(xn, yn)
        ok = reachable & (np.hypot(ex - xd, ey - yd) < 1e-10)
        if math.isfinite(rfold):
            ok &= np.hypot(xn, yn) < rfold
        xn = np.where(ok, xn, np.nan)
        yn = np.where(ok, yn, np.nan)
        return xn, yn

    def frame_radius(self) -> float:
        """Largest distorted normalized radius of the image frame (its farthest corner)."""
        W, H = self.image_size
        return _frame_radius(W, H, float(self.cx), float(self.cy), float(self.f),
                             self.focal_y)

    def is_one_to_one(self) -> bool:
        """True when every pixel of the frame has a ray (the distortion does not fold)."""
        rfold = self.fold_radius
        if not math.isfinite(rfold):
            return True
        u, v = self.frame_edge(64, 64).T
        xn, _ = self.undistort((u - self.cx) / self.f, (v - self.cy) / self.focal_y)
        return bool(np.all(np.isfinite(xn)))

    def frame_edge(self, nu: int, nv: int, margin: float = 0.0) -> np.ndarray:
        """(2 nu + 2 nv, 2) pixel positions on the frame's outer edges (pixel edges
        u = -0.5 .. W - 0.5, v = -0.5 .. H - 0.5, moved out by ``margin`` pixels): nu
        evenly spaced along the top and the bottom, nv along each side, corners
        included."""
        W, H = self.image_size
        u0, u1, v0, v1 = -0.5 - margin, W - 0.5 + margin, -0.5 - margin, H - 0.5 + margin
        u = np.concatenate([np.linspace(u0, u1, nu), np.full(nv, u0),
                            np.linspace(u0, u1, nu), np.full(nv, u1)])
        v = np.concatenate([np.full(nu, v0), np.linspace(v0, v1, nv),
                            np.full(nu, v1), np.linspace(v0, v1, nv)])
        return np.column_stack([u, v])

    # ------------------------------------------------------------------ projection
    def apparent_height(self, xyz) -> np.ndarray:
        """Heights as the camera sees them: z - c D², shape (n,), metres."""
        xyz = np.asarray(xyz, dtype=float)
        c = self.curvature_coefficient
        if c == 0.0:
            return xyz[..., 2].copy()
        C = self.center
        d2 = (xyz[..., 0] - C[0]) ** 2 + (xyz[..., 1] - C[1]) ** 2
        return xyz[..., 2] - c * d2

    def world_to_camera(self, xyz) -> np.ndarray:
        """World points (n, 3) → camera-frame coordinates (n, 3), curvature applied."""
        xyz = np.asarray(xyz, dtype=float)
        app = np.stack([xyz[..., 0], xyz[..., 1], self.apparent_height(xyz)], axis=-1)
        return (app - self.center) @ self.R.T

    def project(self, xyz, return_depth: bool = False):
        """World points (n, 3) (true heights) → pixels (n, 2).

        Points behind the camera (z_cam <= 0) give NaN. With ``return_depth`` also
        returns z_cam (n,) in metres.
        """
        pc = self.world_to_camera(xyz)
        z = pc[..., 2]
        with np.errstate(invalid="ignore", divide="ignore"):
            zs = np.where(z > 0, z, np.nan)
            xd, yd = self.distort(pc[..., 0] / zs, pc[..., 1] / zs)
        uv = np.stack([self.f * xd + self.cx, self.focal_y * yd + self.cy], axis=-1)
        return (uv, z) if return_depth else uv

    def normalized_rays(self, uv):
        """Pixels (n, 2) → undistorted normalized coordinates (xn, yn), NaN if no ray."""
        uv = np.asarray(uv, dtype=float)
        xd = (uv[..., 0] - self.cx) / self.f
        yd = (uv[..., 1] - self.cy) / self.focal_y
        return self.undistort(xd, yd)

    def rays(self, uv) -> np.ndarray:
        """Pixels (n, 2) → unit ray directions (n, 3) in world axes (apparent space).

        A ray starts at :attr:`center`; a point on it at distance t is C + t·d with its
        apparent height, i.e. the true height is that z plus c·D². NaN where the pixel has
        no ray (past the fold of the distortion).
        """
        xn, yn = self.normalized_rays(uv)
        d = np.stack([xn, yn, np.ones_like(xn)], axis=-1) @ self.R
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def in_frame(self, uv) -> np.ndarray:
        """Boolean mask (n,): pixel positions inside the image frame."""
        uv = np.asarray(uv, dtype=float)
        W, H = self.image_size
        return ((uv[..., 0] >= -0.5) & (uv[..., 0] <= W - 0.5)
                & (uv[..., 1] >= -0.5) & (uv[..., 1] <= H - 0.5))

    # ------------------------------------------------------------------ parameters
    def to_vector(self) -> np.ndarray:
        """The 15 parameters in :data:`PARAMETER_NAMES` order, float64 (fy = focal_y)."""
        return np.array([*self.position, self.pan, self.tilt, self.roll, self.f,
                         self.cx, self.cy, self.k1, self.k2, self.k3, self.p1, self.p2,
                         self.focal_y])

    def with_vector(self, vec) -> Camera:
        """A copy with the parameters replaced (PARAMETER_NAMES order; 14 or 15 values).

        Square pixels stay square: when this camera has no fy of its own and the fy value
        is left at its focal_y (or not given), fy keeps following f. Any other fy value
        sets a separate vertical focal length.
        """
        v = [float(x) for x in vec]
        fy = self.fy
        if len(v) > 14 and not (self.fy is None and v[14] == self.focal_y):
            fy = v[14]
        return self.replace(position=tuple(v[0:3]), pan=v[3], tilt=v[4], roll=v[5],
                            f=v[6], cx=v[7], cy=v[8], k1=v[9], k2=v[10], k3=v[11],
                            p1=v[12], p2=v[13], fy=fy)

    # ------------------------------------------------------------------ OpenCV
    def opencv(self) -> dict:
        """The OpenCV form: K (3, 3), dist [k1, k2, p1, p2, k3], R (3, 3), t (3,).

        x_cam = R X + t with X in the CRS. OpenCV knows no Earth curvature: with
        ``curvature`` on, apply :meth:`apparent_height` to points before projecting.
        """
        R = self.R
        return {"K": self.K.tolist(), "dist": [self.k1, self.k2, self.p1, self.p2, self.k3],
                "R": R.tolist(), "t": (-R @ self.center).tolist()}

    @classmethod
    def from_opencv(cls, K, dist, R, t, image_size, **kwargs) -> Camera:
        """Build a camera from OpenCV's K, dist (4, 5 or more terms), R (or rvec), t."""
        K = np.asarray(K, dtype=float)
        R = np.asarray(R, dtype=float)
        if R.shape in ((3,), (3, 1), (1, 3)):
            R = _rodrigues(R.ravel())
        t = np.asarray(t, dtype=float).ravel()
        if K.shape != (3, 3) or R.shape != (3, 3) or t.shape != (3,):
            raise CameraError("opencv block needs K 3x3, R 3x3 (or rvec) and t of length 3")
        if abs(np.linalg.det(R) - 1.0) > 1e-6 or np.abs(R @ R.T - np.eye(3)).max() > 1e-6:
            raise CameraError("opencv R is not a proper rotation matrix")
        dist = [float(x) for x in np.asarray(dist, dtype=float).ravel()] + [0.0] * 5
        if any(x != 0.0 for x in dist[5:]):
            raise CameraError("opencv dist has terms beyond k1, k2, p1, p2, k3 (unsupported)")
        k1, k2, p1, p2, k3 = dist[:5]
        pan, tilt, roll = angles_from_rotation(R)
        C = -R.T @ t
        fy = float(K[1, 1])
        return cls(image_size=tuple(image_size), position=tuple(C), pan=pan, tilt=tilt,
                   roll=roll, f=float(K[0, 0]), fy=None if fy == K[0, 0] else fy,
                   cx=float(K[0, 2]), cy=float(K[1, 2]), k1=k1, k2=k2, k3=k3, p1=p1,
                   p2=p2, **kwargs)

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict:
        """The camera.json document (DESIGN.md schema), with the opencv block."""
        doc: dict[str, Any] = {"glmono_camera": 1, "image_size": list(self.image_size),
                               "crs": self.crs, "position": list(self.position),
                               "pan": self.pan, "tilt": self.tilt, "roll": self.roll,
                               "f": self.f}
        if self.fy is not None:
            doc["fy"] = self.fy
        doc["principal_point"] = [self.cx, self.cy]
        doc["distortion"] = {n: getattr(self, n) for n in DISTORTION_NAMES}
        doc["curvature"] = self.curvature
        doc["refraction"] = self.refraction
        doc["opencv"] = self.opencv()
        if self.calibration is not None:
            doc["calibration"] = self.calibration
        return doc

    @classmethod
    def from_dict(cls, doc: dict, source: str = "camera") -> Camera:
        """Read a camera.json document; raises CameraError naming what is wrong."""
        if not isinstance(doc, dict):
            raise CameraError(f"{source}: not a JSON object")
        if doc.get("type") in ("FeatureCollection", "Feature") or not (
                {"glmono_camera", "image_size", "opencv", "position"} & set(doc)):
            what = "a GeoJSON file" if "type" in doc else "a JSON file without camera keys"
            raise CameraError(f"{source}: not a camera file ({what}; a camera.json has "
                              "glmono_camera, image_size, position, ...)")
        version = doc.get("glmono_camera", 1)
        if version != 1:
            raise CameraError(f"{source}: unsupported glmono_camera version {version!r}")
        try:
            image_size = _numbers(doc, "image_size", 2, source)
            if any(v != int(v) or v <= 0 for v in image_size):
                raise CameraError(f"{source}: image_size must be two positive integers")
            common = {"image_size": tuple(int(v) for v in image_size),
                      "crs": doc.get("crs"),
                      "curvature": bool(doc.get("curvature", True)),
                      "refraction": _number(doc, "refraction", source, DEFAULT_REFRACTION),
                      "calibration": doc.get("calibration")}
            native_keys = ("position", "pan", "tilt", "roll", "f")
            has_native = any(k in doc for k in native_keys)
            cam_native = cam_cv = None
            if has_native:
                missing = [k for k in native_keys if k not in doc]
                if missing:
                    raise CameraError(f"{source}: missing key(s) {', '.join(missing)}")
                pp = doc.get("principal_point")
                if pp is not None:
                    pp = _numbers(doc, "principal_point", 2, source)
                dist = doc.get("distortion") or {}
                if not isinstance(dist, dict):
                    raise CameraError(f"{source}: 'distortion' must be an object")
                unknown = set(dist) - set(DISTORTION_NAMES)
                if unknown:
                    raise CameraError(f"{source}: unknown distortion term(s) {sorted(unknown)}")
                cam_native = cls(
                    position=tuple(_numbers(doc, "position", 3, source)),
                    pan=_number(doc, "pan", source), tilt=_number(doc, "tilt", source),
                    roll=_number(doc, "roll", source), f=_number(doc, "f", source),
                    fy=_number(doc, "fy", source, None),
                    cx=None if pp is None else pp[0], cy=None if pp is None else pp[1],
                    **{n: _number(dist, n, source, 0.0) for n in DISTORTION_NAMES},
                    **common)
            if "opencv" in doc:
                cv = doc["opencv"]
                if not isinstance(cv, dict) or not {"K", "R", "t"} <= set(cv):
                    raise CameraError(f"{source}: 'opencv' needs keys K, R, t (and dist)")
                try:
                    cam_cv = cls.from_opencv(cv["K"], cv.get("dist", []), cv["R"], cv["t"],
                                             **common)
                except (TypeError, ValueError) as exc:
                    if isinstance(exc, CameraError):
                        raise
                    raise CameraError(f"{source}: malformed opencv block ({exc})") from None
            if cam_native is None and cam_cv is None:
                raise CameraError(f"{source}: missing key(s) position, pan, tilt, roll, f "
                                  "(or an 'opencv' block)")
            if cam_native is not None and cam_cv is not None:
                gap = corner_disagreement(cam_native, cam_cv)
                if not gap <= 1e-6:
                    raise CameraError(f"{source}: the opencv block and the native parameters "
                                      f"disagree by {gap:.3g} px on the frame corners")
            return cam_native if cam_native is not None else cam_cv
        except CameraError as exc:
            if str(exc).startswith(source):
                raise
            raise CameraError(f"{source}: {exc}") from None

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def save(self, path: str | os.PathLike) -> None:
        """Write camera.json atomically (temporary file, then rename)."""
        from .io import atomic_path

        with atomic_path(path) as tmp, open(tmp, "w") as fh:
            fh.write(self.to_json() + "\n")

    @classmethod
    def load(cls, path: str | os.PathLike) -> Camera:
        """Read camera.json; CameraError with the file name on any problem."""
        name = os.fspath(path)
        try:
            with open(path) as fh:
                doc = json.load(fh)
        except FileNotFoundError:
            raise CameraError(f"{name}: camera file not found") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise CameraError(f"{name}: cannot read camera file ({exc})") from None
        except json.JSONDecodeError as exc:
            raise CameraError(f"{name}: not valid JSON ({exc.msg} at line {exc.lineno})") \
                from None
        return cls.from_dict(doc, source=name)


def corner_disagreement(a: Camera, b: Camera, distance: float = 100.0) -> float:
    """Largest pixel gap between two cameras' images of a's frame corners (pinhole part).

    Points at ``distance`` metres along a's corner rays are projected by b, curvature
    ignored (it is not part of the OpenCV form).
    """
    W, H = a.image_size
    uv = np.array([[-0.5, -0.5], [W - 0.5, -0.5], [-0.5, H - 0.5], [W - 0.5, H - 0.5],
                   [(W - 1) / 2, (H - 1) / 2]])
    a0, b0 = a.replace(curvature=False), b.replace(curvature=False)
    rays = a0.rays(uv)
    ok = np.all(np.isfinite(rays), axis=1)
    if not ok.any():
        return math.inf
    pts = a0.center + distance * rays[ok]
    return float(np.max(np.abs(b0.project(pts) - uv[ok])))


def _rodrigues(rvec: np.ndarray) -> np.ndarray:
    theta = float(np.linalg.norm(rvec))
    if theta < 1e-300:
        return np.eye(3)
    k = rvec / theta
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * Kx + (1 - math.cos(theta)) * Kx @ Kx


def _number(doc: dict, key: str, source: str, default: Any = ...) -> Any:
    if key not in doc or doc[key] is None:
        if default is ...:
            raise CameraError(f"{source}: missing key '{key}'")
        return default
    value = doc[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CameraError(f"{source}: '{key}' must be a number, got {value!r}")
    if not math.isfinite(value):
        raise CameraError(f"{source}: '{key}' must be finite, got {value!r}")
    return float(value)


def _numbers(doc: dict, key: str, n: int, source: str) -> list[float]:
    if key not in doc:
        raise CameraError(f"{source}: missing key '{key}'")
    value = doc[key]
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise CameraError(f"{source}: '{key}' must be a list of {n} numbers")
    return [_number({key: v}, key, source) for v in value]
