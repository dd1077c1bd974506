"""Shared test fixtures and helpers.

* the real Finse data (``../shared/data/finse``, never copied into the repository): its
  paths, :func:`need_finse` / the ``finse`` fixture, which skip with the reason when the
  data is absent, and ``finse_calibration`` / ``finse_camera``: the one Finse camera, made
  by glmono.calibrate from the data's GCPs and DSM;
* :func:`run_cli` (the CLI runner) and :func:`assert_clean_failure`, the strictest form of
  "a bad input fails cleanly";
* :func:`write_dem`, a Terrain as a GeoTIFF, and :func:`copy_without_crs`;
* a GL error check after every test that used this thread's GL context.

Test modules import the helpers (``from conftest import run_cli``); fixtures are found by
pytest.
"""

from __future__ import annotations

from pathlib import Path

import pytest

FINSE = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "finse"
FINSE_DSM = FINSE / "time_lapse_finse_DSM_midfilled.tif"
FINSE_GCPS = FINSE / "GCPs_pointagev4.csv"
FINSE_PHOTO = FINSE / "2019-05-24_12-00_ori.jpg"
#: the Finse DSM carries no CRS; it is UTM 32N (the data's README)
FINSE_CRS = "EPSG:32632"
FINSE_SIZE = (1920, 1080)


def need_finse(*paths) -> Path:
    """Skip the calling test unless the Finse data (and ``paths`` in it) exist."""
    for p in (FINSE, *paths):
        if not Path(p).exists():
            pytest.skip(f"Finse data not found: {p} (../shared/data/finse)")
    return FINSE


@pytest.fixture(scope="session")
def finse() -> Path:
    """The Finse data folder (the test is skipped when it is absent)."""
    return need_finse(FINSE_DSM, FINSE_GCPS, FINSE_PHOTO)


@pytest.fixture(scope="session")
def finse_calibration(finse):
    """glmono's calibration of the Finse webcam: its 42 use=1 GCPs, heights and the
    under-terrain check from the DSM, default free parameters, no initial values (the
    workflow every front end runs; README: fit RMSE 3.62 px)."""
    from glmono.workflow import calibrate_from_files

    return calibrate_from_files(FINSE_GCPS, size=FINSE_SIZE, dem=FINSE_DSM,
                                dem_crs=FINSE_CRS, loo=False, ground_checks=False).result


@pytest.fixture(scope="session")
def finse_camera(finse_calibration):
    """The calibrated Finse camera (EPSG:32632, with its calibration record)."""
    return finse_calibration.camera


def run_cli(*args, input=None):
    """Run ``glmono ARGS`` in this process (click's CliRunner); the Result."""
    from click.testing import CliRunner

    from glmono.cli.main import cli

    return CliRunner().invoke(cli, [str(a) for a in args], input=input)


def cli_ok(*args):
    """``glmono ARGS -q``, asserting that it succeeded; the Result."""
    r = run_cli(*args, "-q")
    assert r.exit_code == 0, r.output
    return r


def assert_clean_failure(result, out_path=None, *words):
    """A bad input failed cleanly: exit code != 0, no traceback, exactly ONE line that is
    not a warning, starting with "Error: " and holding each of ``words``; neither the
    output ``out_path`` nor a temporary file of it left behind."""
    assert result.exit_code != 0, result.output
    text = result.output.strip()
    assert "Traceback" not in text, text
    lines = [x for x in text.splitlines() if x.strip() and not x.startswith("Warning: ")]
    assert len(lines) == 1, text
    assert lines[0].startswith("Error: "), text
    for w in words:
        assert w in lines[0], lines[0]
    if out_path is not None:
        out_path = Path(out_path)
        assert not out_path.exists()
        assert not list(out_path.parent.glob(f".{out_path.stem}.tmp-*"))


def write_dem(path, terrain, crs=True, nodata=None, dtype="float32"):
    """``terrain`` as a GeoTIFF in UTM 32N (the synthetic scenes' CRS; no CRS with
    crs=False, another with crs="EPSG:3413"); NaN cells as ``nodata`` when given."""
    import numpy as np
    import rasterio
    from pyproj import CRS
    from rasterio.transform import from_origin

    rows, cols = terrain.shape
    profile = dict(driver="GTiff", width=cols, height=rows, count=1, dtype=dtype,
                   transform=from_origin(terrain.x0, terrain.y0, terrain.dx, terrain.dy))
    if crs:
        profile["crs"] = CRS.from_user_input(32632 if crs is True else crs).to_wkt()
    heights = terrain.heights
    if nodata is not None:
        profile["nodata"] = nodata
        heights = np.where(np.isfinite(heights), heights, nodata)
    with rasterio.open(path, "w", **profile) as dst:
        dst.write(heights.astype(dtype), 1)


def copy_without_crs(src, dst) -> Path:
    """A copy of the raster ``src`` at ``dst`` with the same grid and data but no CRS (as
    the Finse DSM comes); returns dst."""
    import rasterio

    with rasterio.open(src) as f:
        profile, data = f.profile, f.read()
    profile.update(crs=None)
    with rasterio.open(dst, "w", **profile) as f:
        f.write(data)
    return Path(dst)


@pytest.fixture(autouse=True)
def gl_error_check():
    """After each test: this thread's GL context (if one was made) holds no GL error."""
    yield
    from glmono.gl.context import current_context

    ctx = current_context()
    if ctx is not None:
        assert ctx.error == "GL_NO_ERROR", f"the test left a GL error: {ctx.error}"
