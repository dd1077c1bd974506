"""Regenerate the plugin's .qml styles with PyQGIS (run with QGIS's Python, /usr/bin/python3).

    QT_QPA_PLATFORM=offscreen /usr/bin/python3 qgis_plugin/make_styles.py

Writes qgis_plugin/glmono/styles/{viewshed,error,ortho_quality}.qml. The ramps' ranges
are placeholders: the plugin fits them to each output's 2nd-98th percentile on loading.
"""

import os
import sys
import tempfile

import numpy as np  # Debian's python3-numpy comes with python3-qgis's GDAL bindings
from osgeo import gdal
from qgis.core import (
    QgsApplication,
    QgsBasicNumericFormat,
    QgsColorRampLegendNodeSettings,
    QgsColorRampShader,
    QgsPalettedRasterRenderer,
    QgsRasterLayer,
    QgsRasterShader,
    QgsSingleBandPseudoColorRenderer,
    QgsStyle,
)
from qgis.PyQt.QtGui import QColor

HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "glmono", "styles")


def scratch_raster(folder, name, bands, dtype=gdal.GDT_Float32):
    path = os.path.join(folder, name)
    ds = gdal.GetDriverByName("GTiff").Create(path, 8, 8, bands, dtype)
    ds.SetGeoTransform((0, 1, 0, 8, 0, -1))
    for b in range(1, bands + 1):
        ds.GetRasterBand(b).WriteArray(np.arange(64, dtype=float).reshape(8, 8))
    ds = None
    return QgsRasterLayer(path, name)


def pseudocolor(layer, band, ramp_name, suffix, lo, hi):
    ramp = QgsStyle.defaultStyle().colorRamp(ramp_name)
    fn = QgsColorRampShader(lo, hi, ramp, QgsColorRampShader.Interpolated,
                            QgsColorRampShader.Continuous)
    fn.classifyColorRamp(5, band, input=layer.dataProvider())
    fn.setLabelPrecision(2)
    legend = QgsColorRampLegendNodeSettings()
    legend.setSuffix(suffix)
    fmt = QgsBasicNumericFormat()
    fmt.setNumberDecimalPlaces(2)
    legend.setNumericFormat(fmt)
    fn.setLegendSettings(legend)
    shader = QgsRasterShader(lo, hi)
    shader.setRasterShaderFunction(fn)
    r = QgsSingleBandPseudoColorRenderer(layer.dataProvider(), band, shader)
    r.setClassificationMin(lo)
    r.setClassificationMax(hi)
    layer.setRenderer(r)


def main():
    app = QgsApplication([], False)
    app.initQgis()
    os.makedirs(HERE, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        vs = scratch_raster(tmp, "viewshed.tif", 1, gdal.GDT_Byte)
        classes = [QgsPalettedRasterRenderer.Class(0, QColor(90, 90, 90, 150), "not seen"),
                   QgsPalettedRasterRenderer.Class(1, QColor(255, 176, 0, 210), "seen"),
                   QgsPalettedRasterRenderer.Class(255, QColor(200, 40, 40, 70),
                                                   "no DEM (nodata)")]
        vs.setRenderer(QgsPalettedRasterRenderer(vs.dataProvider(), 1, classes))
        # show 255 as its class instead of hiding it as the file's nodata
        vs.dataProvider().setUseSourceNoDataValue(1, False)
        err = scratch_raster(tmp, "error.tif", 6)
        pseudocolor(err, 1, "Viridis", " m", 0.0, 20.0)  # band 1 = sigma_h
        qual = scratch_raster(tmp, "quality.tif", 3)
        pseudocolor(qual, 3, "Magma", " m", 0.0, 10.0)  # band 3 = pixel_ground_size_m
        for layer, name in ((vs, "viewshed"), (err, "error"), (qual, "ortho_quality")):
            path = os.path.join(HERE, name + ".qml")
            msg, ok = layer.saveNamedStyle(path)
            if not ok:
                sys.exit(f"{path}: {msg}")
            print("wrote", path)
    app.exitQgis()


if __name__ == "__main__":
    main()
