"""Camera model: angles, projection, inverse distortion, curvature, JSON and OpenCV forms."""

import json
import math

import numpy as np
import pytest
from synthetic import true_camera

from glmono.camera import Camera, angles_from_rotation, rotation_from_angles
from glmono.errors import CameraError, GlmonoError


def make_camera(**kw):
    """synthetic.true_camera with the principal point at the centre, k1 = -0.2, no k3."""
    return true_camera(**{"cx": None, "cy": None, "k1": -0.2, "k3": 0.0, **kw})


def test_angles_match_design_vectors():
    # pan 90, tilt 0, roll 0: looking east; camera x = south (grid -y), camera y = down.
    R = rotation_from_angles(90, 0, 0)
    np.testing.assert_allclose(R[2], [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(R[0], [0, -1, 0], atol=1e-15)
    np.testing.assert_allclose(R[1], [0, 0, -1], atol=1e-15)
    # tilt -30: looking down; the optical axis has z = sin(-30°)
    assert rotation_from_angles(0, -30, 0)[2, 2] == pytest.approx(-0.5)
    # proper rotation
    R = rotation_from_angles(62.3, -7.2, 0.6)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_positive_roll_makes_horizon_rise_to_the_right():
    cam = Camera(image_size=(1000, 800), position=(0, 0, 0), pan=0, tilt=0, roll=5, f=800,
                 curvature=False)
    far_left = cam.project([[-1000, 10000, 0]])[0]
    far_right = cam.project([[1000, 10000, 0]])[0]
    assert far_right[1] < far_left[1]  # v smaller = higher in the image


@pytest.mark.parametrize("angles", [(0, 0, 0), (62.3, -7.2, 0.6), (200, 35, -20),
                                    (359, -89, 170), (10, 80, 45)])
def test_angle_round_trip(angles):
    R = rotation_from_angles(*angles)
    back = angles_from_rotation(R)
    np.testing.assert_allclose(rotation_from_angles(*back), R, atol=1e-12)


def test_projection_of_the_principal_ray_lands_on_the_principal_point():
    cam = make_camera(cx=950.25, cy=530.75, curvature=False)
    p = cam.center + 500.0 * cam.R[2]
    np.testing.assert_allclose(cam.project(p[None])[0], [950.25, 530.75], atol=1e-9)


def test_pinhole_projection_matches_hand_computation():
    cam = Camera(image_size=(100, 80), position=(10, 20, 30), pan=90, tilt=0, roll=0, f=50,
                 curvature=False)
    # looking east: a point 100 m east and 10 m north, 5 m up -> x_cam = -10, y_cam = -5
    uv = cam.project([[110, 30, 35]])[0]
    np.testing.assert_allclose(uv, [49.5 + 50 * -10 / 100, 39.5 + 50 * -5 / 100], atol=1e-12)


@pytest.mark.parametrize("k1,k2,k3,p1,p2", [(-0.3, 0, 0, 0, 0), (-0.27, 0.0, 0, 0, 0),
                                             (-0.2, 0.05, 0.01, 1e-3, -5e-4),
                                             (0.1, 0.02, 0, 0, 0), (-0.35, 0.08, 0, 2e-3, 0)])
def test_project_of_ray_is_identity(k1, k2, k3, p1, p2):
    cam = make_camera(k1=k1, k2=k2, k3=k3, p1=p1, p2=p2, curvature=False)
    W, H = cam.image_size
    u, v = np.meshgrid(np.linspace(-0.5, W - 0.5, 97), np.linspace(-0.5, H - 0.5, 61))
    uv = np.stack([u.ravel(), v.ravel()], axis=1)
    rays = cam.rays(uv)
    ok = np.all(np.isfinite(rays), axis=1)
    back = cam.project(cam.center + 250.0 * rays[ok])
    assert np.max(np.abs(back - uv[ok])) < 1e-6
    if cam.is_one_to_one():
        assert ok.all()


def test_folded_distortion_gives_nan_not_wrong_rays():
    # k1 = -0.27 alone folds at r = 1/sqrt(0.81): the corners of a 1920x1080 frame at
    # f = 1428 lie past the largest radius the model can reach.
    cam = make_camera(k1=-0.27, k2=0, p1=0, p2=0)
    assert not cam.is_one_to_one()
    rmax_reach = cam.fold_radius * (1 - 0.27 * cam.fold_radius ** 2)
    assert cam.frame_radius() > rmax_reach
    rays = cam.rays(np.array([[-0.5, -0.5], [959.5, 539.5]]))
    assert np.isnan(rays[0]).all() and np.isfinite(rays[1]).all()
    assert cam.fold_radius == pytest.approx(1 / math.sqrt(3 * 0.27))


def test_curvature_lowers_distant_points():
    cam = make_camera(curvature=True, refraction=0.13)
    far = np.array([[cam.position[0] + 6000.0, cam.position[1] + 8000.0, 1000.0]])
    drop = 1000.0 - cam.apparent_height(far)[0]
    assert drop == pytest.approx((1 - 0.13) * 1e8 / (2 * 6371000.0), rel=1e-12)
    # a ray through the projected pixel passes through the APPARENT point
    uv = cam.project(far)
    ray = cam.rays(uv)[0]
    app = np.array([far[0, 0], far[0, 1], cam.apparent_height(far)[0]])
    t = np.dot(app - cam.center, ray)
    np.testing.assert_allclose(cam.center + t * ray, app, atol=1e-6)


def test_points_behind_give_nan():
    cam = make_camera()
    behind = cam.center - 100 * cam.R[2]
    assert np.isnan(cam.project(behind[None])).all()


def test_json_round_trip(tmp_path):
    cam = make_camera(fy=1430.5, cx=955.0, cy=541.0, k3=0.01)
    path = tmp_path / "camera.json"
    cam.save(path)
    back = Camera.load(path)
    assert back == cam
    doc = json.loads(path.read_text())
    assert doc["glmono_camera"] == 1 and doc["crs"] == "EPSG:32632"
    assert "opencv" in doc and doc["distortion"]["k1"] == -0.2


def test_opencv_block_alone_and_agreement(tmp_path):
    cam = make_camera()
    doc = {"glmono_camera": 1, "image_size": [1920, 1080], "crs": "EPSG:32632",
           "opencv": cam.opencv()}
    back = Camera.from_dict(doc)
    np.testing.assert_allclose(back.to_vector(), cam.to_vector(), rtol=1e-10, atol=1e-7)
    # an opencv block that disagrees is rejected
    bad = cam.to_dict()
    bad["opencv"]["t"][0] += 1.0
    with pytest.raises(CameraError, match="disagree"):
        Camera.from_dict(bad)


def test_opencv_projectpoints_agrees():
    cv2 = pytest.importorskip("cv2")
    cam = make_camera(curvature=False)
    cv = cam.opencv()
    rng = np.random.default_rng(1)
    uv = rng.uniform([0, 0], [1919, 1079], size=(50, 2))
    pts = cam.center + rng.uniform(50, 3000, size=(50, 1)) * cam.rays(uv)
    rvec, _ = cv2.Rodrigues(np.array(cv["R"]))
    proj, _ = cv2.projectPoints(pts - cam.center, rvec, np.zeros(3), np.array(cv["K"]),
                                np.array(cv["dist"]))
    # (t applied by shifting the points keeps float32-free precision in OpenCV)
    np.testing.assert_allclose(proj[:, 0, :], uv, atol=1e-6)


@pytest.mark.parametrize("mutate,match", [
    (lambda d: d.pop("f"), "missing key"),
    (lambda d: d.update(pan="north"), "must be a number"),
    (lambda d: d.update(position=[1, 2]), "list of 3"),
    (lambda d: d.update(tilt=float("nan")), "finite"),
    (lambda d: d.update(image_size=[0, 10]), "image_size"),
    (lambda d: d.update(f=-3.0), "positive"),
])
def test_bad_camera_documents(mutate, match):
    doc = make_camera().to_dict()
    doc.pop("opencv")
    mutate(doc)
    with pytest.raises(CameraError, match=match) as info:
        Camera.from_dict(doc, source="cam.json")
    assert isinstance(info.value, GlmonoError) and "cam.json" in str(info.value)


def test_bad_camera_files(tmp_path):
    with pytest.raises(CameraError, match="not found"):
        Camera.load(tmp_path / "nope.json")
    p = tmp_path / "broken.json"
    p.write_text("{not json")
    with pytest.raises(CameraError, match="not valid JSON"):
        Camera.load(p)
