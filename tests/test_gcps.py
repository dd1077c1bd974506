"""GCP tables: CSV/GeoJSON reading, column mapping, CRS transform, DEM heights, checks."""

import json

import numpy as np
import pytest
from conftest import FINSE_GCPS, need_finse

from glmono.errors import GcpError, GlmonoError
from glmono.gcps import (
    GcpTable,
    check_geometry,
    check_in_frame,
    fill_heights,
    read_gcps,
    transform_gcps,
)


def write(tmp_path, text, name="gcps.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_plain_csv_with_optional_columns(tmp_path):
    p = write(tmp_path, "id,u,v,x,y,z,use,sigma_px\na,1,2,10,20,30,1,0.5\n"
                        "b,3,4,11,21,31,0,\n")
    t = read_gcps(p)
    assert list(t.ids) == ["a", "b"]
    np.testing.assert_array_equal(t.uv, [[1, 2], [3, 4]])
    np.testing.assert_array_equal(t.xyz, [[10, 20, 30], [11, 21, 31]])
    np.testing.assert_array_equal(t.use, [True, False])
    np.testing.assert_array_equal(t.sigma_px, [0.5, 1.0])  # empty sigma -> 1 px


def test_column_mapping_and_missing_z(tmp_path):
    p = write(tmp_path, "name;col;row;E;N\nq1;5;6;100;200\n")
    t = read_gcps(p, "name=id,col=u,row=v,E=x,N=y")
    assert t.ids[0] == "q1" and np.isnan(t.xyz[0, 2])


def test_finse_naming_is_detected():
    need_finse(FINSE_GCPS)
    t = read_gcps(FINSE_GCPS)
    assert len(t) == 45 and t.n_used == 42
    assert set(t.ids[~t.use]) == {"p11", "p17", "s28"}
    np.testing.assert_allclose(t.uv[0], [832, 383])
    np.testing.assert_allclose(t.xyz[0], [419343.856947135, 6718533.90130455, 1210.88])


def test_geojson_points(tmp_path):
    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [10, 20, 30]},
         "properties": {"id": "a", "u": 1, "v": 2}},
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [11, 21]},
         "properties": {"id": "b", "u": 3, "v": 4, "use": 0}}]}
    t = read_gcps(write(tmp_path, json.dumps(doc), "g.geojson"))
    np.testing.assert_array_equal(t.xyz[0], [10, 20, 30])
    assert np.isnan(t.xyz[1, 2]) and list(t.use) == [True, False]


@pytest.mark.parametrize("text, words", [
    ("id,u,v,x,y\n", ["no GCP rows"]),
    ("id,u,x,y,z\na,1,2,3,4\n", ["missing column", "v"]),
    ("id,u,v,x,y,z\na,1,2,3,4,5\nb,1,zz,3,4,5\n", ["row 3", "'v'", "'zz'"]),
    ("id,u,v,x,y,z\na,1,2,3,4,5\na,2,3,4,5,6\n", ["duplicate", "a"]),
    ("id,u,v,x,y,z,use\na,1,2,3,4,5,2\n", ["use must be 1 or 0"]),
    ("id,u,v,x,y,z,sigma_px\na,1,2,3,4,5,-1\n", ["sigma_px must be positive"]),
    ("id,u,v,x,y,z,patch_px\na,1,2,3,4,5,-8\n", ["patch_px must be 0", "a"]),
])
def test_bad_tables_name_the_file_and_the_problem(tmp_path, text, words):
    p = write(tmp_path, text)
    with pytest.raises(GcpError) as exc:
        read_gcps(p)
    msg = str(exc.value)
    assert msg.startswith(str(p)) and "\n" not in msg
    for w in words:
        assert w in msg
    assert isinstance(exc.value, GlmonoError) and isinstance(exc.value, ValueError)


def test_missing_file_and_bad_mapping(tmp_path):
    with pytest.raises(GcpError, match="not found"):
        read_gcps(tmp_path / "nope.csv")
    p = write(tmp_path, "id,u,v,x,y,z\na,1,2,3,4,5\n")
    with pytest.raises(GcpError, match="unknown field"):
        read_gcps(p, "u=colour")
    with pytest.raises(GcpError, match="not in the header"):
        read_gcps(p, "pix=u")


def test_frame_and_geometry_checks():
    uv = np.array([[0, 0], [100, 0], [0, 80], [100, 80.0]])
    xyz = np.array([[0, 0, 0], [10, 0, 1], [0, 10, 2], [10, 10, 0.0]])
    t = GcpTable.from_arrays(uv, xyz)
    check_in_frame(t, (101, 81))  # u = 100 <= W - 0.5
    with pytest.raises(GcpError, match=r"outside the 100x80 image frame: 2 \(100, 0\)"):
        check_in_frame(t, (100, 80))
    check_geometry(t, 7)
    with pytest.raises(GcpError, match="need at least 5 GCPs"):
        check_geometry(t, 9)
    line = GcpTable.from_arrays(uv * [1, 0] + [0, 5], xyz)
    with pytest.raises(GcpError, match="one line in the image"):
        check_geometry(line, 6)
    wline = GcpTable.from_arrays(uv, xyz * [1, 0, 0])
    with pytest.raises(GcpError, match="one line in the world"):
        check_geometry(wline, 6)


def test_crs_transform_round_trip():
    t = GcpTable.from_arrays([[1, 2]], [[7.72, 60.6, 1200.0]])  # lon, lat
    utm = transform_gcps(t, "EPSG:4326", "EPSG:32632")
    assert 400000 < utm.xyz[0, 0] < 500000 and 6.7e6 < utm.xyz[0, 1] < 6.8e6
    assert utm.xyz[0, 2] == 1200.0
    back = transform_gcps(utm, "EPSG:32632", "EPSG:4326")
    np.testing.assert_allclose(back.xyz[0, :2], [7.72, 60.6], atol=1e-9)
    with pytest.raises(GcpError, match="unknown CRS"):
        transform_gcps(t, "EPSG:999999", "EPSG:32632")


def test_heights_from_a_dem():
    from glmono.terrain import Terrain

    heights = np.add.outer(np.arange(5.0), np.arange(6.0)) + 100.0  # rows south
    ter = Terrain(heights, 0.0, 50.0, 10.0, 10.0, None, "dem")
    t = GcpTable.from_arrays([[1, 2], [3, 4]], [[15.0, 45.0, np.nan], [20, 30, 7.0]])
    filled = fill_heights(t, ter)
    assert filled.xyz[0, 2] == pytest.approx(ter.height_at(15.0, 45.0))
    assert filled.xyz[1, 2] == 7.0  # given heights are kept
    with pytest.raises(GcpError, match="off the DEM"):
        fill_heights(GcpTable.from_arrays([[1, 2]], [[-100, 0, np.nan]]), ter)
    with pytest.raises(GcpError, match="give a DEM") as err:
        fill_heights(t, None)
    assert err.value.input == "dem"


def test_relief_matches_count_one_per_patch_cell(tmp_path):
    """Relief matches (patch_px > 0) share their patch's pixels within a cell of its side:
    one per cell counts; point measurements (patch_px 0) always count."""
    from glmono.gcps import independent_rows

    uv = [[10, 10], [50, 40], [70, 10], [130, 10], [10, 200], [20, 20]]
    xyz = np.arange(18, dtype=float).reshape(6, 3)
    t = GcpTable.from_arrays(uv, xyz, patch_px=[64, 64, 64, 64, 0, 0])
    # 64 px cells: rows 0 and 1 share cell (0, 0); 2 is in (1, 0), 3 in (2, 0)
    assert list(independent_rows(t)) == [True, False, True, True, True, True]
    unused = t.with_use([False, True, True, True, True, True])
    assert list(independent_rows(unused)) == [False, True, True, True, True, True]
    assert GcpTable.from_arrays(uv, xyz, patch_px=np.zeros(6)).patch_px is None
    assert list(independent_rows(GcpTable.from_arrays(uv, xyz))) == [True] * 6
    p = write(tmp_path, "id,u,v,x,y,z,patch_px\na,1,2,3,4,5,48\nb,9,2,3,4,6,\n")
    np.testing.assert_array_equal(read_gcps(p).patches, [48.0, 0.0])
    np.testing.assert_array_equal(read_gcps(p).subset([1, 0]).patches, [0.0, 48.0])
