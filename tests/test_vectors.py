"""monoplot / project / transfer against analytic answers and independent estimates."""

import numpy as np
import pytest
import shapely
from conftest import FINSE_CRS, FINSE_DSM
from scenes import X0, grid
from vector_scenes import CAM_Y, flat_camera, flat_plane, pixel_ground_area, ridge, ridge_camera

from glmono.lookup import compute_lut
from glmono.monoplot import monoplot
from glmono.vectorio import Layer, read_vectors, write_vectors
from glmono.vectors import project, transfer


@pytest.fixture(scope="module")
def ridge_scene():
    t, c = ridge(), ridge_camera()
    return t, c, compute_lut(c, t)


def ray_plane(cam, uv, z):
    d = cam.rays(np.asarray(uv, dtype=float))
    C = cam.center
    t = (z - C[2]) / d[:, 2]
    return C + t[:, None] * d


def test_square_on_flat_plane_maps_to_known_quadrilateral():
    terrain, cam = flat_plane(100.0), flat_camera()
    sq = shapely.box(120.3, 140.7, 260.2, 250.9)
    g = monoplot(cam, terrain, [sq]).geometry[0]
    corners = np.asarray(sq.exterior.coords)[:-1]
    quad = shapely.Polygon(ray_plane(cam, corners, 100.0)[:, :2])
    assert shapely.hausdorff_distance(shapely.force_2d(g), quad, densify=0.01) < 0.01
    assert abs(g.area - quad.area) < 1e-3 * quad.area
    np.testing.assert_allclose(shapely.get_coordinates(g, include_z=True)[:, 2], 100.0,
                               atol=1e-6)


def test_distorted_boundary_vertices_are_exact_ray_hits():
    terrain = flat_plane(100.0)
    cam = flat_camera(k1=-0.25, k2=0.05, p1=5e-4)
    sq = shapely.box(40.0, 60.0, 360.0, 280.0)
    g = monoplot(cam, terrain, [sq]).geometry[0]
    xyz = shapely.get_coordinates(g, include_z=True)
    uv = cam.project(xyz)
    # every ground vertex projects back onto the drawn square's boundary
    assert shapely.distance(sq.exterior, shapely.points(uv)).max() < 1e-6
    # and the vertices are densified at about one pixel
    assert np.hypot(*np.diff(uv, axis=0).T).max() <= 1.0 + 1e-6


def test_points_and_lines_on_a_tilted_plane():
    a, b = 0.3, -0.2
    terrain = grid(250, 300, 4.0, lambda x, y: a * (x - X0) + b * (y - 6719000.0) + 100.0)
    cam = flat_camera(position=(X0 + 600.0, 6719000.0 - 900.0, 540.0))
    line = shapely.LineString([(50.0, 200.0), (350.0, 210.0)])
    res = monoplot(cam, terrain, [shapely.Point(200.0, 150.0), line])
    p, g = res.geometry
    back = cam.project(np.array([[p.x, p.y, p.z]]))
    assert np.abs(back - [200.0, 150.0]).max() < 1e-6
    xyz = shapely.get_coordinates(g, include_z=True)
    z_plane = a * (xyz[:, 0] - X0) + b * (xyz[:, 1] - 6719000.0) + 100.0
    assert np.abs(xyz[:, 2] - z_plane).max() < 1e-6
    assert res.lines_split == 0


def test_polygon_across_a_ridge_keeps_only_the_seen_ground(ridge_scene):
    terrain, cam, lut = ridge_scene
    poly = shapely.box(100.2, 90.4, 260.7, 170.3)
    g = monoplot(cam, terrain, [poly], lut=lut).geometry[0]
    assert g.geom_type == "MultiPolygon" and g.is_valid
    # the hidden gully (400..700 m from the camera, behind the ridge crest) is left out
    gully = shapely.box(X0, CAM_Y - 650.0, X0 + 1500.0, CAM_Y - 470.0)
    assert shapely.intersection(g, gully).area < 1e-3 * g.area
    # ground area = Σ pixel footprints of the pixels inside (independent estimate)
    H, W = lut.depth.shape
    v, u = np.mgrid[0:H, 0:W]
    inside = shapely.contains_xy(poly, u, v)
    fp = pixel_ground_area(lut)[inside]
    est = np.nanmean(fp) * inside.sum()  # depth-edge pixels at their mean footprint
    assert abs(g.area - est) < 0.05 * est
    assert g.convex_hull.area > 2.5 * g.area  # the naive hull spans the hidden gully


def test_line_across_the_ridge_is_split(ridge_scene):
    terrain, cam, lut = ridge_scene
    line = shapely.LineString([(180.3, 60.2), (181.7, 200.5)])
    res = monoplot(cam, terrain, [line], lut=lut)
    assert res.geometry[0].geom_type == "MultiLineString"
    assert res.lines_split == 1 and res.pieces == 2


def test_round_trip_photo_ground_photo(ridge_scene):
    terrain, cam, lut = ridge_scene
    front = shapely.box(60.5, 150.5, 300.5, 220.5)  # fully on the ridge's front slope
    g = monoplot(cam, terrain, [front], lut=lut).geometry[0]
    back = project(cam, terrain, [g], lut=lut).geometry[0]
    assert shapely.hausdorff_distance(back, front, densify=0.05) < 0.5
    # across the ridge: exact on the drawn boundary away from the occlusion contour
    poly = shapely.box(100.2, 90.4, 260.7, 170.3)
    g = monoplot(cam, terrain, [poly], lut=lut).geometry[0]
    back = shapely.union_all(shapely.get_parts(project(cam, terrain, [g], lut=lut).geometry[0]))
    edge_rows = np.flatnonzero(np.nanmax(np.abs(np.diff(lut.depth[:, 100:261], axis=0))
                                         / lut.depth[1:, 100:261], axis=1) > 0.05)
    pts = shapely.get_coordinates(shapely.segmentize(poly.exterior, 1.0))
    far = np.min(np.abs(pts[:, 1][:, None] - edge_rows[None, :]), axis=1) > 2.0
    assert shapely.distance(back.boundary, shapely.points(pts[far])).max() < 0.5
    assert shapely.difference(back, poly.buffer(0.5)).area < 1e-6


def test_round_trip_ground_photo_ground(ridge_scene):
    terrain, cam, lut = ridge_scene
    mp = shapely.Polygon([(X0 + 660, CAM_Y - 380), (X0 + 840, CAM_Y - 370),
                          (X0 + 820, CAM_Y - 300), (X0 + 690, CAM_Y - 310)])
    ph = project(cam, terrain, [mp], lut=lut).geometry[0]
    assert ph is not None and ph.geom_type == "Polygon"
    g = monoplot(cam, terrain, [ph], lut=lut).geometry[0]
    assert shapely.hausdorff_distance(shapely.force_2d(g), mp, densify=0.05) < terrain.dx


def test_map_polygon_behind_the_ridge_projects_to_nothing(ridge_scene):
    terrain, cam, lut = ridge_scene
    gully = shapely.box(X0 + 700, CAM_Y - 650, X0 + 800, CAM_Y - 500)
    res = project(cam, terrain, [gully], lut=lut)
    assert res.geometry[0] is None and res.empty == [0]
    # a line from the front slope into the gully keeps only its visible part
    line = shapely.LineString([(X0 + 750, CAM_Y - 250), (X0 + 750, CAM_Y - 600)])
    g = project(cam, terrain, [line], lut=lut).geometry[0]
    assert g.geom_type == "LineString"
    seen = np.column_stack([np.full(200, X0 + 750), CAM_Y - np.linspace(250, 395, 200)])
    seen = np.column_stack([seen, terrain.height_at(seen[:, 0], seen[:, 1])])
    uv = cam.project(seen)
    uv = uv[cam.in_frame(uv)]
    assert shapely.distance(g, shapely.points(uv)).max() < 0.5  # the seen part is there
    # and nothing of the hidden part: it ends at the crest's silhouette
    top = np.array(g.coords)[np.argmin(np.array(g.coords)[:, 1])]
    assert CAM_Y - lut.world_at([top[0]], [top[1] + 1.0])[0, 1] < 450.0


def test_transfer_between_two_cameras(ridge_scene):
    terrain, cam_a, _ = ridge_scene
    cam_b = cam_a.replace(position=(X0 + 700.0, CAM_Y + 30.0, 1160.0), pan=185.0, tilt=-8.0)
    front = shapely.box(60.5, 160.5, 300.5, 220.5)
    ground, photo_b = transfer(cam_a, cam_b, terrain, [front])
    g_b = photo_b.geometry[0]
    # independent: camera B's projection of the exact ground vertices
    xyz = shapely.get_coordinates(ground.geometry[0], include_z=True)
    uv = cam_b.project(xyz)
    inside = cam_b.in_frame(uv)
    assert inside.mean() > 0.9
    assert shapely.distance(g_b.boundary, shapely.points(uv[inside])).max() < 0.5


@pytest.mark.parametrize("ext", [".gpkg", ".shp", ".geojson"])
def test_formats_keep_crs_z_and_attributes(tmp_path, ext):
    terrain, cam = flat_plane(100.0), flat_camera()
    photo = [shapely.box(100, 100, 150, 150), shapely.box(200, 120, 260, 180)]
    res = monoplot(cam, terrain, photo)
    layer = Layer(res.geometry, ["name", "cls"], [np.array(["a", "b"], dtype=object),
                                                  np.array([1, 2])], terrain.crs.to_wkt())
    path = tmp_path / f"out{ext}"
    write_vectors(path, layer)
    back = read_vectors(path)
    assert "32632" in back.crs or "UTM zone 32N" in back.crs
    assert all(shapely.has_z(back.geometry))
    assert list(back.column("name")) == ["a", "b"] and list(back.column("cls")) == [1, 2]
    assert shapely.equals_exact(shapely.force_2d(back.geometry[0]),
                                shapely.force_2d(res.geometry[0]), tolerance=1e-6) or \
        shapely.hausdorff_distance(back.geometry[0], res.geometry[0]) < 1e-6
    # empty layer: valid empty file, a notice
    empty = Layer(np.array([], dtype=object), ["name"], [np.array([], dtype=object)],
                  terrain.crs.to_wkt(), "Polygon Z")
    epath = tmp_path / f"empty{ext}"
    write_vectors(epath, empty)
    assert len(read_vectors(epath)) == 0
    assert not list(tmp_path.glob(".*tmp*"))


def test_qgis_y_round_trip(tmp_path):
    layer = Layer(np.array([shapely.Point(10.0, 20.0)], dtype=object))
    write_vectors(tmp_path / "q.geojson", layer, qgis_y=True)
    raw = read_vectors(tmp_path / "q.geojson")
    assert raw.geometry[0].y == -20.0
    assert read_vectors(tmp_path / "q.geojson", qgis_y=True).geometry[0].y == 20.0


@pytest.mark.finse
def test_finse_polygon_and_line_to_geopackage(tmp_path, finse_camera):
    from glmono.dem import load_dem
    from glmono.frustum import camera_view_bounds

    cam = finse_camera
    assert cam.is_one_to_one()
    import rasterio

    with rasterio.open(FINSE_DSM) as src:
        b = tuple(src.bounds)
    terrain = load_dem(FINSE_DSM, dem_crs=FINSE_CRS, bounds=camera_view_bounds(cam, b))
    lut = compute_lut(cam, terrain)
    poly = shapely.Polygon([(700, 700), (1100, 690), (1150, 850), (650, 870)])
    line = shapely.LineString([(300, 800), (900, 760), (1500, 780)])
    res = monoplot(cam, terrain, [poly, line], lut=lut)
    out = tmp_path / "finse.gpkg"
    write_vectors(out, Layer(res.geometry, ["kind"], [np.array(["patch", "path"],
                                                               dtype=object)],
                             terrain.crs.to_wkt()))
    back = read_vectors(out)
    assert "32632" in back.crs
    assert all(shapely.has_z(back.geometry))
    # each vertex lies where the LUT says (nearest pixel: within its footprint)
    for g in back.geometry:
        xyz = shapely.get_coordinates(g, include_z=True)
        uv = cam.project(xyz)
        ref = lut.world_at(uv[:, 0], uv[:, 1])
        ok = np.isfinite(ref[:, 0])
        d = np.linalg.norm(xyz[ok] - ref[ok], axis=1)
        assert ok.mean() > 0.95 and np.median(d) < 2.0
        np.testing.assert_allclose(xyz[:, 2], terrain.height_at(xyz[:, 0], xyz[:, 1]),
                                   atol=1e-3)
