"""The plugin object QGIS creates: registers the glmono Processing provider."""

from qgis.core import QgsApplication


class GlmonoPlugin:
    """Adds the provider at start-up (also in qgis_process) and removes it on unload."""

    def __init__(self, iface=None):
        self.iface = iface
        self.provider = None

    def initProcessing(self):  # noqa: N802 - QGIS's plugin interface
        from .provider import GlmonoProvider

        if self.provider is None:
            self.provider = GlmonoProvider()
            QgsApplication.processingRegistry().addProvider(self.provider)

    def initGui(self):  # noqa: N802
        self.initProcessing()

    def unload(self):
        if self.provider is not None:
            QgsApplication.processingRegistry().removeProvider(self.provider)
            self.provider = None
