"""Planimetric and surface areas against analytic planes."""

import math

import numpy as np
import pytest
import rasterio
import shapely
from rasterio.transform import from_origin
from scenes import UTM32, X0, Y0, grid

from glmono.area import areas, mask_geometry, surface_area


@pytest.mark.parametrize("slope_deg", [0.0, 20.0, 45.0])
def test_tilted_plane_ratio_is_one_over_cos(slope_deg):
    g = math.tan(math.radians(slope_deg))
    terrain = grid(100, 100, 5.0, lambda x, y: 0.6 * g * (x - X0) + 0.8 * g * (y - Y0))
    poly = shapely.Polygon([(X0 + 40.3, Y0 - 60.1), (X0 + 300.7, Y0 - 80.9),
                            (X0 + 260.2, Y0 - 410.4), (X0 + 70.5, Y0 - 300.3)]).buffer(12.3)
    plan, surf, off = surface_area(terrain, poly)
    assert abs(plan - poly.area) < 1e-9 * plan and off < 1e-6
    assert abs(surf / plan - 1.0 / math.cos(math.radians(slope_deg))) < 1e-3 / math.cos(
        math.radians(slope_deg))


def test_classes_mask_and_percentages(tmp_path):
    terrain = grid(100, 100, 5.0, lambda x, y: 0.5 * (x - X0))  # ratio sqrt(1.25)
    a = shapely.box(X0 + 50, Y0 - 250, X0 + 150, Y0 - 150)
    b = shapely.box(X0 + 250, Y0 - 250, X0 + 300, Y0 - 150)
    a2 = shapely.box(X0 + 100, Y0 - 250, X0 + 200, Y0 - 150)  # overlaps a: dissolved
    # viewshed: the west half (x < X0 + 125) seen
    seen = np.zeros((100, 100), dtype="uint8")
    seen[:, :25] = 1
    path = tmp_path / "vs.tif"
    with rasterio.open(path, "w", driver="GTiff", width=100, height=100, count=1,
                       dtype="uint8", crs=UTM32.to_wkt(), nodata=255,
                       transform=from_origin(X0, Y0, 5.0, 5.0)) as dst:
        dst.write(seen, 1)
    mask = mask_geometry(path, UTM32)
    t = areas(terrain, [a, b, a2], mask=mask, keys=np.array(["veg", "rock", "veg"]))
    assert t.keys == ["rock", "veg"]
    np.testing.assert_allclose(t.planimetric, [5000.0, 15000.0], rtol=1e-9)
    np.testing.assert_allclose(t.surface / t.planimetric, math.sqrt(1.25), rtol=1e-3)
    np.testing.assert_allclose(t.masked_planimetric, [0.0, 7500.0], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(t.percent_planimetric, [0.0, 100.0])
    out = tmp_path / "t.csv"
    t.to_csv(out)
    rows = out.read_text().splitlines()
    assert rows[0].startswith("id,planimetric_m2,surface_m2") and len(rows) == 3
    assert "veg" in t.format()
