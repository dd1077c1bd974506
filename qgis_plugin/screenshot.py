"""The README's QGIS screenshot: QGIS with the glmono plugin under Xvfb, the toolbox
filtered to glmono, the demo's styled viewshed on the map and the glmono:ortho dialog.

    glmono demo /tmp/demo && glmono qgis-plugin install --profile /tmp/q/profiles/default
    GLMONO_SHOT="/tmp/demo examples/images/qgis_ortho_dialog.png" \
    QGIS_CUSTOM_CONFIG_PATH=/tmp/q xvfb-run -a -s "-screen 0 1440x900x24" \
        qgis --nologo --noversioncheck --code qgis_plugin/screenshot.py

(QGIS runs this file with --code once its window is up; it saves the PNG and quits.)
"""

import os

import processing
from glmono.algorithm import apply_style
from qgis.core import QgsProject, QgsRasterLayer, QgsRectangle
from qgis.PyQt.QtCore import Qt, QTimer
from qgis.PyQt.QtWidgets import QApplication, QDockWidget
from qgis.utils import iface, plugins

import glmono  # the plugin (QGIS imports it as glmono)

scene, png = os.environ["GLMONO_SHOT"].split()
window = iface.mainWindow()
window.setGeometry(0, 0, 1440, 900)
for dock in window.findChildren(QDockWidget):
    if dock.objectName() == "Browser":
        dock.hide()
dem = iface.addRasterLayer(os.path.join(scene, "dem.tif"), "dem")
viewshed = QgsRasterLayer(os.path.join(scene, "viewshed.tif"), "viewshed")
apply_style(viewshed, os.path.join(os.path.dirname(glmono.__file__), "styles", "viewshed.qml"))
QgsProject.instance().addMapLayer(viewshed)
photo = QgsRasterLayer(os.path.join(scene, "photo.jpg"), "photo")
QgsProject.instance().addMapLayer(photo, False)
QgsProject.instance().layerTreeRoot().findLayer(dem.id()).setExpanded(False)
toolbox = plugins["processing"].toolbox
window.addDockWidget(Qt.LeftDockWidgetArea, toolbox)
toolbox.setVisible(True)
toolbox.searchBox.setText("glmono")
dialog = processing.createAlgorithmDialog("glmono:ortho", {
    "PHOTO": photo, "CAMERA": os.path.join(scene, "camera.json"), "DEM": dem, "RES": 5.0,
    "OUTPUT": os.path.join(scene, "ortho.tif"),
    "QUALITY": os.path.join(scene, "ortho_quality.tif")})
dialog.setGeometry(720, 110, 710, 720)
dialog.show()


def zoom():
    """The DEM in the part of the map that the dialog leaves free."""
    canvas = iface.mapCanvas()
    canvas.setDestinationCrs(dem.crs())
    e = dem.extent()
    step = 1.2 * e.width() / 420  # metres per pixel: the DEM across 420 px
    x0, yc = e.xMinimum() - 15 * step, e.center().y()
    w, h = canvas.width() * step, canvas.height() * step
    canvas.setExtent(QgsRectangle(x0, yc - h / 2, x0 + w, yc + h / 2))
    canvas.refreshAllLayers()


def shoot():
    QApplication.primaryScreen().grabWindow(0).save(png)
    os._exit(0)  # the picture is saved; no need for QGIS's slow shutdown


QTimer.singleShot(2000, zoom)
QTimer.singleShot(9000, shoot)
