"""Vectors: photo ↔ ground mapping of points, lines and polygons (file IO and the Layer
are in :mod:`glmono.vectorio`, re-exported here).

Conventions (DESIGN.md):

* Photo-space geometries use pixel coordinates (u, v): u right, v DOWN, (0, 0) = centre
  of the top-left pixel; they carry no CRS. QGIS shows an un-georeferenced photo with
  y = −row, so files drawn there hold (u, −v): read and write them with ``qgis_y=True``.
* World geometries are in the DEM's projected CRS, metres, with TRUE heights as Z.

Functions
---------
:func:`monoplot`  photo geometries → 3D world geometries (what the camera SAW inside them).
:func:`project`   world geometries → photo geometries with the occluded parts removed.
:func:`transfer`  photo A → ground → photo B.

Densification is at about one photo pixel: photo-space lines and rings are segmentized at
1 px before mapping; world lines and rings are segmentized at the ground length of one
pixel at their nearest distance from the camera (distance / f), so they follow the terrain.

Depth edges: two photo positions about one pixel apart lie on one continuous piece of
surface when their depths (z_cam) differ by at most ``depth_jump`` (relative, default 5 %)
of the smaller one. A surface seen at a grazing angle α changes depth by ~1/(f tan α) per
pixel, so the default treats surfaces steeper than ~3° to the ray (f = 400 px) or ~1°
(f = 1400 px) as continuous; what a ridge hides behind it is a much larger jump.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import shapely

from .camera import Camera
from .terrain import Terrain
from .vectorio import (  # noqa: F401 - re-exported: the layer and its IO
    VECTOR_EXTENSIONS,
    Layer,
    flip_y,
    read_vectors,
    write_vectors,
)

log = logging.getLogger("glmono")

DEFAULT_DEPTH_JUMP = 0.05


# ============================================================================ helpers

def densify(geometry, step=1.0):
    """Segmentize lines and rings so no segment is longer than ``step`` (same units)."""
    return shapely.segmentize(geometry, step)


def _jumps(d0, d1, depth_jump):
    """Bool: the depth step d0 → d1 is an edge (relative to the smaller depth)."""
    with np.errstate(invalid="ignore"):
        return np.abs(d1 - d0) > depth_jump * np.minimum(d0, d1)


def _runs(points: np.ndarray, owner: np.ndarray, good: np.ndarray, brk: np.ndarray):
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


def _add_line_runs(runs, owners: np.ndarray, pieces: list) -> tuple[int, int]:
    """Append each run (line index, coords) as a line piece of its feature; returns how
    many lines were split and into how many pieces in all."""
    counts = np.bincount([r[0] for r in runs], minlength=len(owners))
    for j, coords in runs:
        pieces.append((int(owners[j]), shapely.linestrings(coords), "line"))
    return int((counts > 1).sum()), int(counts[counts > 1].sum())


def _assemble(n_features: int, kind: str, pieces: list[tuple[int, object]]) -> np.ndarray:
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


def _parts(geoms: np.ndarray):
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


def _feature_kind(kinds: list[str]) -> str:
    return kinds[0] if len(set(kinds)) == 1 else "mixed"


# ============================================================================ monoplot
@dataclass
class MappedLayer:
    """Result of :func:`monoplot` / :func:`project`.

    geometry : (n,) output geometries, one per input feature (None = nothing mapped).
    lines_split : input lines that came out in more than one piece (no terrain under part
        of them, a depth edge, or occlusion), and pieces : how many pieces they gave.
    empty : indices of the features that mapped to nothing.
    """

    geometry: np.ndarray
    lines_split: int = 0
    pieces: int = 0
    empty: list[int] = field(default_factory=list)


def _lut_of(camera, terrain, lut, scene):
    """``lut``, or the camera's LUT computed on ``scene`` (a Scene of the terrain)."""
    from .lookup import compute_lut

    return lut if lut is not None else compute_lut(camera, terrain, scene=scene)


def monoplot(camera: Camera, terrain: Terrain, geometries, lut=None, scene=None,
             depth_jump: float = DEFAULT_DEPTH_JUMP) -> MappedLayer:
    """Photo-space geometries (u, v) → 3D world geometries in the terrain's CRS.

    Points: the exact ray–surface intersection (:func:`glmono.lookup.pixel_to_world`).
    Lines: densified at 1 px, every vertex mapped exactly; the line is split where a vertex
    sees no terrain or the depth jumps by more than ``depth_jump`` (relative) between
    successive vertices (a silhouette: what lies between is hidden), so it may come out as
    a MultiLineString.
    Polygons: the ground the camera SAW inside them. The photo polygon is rasterised
    (all pixels it touches) on the LUT; its pixels are grouped into pieces of continuous
    surface (4-neighbours whose depths differ by at most ``depth_jump``; pixels without
    terrain are left out). Each piece's pixel outline (rasterio.features.shapes) is
    intersected with the exact drawn polygon, densified at 1 px and mapped vertex by vertex
    with the exact lookup. So the drawn boundary maps exactly (float64 ray–triangle
    intersections), and the boundaries the photo does not show (occlusion contours behind
    ridges, edges of the terrain) follow pixel edges: a vertex whose exact hit belongs to
    another surface (a depth jump against the nearest pixel of its piece) takes that
    pixel's LUT point, i.e. those contours are accurate to about one pixel footprint.
    A polygon over a hidden gully thus gives a MultiPolygon of the visible ground only.

    geometries : (n,) shapely geometries in pixel coordinates (v down).
    lut, scene : a precomputed :class:`glmono.lookup.Lut` and GL Scene to reuse.
    Returns a :class:`MappedLayer` with Z = true heights.
    """
    from .lookup import pixel_to_world

    geoms = np.asarray(geometries, dtype=object)
    n = len(geoms)
    parts, owner, kinds = _parts(geoms)
    if not len(parts):
        return MappedLayer(np.full(n, None, dtype=object), empty=list(range(n)))
    from .gl.passes import scene_for

    with scene_for(terrain, camera.center, scene) as scene:
        lut = _lut_of(camera, terrain, lut, scene)
        pieces: list[tuple[int, object, str]] = []
        split = 0
        npieces = 0
        # ---- points
        sel = kinds == "point"
        if sel.any():
            xy = shapely.get_coordinates(parts[sel])
            w = pixel_to_world(camera, terrain, xy, scene=scene)
            for i, p in zip(owner[sel], w, strict=True):
                if np.isfinite(p[0]):
                    pieces.append((int(i), shapely.Point(p[:3]), "point"))
        # ---- lines
        sel = np.flatnonzero(kinds == "line")
        if sel.size:
            dense = densify(parts[sel], 1.0)
            xy, li = shapely.get_coordinates(dense, return_index=True)
            w = pixel_to_world(camera, terrain, xy, scene=scene)
            good = np.isfinite(w[:, 0])
            brk = np.zeros(len(w), dtype=bool)
            brk[1:] = _jumps(w[:-1, 3], w[1:, 3], depth_jump)
            runs = _runs(w[:, :3], li, good, brk)
            s_, n_ = _add_line_runs(runs, owner[sel], pieces)
            split, npieces = split + s_, npieces + n_
        # ---- polygons
        sel = np.flatnonzero(kinds == "polygon")
        if sel.size:
            for j, g in _monoplot_polygons(camera, terrain, parts[sel], lut, scene,
                                           depth_jump):
                pieces.append((int(owner[sel[j]]), g, "polygon"))
    out = np.full(n, None, dtype=object)
    by_feature: dict[int, list] = {}
    for i, g, k in pieces:
        by_feature.setdefault(i, []).append((g, k))
    for i, items in by_feature.items():
        ks = [k for _, k in items]
        kind = _feature_kind(ks)
        if kind == "mixed":
            out[i] = shapely.geometrycollections([g for g, _ in items])
        else:
            out[i] = _assemble(1, kind, [(0, g) for g, _ in items])[0]
    empty = [i for i in range(n) if out[i] is None]
    return MappedLayer(out, split, npieces, empty)


def _pixel_window(bounds, W, H, pad=1):
    u0 = max(0, int(np.floor(bounds[0])) - pad)
    v0 = max(0, int(np.floor(bounds[1])) - pad)
    u1 = min(W, int(np.ceil(bounds[2])) + pad + 1)
    v1 = min(H, int(np.ceil(bounds[3])) + pad + 1)
    return u0, v0, u1, v1


def _components(valid, depth, depth_jump):
    """Labels (h, w) int (0 = none, 1.. = piece) of 4-connected continuous surface."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    h, w = valid.shape
    idx = np.arange(h * w).reshape(h, w)
    a = valid[:, :-1] & valid[:, 1:] & ~_jumps(depth[:, :-1], depth[:, 1:], depth_jump)
    b = valid[:-1, :] & valid[1:, :] & ~_jumps(depth[:-1, :], depth[1:, :], depth_jump)
    if a.sum() == (valid[:, :-1] & valid[:, 1:]).sum() and \
            b.sum() == (valid[:-1, :] & valid[1:, :]).sum():
        from scipy.ndimage import label

        lab, _ = label(valid)  # no depth edge: plain 4-connectivity
        return lab
    rows = np.concatenate([idx[:, :-1][a], idx[:-1, :][b]])
    cols = np.concatenate([idx[:, 1:][a], idx[1:, :][b]])
    g = coo_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)), shape=(h * w, h * w))
    _, lab = connected_components(g, directed=False)
    lab = lab.reshape(h, w) + 1
    lab[~valid] = 0
    # renumber to 1..k
    uniq, inv = np.unique(lab, return_inverse=True)
    lab = inv.reshape(h, w) if uniq[0] == 0 else inv.reshape(h, w) + 1
    return lab


def _monoplot_polygons(camera, terrain, polys, lut, scene, depth_jump):
    """Yield (index in polys, ground polygon Z) for the visible pieces of each polygon."""
    from affine import Affine
    from rasterio.features import rasterize, shapes

    from .lookup import pixel_to_world

    W, H = camera.image_size
    frame = shapely.box(-0.5, -0.5, W - 0.5, H - 0.5)
    photo_pieces = []  # (poly index, photo polygon, u0, v0, labels, label)
    for j, poly in enumerate(polys):
        poly = shapely.intersection(poly, frame)
        if poly.is_empty:
            continue
        u0, v0, u1, v1 = _pixel_window(poly.bounds, W, H)
        if u1 <= u0 or v1 <= v0:
            continue
        tr = Affine(1.0, 0.0, u0 - 0.5, 0.0, 1.0, v0 - 0.5)
        shape = (v1 - v0, u1 - u0)
        touched = rasterize([(poly, 1)], out_shape=shape, transform=tr, all_touched=True,
                            dtype="uint8").astype(bool)
        depth = lut.depth[v0:v1, u0:u1]
        valid = touched & np.isfinite(depth)
        if not valid.any():
            continue
        lab = _components(valid, depth, depth_jump)
        nlab = int(lab.max())
        if nlab == 1 and valid.sum() == touched.sum():
            photo_pieces.append((j, poly, u0, v0, lab, 1))
            continue
        for c in range(1, nlab + 1):
            m = lab == c
            outline = shapely.union_all([shapely.geometry.shape(s) for s, _ in shapes(
                m.astype("uint8"), mask=m, transform=tr)])
            piece = shapely.intersection(poly, outline)
            for part in shapely.get_parts(piece):
                if shapely.get_type_id(part) == 3 and part.area > 1e-6:
                    photo_pieces.append((j, part, u0, v0, lab, c))
    if not photo_pieces:
        return
    geoms = densify(np.array([p[1] for p in photo_pieces], dtype=object), 1.0)
    uv, pi = shapely.get_coordinates(geoms, return_index=True)
    w = pixel_to_world(camera, terrain, uv, scene=scene)
    # check each vertex against the nearest pixel of its own piece
    fu, fv = np.floor(uv[:, 0]), np.floor(uv[:, 1])
    best = np.full(len(uv), np.inf)
    ref = np.zeros((len(uv), 2), dtype=np.intp)
    meta_u0 = np.array([p[2] for p in photo_pieces])[pi]
    meta_v0 = np.array([p[3] for p in photo_pieces])[pi]
    label_of = np.array([p[5] for p in photo_pieces])[pi]
    starts = np.flatnonzero(np.r_[True, pi[1:] != pi[:-1]])
    ends = np.r_[starts[1:], len(pi)]
    for du in (0, 1):
        for dv in (0, 1):
            cu, cv = fu + du, fv + dv
            dist = np.hypot(uv[:, 0] - cu, uv[:, 1] - cv)
            ok = np.zeros(len(uv), dtype=bool)
            for s, e in zip(starts, ends, strict=True):
                lab = photo_pieces[pi[s]][4]
                lu = (cu[s:e] - meta_u0[s:e]).astype(np.intp)
                lv = (cv[s:e] - meta_v0[s:e]).astype(np.intp)
                inside = (lu >= 0) & (lv >= 0) & (lu < lab.shape[1]) & (lv < lab.shape[0])
                hit = np.zeros(e - s, dtype=bool)
                hit[inside] = lab[lv[inside], lu[inside]] == label_of[s:e][inside]
                ok[s:e] = hit
            better = ok & (dist < best)
            best = np.where(better, dist, best)
            ref[better] = np.stack([cu, cv], 1)[better].astype(np.intp)
    have_ref = np.isfinite(best)
    ref_pts = lut.data[ref[:, 1], ref[:, 0]]
    bad = ~np.isfinite(w[:, 0]) | _jumps(w[:, 3], ref_pts[:, 3], depth_jump)
    fix = bad & have_ref
    w[fix] = ref_pts[fix]
    xyz = w[:, :3]
    out = shapely.set_coordinates(shapely.force_3d(geoms), xyz)
    lost = ~np.isfinite(xyz[:, 0])
    lost_pieces = set(np.unique(pi[lost]).tolist())
    for k, g in enumerate(out):
        if k in lost_pieces:
            # vertices with no terrain at all: drop them from the ring (rare)
            g = _drop_nan_vertices(g)
            if g is None:
                continue
        if not g.is_valid:
            g = _revalidate(g, terrain)
        if g is not None and not g.is_empty and g.area > 0:
            yield photo_pieces[k][0], g


def _drop_nan_vertices(poly):
    rings = [poly.exterior, *poly.interiors]
    keep = []
    for r in rings:
        c = np.asarray(r.coords)
        c = c[np.isfinite(c[:, 0])]
        if len(c) >= 3:
            keep.append(np.vstack([c, c[:1]]))
    if not keep:
        return None
    return shapely.Polygon(keep[0], keep[1:])


def _revalidate(geom, terrain):
    """make_valid, keep the polygonal parts, heights back from the exact surface."""
    g = shapely.make_valid(shapely.force_2d(geom))
    polys = [p for p in shapely.get_parts(g) if shapely.get_type_id(p) in (3, 6)]
    if not polys:
        return None
    flat = []
    for p in polys:
        flat.extend(shapely.get_parts(p).tolist())
    g = flat[0] if len(flat) == 1 else shapely.multipolygons(flat)
    return drape(g, terrain)


def drape(geometry, terrain: Terrain):
    """Z from the triangulated surface (:meth:`Terrain.height_at`) for every vertex."""
    g2 = shapely.force_2d(geometry)
    xy = shapely.get_coordinates(g2)
    z = terrain.height_at(xy[:, 0], xy[:, 1])
    return shapely.set_coordinates(shapely.force_3d(g2), np.column_stack([xy, z]))


# ============================================================================ project
def _visible(camera, lut, xyz):
    """Pixels (n, 2) and visibility (n,): the one visibility rule against the LUT
    (glmono.lookup.visible_pixels)."""
    from .lookup import visible_pixels

    return visible_pixels(camera, lut, xyz)


def _world_xyz(coords, has_z, terrain):
    """Heights: given Z where the geometry is 3D, else from the DEM."""
    z = coords[:, 2] if has_z and coords.shape[1] > 2 else \
        terrain.height_at(coords[:, 0], coords[:, 1])
    return np.column_stack([coords[:, 0], coords[:, 1], z])


def _ground_step(camera, geoms):
    """Ground segment length (m) of ~1 photo pixel at each geometry's nearest distance."""
    C = shapely.Point(camera.center[:2])
    d = shapely.distance(geoms, C)
    return np.maximum(d, 1.0) / max(camera.f, camera.focal_y)


def project(camera: Camera, terrain: Terrain, geometries, lut=None, scene=None
            ) -> MappedLayer:
    """World geometries → photo-space geometries (u, v), occluded parts removed.

    Heights: the geometry's Z where it has one, else the DEM's surface (:func:`drape`).
    Points: projected; left out when hidden or outside the frame.
    Lines: densified on the ground at ~1 px, projected, the visible runs kept (visibility:
    in the frame and not behind the surface the LUT sees there); a line that disappears
    behind a ridge comes out as a MultiLineString.
    Polygons: the photo pixels whose LUT ground point lies inside the polygon (shapely
    contains_xy) form its visible region; its outline (rasterio.features.shapes) is then
    refined: where the true boundary is visible, the result follows the exact projection of
    the boundary (densified on the ground, draped); where it is hidden (occlusion contours),
    it follows the pixel edges of the visible region (≤ 0.5 px).
    Returns a :class:`MappedLayer` in pixel coordinates (v down).
    """
    geoms = np.asarray(geometries, dtype=object)
    n = len(geoms)
    parts, owner, kinds = _parts(geoms)
    if not len(parts):
        return MappedLayer(np.full(n, None, dtype=object), empty=list(range(n)))
    if lut is None:
        from .gl.passes import scene_for

        with scene_for(terrain, camera.center, scene) as scene:
            lut = _lut_of(camera, terrain, lut, scene)
    pieces = []
    split = npieces = 0
    sel = kinds == "point"
    if sel.any():
        pts = parts[sel]
        c = shapely.get_coordinates(pts, include_z=True)
        xyz = _world_xyz(c, bool(shapely.has_z(pts).all()), terrain)
        uv, ok = _visible(camera, lut, xyz)
        ok &= np.isfinite(xyz[:, 2])
        for i, p, k in zip(owner[sel], uv, ok, strict=True):
            if k:
                pieces.append((int(i), shapely.Point(p), "point"))
    sel = np.flatnonzero(kinds == "line")
    if sel.size:
        lines = parts[sel]
        has_z = shapely.has_z(lines)
        dense = shapely.segmentize(lines, _ground_step(camera, lines))
        c, li = shapely.get_coordinates(dense, include_z=True, return_index=True)
        xyz = _world_xyz(c, False, terrain)
        xyz[:, 2] = np.where(has_z[li], c[:, 2], xyz[:, 2])
        uv, ok = _visible(camera, lut, xyz)
        ok &= np.isfinite(xyz[:, 2])
        runs = _runs(uv, li, ok, np.zeros(len(uv), dtype=bool))
        s_, n_ = _add_line_runs(runs, owner[sel], pieces)
        split, npieces = split + s_, npieces + n_
    sel = np.flatnonzero(kinds == "polygon")
    if sel.size:
        for j, g in _project_polygons(camera, terrain, parts[sel], lut):
            pieces.append((int(owner[sel[j]]), g, "polygon"))
    out = np.full(n, None, dtype=object)
    by_feature: dict[int, list] = {}
    for i, g, k in pieces:
        by_feature.setdefault(i, []).append((g, k))
    for i, items in by_feature.items():
        kind = _feature_kind([k for _, k in items])
        if kind == "mixed":
            out[i] = shapely.geometrycollections([g for g, _ in items])
        else:
            out[i] = _assemble(1, kind, [(0, g) for g, _ in items])[0]
    empty = [i for i in range(n) if out[i] is None]
    return MappedLayer(out, split, npieces, empty)


def _project_polygons(camera, terrain, polys, lut):
    """Yield (index, photo polygon) of the visible part of each world polygon."""
    from affine import Affine
    from rasterio.features import shapes

    W, H = camera.image_size
    frame = shapely.box(-0.5, -0.5, W - 0.5, H - 0.5)
    xs, ys = terrain.cell_centres()
    cell = max(terrain.dx, terrain.dy)
    steps = _ground_step(camera, polys)
    for j, poly in enumerate(polys):
        p2 = shapely.force_2d(poly)
        # photo window: projection of the ring and of the DEM vertices in the polygon
        ring = shapely.segmentize(p2, steps[j])
        rc = shapely.get_coordinates(ring)
        x0, y0, x1, y1 = shapely.buffer(p2, 1.5 * cell).bounds
        ci = np.flatnonzero((xs >= x0) & (xs <= x1))
        ri = np.flatnonzero((ys >= y0) & (ys <= y1))
        gx, gy = np.meshgrid(xs[ci], ys[ri])
        gz = terrain.heights[np.ix_(ri, ci)]
        near = shapely.contains_xy(shapely.buffer(p2, 1.5 * cell), gx, gy) & np.isfinite(gz)
        cand = np.vstack([np.column_stack([gx[near], gy[near], gz[near]]),
                          np.column_stack([rc, terrain.height_at(rc[:, 0], rc[:, 1])])])
        cand = cand[np.isfinite(cand[:, 2])]
        if not len(cand):
            continue
        uvc = camera.project(cand)
        uvc = uvc[np.all(np.isfinite(uvc), axis=1)]
        if not len(uvc):
            continue
        u0, v0, u1, v1 = _pixel_window((uvc[:, 0].min(), uvc[:, 1].min(), uvc[:, 0].max(),
                                        uvc[:, 1].max()), W, H, pad=2)
        if u1 <= u0 or v1 <= v0:
            continue
        block = lut.data[v0:v1, u0:u1]
        lx, ly = block[..., 0], block[..., 1]
        hit = np.isfinite(lx)
        shapely.prepare(p2)
        inside = np.zeros(hit.shape, dtype=bool)
        inside[hit] = shapely.contains_xy(p2, lx[hit], ly[hit])
        if not inside.any():
            continue
        tr = Affine(1.0, 0.0, u0 - 0.5, 0.0, 1.0, v0 - 0.5)
        # pixels within one ground footprint of the polygon (the boundary's pixels)
        fp = _footprint(block)
        cand_px = hit & ~inside & (fp > 0)
        near_px = np.zeros(hit.shape, dtype=bool)
        if cand_px.any():
            pts = shapely.points(lx[cand_px], ly[cand_px])
            near_px[cand_px] = shapely.dwithin(p2, pts, fp[cand_px])
        region = inside | near_px
        grown = shapely.union_all([shapely.geometry.shape(s) for s, _ in shapes(
            region.astype("uint8"), mask=region, transform=tr)])
        core = shapely.union_all([shapely.geometry.shape(s) for s, _ in shapes(
            inside.astype("uint8"), mask=inside, transform=tr)])
        # the exact projected boundary, where it can be used
        ring3 = shapely.segmentize(poly, steps[j]) if shapely.has_z(poly) else \
            drape(ring, terrain)
        c3 = shapely.get_coordinates(ring3, include_z=True)
        exact = None
        if np.isfinite(c3).all():
            uvr, dep = camera.project(c3, return_depth=True)
            if np.isfinite(uvr).all() and (dep > 0).all():
                exact = shapely.make_valid(shapely.set_coordinates(shapely.force_2d(ring3),
                                                                   uvr))
        result = core if exact is None else shapely.intersection(exact, grown)
        result = shapely.intersection(result, frame)
        polys_out = [p for p in shapely.get_parts(result) if shapely.get_type_id(p) == 3
                     and p.area > 1e-6]
        if not polys_out:
            continue
        yield j, (polys_out[0] if len(polys_out) == 1 else shapely.multipolygons(polys_out))


def _footprint(block):
    """Per pixel: ground distance to its 4-neighbours' LUT points, the 2nd largest (m)."""
    x, y = block[..., 0], block[..., 1]
    h, w = x.shape
    d = np.full((4, h, w), np.nan)
    dxr = np.hypot(x[:, 1:] - x[:, :-1], y[:, 1:] - y[:, :-1])
    dyr = np.hypot(x[1:, :] - x[:-1, :], y[1:, :] - y[:-1, :])
    d[0, :, :-1] = dxr
    d[1, :, 1:] = dxr
    d[2, :-1, :] = dyr
    d[3, 1:, :] = dyr
    d = np.where(np.isfinite(d), d, -np.inf)
    d.sort(axis=0)
    fp = d[2]
    return np.where(np.isfinite(fp), fp, 0.0)


# ============================================================================ transfer
def transfer(camera_a: Camera, camera_b: Camera, terrain: Terrain, geometries,
             depth_jump: float = DEFAULT_DEPTH_JUMP) -> tuple[MappedLayer, MappedLayer]:
    """Photo A geometries → ground (:func:`monoplot`) → photo B (:func:`project`).

    Returns (ground, photo_b) results; the ground geometries carry the exact heights, so
    photo B sees exactly the ground that photo A saw, minus what B cannot see.
    """
    ground = monoplot(camera_a, terrain, geometries, depth_jump=depth_jump)
    return ground, project(camera_b, terrain, ground.geometry)
