"""World → photo: world geometries projected into the photo with their occluded parts
removed (:func:`project`), and photo A → ground → photo B (:func:`transfer`). The photo →
ground direction is :mod:`glmono.monoplot`; file IO and the Layer are
:mod:`glmono.vectorio`.

Conventions (DESIGN.md):

* Photo-space geometries use pixel coordinates (u, v): u right, v DOWN, (0, 0) = centre
  of the top-left pixel; they carry no CRS. QGIS shows an un-georeferenced photo with
  y = −row, so files drawn there hold (u, −v): read and write them with ``qgis_y=True``.
* World geometries are in the DEM's projected CRS, metres, with TRUE heights as Z.

World lines and rings are segmentized at the ground length of one pixel at their nearest
distance from the camera (distance / f), so they follow the terrain.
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
from .monoplot import DEFAULT_DEPTH_JUMP, monoplot
from .terrain import Terrain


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


def project(camera: Camera, terrain: Terrain, geometries, *, lut=None, scene=None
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
    parts, owner, kinds = parts_of(geoms)
    if not len(parts):
        return MappedLayer(np.full(n, None, dtype=object), empty=list(range(n)))
    if lut is None:
        from .gl.passes import scene_for

        with scene_for(terrain, camera.center, scene) as scene:
            lut = lut_of(camera, terrain, lut=lut, scene=scene)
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
        runs = vertex_runs(uv, li, ok, np.zeros(len(uv), dtype=bool))
        s_, n_ = add_line_runs(runs, owner[sel], pieces)
        split, npieces = split + s_, npieces + n_
    sel = np.flatnonzero(kinds == "polygon")
    if sel.size:
        for j, g in _project_polygons(camera, terrain, parts[sel], lut):
            pieces.append((int(owner[sel[j]]), g, "polygon"))
    return collect(n, pieces, split, npieces)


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
        u0, v0, u1, v1 = pixel_window((uvc[:, 0].min(), uvc[:, 1].min(), uvc[:, 0].max(),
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
def transfer(camera_a: Camera, camera_b: Camera, terrain: Terrain, geometries, *,
             depth_jump: float = DEFAULT_DEPTH_JUMP) -> tuple[MappedLayer, MappedLayer]:
    """Photo A geometries → ground (:func:`monoplot`) → photo B (:func:`project`).

    Returns (ground, photo_b) results; the ground geometries carry the exact heights, so
    photo B sees exactly the ground that photo A saw, minus what B cannot see.
    """
    ground = monoplot(camera_a, terrain, geometries, depth_jump=depth_jump)
    return ground, project(camera_b, terrain, ground.geometry)
