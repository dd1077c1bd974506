"""Viewsheds against an exact (Embree) visibility test of every cell centre."""

from __future__ import annotations

import numpy as np
from ortho_truth import camera, exact_visibility, ridge_valley

from glmono.viewshed import NODATA, viewshed


def test_viewshed_matches_exact_cell_centre_visibility():
    ter, cam = ridge_valley(), camera()
    h = ter.heights.copy()
    h[5:9, 20:30] = np.nan          # a hole: no DEM there
    from glmono.terrain import Terrain

    ter = Terrain(h, ter.x0, ter.y0, ter.dx, ter.dy, ter.crs, "holey")
    vs = viewshed(cam, ter)
    assert vs.dtype == np.uint8 and vs.shape == ter.shape
    assert np.all(vs[5:9, 20:30] == NODATA)
    xs, ys = ter.cell_centres()
    X, Y = np.meshgrid(xs, ys)
    pts = np.column_stack([X.ravel(), Y.ravel(), h.ravel()])
    truth = exact_visibility(cam, ter, pts, ter.dx).reshape(h.shape)
    valid = np.isfinite(h)
    agree = ((vs == 1) == truth)[valid].mean()
    assert truth.sum() > 2000 and (~truth[valid]).sum() > 2000
    assert agree >= 0.99, agree
