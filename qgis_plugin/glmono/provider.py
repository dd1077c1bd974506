"""The glmono Processing provider: one algorithm per glmono command (spec.COMMANDS)."""

import os

from qgis.core import QgsProcessingProvider
from qgis.PyQt.QtGui import QIcon

from . import spec
from .algorithm import GlmonoAlgorithm

#: the Processing setting (Options > Processing > Providers > glmono) with the command
COMMAND_SETTING = "GLMONO_COMMAND"
ICON = os.path.join(os.path.dirname(__file__), "icon.svg")


def configured_command():
    """The glmono command set in the Processing options ('' = find it automatically)."""
    try:
        from processing.core.ProcessingConfig import ProcessingConfig
    except ImportError:  # Processing's Python plugin not loaded
        return ""
    return ProcessingConfig.getSetting(COMMAND_SETTING) or ""


class GlmonoProvider(QgsProcessingProvider):
    """Provider id ``glmono``; algorithms ``glmono:<command>``."""

    def id(self):
        return "glmono"

    def name(self):
        return "glmono"

    def longName(self):  # noqa: N802
        return "glmono: georeference oblique photos against a DEM"

    def icon(self):
        return QIcon(ICON)

    def load(self):
        try:
            from processing.core.ProcessingConfig import ProcessingConfig, Setting
        except ImportError:
            ProcessingConfig = None  # noqa: N806
        if ProcessingConfig is not None:
            ProcessingConfig.settingIcons[self.name()] = self.icon()
            ProcessingConfig.addSetting(Setting(
                self.name(), COMMAND_SETTING,
                "glmono command (empty: $GLMONO_COMMAND, the glmono that installed the "
                "plugin, or glmono on PATH)", "", valuetype=Setting.FILE))
            ProcessingConfig.readSettings()
        self.refreshAlgorithms()
        return True

    def unload(self):
        try:
            from processing.core.ProcessingConfig import ProcessingConfig
        except ImportError:
            return
        ProcessingConfig.removeSetting(COMMAND_SETTING)

    def loadAlgorithms(self):  # noqa: N802
        for command in spec.COMMANDS:
            self.addAlgorithm(GlmonoAlgorithm(command))

    def supportsNonFileBasedOutput(self):  # noqa: N802 - glmono writes files
        return False

    def supportedOutputRasterLayerExtensions(self):  # noqa: N802
        return ["tif", "tiff"]

    def supportedOutputVectorLayerExtensions(self):  # noqa: N802
        return ["gpkg", "shp", "geojson"]

    def defaultVectorFileExtension(self, hasGeometry=True):  # noqa: N802, N803
        return "gpkg"

    def defaultRasterFileExtension(self):  # noqa: N802
        return "tif"
