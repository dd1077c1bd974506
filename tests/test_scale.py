"""Scale: photo tiling in the ortho, LUTs written block by block, DEM level of detail (with
its error bound measured on real terrain), VRT mosaics, huge and rotated photos, and
interrupted runs. Small synthetic inputs; the big cases are in benchmarks/bench_scale.py.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rasterio
from conftest import FINSE_CRS, FINSE_DSM, need_finse, write_dem
from PIL import Image
from scenes import UTM32, depth_edges, hills, hills_camera

from glmono.camera import Camera
from glmono.dem import load_dem, load_dem_for_cameras
from glmono.lod import LOD_BOUND_PX
from glmono.lookup import compute_lut, read_lut, write_lut_blocks
from glmono.ortho import orthorectify
from glmono.photo import Photo, photo_size, read_photo
from glmono.terrain import Terrain


def gray16(W, H, seed=1):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W]
    a = 30000 + 20000 * np.sin(xx / 7.0) * np.cos(yy / 5.0) + rng.normal(0, 2000, (H, W))
    return a.clip(0, 65535).astype(np.uint16)[..., None]


# ------------------------------------------------------------------------- photo tiling
@pytest.mark.parametrize("resampling, tol", [("nearest", 0), ("bilinear", 1),
                                             ("area", 0.001 * 65535)])
def test_tiled_ortho_equals_untiled(resampling, tol):
    """Photo tiles of 64 px (forced; real photos tile past 16384 px) give the untiled
    orthophoto: exactly for nearest, to 1 DN for bilinear (texture coordinates rounded
    differently), to 0.1 % of full scale for area (mipmap level rounding)."""
    terrain = hills(200, 200, 5.0)
    cam = hills_camera()
    photo = Photo(gray16(*cam.image_size), ("gray",), "synthetic")
    a = orthorectify(cam, terrain, photo, resampling=resampling, quality=True)
    b = orthorectify(cam, terrain, photo, resampling=resampling, quality=True,
                     photo_tile=64, map_tile=100)
    assert a.data.dtype == np.uint16 and a.alpha.sum() > 3000
    np.testing.assert_array_equal(a.alpha, b.alpha)
    assert np.abs(a.data.astype(int) - b.data.astype(int)).max() <= tol
    np.testing.assert_array_equal(np.isnan(a.quality), np.isnan(b.quality))


def test_tiled_ortho_keeps_negative_float_samples():
    """Photo tiles blend by MAX (each cell is written by the tile that owns it, the others
    write the most negative float): float photos with negative values (e.g. a thermal
    image in degrees C) come out exactly as untiled, 0 where not seen."""
    terrain = hills(200, 200, 5.0)
    cam = hills_camera()
    W, H = cam.image_size
    v, u = np.mgrid[0:H, 0:W]
    photo = Photo((np.sin(u / 9.0) * np.cos(v / 7.0) * 40.0 - 20.0).astype(np.float32)
                  [..., None], ("celsius",), "synthetic")
    a = orthorectify(cam, terrain, photo, resampling="nearest", quality=True)
    b = orthorectify(cam, terrain, photo, resampling="nearest", quality=True,
                     photo_tile=64, map_tile=100)
    assert (a.data[0][a.alpha] < 0).mean() > 0.3
    np.testing.assert_array_equal(a.alpha, b.alpha)
    np.testing.assert_array_equal(a.data, b.data)
    assert (b.data[0][~b.alpha] == 0).all()
    np.testing.assert_array_equal(a.quality, b.quality)


def test_view_tiles_fix_the_result_whatever_the_tiling(monkeypatch):
    """The view pass renders view tiles that depend on the photo size alone (one tile up
    to 16380 px; forced to 128 px here), so LUT blocks and photo tiles of any size give
    bit-identical results; across view-tile borders there are no seams (a few pixel
    centres within ~1e-3 px of a triangle edge may fall to the other triangle)."""
    from glmono.gl import passes

    terrain = hills(150, 150, 10.0)
    cam = hills_camera(image_size=(600, 400), f=480.0)
    photo = Photo(gray16(*cam.image_size), ("gray",), "synthetic")
    one_lut = compute_lut(cam, terrain)
    one_ortho = orthorectify(cam, terrain, photo, resampling="nearest")
    monkeypatch.setattr(passes, "SINGLE_VIEW_MAX", 0)
    monkeypatch.setattr(passes, "VIEW_TILE", 128)
    assert len(passes.view_tiles(600, 400)) == 20
    a = compute_lut(cam, terrain)
    b = compute_lut(cam, terrain, lut_tile=64)  # blocks straddle no view tile: nested in them
    np.testing.assert_array_equal(a.data, b.data)
    for resampling in ("nearest", "bilinear"):
        oa = orthorectify(cam, terrain, photo, resampling=resampling)
        ob = orthorectify(cam, terrain, photo, resampling=resampling, photo_tile=64,
                          map_tile=100)
        np.testing.assert_array_equal(oa.alpha, ob.alpha)
        # bilinear: the photo textures' coordinates round differently by tile: <= 1 DN
        tol = 0 if resampling == "nearest" else 1
        assert np.abs(oa.data.astype(int) - ob.data.astype(int)).max() <= tol
        if resampling == "nearest":
            o_multi = oa
    # no seams: the 20-tile render agrees with the one-tile render but for edge ties
    differ = (one_lut.hit != a.hit) | (np.abs(one_lut.xyz - a.xyz).max(axis=-1) > 1e-6)
    assert differ.mean() < 1e-3, differ.sum()
    assert (one_ortho.alpha != o_multi.alpha).mean() < 1e-3


def test_lut_blocks_equal_lut(tmp_path):
    terrain = hills(150, 150, 10.0)
    cam = hills_camera(image_size=(600, 400), f=480.0)
    ref = compute_lut(cam, terrain)
    out = tmp_path / "lut.tif"
    done = []
    stats = write_lut_blocks(out, cam, terrain, lut_tile=256,
                             progress=lambda n, total: done.append(n))
    assert sum(done) == 600 * 400  # progress reaches 100 %
    lut = read_lut(out)
    np.testing.assert_array_equal(np.isnan(lut.x), ~ref.hit)
    assert np.nanmax(np.abs(lut.xyz - ref.xyz)) == 0.0
    assert stats["hit"] == int(ref.hit.sum())


# ------------------------------------------------------------------------- photos
def test_photos_keep_depth_and_ignore_the_pillow_limit(tmp_path, monkeypatch):
    from PIL import Image as PILImage

    monkeypatch.setattr(PILImage, "MAX_IMAGE_PIXELS", 1000)  # a 'bomb' of 12000 pixels
    arr = gray16(120, 100)[..., 0]
    tif = tmp_path / "scan16.tif"
    with rasterio.open(tif, "w", driver="GTiff", width=120, height=100, count=1,
                       dtype="uint16") as dst:
        dst.write(arr, 1)
    png = tmp_path / "scan16.png"
    Image.fromarray(arr).save(png)
    gray8 = tmp_path / "gray8.png"
    Image.fromarray((arr >> 8).astype(np.uint8)).save(gray8)
    for path, dtype in ((tif, np.uint16), (png, np.uint16), (gray8, np.uint8)):
        p = read_photo(path, expected_size=(120, 100))
        assert p.dtype == dtype and p.band_names == ("gray",), path
        assert photo_size(path) == (120, 100)
    np.testing.assert_array_equal(read_photo(tif).array[..., 0], arr)
    np.testing.assert_array_equal(read_photo(png).array[..., 0], arr)


def test_exif_orientation_is_honoured_and_reported(tmp_path, caplog):
    rgb = np.zeros((60, 100, 3), np.uint8)
    rgb[:10, :20] = 255  # a white block top left as stored
    path = tmp_path / "rotated.jpg"
    img = Image.fromarray(rgb)
    exif = img.getexif()
    exif[0x0112] = 6  # rotate 90 degrees clockwise to display
    img.save(path, exif=exif, quality=95)
    caplog.set_level("INFO", logger="glmono")
    p = read_photo(path)
    assert p.size == (60, 100) == photo_size(path)
    assert "EXIF orientation 6" in caplog.text
    assert p.array[:20, -10:].mean() > 200  # the block is now top right


# ------------------------------------------------------------------------- DEM LOD
def lod_error_px(cam: Camera, full: Terrain, lut_lod) -> np.ndarray:
    """Reprojection error (px) of a LOD LUT: its ground point (x, y) with the FULL DEM's
    height, projected back into the photo, against the pixel (away from depth edges)."""
    H, W = lut_lod.data.shape[:2]
    v, u = np.mgrid[0:H, 0:W]
    ok = lut_lod.hit & ~depth_edges(lut_lod.depth)
    x, y = lut_lod.x[ok], lut_lod.y[ok]
    z = full.height_at(x, y)
    uv = cam.project(np.stack([x, y, z], 1))
    err = np.hypot(uv[:, 0] - u[ok], uv[:, 1] - v[ok])
    return err[np.isfinite(err)]


def distant_camera(terrain: Terrain, distance: float, f: float, size=(800, 500),
                   rise: float = 0.1) -> Camera:
    left, bottom, right, top = terrain.bounds
    cx, cy = 0.5 * (left + right), 0.5 * (bottom + top)
    z = float(np.nanmax(terrain.heights)) + rise * distance
    target = float(np.nanmedian(terrain.heights))
    tilt = -math.degrees(math.atan2(z - target, distance))
    return Camera(image_size=size, position=(cx, cy - distance, z), pan=0.0, tilt=tilt,
                  roll=0.0, f=f, k1=-0.05, curvature=True, crs="EPSG:32632")


def check_lod(dem_path, cam, dem_crs=None, factor=None):
    full = load_dem_for_cameras(dem_path, cam, dem_crs=dem_crs)
    lod = load_dem_for_cameras(dem_path, cam, dem_crs=dem_crs, lod=True, lod_factor=factor)
    assert lod.lod >= 2, "the camera should allow decimation"
    err = lod_error_px(cam, full, compute_lut(cam, lod))
    assert err.size > 1000
    return lod, err


@pytest.mark.finse
@pytest.mark.parametrize("factor", [2, 4])
def test_lod_error_bound_holds_on_the_finse_dsm(factor):
    """Forced decimation of the real DSM (buildings, cliffs): the measured reprojection
    error stays below the bound the loader states (the bound is sound)."""
    need_finse(FINSE_DSM)
    cam = distant_camera(load_dem(FINSE_DSM, dem_crs=FINSE_CRS), 6000.0, 800.0)
    lod, err = check_lod(FINSE_DSM, cam, dem_crs=FINSE_CRS, factor=factor)
    print(f"Finse DSM, camera 6 km away, LOD 1/{factor}: reprojection error p99 "
          f"{np.percentile(err, 99):.3f} px, max {err.max():.3f} px, stated bound "
          f"{lod.lod_error_px:.3f} px")
    assert err.max() <= lod.lod_error_px


def fractal(n=1024, cell=4.0, seed=3, beta=4.0) -> Terrain:
    """A fractal (spectral, power ~ k^-beta) terrain with 300 m of relief."""
    rng = np.random.default_rng(seed)
    k = np.hypot(*np.meshgrid(np.fft.fftfreq(n), np.fft.fftfreq(n)))
    k[0, 0] = 1.0
    spec = rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n))
    z = np.real(np.fft.ifft2(spec * k ** (-beta / 2)))
    z = 1500 + 300 * (z - z.min()) / np.ptp(z)
    return Terrain(z, 419000.0, 6719000.0, cell, cell, UTM32, "fractal")


def test_lod_error_below_the_bound_on_fractal_terrain(tmp_path):
    terrain = fractal()
    dem = tmp_path / "fractal.tif"
    write_dem(dem, terrain)
    cam = distant_camera(terrain, 15000.0, 300.0, rise=0.6)
    lod, err = check_lod(dem, cam)  # chosen automatically for the 0.25 px bound
    print(f"fractal terrain, camera 15 km away: LOD 1/{lod.lod}, reprojection error p99 "
          f"{np.percentile(err, 99):.3f} px, max {err.max():.3f} px, stated bound "
          f"{lod.lod_error_px:.3f} px <= {LOD_BOUND_PX}")
    assert lod.lod_error_px <= LOD_BOUND_PX
    assert err.max() <= lod.lod_error_px


def test_lod_forced_by_the_memory_budget_is_reported(tmp_path, caplog):
    terrain = fractal(256, beta=3.2)
    dem = tmp_path / "fractal.tif"
    write_dem(dem, terrain)
    cam = distant_camera(terrain, 2000.0, 900.0)
    caplog.set_level("INFO", logger="glmono")
    t = load_dem_for_cameras(dem, cam, lod=True, memory_limit=4 * 32 * 5000)
    assert t.lod >= 4 and t.heights.size <= 5000
    assert t.native_grid == (terrain.x0, terrain.y0, terrain.dx, terrain.dy)
    assert "decimated by" in caplog.text


# ------------------------------------------------------------------------- VRT mosaics
def test_vrt_mosaic_gives_the_lut_of_the_mosaic(tmp_path):
    terrain = hills(150, 150, 10.0)
    cam = hills_camera(image_size=(160, 120), f=130.0)
    whole = tmp_path / "whole.tif"
    write_dem(whole, terrain)
    names = []
    for i, (c0, c1) in enumerate(((0, 80), (80, 150))):
        part = Terrain(terrain.heights[:, c0:c1], terrain.x0 + c0 * terrain.dx, terrain.y0,
                       terrain.dx, terrain.dy, terrain.crs)
        names.append(tmp_path / f"tile{i}.tif")
        write_dem(names[-1], part)
    rows = terrain.shape[0]
    srcs = "".join(f"""
    <SimpleSource><SourceFilename relativeToVRT="1">{n.name}</SourceFilename>
      <SourceBand>1</SourceBand>
      <SrcRect xOff="0" yOff="0" xSize="{w}" ySize="{rows}"/>
      <DstRect xOff="{c0}" yOff="0" xSize="{w}" ySize="{rows}"/></SimpleSource>"""
                   for n, c0, w in ((names[0], 0, 80), (names[1], 80, 70)))
    vrt = tmp_path / "mosaic.vrt"
    vrt.write_text(f"""<VRTDataset rasterXSize="150" rasterYSize="{rows}">
  <SRS>{UTM32.to_wkt()}</SRS>
  <GeoTransform>{terrain.x0}, {terrain.dx}, 0, {terrain.y0}, 0, {-terrain.dy}</GeoTransform>
  <VRTRasterBand dataType="Float32" band="1">{srcs}
  </VRTRasterBand>
</VRTDataset>""")
    a = compute_lut(cam, load_dem_for_cameras(whole, cam))
    b = compute_lut(cam, load_dem_for_cameras(vrt, cam))
    np.testing.assert_array_equal(a.data, b.data)


# ------------------------------------------------------------------------- interrupts
@pytest.fixture(scope="module")
def long_ortho(tmp_path_factory):
    d = tmp_path_factory.mktemp("interrupt")
    terrain = hills(300, 300, 5.0)
    cam = hills_camera(image_size=(960, 640), f=760.0)
    write_dem(d / "dem.tif", terrain)
    cam.save(d / "cam.json")
    Image.fromarray(gray16(960, 640)[..., 0]).save(d / "photo.png")
    return d


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("old", [False, True])
def test_killing_a_long_ortho_leaves_no_output(long_ortho, tmp_path, sig, old):
    d = long_ortho
    out = tmp_path / "ortho.tif"
    if old:
        out.write_bytes(b"old ortho")
    # a fine grid in small tiles: many seconds of work
    cmd = [sys.executable, "-m", "glmono.cli.main", "ortho", d / "photo.png", d / "cam.json",
           "--dem", d / "dem.tif", "-o", out, "--res", "0.4", "--memory-limit", "8",
           "--overwrite"]
    # SIGINT at its default in the child: a shell starts background jobs with it ignored
    # (then Python never raises KeyboardInterrupt), and this suite may run as one
    proc = subprocess.Popen([str(c) for c in cmd], stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"),
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    t0 = time.time()
    while not list(tmp_path.glob(".ortho.tmp-*")) and proc.poll() is None \
            and time.time() - t0 < 60:
        time.sleep(0.02)
    time.sleep(0.3)  # half way: writing has started
    assert proc.poll() is None, "the ortho finished before it could be interrupted"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == (130 if sig == signal.SIGINT else 143), err
    assert "Traceback" not in err
    assert ("Interrupted." if sig == signal.SIGINT else "Terminated.") in err
    if old:
        assert out.read_bytes() == b"old ortho"
    else:
        assert not out.exists()
    assert not list(tmp_path.glob(".ortho.tmp-*")), list(tmp_path.iterdir())


def test_photo_file_reads_by_region_as_read_photo(tmp_path):
    """open_photo gives TIFF scans as a PhotoFile (read photo tile by photo tile) with the
    pixels of read_photo, and the same orthophoto, tiled or not; other formats a Photo."""
    from glmono.photo import PhotoFile, open_photo

    terrain = hills(200, 200, 5.0)
    cam = hills_camera()
    W, H = cam.image_size
    tif = tmp_path / "scan16.tif"
    with rasterio.open(tif, "w", driver="GTiff", width=W, height=H, count=1,
                       dtype="uint16", tiled=True, blockxsize=64, blockysize=64) as dst:
        dst.write(gray16(W, H)[..., 0], 1)
    ref, lazy = read_photo(tif), open_photo(tif, expected_size=(W, H))
    assert isinstance(lazy, PhotoFile) and lazy.size == ref.size and lazy.dtype == ref.dtype
    assert lazy.band_names == ref.band_names and lazy.resident_bytes == 0
    np.testing.assert_array_equal(lazy.region(30, 20, 100, 70), ref.region(30, 20, 100, 70))
    for tile in (None, 64):
        a = orthorectify(cam, terrain, ref, photo_tile=tile)
        b = orthorectify(cam, terrain, lazy, photo_tile=tile)
        np.testing.assert_array_equal(a.data, b.data)
        np.testing.assert_array_equal(a.alpha, b.alpha)
    png = tmp_path / "photo.png"
    Image.fromarray(gray16(W, H)[..., 0]).save(png)
    assert not isinstance(open_photo(png), PhotoFile)
