"""Block culling of the top-down pass (glmono/frustum.py): conservative, and it changes
no result."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import X0, Y0, hills, hills_camera

from glmono import ortho
from glmono.frustum import block_size, frame_cone, view_blocks
from glmono.gl import topdown
from glmono.grids import OutputGrid
from glmono.ortho import orthorectify
from glmono.photo import Photo
from glmono.viewshed import visible_cells


def test_cone_holds_every_frame_ray():
    """Every pixel edge of the frame (dense, 1/4-px steps) undistorts inside the cone."""
    cam = hills_camera()
    x_lo, x_hi, y_lo, y_hi = frame_cone(cam)
    W, H = cam.image_size
    u = np.concatenate([np.arange(-0.5, W - 0.5, 0.25), np.full(4 * H, -0.5),
                        np.full(4 * H, W - 0.5)])
    v = np.concatenate([np.full(4 * W, H - 0.5), np.arange(-0.5, H - 0.5, 0.25),
                        np.arange(-0.5, H - 0.5, 0.25)])
    xn, yn = cam.normalized_rays(np.column_stack([u, v]))
    assert (xn > x_lo).all() and (xn < x_hi).all() and (yn > y_lo).all() and (yn < y_hi).all()
    # and the cone is tight: the margin is 1e-3 in normalized units
    assert xn.min() - x_lo < 2e-3 and y_hi - yn.max() < 2e-3


@pytest.mark.parametrize("max_distance", [None, 700.0])
def test_kept_blocks_hold_every_cell_seen_in_the_frame(max_distance):
    """Brute force on a 2.5 m grid over the hills: every point that projects inside the
    frame (in front of the camera, within the distance limit) lies in a kept block, and
    the camera (looking south, 65 degrees wide) lets at least a third of the blocks go."""
    ter, cam = hills(), hills_camera()
    vb = view_blocks(cam, ter, max_distance=max_distance)
    left, bottom, right, top = ter.surface_bounds
    xs = np.arange(left, right, 2.5)
    ys = np.arange(top, bottom, -2.5)
    X, Y = (a.ravel() for a in np.meshgrid(xs, ys))
    xyz = np.column_stack([X, Y, ter.height_at(X, Y)])
    uv, zc = cam.project(xyz, return_depth=True)
    inside = (zc > 0) & cam.in_frame(np.nan_to_num(uv, nan=-1e9)) & np.isfinite(xyz[:, 2])
    if max_distance:
        inside &= np.hypot(X - cam.center[0], Y - cam.center[1]) <= max_distance
    j = np.clip(np.searchsorted(vb.xs, X[inside], "right") - 1, 0, vb.keep.shape[1] - 1)
    i = np.clip(np.searchsorted(-vb.ys, -Y[inside], "right") - 1, 0, vb.keep.shape[0] - 1)
    assert inside.sum() > 10_000
    assert vb.keep[i, j].all()
    assert vb.keep.mean() < (0.3 if max_distance else 0.67), vb.keep.mean()


def test_blocks_tile_the_mesh():
    ter = hills(203, 157, 5.0)
    vb = view_blocks(hills_camera(), ter)
    T = block_size(ter.shape)
    left, bottom, right, top = ter.surface_bounds
    assert vb.xs[0] == left and vb.xs[-1] == right and vb.ys[0] == top and vb.ys[-1] == bottom
    assert vb.keep.shape == (-(-202 // T), -(-156 // T))
    assert np.all(np.diff(vb.xs) > 0) and np.all(np.diff(vb.ys) < 0)


def test_window_rects_cover_the_kept_cells():
    """The scissor rectangles of a window cover every cell whose centre lies in a kept
    block, in whole 64-cell bins (a cell centre on a block edge belongs to both)."""
    ter, cam = hills(), hills_camera()
    vb = view_blocks(cam, ter)
    grid = OutputGrid(X0 - 10.0, Y0 + 5.0, 2.0, 2.0, 800, 780)
    window = (96, 0, 600, 500)   # reaching north of the camera, behind it
    rects = vb.window_rects(grid, window)
    covered = np.zeros((window[3], window[2]), bool)
    for x, y, w, h in rects:
        assert x % 64 == 0 and y % 64 == 0
        covered[y:y + h, x:x + w] = True
    c = window[0] + np.arange(window[2]) + 0.5
    r = window[1] + np.arange(window[3]) + 0.5
    X, Y = np.meshgrid(grid.left + c * grid.res_x, grid.top - r * grid.res_y)
    on_mesh = ((X >= vb.xs[0]) & (X <= vb.xs[-1]) & (Y <= vb.ys[0]) & (Y >= vb.ys[-1]))
    j = np.clip(np.searchsorted(vb.xs, X, "right") - 1, 0, vb.keep.shape[1] - 1)
    i = np.clip(np.searchsorted(-vb.ys, -Y, "right") - 1, 0, vb.keep.shape[0] - 1)
    must = on_mesh & vb.keep[i, j]
    assert must.sum() > 20_000
    assert covered[must].all()
    assert covered.mean() < 0.8, covered.mean()  # and the part behind is left out


def _no_culling(monkeypatch):
    monkeypatch.setattr(topdown, "view_blocks", lambda *a, **k: None)


@pytest.mark.parametrize("resampling", ["bilinear", "area"])
def test_culling_changes_no_orthophoto(monkeypatch, resampling):
    """Bit-identical orthophotos, quality bands and viewsheds with and without culling
    (distortion, curvature, a distance limit, bounds reaching past the DEM), in strips
    and in square tiles."""
    ter, cam = hills(), hills_camera()
    W, H = cam.image_size
    v, u = np.mgrid[0:H, 0:W]
    photo = Photo(np.stack([(u * 7 + v * 3) % 256, (u * v) % 251, (u - v) % 256],
                           axis=-1).astype(np.uint8), ("red", "green", "blue"))
    bounds = (X0 - 200.0, Y0 - 1700.0, X0 + 1300.0, Y0 + 100.0)
    runs = []
    for cull in (True, False):
        with monkeypatch.context() as m:
            if not cull:
                _no_culling(m)
            a = orthorectify(cam, ter, photo, res=2.5, bounds=bounds, resampling=resampling,
                             quality=True, max_distance=1200.0)
            m.setattr(ortho, "STRIP_MAX_WIDTH", 0)  # square tiles
            b = orthorectify(cam, ter, photo, res=2.5, bounds=bounds, resampling=resampling,
                             quality=True, max_distance=1200.0, map_tile=128)
            runs.append((a, b, visible_cells(cam, ter)))
    (a, b, vis), (a0, b0, vis0) = runs
    assert a.alpha.sum() > 20_000
    for x, y in ((a, a0), (b, b0), (a, b)):
        np.testing.assert_array_equal(x.alpha, y.alpha)
        np.testing.assert_array_equal(x.data, y.data)
        np.testing.assert_array_equal(x.quality, y.quality)
    np.testing.assert_array_equal(vis, vis0)


def test_depth_map_draws_only_the_cells_that_may_appear(monkeypatch):
    """The depth map's compute pass draws only the bands of DEM cells whose blocks may
    appear in its textures (the frame and their margin of VIEW_MARGIN pixels): the depth
    map is bit-identical to drawing every cell, with a narrow camera that sees a small
    part of the DEM."""
    from glmono.gl.passes import Scene

    ter = hills()
    cam = hills_camera(f=1200.0, k1=-0.05, k2=0.0)
    rows, cols = ter.shape
    maps = []
    with Scene.create(ter, origin=cam.center) as scene:
        for cull in (True, False):
            with monkeypatch.context() as m:
                if not cull:
                    _no_culling(m)
                with topdown.DepthView(scene, cam) as depth:
                    maps.append(np.frombuffer(depth.texture.read(), np.float32))
                    if cull:
                        bands = depth.blocks.cell_bands(ter.shape)
    drawn = sum(nc * nr for _, _, nc, nr in bands) / ((rows - 1) * (cols - 1))
    assert drawn < 0.5, drawn
    assert (maps[0] < 1.0).mean() > 0.5  # the frame sees terrain
    np.testing.assert_array_equal(maps[0], maps[1])
