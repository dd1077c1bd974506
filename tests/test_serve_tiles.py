"""A 300 MP grayscale scan stays responsive: every tile request well under a second.

The scan (20000 x 15000, uint8, 256 px tiled TIFF) is written strip by strip with numpy;
the pyramid is built once (timed separately), then random tiles at every level are
requested through the HTTP API. Timings go to tests/artifacts/serve/tile_timing.json.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="glmono serve needs fastapi (pip install glmono[serve])")
pytest.importorskip("httpx", reason="FastAPI's TestClient needs httpx")

from serve_helpers import ARTIFACTS, app_client  # noqa: E402

W, H = 20000, 15000
BOUND_S = 1.0  # generous; the target is 0.2 s


def write_scan(path):
    import rasterio
    from rasterio.windows import Window

    profile = dict(driver="GTiff", width=W, height=H, count=1, dtype="uint8", tiled=True,
                   blockxsize=256, blockysize=256)
    x9 = np.arange(W, dtype=np.uint32)[None, :] // 9
    with rasterio.open(path, "w", **profile) as dst:
        for r0 in range(0, H, 2048):
            # pixel (row, x) = ((x // 9 + row // 7) * 37) % 251: the rows of one row // 7
            # are equal, so each distinct row is computed once and repeated
            bands, which = np.unique(np.arange(r0, min(H, r0 + 2048)) // 7,
                                     return_inverse=True)
            rows = ((x9 + bands[:, None].astype(np.uint32)) * 37 % 251).astype(np.uint8)
            block = rows[which]
            dst.write(block[None], window=Window(0, r0, W, len(block)))


@pytest.mark.slow
def test_300mp_scan_tiles_are_fast(tmp_path):
    import warnings

    from rasterio.errors import NotGeoreferencedWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        write_scan(tmp_path / "scan.tif")
    (tmp_path / "project.json").write_text(json.dumps({"photo": "scan.tif"}))
    with app_client(tmp_path) as c:
        t0 = time.perf_counter()
        info = c.get("/api/photo/info").json()  # builds the pyramid (once per scan)
        build = time.perf_counter() - t0
        assert (info["width"], info["height"], info["bands"]) == (W, H, 1)
        assert info["levels"] == 8
        rng = np.random.default_rng(1)
        times = []
        for i in range(160):
            z = i % info["levels"]
            nx = math.ceil(math.ceil(W / 2 ** z) / 256)
            ny = math.ceil(math.ceil(H / 2 ** z) / 256)
            url = f"/api/photo/tiles/{z}/{rng.integers(nx)}/{rng.integers(ny)}.jpg"
            t = time.perf_counter()
            r = c.get(url)
            times.append(time.perf_counter() - t)
            assert r.status_code == 200 and r.content[:2] == b"\xff\xd8"
    # the scan itself is level 0: never copied
    assert not any(p.name == "level0.tif" for p in (tmp_path / ".glmono-cache").rglob("*"))
    stats = {"pixels": W * H, "pyramid_build_s": round(build, 3),
             "tiles": len(times), "median_ms": round(1e3 * float(np.median(times)), 2),
             "p95_ms": round(1e3 * float(np.percentile(times, 95)), 2),
             "max_ms": round(1e3 * max(times), 2)}
    (ARTIFACTS / "serve").mkdir(parents=True, exist_ok=True)
    (ARTIFACTS / "serve" / "tile_timing.json").write_text(json.dumps(stats, indent=2))
    print(stats)
    assert max(times) < BOUND_S, stats
