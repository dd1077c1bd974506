"""Monoplotting: photo geometries (u, v) → 3D world geometries, what the camera SAW inside
them (:func:`monoplot`); the way back is :mod:`glmono.vectors`.

Conventions (DESIGN.md): photo-space geometries use pixel coordinates (u, v): u right,
v DOWN, (0, 0) = centre of the top-left pixel; world geometries are in the DEM's projected
CRS, metres, with TRUE heights as Z.

Densification is at about one photo pixel: photo-space lines and rings are segmentized at
1 px before mapping.

Depth edges: two photo positions about one pixel apart lie on one continuous piece of
surface when their depths (z_cam) differ by at most ``depth_jump`` (relative, default 5 %)
of the smaller one. A surface seen at a grazing angle α changes depth by ~1/(f tan α) per
pixel, so the default treats surfaces steeper than ~3° to the ray (f = 400 px) or ~1°
(f = 1400 px) as continuous; what a ridge hides behind it is a much larger jump.
"""

from __future__ import annotations

import numpy as np
import shapely

from .camera import Camera
from .mapped import (
    MappedLayer,
    add_line_runs,
    collect,
    drape,
    lut_of,
    parts_of,
    pixel_window,
    vertex_runs,
)
from .terrain import Terrain

DEFAULT_DEPTH_JUMP = 0.05


def densify(geometry, step=1.0):
    """Segmentize lines and rings so no segment is longer than ``step`` (same units)."""
    return shapely.segmentize(geometry, step)


def _jumps(d0, d1, depth_jump):
    """Bool: the depth step d0 → d1 is an edge (relative to the smaller depth)."""
    with np.errstate(invalid="ignore"):
        return np.abs(d1 - d0) > depth_jump * np.minimum(d0, d1)


def monoplot(camera: Camera, terrain: Terrain, geometries, *, lut=None, scene=None,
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
    parts, owner, kinds = parts_of(geoms)
    if not len(parts):
        return MappedLayer(np.full(n, None, dtype=object), empty=list(range(n)))
    from .gl.passes import scene_for

    with scene_for(terrain, camera.center, scene) as scene:
        lut = lut_of(camera, terrain, lut=lut, scene=scene)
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
            runs = vertex_runs(w[:, :3], li, good, brk)
            s_, n_ = add_line_runs(runs, owner[sel], pieces)
            split, npieces = split + s_, npieces + n_
        # ---- polygons
        sel = np.flatnonzero(kinds == "polygon")
        if sel.size:
            for j, g in _monoplot_polygons(camera, terrain, parts[sel], lut, scene,
                                           depth_jump):
                pieces.append((int(owner[sel[j]]), g, "polygon"))
    return collect(n, pieces, split, npieces)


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
        u0, v0, u1, v1 = pixel_window(poly.bounds, W, H)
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
