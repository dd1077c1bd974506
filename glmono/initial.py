"""Initial camera values from GCPs alone: DLT, P3P over a focal-length sweep, Wahba.

These give pinhole poses (C, R, f) that the least-squares adjustment
(:mod:`glmono.calibrate`) starts from. They ignore distortion and Earth curvature; the
adjustment adds both. Conventions as in :mod:`glmono.camera`: x_cam = R (X - C), pixels
(u, v) with (0, 0) the centre of the top-left pixel, f in pixels.

* :func:`dlt` — the 11-parameter direct linear transform (Hartley-normalised), for 6 or
  more GCPs that are not coplanar; decomposed into K R [I | -C].
* :func:`p3p` — the perspective-three-point problem solved numerically: all poses that
  put three points at their bearings (up to four; both members of a mirrored pair).
* :func:`rotation_from_bearings` — the rotation that best maps world directions onto
  image bearings (Wahba's problem), for a known camera position.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Pose:
    """A pinhole start: centre C (3,) metres, world→camera R (3, 3), f and (cx, cy) px."""

    C: np.ndarray
    R: np.ndarray
    f: float
    cx: float
    cy: float
    method: str


def _kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Proper rotation R (3, 3) minimising sum |dst_i - R src_i|² (rows are vectors)."""
    U, _, Vt = np.linalg.svd(dst.T @ src)
    d = np.sign(np.linalg.det(U @ Vt)) or 1.0
    return U @ np.diag([1.0, 1.0, d]) @ Vt


def bearings(uv: np.ndarray, f: float, cx: float, cy: float) -> np.ndarray:
    """Pixels (n, 2) → unit pinhole bearings (n, 3) in the camera frame."""
    b = np.column_stack([(uv[:, 0] - cx) / f, (uv[:, 1] - cy) / f, np.ones(len(uv))])
    return b / np.linalg.norm(b, axis=1, keepdims=True)


def rotation_from_bearings(uv, xyz, C, f, cx, cy) -> np.ndarray:
    """World→camera R (3, 3) for a known centre C: best fit of bearings to directions."""
    w = np.asarray(xyz, float) - np.asarray(C, float)
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    return _kabsch(w, bearings(np.asarray(uv, float), f, cx, cy))


def pinhole_project(poses_C, poses_R, f, cx, cy, xyz) -> np.ndarray:
    """Project xyz (n, 3) with m pinhole poses → (m, n, 2); NaN behind the camera."""
    pc = np.einsum("mij,mnj->mni", poses_R, xyz[None, :, :] - poses_C[:, None, :])
    z = np.where(pc[..., 2] > 0, pc[..., 2], np.nan)
    f = np.asarray(f, float).reshape(-1, 1)
    return np.stack([f * pc[..., 0] / z + cx, f * pc[..., 1] / z + cy], axis=-1)


def dlt(uv, xyz) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Direct linear transform: (C (3,), R (3, 3), K (3, 3)) or None if degenerate.

    Needs n >= 6 points, not all coplanar. K is upper triangular with a positive
    diagonal (its skew and aspect are what the data say; callers take f and (cx, cy)).
    """
    uv = np.asarray(uv, float)
    xyz = np.asarray(xyz, float)
    n = len(uv)
    if n < 6:
        return None
    m2, m3 = uv.mean(0), xyz.mean(0)
    s2 = np.sqrt(2) / np.mean(np.linalg.norm(uv - m2, axis=1))
    s3 = np.sqrt(3) / np.mean(np.linalg.norm(xyz - m3, axis=1))
    T2 = np.array([[s2, 0, -s2 * m2[0]], [0, s2, -s2 * m2[1]], [0, 0, 1]])
    T3 = np.diag([s3, s3, s3, 1.0])
    T3[:3, 3] = -s3 * m3
    p = (uv - m2) * s2
    X = np.column_stack([(xyz - m3) * s3, np.ones(n)])
    A = np.zeros((2 * n, 12))
    A[0::2, 0:4] = X
    A[0::2, 8:12] = -p[:, :1] * X
    A[1::2, 4:8] = X
    A[1::2, 8:12] = -p[:, 1:] * X
    _, s, Vt = np.linalg.svd(A)
    if s[-2] <= 1e-9 * s[0]:
        return None
    P = np.linalg.inv(T2) @ Vt[-1].reshape(3, 4) @ T3
    M = P[:, :3]
    if abs(np.linalg.det(M)) < 1e-300:
        return None
    if np.linalg.det(M) < 0:
        P, M = -P, -M
    import scipy.linalg

    K, R = scipy.linalg.rq(M)
    S = np.diag(np.sign(np.diag(K)))
    K, R = K @ S, S @ R
    if np.linalg.det(R) < 0 or K[2, 2] == 0:
        return None
    K = K / K[2, 2]
    C = -np.linalg.solve(M, P[:, 3])
    return C, R, K


def p3p(bearing3: np.ndarray, world3: np.ndarray, samples: int = 2000):
    """All camera poses (C, R) that see three world points at three unit bearings.

    The depths l1, l2, l3 along the bearings satisfy the three law-of-cosines equations;
    l2 and l3 follow from l1 on one of two branches each, and the third equation is
    solved for l1 by sampling and bisection. Returns a list of (C (3,), R (3, 3)).
    """
    b1, b2, b3 = bearing3
    X1, X2, X3 = world3
    a, b, c = (np.linalg.norm(X2 - X3), np.linalg.norm(X1 - X3), np.linalg.norm(X1 - X2))
    cg, cb, ca = b1 @ b2, b1 @ b3, b2 @ b3
    sg, sb = np.sqrt(max(1e-300, 1 - cg * cg)), np.sqrt(max(1e-300, 1 - cb * cb))
    lmax = min(c / sg, b / sb)
    # denser sampling near both ends, where the branches meet
    t = lmax * 0.5 * (1 - np.cos(np.linspace(0.0, np.pi, samples)))

    def branch(l1, s2, s3):
        l2 = l1 * cg + s2 * np.sqrt(np.maximum(c * c - l1 * l1 * sg * sg, 0.0))
        l3 = l1 * cb + s3 * np.sqrt(np.maximum(b * b - l1 * l1 * sb * sb, 0.0))
        return l2, l3, l2 * l2 + l3 * l3 - 2 * l2 * l3 * ca - a * a

    poses = []
    for s2 in (1.0, -1.0):
        for s3 in (1.0, -1.0):
            _, _, g = branch(t, s2, s3)
            idx = np.nonzero(np.sign(g[:-1]) * np.sign(g[1:]) <= 0)[0]
            if len(idx) == 0:
                continue
            lo, hi = t[idx], t[idx + 1]
            glo = branch(lo, s2, s3)[2]
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                gm = branch(mid, s2, s3)[2]
                left = np.sign(gm) == np.sign(glo)
                lo, glo = np.where(left, mid, lo), np.where(left, gm, glo)
                hi = np.where(left, hi, mid)
            l1 = 0.5 * (lo + hi)
            l2, l3, _ = branch(l1, s2, s3)
            for d1, d2, d3 in zip(l1, l2, l3, strict=True):
                if min(d1, d2, d3) <= 0:
                    continue
                P = np.array([d1 * b1, d2 * b2, d3 * b3])
                W = np.asarray(world3, float)
                R = _kabsch(W - W.mean(0), P - P.mean(0))
                C = W.mean(0) - R.T @ P.mean(0)
                poses.append((C, R))
    return poses


def spread_triplets(uv: np.ndarray, count: int, rng: np.random.Generator) -> list:
    """Up to ``count`` index triplets with large image triangles (well conditioned)."""
    n = len(uv)
    if n == 3:
        return [(0, 1, 2)]
    trials = rng.integers(0, n, size=(400, 3))
    trials = trials[(trials[:, 0] != trials[:, 1]) & (trials[:, 1] != trials[:, 2])
                    & (trials[:, 0] != trials[:, 2])]
    a, b, c = uv[trials[:, 0]], uv[trials[:, 1]], uv[trials[:, 2]]
    area = 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1])
                        - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
    order = np.argsort(-area)
    chosen: list[tuple[int, int, int]] = []
    for i in order:
        tri = tuple(sorted(int(k) for k in trials[i]))
        if tri not in chosen:
            chosen.append(tri)
        if len(chosen) == count:
            break
    return chosen
