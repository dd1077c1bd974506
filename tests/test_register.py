"""Automatic registration (glmono register) against synthetic photos with a known camera.

The photos are rendered by glmono's exact LUT from a textured ridged-fractal terrain with
haze and a sky gradient (tests/register_scenes.py), 800x600 px to keep the suite quick:
the issue's 1.5 px median at 1600x1200 is 0.75 px here.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import FINSE_CRS, FINSE_DSM, FINSE_GCPS, FINSE_PHOTO, run_cli
from PIL import Image
from register_scenes import (
    add_people,
    add_timestamp,
    make_print,
    make_register_scene,
    old_print_colours,
    terrain_point_errors,
)

from glmono.camera import PARAMETER_NAMES, Camera
from glmono.dem import load_dem
from glmono.errors import RegistrationError
from glmono.print_mask import detect_print_mask
from glmono.register import dem_skyline, register_photo
from glmono.skyline import detect_skyline

SIZE = (800, 600)
#: 1.5 px at 1600x1200, scaled to SIZE
TRUE_POSITION_MEDIAN_PX = 1.5 * SIZE[0] / 1600


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return make_register_scene(tmp_path_factory.mktemp("register"), image_size=SIZE)


def _photo(path):
    return np.asarray(Image.open(path).convert("RGB"))


def test_skyline_matches_the_true_dem_skyline(scene):
    sky = detect_skyline(_photo(scene.photo))
    assert sky.coverage > 0.95
    uv, _ = dem_skyline(scene.truth, scene.terrain)
    r = sky.row_at(uv[:, 0]) - uv[:, 1]
    r = r[np.isfinite(r)]
    assert len(r) > 0.9 * len(uv)
    # the DEM skyline is rendered at the photo's scale: one pixel of quantization
    assert np.median(np.abs(r)) < 1.0
    assert abs(np.median(r)) < 0.5


def test_register_cli_true_position(scene, tmp_path):
    out = tmp_path / "camera.json"
    report = tmp_path / "report.png"
    C = scene.truth.position
    res = run_cli(
        "register", str(scene.photo), "--dem", str(scene.dem), "--position",
        f"{C[0]}", f"{C[1]}", f"{C[2]}", "--ortho", str(scene.texture), "--fov", "30", "90",
        "--report", str(report), "-o", str(out), "-q")
    assert res.exit_code == 0, res.output
    cam = Camera.load(out)
    cal = cam.calibration
    assert cal["method"] == "register"
    assert cal["auto_mask"] == {"fraction": 0.0, "bands": []}  # no frame, no caption
    assert "not landscape" not in res.output
    assert cal["ambiguity"] < 0.9
    assert cal["skyline_rmse_px"] < 1.5
    assert len(cal["auto_gcps"]) >= 20
    err = terrain_point_errors(cam, scene.truth, scene.terrain, step=10)
    assert np.median(err) < TRUE_POSITION_MEDIAN_PX, np.median(err)
    assert np.percentile(err, 90) < 3 * TRUE_POSITION_MEDIAN_PX
    assert report.stat().st_size > 10000
    # the automatic GCPs are a table glmono calibrate reads and fits to the same camera
    csv = tmp_path / "camera_gcps.csv"
    again = tmp_path / "again.json"
    res = run_cli("calibrate", str(csv), "--image-size", *map(str, SIZE),
                  "--position", *map(str, C), "--fix", "position",
                  "--no-loo", "-o", str(again), "-q")
    assert res.exit_code == 0, res.output
    err2 = terrain_point_errors(Camera.load(again), scene.truth, scene.terrain, step=20)
    assert np.median(err2) < 3 * TRUE_POSITION_MEDIAN_PX


@pytest.mark.slow
def test_register_position_off_by_5_m(scene):
    C = np.array(scene.truth.position) + [3.0, 4.0, 0.0]
    reg = register_photo(_photo(scene.photo), scene.terrain, C, position_sigma=10.0,
                         fov=(30, 90), drape_path=scene.texture, crs=scene.truth.crs)
    cam = reg.result.camera
    far = terrain_point_errors(cam, scene.truth, scene.terrain, step=10, min_distance=300.0)
    # 12 px at 1600x1200 for terrain farther than 300 m (a position 5 m off moves the
    # nearby ground by far more than that: see the README)
    assert np.median(far) < 12.0 * SIZE[0] / 1600, np.median(far)
    # the near ground is one flat colour here (no SIFT matches near the camera): the
    # position scan (glmono.register_position) brings the camera back from how the near
    # view lines up (measured 8.9 px median over all terrain, the position 0.75 m off;
    # without the scan 68.7 px, 5 m off). Not yet the 6 px here.
    err = terrain_point_errors(cam, scene.truth, scene.terrain, step=10)
    assert np.median(err) < 12.0, np.median(err)
    assert np.linalg.norm(cam.center - scene.truth.center) < 1.0
    assert cam.calibration["position_scan"] is not None


def test_register_an_old_print_with_an_orthophoto_keeps_the_given_position(scene):
    """The scene's photo in an old print's colours (grey, low contrast, brown cast, grain:
    register_scenes.old_print_colours) with the land-cover image as the orthophoto: its
    matches lie ~0.9 px from the truth but leave the position free to drift in the joint
    skyline + GCP fit, which once moved the height 3.5 m and won on its skyline RMS (115
    px median off over all terrain, 0.38 px beyond 300 m). The position test holds the
    position, so the joint fit may not move it either: all terrain within the true-
    position bound (measured 0.15 px)."""
    rgb = old_print_colours(_photo(scene.photo))
    reg = register_photo(rgb, scene.terrain, scene.truth.position, position_sigma=10.0,
                         fov=(30, 90), drape_path=scene.texture, crs=scene.truth.crs)
    cam = reg.result.camera
    assert np.linalg.norm(cam.center - scene.truth.center) < 0.3
    err = terrain_point_errors(cam, scene.truth, scene.terrain, step=10)
    assert np.median(err) < TRUE_POSITION_MEDIAN_PX, np.median(err)


#: the issue's bound with the position ~5 m off: 12 px at 1600x1200, scaled to SIZE
POSITION_OFF_MEDIAN_PX = 12.0 * SIZE[0] / 1600


@pytest.mark.slow
def test_register_position_off_by_5_m_over_all_terrain(tmp_path):
    """The position 5 m off (3 m east, 3.5 m south, 2 m up; sigma 10 m), on a scene whose
    ground within 50 m of the camera shows grass and stones (foreground.tif, in the photo
    and in the orthophoto given): the near matches carry the parallax that says where
    the camera is, and every terrain point, the ground a few metres from the camera too,
    lands within the issue's bound of where the true camera puts it (measured 0.14 px
    median, the position 4 mm off; the camera 5 m off puts it ~150 px away)."""
    sc = make_register_scene(tmp_path, image_size=SIZE, foreground_m=50.0)
    C = np.array(sc.truth.position) + [3.0, -3.5, 2.0]
    stay = terrain_point_errors(sc.truth.replace(position=tuple(C)), sc.truth, sc.terrain,
                                step=10)
    assert np.median(stay) > 10 * POSITION_OFF_MEDIAN_PX  # the offset matters
    reg = register_photo(_photo(sc.photo), sc.terrain, C, position_sigma=10.0,
                         fov=(30, 90), drape_path=sc.drape, crs=sc.truth.crs)
    cam = reg.result.camera
    err = terrain_point_errors(cam, sc.truth, sc.terrain, step=10)
    assert np.median(err) < POSITION_OFF_MEDIAN_PX, np.median(err)
    assert np.percentile(err, 90) < 3 * POSITION_OFF_MEDIAN_PX, np.percentile(err, 90)
    # the GCPs moved the position (not a camera that bends its lens to fit)
    assert np.linalg.norm(cam.center - sc.truth.center) < 0.5
    assert "x" in reg.result.free and "y" in reg.result.free


def _photochrom(photo):
    """The photo as a historical print, same size (so the true camera still holds): a
    flat white frame 4 % of the width on all four sides, a dark caption strip with white
    text across the bottom 8 % inside it and four dark people in the foreground. Returns
    the print and the (H, W) bool mask of the caption and the people (True = ignore)."""
    out, printed = make_print(photo, strip=(30, 25, 20))
    H, W = out.shape[:2]
    b = round(0.04 * W)
    mask = printed.copy()
    mask[:b], mask[H - b:], mask[:, :b], mask[:, W - b:] = False, False, False, False
    add_people(out, mask)
    return out, mask


@pytest.mark.slow
def test_register_a_framed_captioned_print(scene, tmp_path):
    """A photochrom: registered with a mask of its caption and people (white = ignore),
    and without one: its white frame and caption strip are found and left out by
    themselves (glmono.print_mask, drawn on the report, recorded in the camera); with
    that turned off (--no-auto-mask) the caption's top edge is taken for the skyline and
    the photo is refused, never registered wrong."""
    photo, mask = _photochrom(_photo(scene.photo))
    framed, mask_png = tmp_path / "print.png", tmp_path / "mask.png"
    Image.fromarray(photo).save(framed)
    Image.fromarray(mask.astype(np.uint8) * 255).save(mask_png)
    # with the mask, the skyline is the plain photo's in all but the frame's columns
    # (measured 92 % of the columns, within 1.1 px of the DEM's)
    sky = detect_skyline(photo, mask)
    assert sky.coverage > 0.85, sky.coverage
    uv, _ = dem_skyline(scene.truth, scene.terrain)
    r = sky.row_at(uv[:, 0]) - uv[:, 1]
    r = r[np.isfinite(r)]
    assert np.median(np.abs(r)) < 1.0 and np.max(np.abs(r)) < 2.5, np.sort(np.abs(r))[-5:]
    out = tmp_path / "camera.json"
    C = scene.truth.position
    res = run_cli("register", str(framed), "--dem", str(scene.dem), "--position",
                  *map(str, C), "--ortho", str(scene.texture), "--fov", "30", "90",
                  "--mask", str(mask_png), "-o", str(out), "-q")
    assert res.exit_code == 0, res.output
    # measured 0.15 px median (the plain photo: the same bound)
    err = terrain_point_errors(Camera.load(out), scene.truth, scene.terrain, step=10)
    assert np.median(err) < TRUE_POSITION_MEDIAN_PX, np.median(err)
    assert np.percentile(err, 90) < 3 * TRUE_POSITION_MEDIAN_PX
    # no mask: the frame on four sides and the caption strip are found (measured 0.12 px
    # median, 90th percentile 0.38 px; the people are left in, below the skyline)
    report = tmp_path / "report.png"
    res = run_cli("register", str(framed), "--dem", str(scene.dem), "--position",
                  *map(str, C), "--ortho", str(scene.texture), "--fov", "30", "90",
                  "--report", str(report), "-o", str(out), "--overwrite")
    assert res.exit_code == 0, res.output
    assert "left out as not landscape: frame (top, bottom, left, right), caption " \
        "(bottom)" in res.output, res.output
    cam = Camera.load(out)
    bands = cam.calibration["auto_mask"]["bands"]
    assert sorted((b["kind"], b["side"]) for b in bands) == sorted(
        [("frame", s) for s in ("top", "bottom", "left", "right")] + [("caption", "bottom")])
    err = terrain_point_errors(cam, scene.truth, scene.terrain, step=10)
    assert np.median(err) < TRUE_POSITION_MEDIAN_PX, np.median(err)
    assert np.percentile(err, 90) < 3 * TRUE_POSITION_MEDIAN_PX
    assert report.stat().st_size > 10000
    # without the automatic mask the caption strip's top edge is taken for the skyline in
    # most columns (measured 80 %, 350 px below the true one): refused
    res = run_cli("register", str(framed), "--dem", str(scene.dem), "--position",
                  *map(str, C), "--ortho", str(scene.texture), "--fov", "30", "90",
                  "--no-auto-mask", "-o", str(tmp_path / "refused.json"), "-q")
    assert res.exit_code != 0 and "mask" in res.output, res.output
    assert not (tmp_path / "refused.json").exists()


@pytest.mark.slow
def test_register_a_webcam_photo_with_a_timestamp_over_the_sky(scene):
    """A webcam's timestamp burnt into the sky at the top left (white letters, 3.5 % of
    H): its letters gave the skyline path a second, straight "skyline" and the photo was
    refused (two headings, scores 0.31 and 0.30); the line is found and left out
    (glmono.print_mask, recorded as a text band) and the photo registers as the plain
    one does (measured 0.14 px median, 90th percentile 0.19 px; plain 0.07 / 0.13)."""
    photo, printed = add_timestamp(_photo(scene.photo))
    reg = register_photo(photo, scene.terrain, scene.truth.position,
                         drape_path=scene.texture, fov=(30, 90), crs=scene.truth.crs)
    bands = reg.result.camera.calibration["auto_mask"]["bands"]
    assert [(b["kind"], b["side"]) for b in bands] == [("text", "top")], bands
    assert not (printed & ~reg.print_mask.mask).any()
    err = terrain_point_errors(reg.result.camera, scene.truth, scene.terrain, step=10)
    assert np.median(err) < TRUE_POSITION_MEDIAN_PX, np.median(err)
    assert np.percentile(err, 90) < 3 * TRUE_POSITION_MEDIAN_PX


#: two scenes of the benchmark (benchmarks/bench_register.py, seed 100) that the search
#: used to get wrong: a wide lens whose far ridges fade into the haze (the skyline detector
#: followed them part way; the true heading ranked 14th on the coarse curve at 3° roll
#: steps), and a narrow one tilted down whose snowy peaks reach the top of the frame (the
#: detector took the snow for sky there)
HARD_SCENES = {
    "wide-hazy": dict(seed=596, pan=327.72, tilt=0.26, roll=-1.86, hfov=74.26, k1=-0.063),
    "narrow-snow": dict(seed=83, pan=236.2, tilt=-7.82, roll=2.01, hfov=37.9, k1=-0.049),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", HARD_SCENES)
def test_registers_hard_scenes_with_the_true_position(name, tmp_path):
    from glmono.register import AMBIGUITY_LIMIT

    sc = make_register_scene(tmp_path, image_size=SIZE, **HARD_SCENES[name])
    photo = _photo(sc.photo)
    # every column the detector trusts lies on the true DEM skyline (faded ridges and
    # snow next to the frame's top are left out, not followed: they were 15-50 px off);
    # the DEM's skyline is quantized to its rendered pixels, steep flanks to a few
    sky = detect_skyline(photo)
    uv, _ = dem_skyline(sc.truth, sc.terrain)
    r = sky.row_at(uv[:, 0]) - uv[:, 1]
    r = r[np.isfinite(r)]
    assert not detect_print_mask(photo).bands  # a plain photo: no frame, no caption
    assert len(r) > 0.4 * len(uv)
    assert np.percentile(np.abs(r), 99) < 2.5
    assert np.max(np.abs(r)) < 4.0, np.sort(np.abs(r))[-5:]
    reg = register_photo(photo, sc.terrain, sc.truth.position, position_sigma=10.0,
                         drape_path=sc.texture, crs=sc.truth.crs)
    cam = reg.result.camera
    assert reg.ambiguity < AMBIGUITY_LIMIT
    err = terrain_point_errors(cam, sc.truth, sc.terrain, step=10)
    assert np.median(err) < TRUE_POSITION_MEDIAN_PX, np.median(err)
    # the automatic GCPs agree to a fraction of a pixel, but not so much that they may
    # move a true position (0.5 m put the near ground 15 px off in the wide-hazy one)
    assert np.linalg.norm(cam.center - sc.truth.center) < 0.2


@pytest.mark.slow
def test_the_position_scan_keeps_a_true_position(tmp_path):
    """A wide lens at 400x300 whose automatic GCPs all lie 1.6-3.5 km away
    (benchmarks/bench_register_sigma.py --held-at-defaults --seed 300, draw 5): they leave
    the joint skyline + GCP fit's height free along with its tilt (5.1 m lower, tilt
    0.13 deg up). The position scan once started from that camera's far field carried
    back to the true position, whose near view then lined up worse than one 2 m away
    (correlation 0.971 against 0.988): 17 px median off over all terrain. Started from
    the fit at the prior, it stays (measured 0.05 px)."""
    size = (400, 300)
    sc = make_register_scene(tmp_path, image_size=size, seed=923, pan=320.62, tilt=1.25,
                             roll=1.20, hfov=69.77, k1=-0.024)
    reg = register_photo(_photo(sc.photo), sc.terrain, sc.truth.position,
                         position_sigma=10.0, fov=(30, 90), drape_path=sc.texture,
                         crs=sc.truth.crs)
    cam = reg.result.camera
    assert cam.calibration["position_scan"] is None
    assert np.linalg.norm(cam.center - sc.truth.center) < 0.2
    err = terrain_point_errors(cam, sc.truth, sc.terrain, step=10)
    assert np.median(err) < 1.5 * size[0] / 1600, np.median(err)


def test_refuses_a_photo_without_sky(tmp_path):
    sc = make_register_scene(tmp_path, image_size=(400, 300), tilt=-50.0, hfov=40.0)
    assert not np.isnan(_photo(sc.photo)).any()
    with pytest.raises(RegistrationError, match="too little sky"):
        register_photo(_photo(sc.photo), sc.terrain, sc.truth.position)


@pytest.fixture(scope="module")
def symmetric(tmp_path_factory):
    return make_register_scene(tmp_path_factory.mktemp("symmetric"), image_size=(400, 300),
                               symmetric=True, hfov=60.0)


def test_refuses_two_equally_good_headings(symmetric):
    import glmono

    sc = symmetric
    # through the public API (a photo path, like glmono.calibrate's callers use)
    with pytest.raises(glmono.RegistrationError, match="two headings"):
        glmono.register(sc.photo, sc.terrain, sc.truth.position, fov=(45, 75))


def test_batch_registers_jobs_with_a_position(symmetric, tmp_path):
    from glmono.batch_manifest import output_paths, read_manifest
    from glmono.batch_tasks import run_product
    from glmono.errors import ManifestError

    sc = symmetric
    x, y, z = sc.truth.position
    manifest = tmp_path / "jobs.csv"
    manifest.write_text(f"id,photo,dem,position,products\nsym,{sc.photo},{sc.dem},"
                        f"{x} {y} {z},lut\n")
    (job,) = read_manifest(manifest)
    assert job.get("position") == (x, y, z)
    assert [p.name for p in output_paths(job, tmp_path)["camera"]] == ["camera.json"]
    row = run_product(job, "camera", str(tmp_path))
    # the symmetric scene is refused: a failed row with the reason, no camera written
    assert row["status"] == "failed" and "two headings" in row["error"]
    assert not (tmp_path / "sym" / "camera.json").exists()
    row = run_product(job, "lut", str(tmp_path), camera=row)
    assert row["status"] == "failed" and row["error"].startswith("registration failed")
    bad = tmp_path / "bad.csv"
    bad.write_text(f"photo,dem,position,gcps,products\n{sc.photo},{sc.dem},1 2,"
                   f"{manifest},lut\n")
    with pytest.raises(ManifestError, match="not gcps and position"):
        read_manifest(bad)


def test_batch_register_jobs_take_a_mask_and_auto_mask(symmetric, tmp_path, caplog):
    """A registered job's mask (white = ignore, a path relative to the manifest) and
    auto_mask columns reach the registration: the photo carries a burnt-in timestamp and
    the mask hides all of it, so both jobs are refused for want of sky (before any
    rendering); the timestamp is found and left out only where auto_mask is on."""
    import logging

    from glmono.batch_manifest import read_manifest
    from glmono.batch_tasks import run_product
    from glmono.errors import ManifestError

    sc = symmetric
    photo, _ = add_timestamp(_photo(sc.photo))
    Image.fromarray(photo).save(tmp_path / "stamped.png")
    Image.fromarray(np.full(photo.shape[:2], 255, np.uint8)).save(tmp_path / "all.png")
    x, y, z = sc.truth.position
    manifest = tmp_path / "jobs.csv"
    head = "id,photo,dem,position,mask,auto_mask,products\n"
    manifest.write_text(head + "".join(f"{i},stamped.png,{sc.dem},{x} {y} {z},all.png,{a},lut\n"
                                       for i, a in (("on", "yes"), ("off", "no"))))
    on, off = read_manifest(manifest)
    assert on.get("mask") == off.get("mask") == str(tmp_path / "all.png")
    assert on.get("auto_mask") is True and off.get("auto_mask") is False
    for job, found in ((on, True), (off, False)):
        caplog.clear()
        with caplog.at_level(logging.INFO, logger="glmono"):
            row = run_product(job, "camera", str(tmp_path))
        assert row["status"] == "failed" and "too little sky" in row["error"], row
        assert ("left out as not landscape: text (top)" in caplog.text) is found, caplog.text
    for rows, message in [
        (f"a,stamped.png,{sc.dem},1 2,,maybe,lut", "auto_mask must be true or false"),
        (f"a,stamped.png,{sc.dem},1 2,nothere.png,,lut", "mask .*nothere.png not found"),
    ]:
        manifest.write_text(head + rows + "\n")
        with pytest.raises(ManifestError, match=message):
            read_manifest(manifest)
    manifest.write_text(f"photo,camera,dem,auto_mask,products\nstamped.png,{manifest},"
                        f"{sc.dem},no,lut\n")
    with pytest.raises(ManifestError, match="auto_mask is an option of registered jobs"):
        read_manifest(manifest)


def test_cli_errors_are_one_line(scene, tmp_path):
    out = tmp_path / "c.json"
    for args, message in [
        (["--position", "1", "2"], "outside the DEM"),
        (["--position", "1"], "2 or 3 numbers"),
        ([], "give the camera position"),
        (["--position", "1", "2", "--position-crs", "nonsense"], "--position-crs"),
        (["--position-from-exif"], "no EXIF GPS"),
    ]:
        res = run_cli("register", str(scene.photo), "--dem", str(scene.dem),
                      *args, "-o", str(out))
        assert res.exit_code == 1, res.output
        assert message in res.output
        assert "Traceback" not in res.output
        assert not out.exists()


def test_position_without_z_stands_on_the_dem(scene):
    from glmono.workflow import register_position

    x, y, _ = scene.truth.position
    xyz, terrain = register_position(scene.photo, scene.dem, position=[x, y])
    ground = float(terrain.height_at(np.array([x]), np.array([y]))[0])
    assert xyz[2] == pytest.approx(ground + 1.7, abs=1e-9)
    # a position in longitude/latitude is transformed to the DEM's CRS
    from pyproj import Transformer

    lon, lat = Transformer.from_crs("EPSG:32632", "EPSG:4326", always_xy=True).transform(x, y)
    # (z above the ~1067 m ground: a position far under it is refused)
    xyz2, _ = register_position(scene.photo, scene.dem, position=[lon, lat, 1100.0],
                                position_crs="EPSG:4326")
    assert np.allclose(xyz2, [x, y, 1100.0], atol=1e-3)




@pytest.mark.finse
@pytest.mark.slow
def test_finse_registration_against_the_surveyed_gcps(finse, finse_calibration):
    from glmono.gcps import read_gcps

    terrain = load_dem(FINSE_DSM, dem_crs=FINSE_CRS)
    photo = _photo(FINSE_PHOTO)
    gcps = read_gcps(FINSE_GCPS, columns="name=id,x_img=u,y_img=v,"
                     "x_world=x,y_world=y,z_world=z,lstsq_IO=use")
    reg = register_photo(photo, terrain, (419169.2, 6718421.3, 1212.47), position_sigma=2.0,
                         crs="EPSG:32632")
    cam = reg.result.camera
    r = cam.project(gcps.xyz) - gcps.uv
    rms = float(np.sqrt(np.mean(np.sum(r * r, axis=1))))
    json.dumps(cam.to_dict())  # the record is JSON
    # the heading: the ray through the frame centre points where the camera glmono
    # calibrate fits to the 45 GCPs points it (within 1°). Its principal point is 33 px
    # right of the centre, which its pan (63.65°) offsets by 1.3°: register keeps the
    # principal point at the centre, so the pans themselves differ by that much
    ref = finse_calibration.camera
    centre = np.array([[(cam.width - 1) / 2.0, (cam.height - 1) / 2.0]])
    az = [float(np.degrees(np.arctan2(*c.rays(centre)[0, :2]))) for c in (cam, ref)]
    assert abs((az[0] - az[1] + 180) % 360 - 180) < 1.0, az
    # relief matching (snow lies in the hollows) gives the automatic GCPs: measured 165
    # (every consistent relief match; 39 when they were thinned to one per 117 px cell,
    # 15 of them within 400 m of the camera; 44 and 19 with the old view pass, whose near
    # ground was wrong under this distortion; 41 and 17 before the timestamp was masked;
    # before the height scan all were 550-1200 m away: the near ground matches only near
    # the right height)
    auto = reg.auto_gcps
    assert auto is not None and len(auto) >= 120, None if auto is None else len(auto)
    near = np.hypot(*(auto.xyz[:, :2] - cam.center[:2]).T) < 400.0
    assert near.sum() >= 10, near.sum()
    # the height: the measured 1212.47 m is 2.8 m (1.4 sigma) under the camera calibrate
    # fits to the 45 GCPs; register finds calibrate's height within 0.3 m (measured 0.09
    # m under it, 0.12 m from it horizontally; 0.07-0.18 m under it over the 10 perturbed
    # priors of benchmarks/bench_register_finse.py --perturb; 0.36 m when the relief
    # matches were thinned; 0.3 m moves the nearest GCPs, 25-50 m away, by 9-18 px)
    assert abs(cam.center[2] - ref.center[2]) < 0.3, (cam.center, ref.center)
    # measured 5.9 px RMS (median 3.2, max 21; 5.85-8.70 px over the 10 perturbed priors;
    # with the relief matches thinned 7.6 px, 7.50-12.56 over the same 10; 8.0 px with
    # the old view pass, 9.9 px before the timestamp was masked): the target, 3 x
    # calibrate's 3.6 px, is met (41.1 px before the height scan; 40.9 px with the exact
    # LUT before the relief GCPs' sigma grew near the camera and the relief support
    # could free the position: register.relief_sigma_px, register._relief_prefers). The
    # timestamp over the sky is found by itself (glmono.print_mask) and the heading is
    # clear (measured ambiguity 0.48; 0.60 with the letters in)
    assert [b["kind"] for b in cam.calibration["auto_mask"]["bands"]] == ["text"]
    assert reg.ambiguity < 0.55, reg.ambiguity
    assert rms < 10.8, rms
    # the σ it reports holds calibrate's camera within 3 σ of the position and of pan,
    # tilt, roll and f (glmono.register_sigma; measured z: x +0.7, y -0.8, z -1.7, pan
    # -1.2, tilt +0.3, roll +0.9, f +0.7; with the old view pass x +0.8, y +0.8, z -1.1,
    # pan -1.9, tilt +1.1, roll +1.4, f +0.5; the automatic GCPs counted as independent
    # gave x -3.8 and y +5.4 on an earlier registration). Pan: register holds the
    # principal point at the centre here (calibrate's is +33 +- 22 px from it, which
    # turns pan by 1.3°; with the old view pass register freed it, cx -29 +- 34 px, z
    # -1.9), and its σ holds the principal point's prior (register_sigma.held_priors)
    # calibrate's camera is itself an estimate (from the 45 surveyed GCPs, independent
    # of the automatic ones): the difference of the two has the variance of both (its
    # f: 5.3 px, pan 0.89°). With all relief matches as GCPs register's own σ of f is
    # ~2 px: over the 10 perturbed priors of benchmarks/bench_register_finse.py f is
    # 1.0-4.8 of register's σ from calibrate's, at most 1.3 of the difference's; the
    # largest of the difference's is x -2.6 (y -1 cm; -2.7 of register's own)
    sigma, ref_sigma = reg.result.sigma, finse_calibration.sigma
    for name in ("x", "y", "z", "pan", "tilt", "roll", "f"):
        i = PARAMETER_NAMES.index(name)
        d = cam.to_vector()[i] - ref.to_vector()[i]
        s = float(np.hypot(sigma[name], ref_sigma[name]))
        assert abs(d) < 3 * s, (name, d, sigma[name], ref_sigma[name])


def test_the_dem_is_read_as_for_every_other_command(scene, tmp_path, caplog):
    """register reads its DEM through workflow.open_terrain: the window all round the
    position at the level of detail the longest focal length searched allows, decimated
    to fit --memory-limit, and the position checked against the surface."""
    from glmono.workflow import all_round_cameras, register_position

    x, y, z = scene.truth.position
    xyz, terrain = register_position(scene.photo, scene.dem, position=[x, y, z],
                                     fov=(30, 90))
    # the DEM's own 25 m cells, all of them (all round, and no decimation: a 30° lens
    # 800 px wide sees a 25 m step at 9 km as ~1 px)
    assert terrain.lod == 1 and terrain.shape == scene.terrain.shape
    # the four cameras cover every heading from 60° down to 60° up at f of 30°
    cams = all_round_cameras(xyz, SIZE, (30, 90))
    f30 = (SIZE[0] / 2) / np.tan(np.radians(15))
    assert [c.pan for c in cams] == [0, 90, 180, 270]
    assert all(c.f == pytest.approx(f30) for c in cams)
    d = np.array([[np.sin(np.radians(a)), np.cos(np.radians(a)), 0.0] for a in range(360)])
    seen = np.zeros(360, bool)
    for c in cams:
        seen |= c.in_frame(c.project(xyz + 1000.0 * d))
    assert seen.all()
    # a memory budget of 1 MiB (a quarter for the DEM: 8,192 cells) decimates the grid
    _, small = register_position(scene.photo, scene.dem, position=[x, y, z], fov=(30, 90),
                                 memory_limit=2 ** 20)
    assert small.lod >= 4 and small.heights.size <= 2 ** 20 // 4 // 32
    # the CLI: --memory-limit, and a position far under the surface is refused with one
    # line that names --position
    out = tmp_path / "c.json"
    ground = float(scene.terrain.height_at(np.array([x]), np.array([y]))[0])
    res = run_cli("register", str(scene.photo), "--dem", str(scene.dem),
                  "--position", f"{x}", f"{y}", f"{ground - 80}",
                  "--memory-limit", "64", "-o", str(out))
    assert res.exit_code == 1, res.output
    assert "80.0 m under the terrain" in res.output and "(--position X Y [Z])" in res.output
    assert len(res.output.strip().splitlines()) == 1 and not out.exists()
    res = run_cli("register", str(scene.photo), "--dem", str(scene.dem),
                  "--position", f"{x}", f"{y}", "--memory-limit", "0",
                  "-o", str(out))
    assert res.exit_code == 1 and "--memory-limit" in res.output, res.output


def test_reoriented_camera_keeps_the_far_field():
    """glmono.register_position.reoriented: the camera moved 5 m whose rotation is
    refitted to far points (Wahba's problem) puts points 5 km away within 5 m / 5 km x f
    (0.8 px here) of where the unmoved camera puts them, returns the same angles when not
    moved, and a known rotation from exact directions."""
    from glmono.register_position import reoriented

    cam = Camera(image_size=(800, 600), position=(1000.0, 2000.0, 500.0), pan=30.0,
                 tilt=-3.0, roll=1.0, f=700.0, k1=-0.05)
    rng = np.random.default_rng(3)
    uv = rng.uniform([0, 0], [800, 300], (200, 2))
    xyz = cam.center + 5000.0 * cam.rays(uv)  # apparent space: to true heights
    xyz[:, 2] += cam.curvature_coefficient * np.sum((xyz[:, :2] - cam.center[:2]) ** 2, 1)
    same = reoriented(cam, cam.center, uv, xyz)
    assert abs(same.pan - cam.pan) < 1e-9 and abs(same.tilt - cam.tilt) < 1e-9
    assert abs(same.roll - cam.roll) < 1e-9
    moved = reoriented(cam, cam.center + [3.0, -4.0, 0.0], uv, xyz)
    r = np.linalg.norm(moved.project(xyz) - uv, axis=1)
    assert np.max(r) < 5.0 / 5000.0 * cam.f
    assert np.allclose(moved.center, cam.center + [3.0, -4.0, 0.0])
    # exact directions from the new position: the rotation that sees them there
    truth = cam.replace(position=(1003.0, 1996.0, 500.0), pan=31.0, tilt=-2.0, roll=0.0)
    exact = reoriented(cam.replace(pan=31.0, tilt=-2.0, roll=0.0), truth.center,
                       truth.project(xyz), xyz)
    assert abs(exact.pan - 31.0) < 1e-6 and abs(exact.tilt + 2.0) < 1e-6
    assert abs(exact.roll) < 1e-6



def _heading_candidates(sc):
    """The photo's skyline and the refined heading candidates of register's search
    (glmono.register._search, _refine_candidates) for a scene with the true position:
    (register module, skyline, terrain cleared round the camera, candidates)."""
    import importlib

    from glmono.gl.passes import Scene
    from glmono.panorama import render_panorama

    reg = importlib.import_module("glmono.register")  # glmono.register is the function
    C = sc.truth.center
    sky = detect_skyline(_photo(sc.photo))
    pts = sky.points()
    pts = pts[np.linspace(0, len(pts) - 1, reg.SEARCH_POINTS).round().astype(int)]
    terrain = reg.clear_around(sc.terrain, C)
    scene = Scene.create(terrain, origin=C)
    try:
        pano = render_panorama(terrain, C, scene=scene)
    finally:
        scene.release()
    fine = max(reg.FINE_TOL_PX, reg.FINE_TOL * SIZE[0])
    pans, curve, extra = reg._search(pts, pano, SIZE, reg.FOV_RANGE_DEG)
    return reg, sky, terrain, reg._refine_candidates(
        pts, pano, SIZE, reg.FOV_RANGE_DEG, pans, curve, extra["params"], fine,
        extra["k1_best"])


#: scenes of seeds never used before whose panorama scores put a runner-up heading above
#: the limit for a camera no automatic GCP confirms (bench_register.py): a 74° lens with
#: k1 -0.0725 (--seed 400, scene 2; the panorama's candidates hold k1 at 0, -0.15 or
#: -0.3: 0.81 at the true heading against 0.64 at pan 125°, refused as "two headings"
#: even with --ortho), and a camera on a valley floor, no summit under it (--seed 420
#: --knoll 0, scene 2: 0.70 for a runner-up 145° away; without an orthophoto SIFT finds
#: no GCP and it was refused)
SECOND_LOOK_SCENES = {
    "wide-lens": dict(seed=110, pan=7.50, tilt=-6.84, roll=-1.01, hfov=74.36, k1=-0.0725),
    "valley-floor": dict(seed=362, pan=256.74, tilt=-5.62, roll=-0.36, hfov=72.96,
                         k1=-0.0448, knoll=0.0),
}


@pytest.mark.parametrize("name", SECOND_LOOK_SCENES)
def test_second_look_tells_headings_apart_on_the_skyline_fit(name, tmp_path):
    """Fitted to the DEM's skyline like the chosen camera (glmono.register._second_look),
    the runner-ups score well under the limit against it (measured 0.56 and 0.35; the
    full registrations then 0.10 and 0.58 px median, the latter without an orthophoto),
    and the chosen camera lies within 0.05° and 0.5 % of the truth; it has no near
    rival, a wrong one near it has the true camera for one."""
    sc = make_register_scene(tmp_path, image_size=SIZE, **SECOND_LOOK_SCENES[name])
    t = sc.truth
    reg, sky, terrain, refined = _heading_candidates(sc)
    best_s, p = refined[0]
    runner = max(s for s, q in refined[1:]
                 if abs((q[0] - p[0] + 180) % 360 - 180) >= reg.AMBIGUITY_SEPARATION_DEG)
    assert runner / best_s > reg.AMBIGUITY_SKYLINE_ONLY
    fine = max(reg.FINE_TOL_PX, reg.FINE_TOL * SIZE[0])
    cam = reg._refit_skyline(t.replace(pan=p[0], tilt=p[1], roll=p[2], f=p[3], k1=p[4]),
                             terrain, sky, fine, reg.FOV_RANGE_DEG)
    assert abs((cam.pan - t.pan + 180) % 360 - 180) < 0.05, cam.pan
    assert abs(cam.tilt - t.tilt) < 0.05 and abs(cam.roll - t.roll) < 0.05
    assert abs(cam.f / t.f - 1) < 0.005, cam.f
    best, runner, runner_pan = reg._second_look(cam, refined, terrain, sky, fine,
                                                reg.FOV_RANGE_DEG)
    assert best > 0.95 and runner_pan is not None
    assert runner / best < reg.AMBIGUITY_SKYLINE_ONLY, (runner, best, runner_pan)
    # no candidate near the true heading fits the skyline better than the true camera
    # (glmono.register._near_rival), and one 4° off with a shorter lens (the search's
    # choice on Finse with a cloud over its peaks) has the true camera for a rival
    fov = reg.FOV_RANGE_DEG
    assert reg._near_rival(cam, best, refined, terrain, sky, fine, fov) is None
    wrong = cam.replace(pan=cam.pan - 4.0, f=0.9 * cam.f)
    rival = reg._near_rival(wrong, reg.skyline_score(wrong, terrain, sky, tol_px=fine),
                            refined, terrain, sky, fine, fov)
    assert rival is not None and rival[0] > 0.95, rival
    assert abs((rival[1].pan - t.pan + 180) % 360 - 180) < 0.05, rival[1].pan


@pytest.mark.slow
def test_register_from_a_sharp_summit_keeps_a_true_position_on_a_coarse_dem(tmp_path):
    """A photo from a sharp summit of a world finer than the DEM
    (register_scenes.make_summit_scene: a 5 m world, a ridge with 45° flanks, the camera
    2 m above its crest; the photo rendered from the world, its land cover given as the
    orthophoto; benchmarks/bench_register_summit.py), registered on the world averaged
    to 25 m cells with the true position (sigma 10 m). The DEM's surface at the camera
    is uncertain by more than POSITION_SCAN_MAX_GROUND_M there (its summit lies metres
    under the true one), so the position scan, which moved the camera 8.5 m off the true
    position to where the DEM's smoothed near ground looked like the photo's and held it
    there under a 2 m prior, must not run: the camera stays within 1 m of the truth, and
    the world's terrain beyond 500 m (the near ground of the world and of the DEM differ)
    lands within the issue's bound for an imperfect position (12 px at 1600 px wide, 6 px
    here; measured 1.8 px) of where the true camera puts it."""
    from register_scenes import make_summit_scene

    from glmono.ground import ground_at_camera
    from glmono.register import POSITION_SCAN_MAX_GROUND_M
    from glmono.workflow import register_from_files

    sc = make_summit_scene(tmp_path, image_size=SIZE, rows=160, cols=160,
                           dem_cells=(25.0,))
    truth = sc.truth
    start = ground_at_camera(sc.coarse[25.0], truth.position)
    assert start.uncertainty > POSITION_SCAN_MAX_GROUND_M
    assert truth.position[2] - start.surface > 4.0  # the DEM's summit is under the camera
    reg, _ = register_from_files(sc.photo, sc.dems[25.0], position=list(truth.position),
                                 position_sigma=10.0, ortho=sc.drape)
    cam = reg.result.camera
    assert reg.auto_gcps is not None and reg.auto_gcps.n_used >= 30
    assert np.linalg.norm(cam.center - truth.center) < 1.0, cam.center - truth.center
    far = terrain_point_errors(cam, truth, sc.world, step=10, min_distance=500.0)
    assert np.median(far) < 12.0 * SIZE[0] / 1600, np.median(far)
