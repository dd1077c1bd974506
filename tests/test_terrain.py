"""DemSampler (heights at scattered points from small windows) against Terrain.height_at."""

import numpy as np
import rasterio
from rasterio.transform import from_origin
from scenes import UTM32, hills

from glmono.dem import DemSampler, load_dem


def test_sampler_equals_the_whole_terrain(tmp_path, monkeypatch):
    terrain = hills(200, 220, 5.0)
    path = tmp_path / "dem.tif"
    with rasterio.open(path, "w", driver="GTiff", width=220, height=200, count=1,
                       dtype="float64", crs=UTM32.to_wkt(),
                       transform=from_origin(terrain.x0, terrain.y0, 5.0, 5.0)) as dst:
        dst.write(terrain.heights, 1)
    whole = load_dem(path)
    rng = np.random.default_rng(5)
    left, bottom, right, top = whole.bounds
    x = rng.uniform(left - 50, right + 50, 300)  # some points off the DEM: NaN
    y = rng.uniform(bottom - 50, top + 50, 300)
    expect = whole.height_at(x, y)
    sampler = DemSampler(path)
    np.testing.assert_array_equal(np.isnan(sampler.height_at(x, y)), np.isnan(expect))
    np.testing.assert_allclose(sampler.height_at(x, y), expect, rtol=0, atol=1e-9,
                               equal_nan=True)
    # far-apart points are read one small window each
    monkeypatch.setattr(DemSampler, "MAX_WINDOW_CELLS", 10)
    np.testing.assert_allclose(DemSampler(path).height_at(x, y), expect, atol=1e-9,
                               equal_nan=True)
    assert sampler.crs.to_epsg() == 32632


def _summit(cell=25.0, n=41, top=3000.0, slope=0.7):
    """A sharp cone: height top - slope * horizontal distance from the centre cell's centre."""
    from scenes import X0, Y0, grid

    cx, cy = X0 + (n // 2 + 0.5) * cell, Y0 - (n // 2 + 0.5) * cell
    return grid(n, n, cell, lambda x, y: top - slope * np.hypot(x - cx, y - cy)), (cx, cy)


def test_ground_at_a_camera_under_a_summit_cell():
    from glmono.ground import ground_at_camera

    terrain, (cx, cy) = _summit()
    g = ground_at_camera(terrain, (cx, cy, 2992.0))
    assert g.surface == 3000.0 and g.above == -8.0 and g.under and g.doubtful
    # 3x3 centres: the summit and its diagonal neighbours 0.7 * 25 * sqrt(2) lower
    relief = 0.7 * 25.0 * np.sqrt(2)
    assert abs(g.relief - relief) < 1e-9 and abs(g.uncertainty - relief / 2) < 1e-9
    # the centres above 2992 m: only the summit's (neighbours are 17.5 m lower): the patch
    # is one centre, at distance 0, plus half a cell
    assert abs(g.clearance - 12.5) < 1e-9
    text = g.warning()
    assert "8.0 m under" in text and "24.7 m of relief" in text
    # a camera 40 m under: the centres above it reach 40/0.7 = 57 m out (2 cells)
    deep = ground_at_camera(terrain, (cx, cy, 2960.0))
    assert abs(deep.clearance - (np.hypot(50.0, 25.0) + 12.5)) < 1e-9
    # 100 m under: the patch is searched 2 cells around (its own ground), not farther
    assert abs(ground_at_camera(terrain, (cx, cy, 2900.0)).clearance
               - (np.hypot(50.0, 50.0) + 12.5)) < 1e-9
    # above by less than the uncertainty: doubtful, but nothing stands above it
    near = ground_at_camera(terrain, (cx, cy, 3005.0))
    assert not near.under and near.doubtful and near.clearance == 0.0
    assert "only 5.0 m above" in near.warning()
    # well above: no warning; off the DEM: NaN, no warning
    assert ground_at_camera(terrain, (cx, cy, 3020.0)).warning() is None
    off = ground_at_camera(terrain, (cx + 5000.0, cy, 2000.0))
    assert not off.on_dem and off.warning() is None and off.clearance == 0.0


def test_sampler_ground_equals_the_whole_terrain(tmp_path):
    terrain, (cx, cy) = _summit()
    path = tmp_path / "summit.tif"
    with rasterio.open(path, "w", driver="GTiff", width=41, height=41, count=1,
                       dtype="float64", crs=UTM32.to_wkt(),
                       transform=from_origin(terrain.x0, terrain.y0, 25.0, 25.0)) as dst:
        dst.write(terrain.heights, 1)
    from glmono.ground import ground_at_camera

    for z in (2960.0, 2992.0, 3005.0):
        assert DemSampler(path).ground_at_camera((cx + 3.0, cy - 7.0, z)) == \
            ground_at_camera(terrain, (cx + 3.0, cy - 7.0, z))


def _write(path, heights, x0=419000.0, y0=6719000.0, cell=25.0, nodata=None):
    rows, cols = heights.shape
    with rasterio.open(path, "w", driver="GTiff", width=cols, height=rows, count=1,
                       dtype="float32", crs=UTM32.to_wkt(), nodata=nodata,
                       transform=from_origin(x0, y0, cell, cell)) as dst:
        dst.write(heights.astype(np.float32), 1)


def _mountains_in_zeros(n=120, pad=20):
    """Terrain of 2000-4150 m inside a frame of exact zeros (a photochrom's DEM)."""
    y, x = np.mgrid[0:n, 0:n] / n
    z = 2000 + 2150 * (0.5 + 0.5 * np.sin(7 * x) * np.cos(5 * y))
    z[:pad] = z[-pad:] = 0.0
    z[:, :pad] = z[:, -pad:] = 0.0
    return z


def test_a_constant_impossible_value_on_the_edges_is_named(tmp_path, caplog):
    import glmono.dem as dem_mod

    z = _mountains_in_zeros()
    path = tmp_path / "zeros.tif"
    _write(path, z)
    dem_mod._suspects_warned.clear()
    with caplog.at_level("WARNING", logger="glmono"):
        t = load_dem(path)
    n = int((z == 0).sum())
    lines = [r.getMessage() for r in caplog.records if "declares no nodata" in r.getMessage()]
    assert len(lines) == 1
    assert f"{n:,} cells hold exactly 0 " in lines[0] and "--dem-nodata 0" in lines[0]
    assert np.count_nonzero(t.heights == 0) == n  # still heights: only a warning
    # declared: holes, and no warning
    caplog.clear()
    with caplog.at_level("WARNING", logger="glmono"):
        t = load_dem(path, nodata=0)
        s = DemSampler(path, nodata=0)
    assert not [r for r in caplog.records if "declares no nodata" in r.getMessage()]
    assert np.isnan(t.heights).sum() == n and np.nanmin(t.heights) >= 2000
    x0 = 419000.0 + 5 * 25.0
    assert np.isnan(s.height_at(np.array([x0]), np.array([6719000.0 - 5 * 25.0])))[0]
    # a declared value is honoured by the level-of-detail reader too
    lod = load_dem(path, nodata=0, lod_factor=2)
    assert np.nanmin(lod.heights) >= 2000


def test_plausible_flat_areas_are_not_suspect():
    from glmono.dem import suspect_nodata

    y, x = np.mgrid[0:100, 0:100] / 100
    coast = 2 + 300 * (x - 0.3)  # the sea at 0 m along one edge, land rising from it
    coast[:, :30] = 0.0
    lake = 1000 + 500 * x * y
    lake[40:60, 40:60] = 1200.0  # a lake inside the range
    assert suspect_nodata(coast) is None and suspect_nodata(lake) is None
    assert suspect_nodata(_mountains_in_zeros())[:2] == (0.0, 120 * 120 - 80 * 80)
    nine = _mountains_in_zeros()
    nine[nine == 0] = -9999.0
    assert suspect_nodata(nine)[0] == -9999.0
