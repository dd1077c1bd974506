"""One Processing algorithm per glmono command, built from its spec.Command entry.

processAlgorithm resolves the parameters (layers to their files, CRSs to authority ids,
extents to the DEM's CRS), builds the command line (spec.command_line), runs glmono
(runner.run) and returns the outputs; raster outputs with a style get it when they load.
"""

import os

from qgis.core import (
    QgsPalettedRasterRenderer,
    QgsProcessing,
    QgsProcessingAlgorithm,
    QgsProcessingException,
    QgsProcessingFeedback,
    QgsProcessingLayerPostProcessorInterface,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterCrs,
    QgsProcessingParameterDefinition,
    QgsProcessingParameterEnum,
    QgsProcessingParameterExtent,
    QgsProcessingParameterFeatureSource,
    QgsProcessingParameterField,
    QgsProcessingParameterFile,
    QgsProcessingParameterFileDestination,
    QgsProcessingParameterMapLayer,
    QgsProcessingParameterMultipleLayers,
    QgsProcessingParameterNumber,
    QgsProcessingParameterRasterDestination,
    QgsProcessingParameterRasterLayer,
    QgsProcessingParameterString,
    QgsProcessingParameterVectorDestination,
    QgsProviderRegistry,
    QgsRasterLayer,
    QgsSingleBandPseudoColorRenderer,
)

from . import runner, spec

STYLES = os.path.join(os.path.dirname(__file__), "styles")
#: vector formats glmono reads as they are; any other layer is exported to a GeoPackage
#: of its own first (a layer of a multi-layer GeoPackage, a memory layer, a selection)
SINGLE_LAYER_FORMATS = ["shp", "geojson"]


def _given(parameters, name):
    """Whether the parameter has a value (not missing, None, NULL or '')."""
    v = parameters.get(name)
    if v is None:
        return False
    if hasattr(v, "isNull") and not hasattr(v, "source") and v.isNull():
        return False
    return not (isinstance(v, str) and v.strip() == "")


def make_parameter(p, label):
    """The QgsProcessingParameterDefinition of one spec.Param, with its dialog label."""
    k, opt = p.kind, p.optional
    if k == "raster":
        q = QgsProcessingParameterRasterLayer(p.name, label, optional=opt)
    elif k == "vector":
        q = QgsProcessingParameterFeatureSource(
            p.name, label, [QgsProcessing.TypeVectorAnyGeometry], optional=opt)
    elif k == "layer":
        q = QgsProcessingParameterMapLayer(p.name, label, optional=opt)
    elif k == "file":
        q = QgsProcessingParameterFile(p.name, label, optional=opt, fileFilter=p.ext)
    elif k == "files":
        q = QgsProcessingParameterMultipleLayers(p.name, label, QgsProcessing.TypeFile,
                                                 optional=opt)
    elif k == "crs":
        q = QgsProcessingParameterCrs(p.name, label, optional=opt)
    elif k == "extent":
        q = QgsProcessingParameterExtent(p.name, label, optional=opt)
    elif k in ("number", "int"):
        kw = {}
        if p.minimum is not None:
            kw["minValue"] = p.minimum
        if p.maximum is not None:
            kw["maxValue"] = p.maximum
        q = QgsProcessingParameterNumber(
            p.name, label, QgsProcessingParameterNumber.Double if k == "number"
            else QgsProcessingParameterNumber.Integer, defaultValue=p.default,
            optional=opt, **kw)
    elif k == "bool":
        q = QgsProcessingParameterBoolean(p.name, label, defaultValue=bool(p.default))
    elif k in ("enum", "enums"):
        default = p.choices.index(p.default) if p.default is not None else None
        q = QgsProcessingParameterEnum(p.name, label, list(p.choices),
                                       allowMultiple=k == "enums", defaultValue=default,
                                       optional=opt)
    elif k in ("string", "numbers", "triples"):
        q = QgsProcessingParameterString(p.name, label, optional=opt)
    elif k == "field":
        q = QgsProcessingParameterField(p.name, label, parentLayerParameterName=p.parent,
                                        optional=opt)
    elif k == "raster_out":
        q = QgsProcessingParameterRasterDestination(p.name, label, optional=opt,
                                                    createByDefault=not opt)
    elif k == "vector_out":
        q = QgsProcessingParameterVectorDestination(p.name, label, optional=opt,
                                                    createByDefault=not opt)
    elif k == "file_out":
        q = QgsProcessingParameterFileDestination(p.name, label, fileFilter=p.ext,
                                                  optional=opt, createByDefault=not opt)
    else:  # pragma: no cover - spec.Param validates kinds
        raise ValueError(k)
    q.setHelp(p.help)
    if p.advanced:
        q.setFlags(q.flags() | QgsProcessingParameterDefinition.FlagAdvanced)
    return q


class StyleLoader(QgsProcessingLayerPostProcessorInterface):
    """Applies a .qml to an output raster when it loads; a pseudocolour ramp is fitted
    to the layer's 2nd-98th percentile. One instance per style, kept for the session:
    QGIS holds no Python reference to a post-processor."""

    _by_style = {}

    def __init__(self, qml):
        super().__init__()
        self.qml = qml

    @classmethod
    def create(cls, qml):
        if qml not in cls._by_style:
            cls._by_style[qml] = cls(qml)
        return cls._by_style[qml]

    def postProcessLayer(self, layer, context, feedback):  # noqa: N802
        if not isinstance(layer, QgsRasterLayer):
            return
        apply_style(layer, self.qml, feedback)


def apply_style(layer, qml, feedback=None):
    """Load ``qml`` on ``layer``; refit a pseudocolour ramp to the data; True if loaded."""
    msg, ok = layer.loadNamedStyle(qml)
    if not ok:
        if feedback is not None:
            feedback.reportError(f"style {os.path.basename(qml)}: {msg}", False)
        return False
    renderer = layer.renderer()
    if isinstance(renderer, QgsPalettedRasterRenderer):
        band = renderer.band()
        provider = layer.dataProvider()
        values = {c.value for c in renderer.classes()}
        if provider.sourceHasNoDataValue(band) and provider.sourceNoDataValue(band) in values:
            provider.setUseSourceNoDataValue(band, False)  # the style gives nodata a class
    if isinstance(renderer, QgsSingleBandPseudoColorRenderer):
        band = renderer.band()
        lo, hi = layer.dataProvider().cumulativeCut(band, 0.02, 0.98, sampleSize=250000)
        if hi > lo:  # the style's ramp and legend (units) kept, its range fitted
            ramp = renderer.shader().rasterShaderFunction()
            ramp.setMinimumValue(lo)
            ramp.setMaximumValue(hi)
            ramp.classifyColorRamp(band=band, input=layer.dataProvider())
            renderer.setClassificationMin(lo)
            renderer.setClassificationMax(hi)
    layer.triggerRepaint()
    return True


class GlmonoAlgorithm(QgsProcessingAlgorithm):
    """``glmono:<command>``: runs ``glmono <command>`` with the dialog's parameters."""

    def __init__(self, command):
        super().__init__()
        self.command = command

    def createInstance(self):  # noqa: N802
        return GlmonoAlgorithm(self.command)

    def name(self):
        return self.command.name

    def displayName(self):  # noqa: N802
        return self.command.display

    def group(self):
        return self.command.group

    def groupId(self):  # noqa: N802
        return self.command.group.lower().replace(" ", "_")

    def shortHelpString(self):  # noqa: N802
        return (f"{self.command.help}\n\nRuns the glmono command: glmono "
                f"{self.command.name} (its --help describes every option).")

    def initAlgorithm(self, config=None):  # noqa: N802
        for p in self.command.params:
            self.addParameter(make_parameter(p, spec.label(self.command, p)))

    def checkParameterValues(self, parameters, context):  # noqa: N802
        ok, msg = super().checkParameterValues(parameters, context)
        if not ok:
            return ok, msg
        for p in self.command.params:
            if p.kind in ("numbers", "triples") and _given(parameters, p.name):
                text = self.parameterAsString(parameters, p.name, context)
                try:
                    if p.kind == "numbers":
                        spec.parse_numbers(text, p.count, p.name)
                    else:
                        spec.parse_triples(text, p.name)
                except ValueError as exc:
                    return False, str(exc)
        return True, ""

    def processAlgorithm(self, parameters, context, feedback):  # noqa: N802
        feedback = feedback or QgsProcessingFeedback()
        values = self.resolve(parameters, context, feedback)
        error = self.run_glmono(values, feedback)
        if error is not None:  # raised here, holding no traceback of the subprocess run
            raise QgsProcessingException(f"glmono {self.command.name}: {error}")
        results = {}
        for p in self.command.params:
            path = values.get(p.name)
            if not p.is_output:
                continue
            results[p.name] = path
            if path and p.style and context.willLoadLayerOnCompletion(path):
                details = context.layerToLoadOnCompletionDetails(path)
                details.setPostProcessor(StyleLoader.create(os.path.join(STYLES, p.style)))
        return results

    def run_glmono(self, values, feedback):
        """Run the command; None on success, else glmono's one-line message."""
        from .provider import configured_command

        try:
            argv = spec.command_line(self.command, values)
            runner.run(argv, feedback, runner.find_glmono(configured_command()))
        except (runner.GlmonoFailed, runner.Cancelled, ValueError) as exc:
            return str(exc)
        return None

    # ------------------------------------------------------------------ parameter values
    def resolve(self, parameters, context, feedback):
        """Parameter name → the value spec.command_line takes (paths, strings, numbers)."""
        values = {}
        for p in self.command.params:
            if p.kind == "bool":
                values[p.name] = self.parameterAsBoolean(parameters, p.name, context)
            elif p.kind in ("enum", "enums") and (_given(parameters, p.name)
                                                 or p.default is not None):
                if p.kind == "enum":
                    values[p.name] = p.choices[self.parameterAsEnum(parameters, p.name,
                                                                    context)]
                else:
                    values[p.name] = [p.choices[i] for i in
                                      self.parameterAsEnums(parameters, p.name, context)]
            elif p.is_output:
                values[p.name] = self._output(p, parameters, context)
            elif p.kind == "extent":
                continue  # after the DEM's CRS is known
            elif _given(parameters, p.name) or (p.kind in ("number", "int")
                                                and p.default is not None):
                values[p.name] = self._value(p, parameters, context, feedback)
        for p in self.command.params:
            if p.kind == "extent" and _given(parameters, p.name):
                crs = self._dem_crs(parameters, context)
                r = self.parameterAsExtent(parameters, p.name, context, crs)
                values[p.name] = (r.xMinimum(), r.yMinimum(), r.xMaximum(), r.yMaximum())
        return values

    def _value(self, p, parameters, context, feedback):
        name = p.name
        if p.kind == "raster":
            return raster_path(self.parameterAsRasterLayer(parameters, name, context), name)
        if p.kind == "layer":
            layer = self.parameterAsLayer(parameters, name, context)
            if isinstance(layer, QgsRasterLayer):
                return raster_path(layer, name)
        if p.kind in ("vector", "layer"):
            return self.parameterAsCompatibleSourceLayerPath(
                parameters, name, context, SINGLE_LAYER_FORMATS, "gpkg", feedback)
        if p.kind == "file":
            return self.parameterAsFile(parameters, name, context)
        if p.kind == "files":
            return self.parameterAsFileList(parameters, name, context)
        if p.kind == "crs":
            crs = self.parameterAsCrs(parameters, name, context)
            if not crs.isValid():
                return None
            return crs.authid() or crs.toWkt()
        if p.kind == "number":
            return self.parameterAsDouble(parameters, name, context)
        if p.kind == "int":
            return self.parameterAsInt(parameters, name, context)
        if p.kind == "field":
            fields = self.parameterAsFields(parameters, name, context)
            return fields[0] if fields else None
        return self.parameterAsString(parameters, name, context)

    def _output(self, p, parameters, context):
        if p.kind == "file_out":
            path = self.parameterAsFileOutput(parameters, p.name, context)
        else:
            path = self.parameterAsOutputLayer(parameters, p.name, context)
        return path or None

    def _dem_crs(self, parameters, context):
        """The CRS an extent is given in: DEM_CRS when set, else the DEM layer's."""
        if _given(parameters, "DEM_CRS"):
            crs = self.parameterAsCrs(parameters, "DEM_CRS", context)
            if crs.isValid():
                return crs
        layer = self.parameterAsRasterLayer(parameters, "DEM", context)
        return layer.crs() if layer is not None else None


def raster_path(layer, name):
    """The file behind a raster layer; QgsProcessingException unless GDAL reads it."""
    if layer is None:
        return None
    if layer.providerType() != "gdal":
        raise QgsProcessingException(f"{name}: {layer.name()} is not a raster file "
                                     f"(provider {layer.providerType()}); glmono reads files")
    parts = QgsProviderRegistry.instance().decodeUri("gdal", layer.source())
    return parts.get("path") or layer.source()
