"""Run by QGIS's own Python (tests/test_qgis_plugin.py): glmono's algorithms through
``processing.run`` / ``runAndLoadResults`` with layer objects, in a headless QGIS.

    python3 tests/pyqgis_checks.py PLUGINS_DIR SCENE_DIR OUT_DIR

PLUGINS_DIR holds the installed plugin (glmono/); SCENE_DIR the demo scene with a
calibrated camera.json. Prints one JSON object of facts; the test asserts on them.
"""

import json
import os
import sys
import traceback


def main(plugins, scene, out):
    from qgis.core import (
        QgsApplication,
        QgsFeatureRequest,
        QgsProcessingContext,
        QgsProcessingException,
        QgsProcessingFeedback,
        QgsProject,
        QgsRasterLayer,
        QgsVectorLayer,
    )

    app = QgsApplication([], False)
    app.initQgis()
    sys.path[:0] = [plugins, os.path.join(QgsApplication.pkgDataPath(), "python", "plugins")]
    import processing
    from processing.core.Processing import Processing

    Processing.initialize()
    import glmono as plugin  # the QGIS plugin, not the library

    instance = plugin.classFactory(None)  # kept: QGIS holds no Python reference to it
    instance.initProcessing()
    facts = {"algorithms": sorted(a.id() for a in
                                  QgsApplication.processingRegistry().algorithms()
                                  if a.provider().id() == "glmono")}

    class Log(QgsProcessingFeedback):
        def __init__(self):
            super().__init__()
            self.lines = []

        def reportError(self, error, fatalError=False):  # noqa: N802, N803
            self.lines.append("ERROR " + error)

        def pushInfo(self, info):  # noqa: N802
            self.lines.append("INFO " + info)

        def pushWarning(self, warning):  # noqa: N802
            self.lines.append("WARNING " + warning)

        def pushCommandInfo(self, info):  # noqa: N802
            self.lines.append("COMMAND " + info)

        def pushConsoleInfo(self, info):  # noqa: N802
            self.lines.append("CONSOLE " + info)

    dem = QgsRasterLayer(os.path.join(scene, "dem.tif"), "dem")
    camera = os.path.join(scene, "camera.json")
    project = QgsProject.instance()

    def loaded(path):
        hits = [lay for lay in project.mapLayers().values()
                if os.path.abspath(lay.source()) == os.path.abspath(path)]
        return hits[0] if hits else None

    # 1. viewshed, a layer object as the DEM, loaded into the project with its style
    feedback = Log()
    vs_path = os.path.join(out, "viewshed.tif")
    res = processing.runAndLoadResults("glmono:viewshed", {
        "CAMERA": camera, "DEM": dem, "OUTPUT": vs_path}, feedback=feedback)
    layer = loaded(vs_path)
    r = layer.renderer()
    facts["viewshed"] = dict(
        result=res["OUTPUT"], crs=layer.crs().authid(), renderer=r.type(),
        classes=[[c.value, c.label] for c in r.classes()],
        use_source_nodata=layer.dataProvider().useSourceNoDataValue(1),
        progress=feedback.progress(), log=feedback.lines)

    # 2. error map on the DEM grid (the plugin's default): pseudocolour in metres
    feedback = Log()
    err_path = os.path.join(out, "error.tif")
    processing.runAndLoadResults("glmono:error", {
        "CAMERA": camera, "DEM": dem, "OUTPUT": err_path}, feedback=feedback)
    layer = loaded(err_path)
    r = layer.renderer()
    fn = r.shader().rasterShaderFunction()
    facts["error"] = dict(
        crs=layer.crs().authid(), renderer=r.type(), band=r.band(),
        minimum=r.classificationMin(), maximum=r.classificationMax(),
        ramp=[fn.minimumValue(), fn.maximumValue()],
        items=[[i.value, i.label] for i in fn.colorRampItemList()],
        suffix=fn.legendSettings().suffix(),
        legend=legend_labels(layer))

    # 2b. ortho with its quality raster: the quality style (pseudocolour, metres)
    quality_path = os.path.join(out, "quality.tif")
    processing.runAndLoadResults("glmono:ortho", {
        "PHOTO": QgsRasterLayer(os.path.join(scene, "photo.jpg"), "photo"), "CAMERA": camera,
        "DEM": dem, "RES": 20.0, "OUTPUT": os.path.join(out, "ortho.tif"),
        "QUALITY": quality_path}, feedback=Log())
    layer = loaded(quality_path)
    r = layer.renderer()
    facts["quality"] = dict(
        crs=layer.crs().authid(), renderer=r.type(), band=r.band(),
        minimum=r.classificationMin(), maximum=r.classificationMax(),
        suffix=r.shader().rasterShaderFunction().legendSettings().suffix(),
        ortho_crs=loaded(os.path.join(out, "ortho.tif")).crs().authid())

    # 2c. a model (the graphical modeller's object): calibrate, then the viewshed of the
    # camera it wrote
    facts["model"] = run_model(scene, dem, os.path.join(out, "model_viewshed.tif"))

    # 3. monoplot with a memory layer (exported to a GeoPackage for glmono)
    feedback = Log()
    drawn = QgsVectorLayer(os.path.join(scene, "drawn_on_photo.geojson"), "drawn", "ogr")
    memory = drawn.materialize(QgsFeatureRequest())
    mp_path = os.path.join(out, "monoplot.gpkg")
    processing.run("glmono:monoplot", {"CAMERA": camera, "VECTORS": memory, "DEM": dem,
                                       "OUTPUT": mp_path}, feedback=feedback)
    mapped = QgsVectorLayer(mp_path, "mapped", "ogr")
    facts["monoplot"] = dict(crs=mapped.crs().authid(), count=mapped.featureCount(),
                             source=memory.providerType(),
                             command=[s for s in feedback.lines if s.startswith("COMMAND")])

    # 3b. the glmono command set in Processing > Options > Providers > glmono is used
    from processing.core.ProcessingConfig import ProcessingConfig

    fake = os.path.join(out, "fake-glmono")
    with open(fake, "w") as fh:
        fh.write('#!/bin/sh\necho "Error: fake glmono ran $1" >&2\nexit 1\n')
    os.chmod(fake, 0o755)
    ProcessingConfig.setSettingValue("GLMONO_COMMAND", fake)
    try:
        processing.run("glmono:viewshed", {"CAMERA": camera, "DEM": dem,
                                           "OUTPUT": os.path.join(out, "v2.tif")})
        facts["setting"] = None
    except QgsProcessingException as exc:
        facts["setting"] = str(exc)
    ProcessingConfig.setSettingValue("GLMONO_COMMAND", "")

    # 4. a bad input: the photo (no CRS, no georeferencing) as the DEM
    feedback = Log()
    photo = QgsRasterLayer(os.path.join(scene, "photo.jpg"), "photo")
    bad = os.path.join(out, "bad.tif")
    try:
        processing.run("glmono:viewshed", {"CAMERA": camera, "DEM": photo, "OUTPUT": bad},
                       feedback=feedback, context=QgsProcessingContext())
        facts["bad"] = dict(raised=None)
    except QgsProcessingException as exc:
        facts["bad"] = dict(raised=str(exc), log=feedback.lines, exists=os.path.exists(bad))
    project.clear()
    instance.unload()  # the provider goes before QGIS does, as when QGIS quits
    Processing.deinitialize()
    print("FACTS " + json.dumps(facts), flush=True)
    return app


def run_model(scene, dem, out_path):
    """calibrate -> viewshed as a Processing model; returns what it wrote."""
    import processing
    from qgis.core import (
        QgsProcessingModelAlgorithm,
        QgsProcessingModelChildAlgorithm,
        QgsProcessingModelChildParameterSource,
        QgsProcessingModelOutput,
        QgsProcessingModelParameter,
        QgsProcessingParameterFile,
        QgsProcessingParameterRasterLayer,
    )

    src = QgsProcessingModelChildParameterSource
    model = QgsProcessingModelAlgorithm("calibrate_viewshed", "glmono")
    for param in (QgsProcessingParameterFile("gcps", "GCPs"),
                  QgsProcessingParameterRasterLayer("dem", "DEM"),
                  QgsProcessingParameterRasterLayer("photo", "Photo")):
        model.addModelParameter(param, QgsProcessingModelParameter(param.name()))
    cal = QgsProcessingModelChildAlgorithm("glmono:calibrate")
    cal.setChildId("cal")
    for name, source in (("GCPS", "gcps"), ("PHOTO", "photo"), ("DEM", "dem")):
        cal.addParameterSources(name, [src.fromModelParameter(source)])
    cal.addParameterSources("NO_LOO", [src.fromStaticValue(True)])
    model.addChildAlgorithm(cal)
    vs = QgsProcessingModelChildAlgorithm("glmono:viewshed")
    vs.setChildId("vs")
    vs.addParameterSources("CAMERA", [src.fromChildOutput("cal", "OUTPUT")])
    vs.addParameterSources("DEM", [src.fromModelParameter("dem")])
    output = QgsProcessingModelOutput("viewshed", "Viewshed")
    output.setChildId("vs")
    output.setChildOutputName("OUTPUT")
    vs.setModelOutputs({"viewshed": output})
    model.addChildAlgorithm(vs)
    res = processing.run(model, {"gcps": os.path.join(scene, "gcps.csv"), "dem": dem,
                                 "photo": os.path.join(scene, "photo.jpg"),
                                 "vs:viewshed": out_path})
    return dict(result=res.get("vs:viewshed"), children=sorted(model.childAlgorithms()))


def legend_labels(layer):
    """What the layer's legend shows: item texts, or a colour ramp's prefix and suffix."""
    from qgis.core import QgsColorRampLegendNode, QgsLayerTreeLayer

    nodes = layer.legend().createLayerTreeModelLegendNodes(QgsLayerTreeLayer(layer))
    out = []
    for n in nodes:
        if isinstance(n, QgsColorRampLegendNode):
            out.append(["ramp", n.settings().prefix(), n.settings().suffix()])
        else:
            out.append(["item", n.data(0)])
    return out


if __name__ == "__main__":
    try:
        qgis_app = main(*sys.argv[1:4])
    except Exception:
        traceback.print_exc()
        sys.exit(3)
    qgis_app.exitQgis()
    sys.stdout.flush()
    # QGIS 3.22's standalone Python can crash in the interpreter's own teardown, after
    # exitQgis, once an algorithm of a Python provider has raised (step 4; qgis_process
    # exits cleanly in the same case, see the tests): everything is reported, leave now
    os._exit(0)
