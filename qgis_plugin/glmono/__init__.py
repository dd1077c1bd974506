"""glmono for QGIS: a Processing provider whose algorithms run the ``glmono`` command.

The plugin needs none of glmono's Python dependencies: each algorithm starts the
``glmono`` executable (found on PATH, in a virtual environment, or set in Processing >
Options > Providers > glmono) and reads its progress, log and errors.
"""


def classFactory(iface):  # noqa: N802 - the name QGIS looks for
    from .plugin import GlmonoPlugin

    return GlmonoPlugin(iface)
