"""Orthophotos against synthetic truth (Embree-rendered photo of a known texture) and Finse."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FINSE, FINSE_DSM, FINSE_PHOTO, need_finse
from ortho_truth import (
    camera,
    cell_points,
    exact_visibility,
    phase_shift,
    render_photo,
    ridge_valley,
    texture,
)
from scenes import X0, Y0

from glmono.ortho import orthorectify
from glmono.photo import Photo


@pytest.fixture(scope="module")
def scene():
    ter, cam = ridge_valley(), camera()
    assert cam.is_one_to_one()
    return ter, cam, render_photo(cam, ter)


@pytest.fixture(scope="module")
def ortho5(scene):
    ter, cam, photo = scene
    o = orthorectify(cam, ter, photo, resampling="bilinear", quality=True)
    pts = cell_points(ter, o.grid)
    vis = exact_visibility(cam, ter, pts, ter.dx).reshape(o.grid.height, o.grid.width)
    truth = texture(pts[:, 0], pts[:, 1]).reshape(vis.shape) * 255
    has_dem = np.isfinite(pts[:, 2]).reshape(vis.shape)
    return o, vis, truth, has_dem


def test_grid_on_the_dem_grid(scene, ortho5):
    ter = scene[0]
    g = ortho5[0].grid
    assert (g.res_x, g.res_y) == (ter.dx, ter.dy)
    assert ((g.left - ter.x0) / ter.dx) % 1 == 0 and ((ter.y0 - g.top) / ter.dy) % 1 == 0


def test_values_match_the_texture(ortho5):
    o, vis, truth, _ = ortho5
    both = o.alpha & vis
    assert both.sum() > 3000
    err = np.abs(o.data[0].astype(float) - truth)[both]
    assert (err <= 10).mean() >= 0.95, np.percentile(err, [50, 95, 99])


def test_alpha_agrees_with_exact_visibility(ortho5):
    o, vis, _, has_dem = ortho5
    agree = (o.alpha == vis)[has_dem].mean()
    assert agree >= 0.98, agree
    assert not (o.alpha & ~has_dem).any()


def test_ridge_hides_the_valley(scene, ortho5):
    ter, cam, _ = scene
    o, vis, _, _ = ortho5
    g = o.grid
    ys = g.top - (np.arange(g.height) + 0.5) * g.res_y
    n = 1 - (Y0 - ys) / (ter.shape[0] * ter.dx)
    valley = (n > 0.45) & (n < 0.60)   # the floor behind the ridge
    assert valley.sum() > 10
    assert not o.alpha[valley].any()
    ridge_front = (n > 0.30) & (n < 0.36)
    assert o.alpha[ridge_front].any()


def test_alignment_by_phase_correlation(scene):
    ter, cam, photo = scene
    bounds = (X0 + 320, Y0 - 680, X0 + 480, Y0 - 540)
    o = orthorectify(cam, ter, photo, res=2.0, bounds=bounds, resampling="bilinear")
    pts = cell_points(ter, o.grid)
    truth = texture(pts[:, 0], pts[:, 1]).reshape(o.alpha.shape) * 255
    assert o.alpha.mean() > 0.99
    img = np.where(o.alpha, o.data[0].astype(float), truth)
    # the estimator itself: the truth moved by half a cell east is found
    moved = texture(pts[:, 0] - 0.5 * o.grid.res_x, pts[:, 1]).reshape(truth.shape) * 255
    s = phase_shift(moved, truth)
    assert abs(s[1] - 0.5) < 0.1 and abs(s[0]) < 0.1, s
    dr, dc = phase_shift(img, truth)
    assert abs(dr) <= 0.25 and abs(dc) <= 0.25, (dr, dc)


def test_tiled_equals_untiled(scene):
    ter, cam, photo = scene
    for method in ("bilinear", "area"):
        a = orthorectify(cam, ter, photo, res=3.0, resampling=method, quality=True)
        b = orthorectify(cam, ter, photo, res=3.0, resampling=method, quality=True,
                         map_tile=50)
        assert a.grid == b.grid
        assert np.array_equal(a.alpha, b.alpha)
        assert np.array_equal(a.data, b.data)


@pytest.mark.parametrize("resampling", ["bilinear", "area"])
def test_any_width_renders_the_same_cells(scene, resampling):
    """A fragment shades 4 cells of a row (gl.topdown.PACK): grids whose width is not a
    multiple of 4 (read back through a copy) give the same cells as a wider grid over the
    same left edge, quality bands included."""
    ter, cam, photo = scene
    left, top = ter.x0 - 170.0, ter.y0 - 100.0  # the right edge across the seen part
    ref = orthorectify(cam, ter, photo, res=5.0, resampling=resampling, quality=True,
                       bounds=(left, top - 600.0, left + 5.0 * 124, top))
    assert ref.grid.width == 124 and ref.alpha[:, 118:].sum() > 200
    for width in (121, 122, 123):
        o = orthorectify(cam, ter, photo, res=5.0, resampling=resampling, quality=True,
                         bounds=(left, top - 600.0, left + 5.0 * width, top))
        assert o.grid.width == width
        np.testing.assert_array_equal(o.alpha, ref.alpha[:, :width])
        np.testing.assert_array_equal(o.data, ref.data[:, :, :width])
        np.testing.assert_array_equal(o.quality, ref.quality[:, :, :width])


def test_write_ortho_makes_one_depth_map(scene, tmp_path, monkeypatch):
    """write_ortho (the CLI's path) makes one depth map for the default extent and the
    rendering, and writes the orthophoto that orthorectify returns."""
    import rasterio

    from glmono.gl import topdown
    from glmono.ortho import write_ortho

    ter, cam, photo = scene
    made = []
    init = topdown.DepthView.__init__

    def counting(self, *args, **kwargs):
        made.append(1)
        init(self, *args, **kwargs)

    monkeypatch.setattr(topdown.DepthView, "__init__", counting)
    write_ortho(tmp_path / "o.tif", cam, ter, photo)
    assert len(made) == 1
    o = orthorectify(cam, ter, photo)
    with rasterio.open(tmp_path / "o.tif") as ds:
        data = ds.read()
    n = o.data.shape[0]
    np.testing.assert_array_equal(data[:n], o.data)
    np.testing.assert_array_equal(data[n] > 0, o.alpha)


def test_area_averages_fine_detail(scene):
    """A one-pixel checkerboard photo: area gives its mean far away, nearest aliases."""
    ter, cam, _ = scene
    W, H = cam.image_size
    v, u = np.mgrid[0:H, 0:W]
    checker = Photo((((u + v) % 2) * 255).astype(np.uint8)[..., None], ("gray",))
    out = {m: orthorectify(cam, ter, checker, res=10.0, resampling=m, quality=True)
           for m in ("nearest", "area")}
    q = out["area"].quality
    far = out["area"].alpha & (q[2] > 0) & (10.0 / q[2] > 6)  # >= 6 photo px per cell
    assert far.sum() > 50
    area = out["area"].data[0][far].astype(float)
    nearest = out["nearest"].data[0][far].astype(float)
    assert abs(area.mean() - 127.5) < 12 and area.std() < 25
    assert nearest.std() > 80


def test_16bit_and_rgb_keep_their_type(scene):
    ter, cam, photo = scene
    g8 = photo.array[..., 0]
    p16 = Photo((g8.astype(np.uint16) * 257)[..., None], ("gray",))
    rgb = Photo(np.stack([g8, 255 - g8, g8 // 2], -1), ("red", "green", "blue"))
    o8 = orthorectify(cam, ter, photo, resampling="nearest")
    o16 = orthorectify(cam, ter, p16, resampling="nearest")
    orgb = orthorectify(cam, ter, rgb, resampling="nearest")
    assert o16.data.dtype == np.uint16 and orgb.data.shape[0] == 3
    assert np.array_equal(o16.data[0], o8.data[0].astype(np.uint16) * 257)
    assert np.array_equal(orgb.data[1][o8.alpha], 255 - o8.data[0][o8.alpha])


def test_quality_bands(scene, ortho5):
    ter, cam, _ = scene
    o = ortho5[0]
    q = o.quality
    pts = cell_points(ter, o.grid).reshape(o.grid.height, o.grid.width, 3)
    d = np.linalg.norm(pts - cam.center, axis=-1)
    assert np.nanmax(np.abs(q[0] - d)[o.alpha]) < 0.05
    assert np.all(np.isnan(q[0][~o.alpha]))
    inc = q[1][o.alpha]
    assert inc.min() >= 0 and np.percentile(inc, 99) < 90.5
    # ground size ~ distance / f near the image centre for a flattish surface seen obliquely
    assert np.nanmedian(q[2][o.alpha]) > np.nanmedian(q[0][o.alpha]) / cam.f


# ------------------------------------------------------------------ Finse (real data)
@pytest.mark.finse
def test_finse_against_the_peer_orthophoto(finse_camera, finse_calibration):
    need_finse(FINSE / "FinseRoof_2019-05-24_12-00.tif")
    import rasterio

    from glmono.dem import load_dem
    from glmono.photo import read_photo

    cam, rms = finse_camera, finse_calibration.rmse_px
    assert cam.is_one_to_one()
    ter = load_dem(FINSE_DSM, dem_crs="EPSG:32632")
    photo = read_photo(FINSE_PHOTO, cam.image_size)
    o = orthorectify(cam, ter, photo, bounds=ter.bounds, resampling="bilinear")
    with rasterio.open(FINSE / "FinseRoof_2019-05-24_12-00.tif") as src:
        peer = src.read()
        assert src.transform.c == o.grid.left and src.transform.f == o.grid.top
    assert peer.shape[1:] == o.alpha.shape
    peer_has = peer.any(axis=0)
    both = peer_has & o.alpha
    overlap_of_ours = both.sum() / o.alpha.sum()
    overlap_of_peer = both.sum() / peer_has.sum()
    diff = np.abs(o.data.astype(float) - peer.astype(float))[:, both].mean()
    print(f"\nFinse: fit rms {rms:.2f} px; ours {o.alpha.sum()} cells, peer {peer_has.sum()}, "
          f"both {both.sum()} ({overlap_of_ours:.1%} of ours, {overlap_of_peer:.1%} of the "
          f"peer's); mean |colour difference| {diff:.1f} DN")
    # measured (glmono.calibrate's camera, this DSM, bilinear): fit 3.62 px, 97.4 % of
    # our cells in the peer's, 77.3 % of the peer's in ours (the peer's ortho also covers
    # ground this camera's depth test hides), mean |difference| 43.6 DN; margins ~5 %
    assert rms < 3.8
    assert overlap_of_ours > 0.95 and overlap_of_peer > 0.75
    assert diff < 46
