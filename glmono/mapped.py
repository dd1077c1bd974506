"""What :func:`glmono.monoplot.monoplot` and :func:`glmono.vectors.project` share: their
result (:class:`MappedLayer`) and the bookkeeping of mapping a layer part by part.

A layer's geometries are split into parts (points, lines, polygon parts; each with the
index of its feature), the parts are mapped between photo and ground, lines come back as
runs of good vertices, and the mapped pieces are put together again, one geometry per
input feature (:func:`collect`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely

from .terrain import Terrain


@dataclass
class MappedLayer:
    """Result of :func:`glmono.monoplot.monoplot` / :func:`glmono.vectors.project`.

    geometry : (n,) output geometries, one per input feature (None = nothing mapped).
    lines_split : input lines that came out in more than one piece (no terrain under part
        of them, a depth edge, or occlusion), and pieces : how many pieces they gave.
    empty : indices of the features that mapped to nothing.
    """

    geometry: np.ndarray
    lines_split: int = 0
    pieces: int = 0
    empty: list[int] = field(default_factory=list)


def lut_of(camera, terrain, *, lut, scene):
    """``lut``, or the camera's LUT computed on ``scene`` (a Scene of the terrain)."""
    from .lookup import compute_lut

    return lut if lut is not None else compute_lut(camera, terrain, scene=scene)


def parts_of(geoms: np.ndarray):
    """(parts, owner feature index, kind per part: 'point' | 'line' | 'polygon')."""
    geoms = np.asarray(geoms, dtype=object)
    valid = np.array([g is not None for g in geoms], dtype=bool)
    safe = np.where(valid, geoms, shapely.Point())
    parts, idx = shapely.get_parts(safe, return_index=True)
    # geometry collections: one more level
    tid = shapely.get_type_id(parts)
    if (tid == 7).any():
        sub, sidx = shapely.get_parts(parts, return_index=True)
        idx = idx[sidx]
        parts = sub
        tid = shapely.get_type_id(parts)
    kind = np.where(tid == 0, "point", np.where(np.isin(tid, (1, 2)), "line",
                                                np.where(tid == 3, "polygon", "")))
    ok = (kind != "") & ~shapely.is_empty(parts)
    return parts[ok], idx[ok], kind[ok]


def vertex_runs(points: np.ndarray, owner: np.ndarray, good: np.ndarray, brk: np.ndarray):
    """Split vertex sequences into runs of good vertices without breaks.

    points (n, k); owner (n,) the line each vertex belongs to (sorted); good (n,);
    brk (n,) True where the step from vertex i-1 to i is an edge. Returns the list of
    (owner, (m, k) coordinates) for runs of at least two vertices.
    """
    new = np.ones(len(points), dtype=bool)
    new[1:] = (owner[1:] != owner[:-1]) | brk[1:] | ~good[1:] | ~good[:-1]
    run = np.cumsum(new) - 1
    keep = good
    out = []
    if not keep.any():
        return out
    r = run[keep]
    p = points[keep]
    o = owner[keep]
    starts = np.flatnonzero(np.r_[True, r[1:] != r[:-1]])
    ends = np.r_[starts[1:], len(r)]
    for s, e in zip(starts, ends, strict=True):
        if e - s >= 2:
            out.append((int(o[s]), p[s:e]))
    return out


def add_line_runs(runs, owners: np.ndarray, pieces: list) -> tuple[int, int]:
    """Append each run (line index, coords) as a line piece of its feature; returns how
    many lines were split and into how many pieces in all."""
    counts = np.bincount([r[0] for r in runs], minlength=len(owners))
    for j, coords in runs:
        pieces.append((int(owners[j]), shapely.linestrings(coords), "line"))
    return int((counts > 1).sum()), int(counts[counts > 1].sum())


def assemble(n_features: int, kind: str, pieces: list[tuple[int, object]]) -> np.ndarray:
    """One geometry per feature from (feature index, part) pairs: a single part as is,
    several as a Multi*; None where a feature got nothing."""
    out = np.full(n_features, None, dtype=object)
    groups: dict[int, list] = {}
    for i, g in pieces:
        groups.setdefault(i, []).append(g)
    for i, parts in groups.items():
        if kind == "polygon":
            flat = []
            for g in parts:
                flat.extend(shapely.get_parts(g).tolist())
            flat = [g for g in flat if shapely.get_type_id(g) == 3 and not g.is_empty]
            if flat:
                out[i] = flat[0] if len(flat) == 1 else shapely.multipolygons(flat)
        elif kind == "line":
            out[i] = parts[0] if len(parts) == 1 else shapely.multilinestrings(parts)
        else:
            out[i] = parts[0] if len(parts) == 1 else shapely.multipoints(parts)
    return out


def _feature_kind(kinds: list[str]) -> str:
    return kinds[0] if len(set(kinds)) == 1 else "mixed"


def collect(n_features: int, pieces: list[tuple[int, object, str]], lines_split: int = 0,
            n_pieces: int = 0) -> MappedLayer:
    """The MappedLayer of ``n_features`` features from their mapped (feature index,
    geometry, kind) pieces: one geometry per feature (a Multi* of several parts of one
    kind, a GeometryCollection of mixed kinds, None where nothing mapped)."""
    out = np.full(n_features, None, dtype=object)
    by_feature: dict[int, list] = {}
    for i, g, k in pieces:
        by_feature.setdefault(i, []).append((g, k))
    for i, items in by_feature.items():
        kind = _feature_kind([k for _, k in items])
        if kind == "mixed":
            out[i] = shapely.geometrycollections([g for g, _ in items])
        else:
            out[i] = assemble(1, kind, [(0, g) for g, _ in items])[0]
    empty = [i for i in range(n_features) if out[i] is None]
    return MappedLayer(out, lines_split, n_pieces, empty)


def pixel_window(bounds, W, H, pad=1):
    """(u0, v0, u1, v1): the pixel window (end-exclusive, clipped to the W x H frame) that
    holds ``bounds`` (u0, v0, u1, v1 in pixels) with ``pad`` pixels around it."""
    u0 = max(0, int(np.floor(bounds[0])) - pad)
    v0 = max(0, int(np.floor(bounds[1])) - pad)
    u1 = min(W, int(np.ceil(bounds[2])) + pad + 1)
    v1 = min(H, int(np.ceil(bounds[3])) + pad + 1)
    return u0, v0, u1, v1


def drape(geometry, terrain: Terrain):
    """Z from the triangulated surface (:meth:`Terrain.height_at`) for every vertex."""
    g2 = shapely.force_2d(geometry)
    xy = shapely.get_coordinates(g2)
    z = terrain.height_at(xy[:, 0], xy[:, 1])
    return shapely.set_coordinates(shapely.force_3d(g2), np.column_stack([xy, z]))
