"""DemSampler (heights at scattered points from small windows) against Terrain.height_at."""

import numpy as np
import rasterio
from rasterio.transform import from_origin
from scenes import UTM32, hills

from glmono.terrain import DemSampler, load_dem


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
