"""Label image → map polygons: the map-grid way (glmono.labels) against the pixel-level way.

Two ways to turn classes painted on the photo into map polygons:

* grid (what glmono does): the label image is mapped onto a map grid by nearest sampling
  through the orthophoto engine (each cell's DEM point projected into the photo, kept
  when seen) and vectorised there with rasterio.features.shapes;
* pixel: the label image is vectorised in photo space (pixel outlines, shapes) and each
  outline monoplotted through the LUT with glmono.monoplot.monoplot (exact vertices; the
  pieces across depth edges split as for drawn polygons).

Both are compared with the drawn polygons monoplotted exactly (the verified vector path)
on the ridge scene of the tests (a ridge hiding a gully, a far slope behind it, 5 m DEM):
per-class planimetric area, area where two classes overlap, invalid polygons, and the
seen ground of the drawn polygons that no class covers (gaps) or that two cover.
Run: python benchmarks/bench_labels.py (about a minute on a 2-core machine).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import shapely
from affine import Affine
from rasterio.features import rasterize, shapes

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from vector_scenes import ridge, ridge_camera  # noqa: E402

from glmono.area import areas  # noqa: E402
from glmono.labels import LabelClass, LabelImage, label_map, label_polygons  # noqa: E402
from glmono.lookup import compute_lut  # noqa: E402
from glmono.monoplot import monoplot  # noqa: E402

PHOTO = Affine(1, 0, -0.5, 0, 1, -0.5)  # pixel (col, row) has its centre at (col, row)


def drawn_polygons():
    """Three classes tiling most of the photo, across the ridge and the far slope."""
    return [shapely.Polygon([(40, 60), (180, 50), (170, 200), (30, 210)]),
            shapely.Polygon([(180, 50), (320, 70), (330, 215), (170, 200)]),
            shapely.Polygon([(30, 210), (170, 200), (330, 215), (335, 238), (25, 238)])]


def pixel_way(cam, terrain, lab, n, lut):
    out = []
    for k in range(1, n + 1):
        parts = [shapely.geometry.shape(g) for g, _ in
                 shapes(lab, mask=lab == k, transform=PHOTO)]
        res = monoplot(cam, terrain, parts, lut=lut)
        good = [g for g in res.geometry if g is not None]
        out.append(shapely.force_2d(shapely.union_all(shapely.make_valid(
            np.array(good, dtype=object)))) if good else shapely.Polygon())
    return out


def stats(name, geoms, ref_area, ref_union, seconds, invalid):
    n = len(geoms)
    plan = np.array([g.area for g in geoms])
    over = sum(shapely.intersection(geoms[i], geoms[j]).area
               for i in range(n) for j in range(i + 1, n))
    union = shapely.union_all(np.array(geoms, dtype=object))
    gap = shapely.difference(ref_union, union).area
    err = 100 * (plan / ref_area - 1)
    print(f"{name:6s} {seconds:6.2f} s  area error per class "
          f"{' '.join(f'{e:+5.2f}%' for e in err)}  overlaps {over:8.1f} m2 "
          f"({100 * over / plan.sum():.2f} %)  gaps {gap:8.1f} m2  invalid {invalid}")


def main():
    terrain, cam = ridge(), ridge_camera()
    W, H = cam.image_size
    polys = drawn_polygons()
    lab = rasterize([(p, k + 1) for k, p in enumerate(polys)], out_shape=(H, W),
                    transform=PHOTO, dtype="uint8")
    lut = compute_lut(cam, terrain)
    ref = monoplot(cam, terrain, polys, lut=lut).geometry
    ref_area = areas(terrain, ref).planimetric
    ref_union = shapely.union_all(shapely.force_2d(ref))
    print(f"ridge scene, {W}x{H} photo, 5 m DEM; reference: the drawn polygons "
          f"monoplotted ({', '.join(f'{a:.0f}' for a in ref_area)} m2)")
    t = time.perf_counter()
    px = pixel_way(cam, terrain, lab, 3, lut)
    stats("pixel", px, ref_area, ref_union, time.perf_counter() - t,
          int((~shapely.is_valid(np.array(px, dtype=object))).sum()))
    li = LabelImage(lab, tuple(LabelClass(k + 1) for k in range(3)), "index")
    for res, exact in ((5.0, False), (5.0, True), (2.0, True), (1.0, True)):
        t = time.perf_counter()
        layer = label_polygons(label_map(cam, terrain, li, res=res, exact=exact), terrain)
        g = [shapely.force_2d(x) for x in layer.geometry]
        stats(f"grid {res:g}{' x' if exact else ''}", g, ref_area, ref_union,
              time.perf_counter() - t,
              int((~shapely.is_valid(layer.geometry)).sum()))


if __name__ == "__main__":
    main()
