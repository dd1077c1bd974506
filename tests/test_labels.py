"""Label rasters: classes painted on the photo → map polygons, classified maps → photo."""

import numpy as np
import pytest
import shapely
from affine import Affine
from PIL import Image
from rasterio.features import rasterize
from scenes import X0, Y0, grid
from vector_scenes import CAM_Y, flat_camera, ridge, ridge_camera

from glmono.area import areas
from glmono.errors import InputError
from glmono.labels import (
    LabelClass,
    LabelImage,
    drape_labels,
    label_map,
    label_polygons,
    read_label_image,
    write_label_image,
)
from glmono.lookup import compute_lut
from glmono.monoplot import monoplot

PHOTO = Affine(1, 0, -0.5, 0, 1, -0.5)  # pixel (col, row) has its centre at (col, row)


@pytest.fixture(scope="module")
def ridge_scene():
    t, c = ridge(), ridge_camera()
    return t, c, compute_lut(c, t)


def drawn_polygons():
    """Three classes tiling most of the ridge photo (across the ridge and the gully)."""
    return [shapely.Polygon([(40, 60), (180, 50), (170, 200), (30, 210)]),
            shapely.Polygon([(180, 50), (320, 70), (330, 215), (170, 200)]),
            shapely.Polygon([(30, 210), (170, 200), (330, 215), (335, 238), (25, 238)])]


def index_labels(lab, n):
    return LabelImage(lab, tuple(LabelClass(k + 1) for k in range(n)), "index")


# -------------------------------------------------------------------- exact (analytic)
def plane_height(x, y):
    return 100.0 + 0.08 * (x - X0) - 0.05 * (y - Y0)


def ray_plane(cam, uv):
    """Exact intersection of pixel rays with the plane (no curvature)."""
    d = cam.rays(np.asarray(uv, dtype=float))
    C = cam.center
    # C + t d on z = 100 + 0.08 (x - X0) - 0.05 (y - Y0)
    a = d[:, 2] - 0.08 * d[:, 0] + 0.05 * d[:, 1]
    t = (plane_height(C[0], C[1]) - C[2]) / a
    return C + t[:, None] * d


def test_tilted_plane_classes_split_along_photo_rows_and_columns_land_exactly():
    terrain = grid(400, 400, 5.0, plane_height)
    cam = flat_camera(position=(X0 + 1000.0, Y0 - 1900.0, 600.0), pan=0.0, tilt=-50.0,
                      roll=2.0, k1=0.0)
    W, H = cam.image_size
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    lab = (1 + (u >= 200) + 2 * (v >= 150)).astype(np.uint8)
    lmap = label_map(cam, terrain, index_labels(lab, 4))
    layer = label_polygons(lmap, terrain)
    assert list(layer.column("class")) == [1, 2, 3, 4]
    g = layer.geometry
    assert shapely.is_valid(g).all() and shapely.coverage_is_valid(shapely.force_2d(g))
    # every vertex on the true (tilted plane) surface
    xyz = shapely.get_coordinates(g, include_z=True)
    np.testing.assert_allclose(xyz[:, 2], plane_height(xyz[:, 0], xyz[:, 1]), atol=1e-6)
    # every cell takes the class of the pixel the camera model puts its centre in
    r, c = np.nonzero(lmap.seen)
    x = lmap.grid.left + (c + 0.5) * lmap.grid.res_x
    y = lmap.grid.top - (r + 0.5) * lmap.grid.res_y
    uv = cam.project(np.column_stack([x, y, plane_height(x, y)]))
    ui, vi = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
    tie = (np.abs(uv[:, 0] - 199.5) < 1e-3) | (np.abs(uv[:, 1] - 149.5) < 1e-3)
    assert len(r) > 15000
    np.testing.assert_array_equal(lmap.codes[r, c][~tie], lab[vi, ui][~tie])
    # every class is the photo quadrant's footprint on the plane (corner rays, exact):
    # within one cell everywhere along its boundary, its area within 0.5 %
    res = lmap.grid.res_x
    for k, (u0, v0, u1, v1) in enumerate([(-0.5, -0.5, 199.5, 149.5),
                                          (199.5, -0.5, W - 0.5, 149.5),
                                          (-0.5, 149.5, 199.5, H - 0.5),
                                          (199.5, 149.5, W - 0.5, H - 0.5)]):
        quad = shapely.Polygon(ray_plane(cam, [(u0, v0), (u1, v0), (u1, v1), (u0, v1)])[:, :2])
        got = shapely.force_2d(g[k])
        assert shapely.hausdorff_distance(got, quad) < res * 0.75, k
        assert abs(got.area / quad.area - 1) < 5e-3, k
    # each shared boundary: its vertices project onto the photo line between the classes,
    # within the shift half a cell makes in the photo there
    for a, b, axis, line in ((0, 1, 0, 199.5), (0, 2, 1, 149.5), (3, 1, 1, 149.5)):
        shared = shapely.intersection(shapely.force_2d(g[a]), shapely.force_2d(g[b]))
        pts = shapely.get_coordinates(shared)
        assert len(pts) >= 4
        p = np.column_stack([pts, plane_height(pts[:, 0], pts[:, 1])])
        uv = cam.project(p)
        step = np.abs(cam.project(p + [res / 2, res / 2, 0.0]) - uv).max(axis=1) + \
            np.abs(cam.project(p + [res / 2, -res / 2, 0.0]) - uv).max(axis=1)
        assert np.all(np.abs(uv[:, axis] - line) <= step + 1e-6)


# ---------------------------------------------------------- against the vector path
def test_label_image_matches_the_monoplotted_polygons(ridge_scene):
    terrain, cam, lut = ridge_scene
    W, H = cam.image_size
    polys = drawn_polygons()
    lab = rasterize([(p, k + 1) for k, p in enumerate(polys)], out_shape=(H, W),
                    transform=PHOTO, dtype="uint8")  # pixel centres inside each polygon
    ref = monoplot(cam, terrain, polys, lut=lut).geometry
    ref_table = areas(terrain, ref)
    lmap = label_map(cam, terrain, index_labels(lab, 3))
    layer = label_polygons(lmap, terrain)
    plan, surf = layer.column("planimetric_m2"), layer.column("surface_m2")
    np.testing.assert_allclose(plan, ref_table.planimetric, rtol=0.02)
    np.testing.assert_allclose(surf, ref_table.surface, rtol=0.02)
    # the stored areas are those of the written polygons (glmono.area, independent cells)
    np.testing.assert_allclose(plan, shapely.area(layer.geometry), rtol=1e-9)
    np.testing.assert_allclose(layer.column("cells") * lmap.grid.res_x * lmap.grid.res_y,
                               plan, rtol=1e-9)
    g = shapely.force_2d(layer.geometry)
    assert shapely.is_valid(g).all() and shapely.coverage_is_valid(g)
    for i in range(3):
        for j in range(i + 1, 3):
            assert shapely.intersection(g[i], g[j]).area < 1e-6
    # no gap wider than a cell in the seen ground of the drawn polygons
    gaps = shapely.difference(shapely.union_all(shapely.force_2d(ref)), shapely.union_all(g))
    assert shapely.buffer(gaps, -0.5 * lmap.grid.res_x).area == 0.0
    # the gully hidden behind the ridge belongs to no class
    gully = shapely.box(X0, CAM_Y - 650.0, X0 + 1500.0, CAM_Y - 470.0)
    assert shapely.intersection(shapely.union_all(g), gully).area < 1e-3 * plan.sum()


def test_the_exact_check_drops_the_ground_just_behind_the_crest(ridge_scene):
    terrain, cam, lut = ridge_scene
    W, H = cam.image_size
    lab = np.ones((H, W), np.uint8)
    loose = label_map(cam, terrain, index_labels(lab, 1), res=2.5, exact=False)
    exact = label_map(cam, terrain, index_labels(lab, 1), res=2.5)
    dropped = (loose.codes > 0) & (exact.codes == 0)
    assert dropped.sum() > 20 and not ((exact.codes > 0) & (loose.codes == 0)).any()
    # the dropped cells are hidden on the exact surface: an independent ray caster
    # (Embree + float64 refinement) finds the ray through their projection hitting
    # something else first (the crest), and the kept cells are their own first hits
    from scenes import reference_lut

    g = exact.grid

    def gap(mask):
        r, c = np.nonzero(mask)
        x, y = g.left + (c + 0.5) * g.res_x, g.top - (r + 0.5) * g.res_y
        p = np.column_stack([x, y, terrain.height_at(x, y)])
        hit = reference_lut(cam, terrain, cam.project(p))[:, :3]
        return np.linalg.norm(hit - p, axis=1)

    assert np.mean(gap(dropped) > 0.05) > 0.95
    kept = exact.codes > 0
    sample = np.zeros_like(kept)
    sample[::7, ::7] = kept[::7, ::7]
    assert np.quantile(gap(sample), 0.99) < 0.05


def test_every_cell_as_an_independent_ray_caster_classifies_it(ridge_scene):
    """Each grid cell's class against Embree (+ float64 refinement): the cell centre's
    surface point is seen when the ray through its projection hits it first, and then
    has the class of the pixel nearest to its projection; else no class."""
    from scenes import reference_lut

    terrain, cam, _ = ridge_scene
    W, H = cam.image_size
    lab = rasterize([(p, k + 1) for k, p in enumerate(drawn_polygons())], out_shape=(H, W),
                    transform=PHOTO, dtype="uint8")
    lmap = label_map(cam, terrain, index_labels(lab, 3), res=2.5)
    g = lmap.grid
    r, c = np.mgrid[0:g.height, 0:g.width]
    x, y = g.left + (c.ravel() + 0.5) * g.res_x, g.top - (r.ravel() + 0.5) * g.res_y
    z = terrain.height_at(x, y)
    on = np.isfinite(z)
    p = np.column_stack([x, y, z])[on]
    uv = cam.project(p)
    hit = reference_lut(cam, terrain, uv)[:, :3]
    seen = (np.linalg.norm(hit - p, axis=1) < 0.05) & cam.in_frame(uv)
    ui = np.clip(np.rint(uv[:, 0]), 0, W - 1).astype(int)
    vi = np.clip(np.rint(uv[:, 1]), 0, H - 1).astype(int)
    want = np.where(seen, lab[vi, ui], 0)
    got = lmap.codes.ravel()[on]
    assert (want > 0).sum() > 30000
    both = (got > 0) & (want > 0)
    np.testing.assert_array_equal(got[both], want[both])  # the class: exact
    # seen or not: the same for all but a few cells at the crest's silhouette, hidden or
    # seen there by less than the checks resolve (measured: 52 of 41,187)
    assert ((got > 0) != (want > 0)).sum() < 2e-3 * (want > 0).sum()


# ------------------------------------------------------------------------ round trip
def test_classified_map_to_photo_labels_and_back(ridge_scene, tmp_path):
    import rasterio

    terrain, cam, lut = ridge_scene
    rows, cols = terrain.shape
    r, c = np.mgrid[0:rows, 0:cols]
    classes = (1 + (r // 20 + c // 20) % 3).astype(np.uint8)  # 100 m squares, 3 classes
    path = tmp_path / "map.tif"
    with rasterio.open(path, "w", driver="GTiff", width=cols, height=rows, count=1,
                       dtype="uint8", crs="EPSG:32632", transform=terrain.transform,
                       nodata=0) as dst:
        dst.write(classes, 1)
        dst.write_colormap(1, {1: (0, 128, 0, 255), 2: (200, 200, 200, 255),
                               3: (0, 0, 255, 255)})
    values, cls = drape_labels(lut, path, terrain.crs_wkt())
    assert set(cls) == {1, 2, 3} and cls[1].colour == "#008000"
    # exact per pixel: the class of the map cell under the pixel's LUT point
    hit = lut.hit
    cc = np.floor((lut.x[hit] - terrain.x0) / terrain.dx).astype(int)
    rr = np.floor((terrain.y0 - lut.y[hit]) / terrain.dy).astype(int)
    np.testing.assert_array_equal(values[hit], classes[rr, cc])
    assert (values[~hit] == 0).all()
    png = tmp_path / "labels.png"
    write_label_image(png, values, cls)
    img = Image.open(png)
    assert img.mode == "P" and img.getpalette()[3:6] == [0, 128, 0]
    labels = read_label_image(png, expected_size=cam.image_size)
    lmap = label_map(cam, terrain, labels)
    seen = lmap.codes > 0
    back = labels.values(lmap.codes)
    # the map's classes at the seen cells' centres
    r, c = np.nonzero(seen)
    g = lmap.grid
    cc = np.floor((g.left + (c + 0.5) * g.res_x - terrain.x0) / terrain.dx).astype(int)
    rr = np.floor((terrain.y0 - g.top + (r + 0.5) * g.res_y) / terrain.dy).astype(int)
    truth = np.zeros(seen.shape, np.int64)
    truth[r, c] = classes[np.clip(rr, 0, rows - 1), np.clip(cc, 0, cols - 1)]
    agree = float((back[seen] == truth[seen]).mean())
    assert seen.sum() > 10000 and agree > 0.97, agree


# ------------------------------------------------------------------------- bad input
def test_rgb_label_image_and_class_table(tmp_path):
    H, W = 30, 40
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[:, :20] = (255, 0, 0)
    rgb[:, 20:] = (0, 0, 255)
    rgb[:5] = 0  # black: unlabelled
    Image.fromarray(rgb).save(tmp_path / "rgb.png")
    table = tmp_path / "classes.csv"
    table.write_text("value,name\n#0000ff,water\n#ff0000,snow\n")
    li = read_label_image(tmp_path / "rgb.png", (W, H), classes=table)
    assert [(c.index, c.name, c.colour) for c in li.classes] == \
        [(1, "water", "#0000ff"), (2, "snow", "#ff0000")]
    assert (li.codes[:5] == 0).all() and (li.codes[5:, 20:] == 1).all() and \
        (li.codes[5:, :20] == 2).all()
    # a table that misses a colour of the image, or lists indices for an RGB image
    table.write_text("value,name\n#0000ff,water\n")
    with pytest.raises(InputError, match="not in the table"):
        read_label_image(tmp_path / "rgb.png", (W, H), classes=table)
    table.write_text("value,name\n1,water\n2,snow\n")
    with pytest.raises(InputError, match="does not match"):
        read_label_image(tmp_path / "rgb.png", (W, H), classes=table)


def test_bad_label_images(tmp_path):
    rng = np.random.default_rng(0)
    photo = rng.integers(0, 256, (60, 80, 3), dtype=np.uint8)  # a photo, not labels
    Image.fromarray(photo).save(tmp_path / "photo.png")
    with pytest.raises(InputError, match="distinct colours.*looks like a photo"):
        read_label_image(tmp_path / "photo.png", (80, 60))
    Image.fromarray(photo).save(tmp_path / "photo.jpg")
    with pytest.raises(InputError, match="must be PNG or TIFF"):
        read_label_image(tmp_path / "photo.jpg", (80, 60))
    lab = np.zeros((60, 80), np.uint8)
    lab[10:, :] = 3
    img = Image.fromarray(lab, mode="P")
    img.putpalette([0, 0, 0, 0, 0, 0, 0, 0, 0, 10, 200, 30])
    img.save(tmp_path / "lab.png")
    with pytest.raises(InputError, match="80x60 pixels but the camera's image_size is 81x60"):
        read_label_image(tmp_path / "lab.png", (81, 60))
    li = read_label_image(tmp_path / "lab.png", (80, 60))
    assert li.kind == "palette" and [(c.index, c.colour) for c in li.classes] == \
        [(3, "#0ac81e")]
    assert (li.codes[:10] == 0).all() and (li.codes[10:] == 1).all()
    # --nodata 3: index 0 becomes a class and 3 unlabelled
    li = read_label_image(tmp_path / "lab.png", (80, 60), nodata=3)
    assert [c.index for c in li.classes] == [0] and (li.codes[10:] == 0).all()
    (tmp_path / "t.csv").write_text("value,name\n1,forest\n")
    with pytest.raises(InputError, match=r"value\(s\) 3 are in the image but not"):
        read_label_image(tmp_path / "lab.png", (80, 60), classes=tmp_path / "t.csv")
    Image.fromarray(rng.random((60, 80)).astype(np.float32), mode="F").save(
        tmp_path / "f.tif")
    with pytest.raises(InputError, match="integer"):
        read_label_image(tmp_path / "f.tif", (80, 60))


def test_cell_surface_areas_equal_clipping_the_class_polygons():
    from glmono.area import cell_surface_areas
    from glmono.grids import OutputGrid
    from glmono.labels import class_areas, raster_class_polygons

    t = ridge()
    h = t.heights.copy()
    h[40:44, 50:53] = np.nan  # a hole in the DEM
    t = type(t)(h[:60, :80], t.x0, t.y0, t.dx, t.dy, t.crs, "synthetic")
    # a class grid one cell larger than the DEM on every side (cells off the mesh)
    g = OutputGrid(t.x0 - t.dx, t.y0 + t.dy, t.dx, t.dy, 82, 62)
    rng = np.random.default_rng(3)
    from scipy.ndimage import zoom

    codes = np.clip(zoom(rng.integers(0, 4, (8, 9)), (62 / 8, 82 / 9), order=0), 0, 3)
    codes = codes[:62, :82].astype(np.uint8)
    plan, surf = class_areas(codes, g, t, 3)
    geoms, present = raster_class_polygons(np.where(codes > 0, codes.astype(np.int64), -1),
                                           g.transform)
    table = areas(t, np.array(geoms, dtype=object))
    assert present == [1, 2, 3]
    np.testing.assert_allclose(plan, table.planimetric, rtol=1e-12)
    np.testing.assert_allclose(surf, table.surface, rtol=1e-10)
    assert (surf > plan).all()
    assert cell_surface_areas(t, g).shape == codes.shape


@pytest.mark.parametrize("k", [2, 3.3, 0.45])
def test_other_grids_cell_surface_areas_equal_clipping(k):
    from glmono.area import cell_surface_areas
    from glmono.grids import OutputGrid
    from glmono.labels import raster_class_polygons

    t = ridge()
    t = type(t)(t.heights[100:130, 100:140], t.x0 + 500.0, t.y0 - 500.0, t.dx, t.dy, t.crs,
                "synthetic")
    res = t.dx / k
    g = OutputGrid(t.x0 - 2.3 * res, t.y0 + 3.1 * res, res, res, int(40 * k) + 5,
                   int(30 * k) + 6)  # edges on neither the DEM's cells nor its centres
    rng = np.random.default_rng(int(10 * k))
    blocks = rng.integers(1, 4, (g.height // 5 + 1, g.width // 5 + 1))
    codes = np.repeat(np.repeat(blocks, 5, 0), 5, 1)[:g.height, :g.width]
    cell = cell_surface_areas(t, g)
    geoms, present = raster_class_polygons(codes, g.transform)
    table = areas(t, np.array(geoms, dtype=object))
    want = [cell[codes == v].sum() for v in present]
    np.testing.assert_allclose(want, table.surface, rtol=1e-10)
