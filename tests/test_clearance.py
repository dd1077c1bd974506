"""A camera under a coarse DEM's surface (issue 23): the clearance lets every pass see
past the camera's own ground, and agrees with an independent Embree ray caster that
leaves the same triangles out; clearance 0 gives back the blind behaviour."""

import numpy as np
import pytest
from conftest import run_cli
from scenes import depth_edges, reference_lut, summit

from glmono.ground import ground_at_camera
from glmono.lookup import compute_lut, pixel_to_world

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


@pytest.fixture(scope="module")
def scene():
    terrain, camera = summit()
    ground = ground_at_camera(terrain, camera.position)
    return terrain, camera, ground


def gcp_pixels(camera, n=12, seed=3):
    """Sub-pixel positions spread over the lower 60 % of the frame (terrain there)."""
    rng = np.random.default_rng(seed)
    W, H = camera.image_size
    return np.column_stack([rng.uniform(5, W - 6, n), rng.uniform(0.45 * H, H - 6, n)])


def test_the_camera_under_the_summit_is_blind_without_a_clearance(scene):
    terrain, camera, ground = scene
    assert ground.under and 7.9 < -ground.above < 8.1 and ground.clearance == 12.5
    lut = compute_lut(camera.replace(clearance=0.0), terrain)  # the old behaviour
    dist = np.linalg.norm(lut.xyz - camera.center, axis=-1)
    assert lut.hit.all() and np.nanmax(dist) < 15.0  # every ray meets the hill at once


def test_lut_with_the_clearance_equals_the_ray_caster(scene):
    terrain, camera, ground = scene
    assert camera.clearance is None  # the default: derived from the DEM by every pass
    lut = compute_lut(camera, terrain)
    ref = reference_lut(camera, terrain, clearance=ground.clearance)
    np.testing.assert_array_equal(lut.hit, np.isfinite(ref[..., 3]))
    assert lut.hit.mean() > 0.5
    good = lut.hit & ~depth_edges(ref[..., 3])
    err = np.linalg.norm(lut.xyz - ref[..., :3], axis=-1)[good]
    assert np.percentile(err, 99) < 0.01
    dist = np.linalg.norm(lut.xyz - camera.center, axis=-1)[lut.hit]
    assert np.mean(dist > 500.0) > 0.95


def test_monoplotted_gcp_pixels_and_the_ortho_agree_with_the_ray_caster(scene):
    from glmono.ortho import orthorectify
    from glmono.photo import Photo

    terrain, camera, ground = scene
    uv = gcp_pixels(camera)
    truth = reference_lut(camera, terrain, uv, clearance=ground.clearance)
    assert np.isfinite(truth).all()
    cam = camera.replace(clearance=ground.clearance)
    got = pixel_to_world(camera, terrain, uv)  # the default clearance
    np.testing.assert_allclose(got[:, :3], truth[:, :3], atol=0.01, rtol=0)
    np.testing.assert_array_equal(pixel_to_world(cam, terrain, uv), got)
    blind = pixel_to_world(camera.replace(clearance=0.0), terrain, uv)
    assert np.all(np.linalg.norm(blind[:, :3] - truth[:, :3], axis=1) > 1000.0)
    # the ortho of a photo whose two bands are its own u and v: at each GCP's cell it
    # holds the photo position of that cell's mesh point, near the GCP's pixel
    W, H = camera.image_size
    v, u = np.mgrid[0:H, 0:W].astype(np.float32)
    photo = Photo(np.stack([u, v], -1), ("u", "v"))
    seen_at = {}
    for name, c in (("clear", camera), ("blind", camera.replace(clearance=0.0))):
        ortho = orthorectify(c, terrain, photo)
        g = ortho.grid
        col = np.floor((truth[:, 0] - g.left) / g.res_x).astype(int)
        row = np.floor((g.top - truth[:, 1]) / g.res_y).astype(int)
        inside = (col >= 0) & (col < g.width) & (row >= 0) & (row < g.height)
        seen = np.zeros(len(uv), bool)
        seen[inside] = ortho.alpha[row[inside], col[inside]]
        seen_at[name] = seen
        if name == "clear":
            xc = g.left + (col + 0.5) * g.res_x
            yc = g.top - (row + 0.5) * g.res_y
            centre = np.column_stack([xc, yc, terrain.height_at(xc, yc)])
            expect = c.project(centre)
            sample = ortho.data[:, row, col].T
            np.testing.assert_allclose(sample[seen], expect[seen], atol=0.05)
            # a 25 m cell 2 km out spans ~4 px: the GCP pixel lies within it
            assert np.all(np.abs(sample[seen] - uv[seen]) < 6.0)
    assert seen_at["clear"].mean() >= 0.9
    assert not seen_at["blind"].any()


def test_ray_caster_honours_the_clearance(scene):
    """The Monte Carlo's ray walk (raycast.glsl) ignores the same ground."""
    from glmono.gl.passes import Scene
    from glmono.gl.raycast import RayCaster, camera_rays

    terrain, camera, ground = scene
    uv = gcp_pixels(camera, n=40, seed=8)
    truth = reference_lut(camera, terrain, uv, clearance=ground.clearance)
    with Scene.create(terrain, origin=camera.center) as sc, RayCaster(sc) as caster:
        o, d = camera_rays(camera, uv)
        hits = caster.cast(o, d, camera.curvature_coefficient, ground.clearance)
        blind = caster.cast(o, d, camera.curvature_coefficient)
    np.testing.assert_allclose(hits[:, :3], truth[:, :3], atol=0.01, rtol=0)
    assert np.all(np.linalg.norm(blind[:, :3] - camera.center, axis=1) < 15.0)


def test_products_record_their_clearance(scene, tmp_path):
    import rasterio

    from glmono.lookup import read_lut, write_lut
    from glmono.ortho import write_ortho
    from glmono.photo import Photo
    from glmono.viewshed import shared_viewshed, write_viewshed

    terrain, camera, ground = scene
    lut = compute_lut(camera, terrain)
    assert lut.clearance == ground.clearance
    for ext in (".tif", ".npz"):
        write_lut(tmp_path / f"lut{ext}", lut)
        assert read_lut(tmp_path / f"lut{ext}").clearance == pytest.approx(12.5, abs=1e-3)
    W, H = camera.image_size
    photo = Photo(np.full((H, W, 1), 128, np.uint8), ("gray",))
    write_ortho(tmp_path / "o.tif", camera.replace(clearance=40.0), terrain, photo)
    with rasterio.open(tmp_path / "o.tif") as src:
        assert src.tags()["GLMONO_CLEARANCE"] == "40.000"
    dem = tmp_path / "dem.tif"
    with rasterio.open(dem, "w", driver="GTiff", width=terrain.shape[1],
                       height=terrain.shape[0], count=1, dtype="float64",
                       crs=terrain.crs.to_wkt(), transform=terrain.transform) as dst:
        dst.write(terrain.heights, 1)
    write_viewshed(tmp_path / "v.tif", shared_viewshed([camera, camera.replace(clearance=0.0)],
                                                      dem))
    with rasterio.open(tmp_path / "v.tif") as src:
        assert src.tags()["GLMONO_CLEARANCE"] == "12.500,0.000"


# ------------------------------------------------------------------ the commands
def _files(tmp_path, terrain, camera, frame=0):
    """The DEM (GeoTIFF; ``frame`` outer cells set to exactly 0, no nodata declared) and
    camera.json of a scene."""
    import rasterio

    z = terrain.heights.copy()
    if frame:
        z[:frame] = z[-frame:] = 0.0
        z[:, :frame] = z[:, -frame:] = 0.0
    dem = tmp_path / "summit.tif"
    with rasterio.open(dem, "w", driver="GTiff", width=z.shape[1], height=z.shape[0],
                       count=1, dtype="float64", crs=terrain.crs.to_wkt(),
                       transform=terrain.transform) as dst:
        dst.write(z, 1)
    cam = tmp_path / "camera.json"
    camera.save(cam)
    return dem, cam


def test_commands_warn_see_past_the_summit_and_clearance_0_is_blind(scene, tmp_path):
    from glmono.lookup import read_lut

    terrain, camera, ground = scene
    dem, cam = _files(tmp_path, terrain, camera)
    r = run_cli("lut", cam, "--dem", dem, "-o", tmp_path / "lut.tif")
    assert r.exit_code == 0, r.output
    assert "the camera is 8.0 m under the DEM's surface" in r.output
    assert "57.4 m of relief" in r.output and "within 12.5 m of it" in r.output
    lut = read_lut(tmp_path / "lut.tif")
    assert lut.clearance == pytest.approx(12.5, abs=1e-3)
    d = np.linalg.norm(lut.xyz - camera.center, axis=-1)
    assert np.mean(d[np.isfinite(d)] > 500) > 0.95
    r = run_cli("lut", cam, "--dem", dem, "--clearance", "0", "-o", tmp_path / "blind.tif")
    assert r.exit_code == 0 and "see the inside of the DEM's surface" in r.output
    blind = read_lut(tmp_path / "blind.tif")
    assert blind.clearance == 0.0
    assert np.nanmax(np.linalg.norm(blind.xyz - camera.center, axis=-1)) < 15.0
    # the render and a monoplotted layer record it too
    from PIL import Image

    assert run_cli("render", cam, "--dem", dem, "-o", tmp_path / "r.png").exit_code == 0
    assert Image.open(tmp_path / "r.png").text["GLMONO_CLEARANCE"] == "12.500"
    pts = tmp_path / "pts.geojson"
    pts.write_text('{"type": "FeatureCollection", "features": [{"type": "Feature", '
                   '"properties": {}, "geometry": {"type": "Point", "coordinates": '
                   '[160, 150]}}]}')
    r = run_cli("monoplot", cam, pts, "--dem", dem, "--clearance", "30", "-o", tmp_path / "m.gpkg")
    assert r.exit_code == 0, r.output
    import pyogrio

    assert pyogrio.read_info(tmp_path / "m.gpkg")["layer_metadata"] == {
        "GLMONO_CLEARANCE": "30.000"}
    r = run_cli("lut", cam, "--dem", dem, "--clearance", "-1", "-o", tmp_path / "bad.tif")
    assert r.exit_code == 1 and "--clearance" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "bad.tif").exists()


def test_calibrate_with_the_dem_warns_and_keeps_the_camera(scene, tmp_path):
    """GCPs from the independent ray caster past the summit; calibrate --dem returns the
    camera (8 m under the surface) with the warning in its table and camera.json."""
    import json

    terrain, camera, ground = scene
    dem, _ = _files(tmp_path, terrain, camera)
    uv = gcp_pixels(camera, n=12)
    truth = reference_lut(camera, terrain, uv, clearance=ground.clearance)
    gcps = tmp_path / "gcps.csv"
    gcps.write_text("id,u,v,x,y,z\n" + "".join(
        f"g{i},{a:.6f},{b:.6f},{x:.4f},{y:.4f},{z:.4f}\n"
        for i, ((a, b), (x, y, z, _)) in enumerate(zip(uv, truth, strict=True))))
    out = tmp_path / "fitted.json"
    r = run_cli("calibrate", gcps, "--image-size", *camera.image_size, "--dem", dem, "-o", out)
    assert r.exit_code == 0, r.output
    assert "the camera is 8.0 m under the DEM's surface" in r.output
    doc = json.loads(out.read_text())
    assert abs(doc["position"][2] - camera.position[2]) < 0.05
    assert doc["calibration"]["ground"]["above"] == pytest.approx(-8.0, abs=0.05)
    assert any("under the DEM's surface" in w for w in doc["calibration"]["warnings"])
    # the GCPs' rays land on them (the check in calibrate's table uses the clearance)
    assert max(g["landing_m"] for g in doc["calibration"]["gcps"]) < 0.05


def test_dem_nodata_declares_a_frame_of_zeros(scene, tmp_path):
    import rasterio

    terrain, camera, ground = scene
    dem, cam = _files(tmp_path, terrain, camera, frame=10)
    r = run_cli("viewshed", cam, "--dem", dem, "-o", tmp_path / "v.tif")
    assert r.exit_code == 0, r.output
    import re

    found = re.search(r"([\d,]+) cells hold exactly 0 around terrain of (\d+) to", r.output)
    # (the cells of the window the camera sees)
    assert found and int(found[1].replace(",", "")) > 1000 and int(found[2]) > 1900
    assert "--dem-nodata 0" in r.output
    n = 200 * 200 - 180 * 180
    r = run_cli("viewshed", cam, "--dem", dem, "--dem-nodata", "0", "-o", tmp_path / "v0.tif")
    assert r.exit_code == 0 and "declares no nodata" not in r.output
    with rasterio.open(tmp_path / "v0.tif") as src:
        v = src.read(1)
    assert np.count_nonzero(v == 255) == n
