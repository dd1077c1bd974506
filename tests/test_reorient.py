"""glmono reorient: a frame's rotation against a calibrated reference from the photos alone.

Truth: frames of the reference camera turned by known pan, tilt and roll, rendered by an
independent ray caster (Embree, OpenCV's undistortion: tests/reorient_scenes.py) with
changed brightness, contrast, gamma, colour cast, noise and a moving cloud; and the real
Finse photo turned through OpenCV's camera model. Errors are the angle of the rotation
between the found and the true relative rotation.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import FINSE_PHOTO, assert_clean_failure, cli_ok, need_finse, run_cli, write_dem
from PIL import Image, ImageDraw
from pyproj import CRS
from reorient_scenes import (
    angle_between_deg,
    change_appearance,
    fog,
    ray_cast_frame,
    relative_rotation,
    turned,
    warp_frame,
)
from scenes import embree_mesh
from synthetic import true_camera

from glmono.camera import Camera
from glmono.errors import CalibrationError
from glmono.reorient import reorient

#: the issue's tolerance on the found rotation, degrees
MEDIAN_TOL_DEG = 0.01
WORST_TOL_DEG = 0.03
#: the turns of the synthetic frames (dpan, dtilt, droll), the extremes of the issue's
#: range (±1°, ±0.5°, ±0.3°) among them
TURNS = [(1.0, 0.5, 0.3), (-1.0, -0.5, -0.3), (0.6, -0.3, 0.2), (-0.4, 0.2, -0.1),
         (0.05, -0.02, 0.01)]


def _looks(rng):
    """Random webcam appearance changes: gain, bias, gamma, colour cast, noise."""
    return dict(gain=rng.uniform(0.7, 1.25), bias=rng.uniform(-20, 20),
                gamma=rng.uniform(0.7, 1.4), cast=rng.uniform(0.85, 1.15, 3), noise=3.0)


@pytest.fixture(scope="module")
def synthetic():
    """The demo relief with its land cover; a 640 x 400 reference camera with distortion;
    the reference frame and turned frames (ray cast), each with another look and cloud."""
    from glmono.demo import DEMO_ORIGIN, fractal_relief, land_cover
    from glmono.terrain import Terrain

    pytest.importorskip("embreex")
    rows = cols = 500
    terrain = Terrain(fractal_relief(rows, cols, 10.0), DEMO_ORIGIN[0], DEMO_ORIGIN[1], 10.0,
                      10.0, CRS.from_epsg(32632), "demo relief")
    texture = land_cover(terrain, 2.5)
    x, y = DEMO_ORIGIN[0] + 1000.0, DEMO_ORIGIN[1] - 750.0
    z = float(terrain.height_at(np.array([x]), np.array([y]))[0]) + 60.0
    W, H = 640, 400
    ref = Camera(image_size=(W, H), position=(x, y, z), pan=95.0, tilt=-4.0, roll=1.2,
                 f=560.0, cx=(W - 1) / 2 + 6.0, cy=(H - 1) / 2 - 4.0, k1=-0.12, k2=0.03,
                 p1=4e-4, p2=-3e-4, crs="EPSG:32632")
    rng = np.random.default_rng(5)
    mesh = embree_mesh(ref, terrain)
    ref_img = change_appearance(ray_cast_frame(ref, terrain, texture, cloud=(150, 40, 40),
                                               mesh=mesh), rng, noise=1.0)
    frames = []
    for k, turn in enumerate(TURNS):
        cam = turned(ref, *turn)
        img = ray_cast_frame(cam, terrain, texture, cloud=(180 + 70 * k, 30 + 8 * k, 45),
                             mesh=mesh)
        frames.append((cam, change_appearance(img, rng, **_looks(rng))))
    return dict(terrain=terrain, texture=texture, ref=ref, ref_img=ref_img, frames=frames,
                mesh=mesh)


def _errors(ref, frames, results):
    return np.array([angle_between_deg(r.rotation, relative_rotation(ref, cam))
                     for (cam, _), r in zip(frames, results, strict=True)])


def test_synthetic_frames_rotation_within_tolerance(synthetic):
    ref, frames = synthetic["ref"], synthetic["frames"]
    results = [reorient(img, synthetic["ref_img"], ref) for _, img in frames]
    err = _errors(ref, frames, results)
    assert np.median(err) < MEDIAN_TOL_DEG, err
    assert err.max() < WORST_TOL_DEG, err
    for (cam, _), r in zip(frames, results, strict=True):
        out = r.camera
        # position, lens and curvature exactly the reference's
        assert out.position == ref.position
        assert (out.f, out.fy, out.cx, out.cy) == (ref.f, ref.fy, ref.cx, ref.cy)
        assert (out.k1, out.k2, out.k3, out.p1, out.p2) == (ref.k1, ref.k2, ref.k3, ref.p1,
                                                            ref.p2)
        assert (out.curvature, out.refraction, out.crs) == (ref.curvature, ref.refraction,
                                                            ref.crs)
        # the frame's own angles are the true ones; the reported change is their difference
        assert out.pan == pytest.approx(cam.pan, abs=WORST_TOL_DEG)
        assert out.tilt == pytest.approx(cam.tilt, abs=WORST_TOL_DEG)
        assert out.roll == pytest.approx(cam.roll, abs=WORST_TOL_DEG)
        assert r.rotation_deg == pytest.approx((cam.pan - ref.pan, cam.tilt - ref.tilt,
                                                cam.roll - ref.roll), abs=WORST_TOL_DEG)
        # the rotation vector is Q's, in the reference camera's axes
        q = np.radians(r.rotation_vector_deg)
        truth = relative_rotation(ref, cam)
        assert np.degrees(np.linalg.norm(q)) == pytest.approx(
            angle_between_deg(truth, np.eye(3)), abs=WORST_TOL_DEG)
        assert r.rmse_px < 1.0 and r.inlier_share > 0.5
        rec = out.calibration
        assert rec["method"] == "reorient"
        assert rec["rotation_deg"]["pan"] == pytest.approx(r.rotation_deg[0])


def test_dem_drops_the_sky_and_keeps_the_accuracy(synthetic):
    ref, frames = synthetic["ref"], synthetic["frames"][:2]
    plain = [reorient(img, synthetic["ref_img"], ref) for _, img in frames]
    with_dem = [reorient(img, synthetic["ref_img"], ref, terrain=synthetic["terrain"])
                for _, img in frames]
    err = _errors(ref, frames, with_dem)
    assert err.max() < WORST_TOL_DEG, err
    # the cloud's features (they see no terrain) are no longer matched
    for a, b in zip(plain, with_dem, strict=True):
        assert b.n_matches < a.n_matches


def _save(path, arr):
    Image.fromarray(np.asarray(arr, dtype=np.uint8)).save(path)


def _stamp(img, text="2026-12-17 04:30:00  CAM 1"):
    """The same timestamp overlay burnt into a frame (top-left, white on black)."""
    pil = Image.fromarray(img.copy())
    draw = ImageDraw.Draw(pil)
    draw.rectangle((0, 0, 300, 26), fill=(0, 0, 0))
    for dx in range(3):
        draw.text((6 + dx, 6), text, fill=(255, 255, 255))
    return np.asarray(pil)


def test_cli_with_timestamp_mask(synthetic, tmp_path):
    ref = synthetic["ref"]
    cam, img = synthetic["frames"][2]
    ref.save(tmp_path / "ref.json")
    _save(tmp_path / "ref.png", _stamp(synthetic["ref_img"]))
    _save(tmp_path / "frame.png", _stamp(img))
    mask = np.full((ref.height, ref.width), 255, np.uint8)
    mask[:30, :305] = 0
    _save(tmp_path / "mask.png", mask)
    out = tmp_path / "frame.json"
    args = ["reorient", str(tmp_path / "frame.png"), "--reference", str(tmp_path / "ref.png"),
            str(tmp_path / "ref.json"), "--mask", str(tmp_path / "mask.png"), "-o", str(out)]
    res = run_cli(*args)
    assert res.exit_code == 0, res.output
    assert "rotation: pan" in res.output and "matches agree" in res.output
    found = Camera.load(out)
    assert angle_between_deg(found.R @ ref.R.T, relative_rotation(ref, cam)) < WORST_TOL_DEG
    doc = json.loads(out.read_text())
    rec = doc["calibration"]
    assert rec["method"] == "reorient"
    assert set(rec["rotation_deg"]) == {"pan", "tilt", "roll"}
    assert rec["reference"] == {"photo": str(tmp_path / "ref.png"),
                                "camera": str(tmp_path / "ref.json")}
    assert 0.5 < rec["inlier_share"] <= 1.0 and rec["rmse_px"] < 1.0
    # an existing output needs --overwrite
    assert_clean_failure(run_cli(*args), None, "--overwrite")
    # a mask of another size: one line naming the mask (and the flag)
    _save(tmp_path / "small.png", mask[:100, :100])
    bad = run_cli(*args[:-4], "--mask", tmp_path / "small.png", "-o", tmp_path / "x.json")
    assert_clean_failure(bad, tmp_path / "x.json", "--mask", "small.png", "100x100")


def test_cli_with_dem(synthetic, tmp_path):
    """--dem: the reference's features that see no terrain (the cloud) are dropped."""
    ref = synthetic["ref"]
    cam, img = synthetic["frames"][1]
    ref.save(tmp_path / "ref.json")
    _save(tmp_path / "ref.png", synthetic["ref_img"])
    _save(tmp_path / "frame.png", img)
    write_dem(tmp_path / "dem.tif", synthetic["terrain"])
    outs = {}
    for name, extra in (("plain", []), ("dem", ["--dem", tmp_path / "dem.tif"])):
        out = tmp_path / f"{name}.json"
        cli_ok("reorient", tmp_path / "frame.png", "--reference", tmp_path / "ref.png",
               tmp_path / "ref.json", *extra, "-o", out)
        outs[name] = Camera.load(out)
        assert angle_between_deg(outs[name].R @ ref.R.T,
                                 relative_rotation(ref, cam)) < WORST_TOL_DEG
    assert outs["dem"].calibration["n_matches"] < outs["plain"].calibration["n_matches"]


def test_refuses_fog_and_another_scene(synthetic, tmp_path):
    ref = synthetic["ref"]
    rng = np.random.default_rng(2)
    ref.save(tmp_path / "ref.json")
    _save(tmp_path / "ref.png", synthetic["ref_img"])
    _save(tmp_path / "fog.png", fog(synthetic["frames"][0][1].astype(float), rng, 0.998))
    res = run_cli("reorient", tmp_path / "fog.png", "--reference", tmp_path / "ref.png",
                  tmp_path / "ref.json", "-o", tmp_path / "fog.json")
    assert_clean_failure(res, tmp_path / "fog.json",
                         "fog.png: cannot align with the reference")
    # another scene: the same relief and texture seen looking the other way
    other = ray_cast_frame(ref.replace(pan=ref.pan + 150.0), synthetic["terrain"],
                           synthetic["texture"], mesh=synthetic["mesh"])
    with pytest.raises(CalibrationError, match="cannot align"):
        reorient(change_appearance(other, rng), synthetic["ref_img"], ref)


@pytest.fixture(scope="module")
def finse_photo():
    need_finse(FINSE_PHOTO)
    return np.asarray(Image.open(FINSE_PHOTO))


#: a webcam like Finse's (pinhole + strong barrel k1, principal point at the centre) for
#: the tests that need no real data
WEBCAM = true_camera(k1=-0.27, k2=0.0, k3=0.0, p1=0.0, p2=0.0, cx=None, cy=None)


@pytest.mark.finse
@pytest.mark.slow
def test_finse_turned_copies(finse_photo, finse_camera):
    ref = finse_camera
    rng = np.random.default_rng(3)
    errs = []
    for turn in ((0.8, -0.4, 0.25), (-0.5, 0.3, -0.2)):
        cam = turned(ref, *turn)
        frame = change_appearance(warp_frame(finse_photo, ref, cam), rng, **_looks(rng))
        r = reorient(frame, finse_photo, ref)
        errs.append(angle_between_deg(r.rotation, relative_rotation(ref, cam)))
        assert r.camera.position == ref.position and r.camera.k1 == ref.k1
    assert np.median(errs) < MEDIAN_TOL_DEG and max(errs) < WORST_TOL_DEG, errs


# ------------------------------------------------------------------ time-lapse batches

def _ortho_shifts_cells(a_path, b_path, patch=16, search=5) -> np.ndarray:
    """Displacements (cells) between two orthos of one grid: 16-cell patches of ``a``
    seen in both, found in ``b`` by normalised cross-correlation (insensitive to gain and
    bias) within ±5 cells, sub-cell by a parabola through the peak; inf where the peak is
    at the search's edge or weak (misaligned by more than the search)."""
    import cv2
    import rasterio

    def grey(path):
        with rasterio.open(path) as src:
            data = src.read()
        return data[:3].astype(np.float32).mean(axis=0), data[-1] > 0

    (ga, ma), (gb, mb) = grey(a_path), grey(b_path)
    assert ga.shape == gb.shape
    H, W = ga.shape
    out = []
    for r in range(search, H - patch - search, patch // 2):
        for c in range(search, W - patch - search, patch // 2):
            window = (slice(r - search, r + patch + search), slice(c - search,
                                                                   c + patch + search))
            t = ga[r:r + patch, c:c + patch]
            if not (ma[r:r + patch, c:c + patch].all() and mb[window].all()) or t.std() < 3:
                continue
            ncc = cv2.matchTemplate(gb[window], t, cv2.TM_CCOEFF_NORMED)
            _, peak, _, (x, y) = cv2.minMaxLoc(ncc)
            if peak < 0.5 or x in (0, 2 * search) or y in (0, 2 * search):
                out.append(np.inf)
                continue
            lx, mx, rx = ncc[y, x - 1:x + 2]
            ly, my, ry = ncc[y - 1:y + 2, x]
            dx = x - search + 0.5 * (lx - rx) / (lx - 2 * mx + rx)
            dy = y - search + 0.5 * (ly - ry) / (ly - 2 * my + ry)
            out.append(math.hypot(dx, dy))
    assert len(out) >= 10
    return np.array(out)


@pytest.mark.slow
def test_reoriented_batch_orthos_align_with_the_reference(tmp_path):
    """Frames of the demo photo turned through the camera model: the re-oriented group's
    orthos line up with the reference frame's ortho, the fixed-camera group's do not."""
    import csv

    pytest.importorskip("distributed")
    from glmono.demo import make_scene

    s = make_scene(tmp_path / "scene", image_size=(800, 544))
    ref = s.truth
    photo = np.asarray(Image.open(s.photo))
    rng = np.random.default_rng(4)
    turns = {"ref": None, "still": (0.001, 0.0, 0.0), "turn1": (0.6, -0.3, 0.2),
             "turn2": (-0.5, 0.25, -0.25)}
    for name, turn in turns.items():
        img = photo if turn is None else change_appearance(
            warp_frame(photo, ref, turned(ref, *turn)), rng, **_looks(rng))
        _save(tmp_path / f"{name}.png", img)
    _save(tmp_path / "fog.png", fog(photo.astype(float), rng, 1.0))
    jobs = []
    for group in ("fixed", "moving"):
        for name in [*turns, "fog"]:
            if group == "fixed" and name == "fog":
                continue
            job = dict(id=f"{group}_{name}", photo=f"{name}.png", timelapse=group,
                       products="ortho", res=10, resampling="bilinear")
            if group == "fixed" or name == "ref":
                job["camera"] = str(s.folder / "truth_camera.json")
            if group == "moving":
                job["reorient"] = True
            jobs.append(job)
    manifest = tmp_path / "m.json"
    manifest.write_text(json.dumps({"defaults": {"dem": str(s.dem), "dem_crs": "EPSG:32632"},
                                    "jobs": jobs}))
    out = tmp_path / "out"
    r = run_cli("batch", manifest, "-o", out, "--workers", 2, "-q")
    assert r.exit_code == 1, r.output  # the fog frame fails, alone
    with open(out / "results.csv", newline="") as fh:
        rows = {(row["job"], row["product"]): row for row in csv.DictReader(fh)}
    fog_row = rows[("moving_fog", "camera")]
    assert fog_row["status"] == "failed" and "cannot align" in fog_row["error"]
    assert rows[("moving_fog", "ortho")]["error"].startswith("re-orientation failed")
    for name, turn in turns.items():
        cam_row, ortho_row = rows[(f"moving_{name}", "camera")], rows[(f"moving_{name}",
                                                                       "ortho")]
        assert cam_row["status"] == ortho_row["status"] == "ok", (cam_row, ortho_row)
        truth = (0.0, 0.0, 0.0) if turn is None else turn
        found = [float(cam_row[f"rotation_{k}"]) for k in ("pan", "tilt", "roll")]
        assert found == pytest.approx(truth, abs=WORST_TOL_DEG)
        assert float(ortho_row["rotation_pan"]) == pytest.approx(found[0])
        assert float(cam_row["residual_px"]) < 1.0 and float(cam_row["inlier_share"]) > 0.5
        moved = turn is not None and max(abs(t) for t in turn) > 0.01
        assert ortho_row["ortho_from"] == ("own camera" if moved else "lookup"), name
        camera = Camera.load(out / f"moving_{name}" / "camera.json")
        assert camera.calibration["method"] == "reorient"
        assert camera.position == ref.position and camera.f == ref.f
    reference = out / "moving_ref" / "ortho.tif"
    for name in ("turn1", "turn2"):
        moving = _ortho_shifts_cells(reference, out / f"moving_{name}" / "ortho.tif")
        fixed = _ortho_shifts_cells(reference, out / f"fixed_{name}" / "ortho.tif")
        assert np.median(moving) < 0.1 and np.percentile(moving, 90) < 0.5, moving
        assert np.median(fixed) > 1.0, fixed
    # the still frame took the shared lookup: aligned as well
    still = _ortho_shifts_cells(reference, out / "moving_still" / "ortho.tif")
    assert np.percentile(still, 90) < 0.5, still


def test_manifest_reorient_groups(tmp_path):
    from glmono.batch_manifest import read_manifest
    from glmono.errors import ManifestError

    for name in ("a.png", "b.png", "c.png", "dem.tif"):
        (tmp_path / name).write_bytes(b"")  # read_manifest checks paths exist only
    WEBCAM.save(tmp_path / "cam.json")
    head = "id,photo,camera,dem,products,timelapse,reorient,reference\n"

    def read(*rows):
        (tmp_path / "m.csv").write_text(head + "".join(r + "\n" for r in rows))
        return read_manifest(tmp_path / "m.csv")

    jobs = read("a,a.png,cam.json,dem.tif,ortho,t,1,", "b,b.png,,dem.tif,ortho,t,1,",
                "c,c.png,,dem.tif,ortho,t,1,")
    for job in jobs:  # the reference frame: the one row with the camera
        assert job.get("camera") == str(tmp_path / "cam.json")
        assert job.get("reference") == str(tmp_path / "a.png")
        assert job.get("reorient_threshold_px") == 0.25
    jobs = read("a,a.png,cam.json,dem.tif,ortho,t,1,c.png", "b,b.png,cam.json,dem.tif,ortho,t,1,")
    assert {j.get("reference") for j in jobs} == {str(tmp_path / "c.png")}
    for rows, message in [
        (("a,a.png,cam.json,dem.tif,ortho,t,1,", "b,b.png,cam.json,dem.tif,ortho,t,1,"),
         "2 rows have a camera: give the camera on the reference frame's row only"),
        (("a,a.png,,dem.tif,ortho,t,1,", "b,b.png,,dem.tif,ortho,t,1,"),
         "no row has the camera of the reference frame"),
        (("a,a.png,cam.json,dem.tif,ortho,,1,",), "row 1: reorient, reference and mask "
         "are options of re-oriented time-lapse groups"),
        (("a,a.png,cam.json,dem.tif,ortho,t,1,", "b,b.png,cam.json,dem.tif,ortho,t,0,"),
         "reorient must be the same on every row"),
        (("a,a.png,,dem.tif,ortho,,,",), "row 1: no camera"),
    ]:
        with pytest.raises(ManifestError, match=message):
            read(*rows)


def test_reported_sigma_matches_a_monte_carlo():
    """sigma_px from the fit's covariance against the spread of the fitted rotation over
    300 draws of matches with 0.3 px Gaussian noise (the fit reorient runs on its inliers)."""
    from glmono.reorient import (
        _refine,
        bearings,
        pixels,
        rotation_covariance,
        rotation_from_vector,
        sigma_px,
        vector_from_rotation,
    )

    cam = WEBCAM
    rng = np.random.default_rng(8)
    W, H = cam.image_size
    uv_r = np.column_stack([rng.uniform(0, W - 1, 150), rng.uniform(H * 0.3, H - 1, 150)])
    b_r = bearings(cam, uv_r)
    b_r = b_r[np.all(np.isfinite(b_r), axis=1)]  # the corners past the lens's fold
    Q = rotation_from_vector(np.radians([0.2, -0.5, 0.1]))
    clean = pixels(cam, b_r @ Q.T)
    w = np.ones(len(b_r))
    errs, sigmas = [], []
    for _ in range(300):
        uv_f = clean + rng.normal(0.0, 0.3, clean.shape)
        Qf, J = _refine(cam, Q, b_r, uv_f, w, "linear")
        r = (pixels(cam, b_r @ Qf.T) - uv_f).ravel()
        cov = rotation_covariance(J, r)
        sigmas.append(sigma_px(cam, cov))
        errs.append(vector_from_rotation(Qf @ Q.T))
    axis = np.linalg.eigh(cov)[1][:, -1]  # the least-determined axis
    empirical = float(np.std(np.asarray(errs) @ axis)) * cam.f
    # 300 draws: the standard deviation itself is known to about 4 % (1 sigma)
    assert np.median(sigmas) == pytest.approx(empirical, rel=0.15)
