"""glmono qgis-plugin: install the QGIS plugin (a Processing provider) or zip it."""

from __future__ import annotations

import click

from .options import handle_errors, verbosity


@click.group("qgis-plugin", short_help="Install the QGIS plugin, or build its zip.")
def command():
    """The QGIS plugin: glmono's commands as Processing algorithms (toolbox, graphical
    modeller, batch mode, qgis_process). It runs this glmono command, so QGIS's Python
    needs none of glmono's dependencies."""


@command.command("install")
@click.option("--profile", type=click.Path(file_okay=False), default=None, metavar="DIR",
              help="QGIS profile folder (default: the user's default profile, e.g. "
                   "~/.local/share/QGIS/QGIS3/profiles/default).")
@click.option("--no-enable", is_flag=True,
              help="Do not mark the plugin enabled in the profile (QGIS3.ini).")
@verbosity
@handle_errors
def install_command(profile, no_enable, verbose, quiet):
    """Copy the plugin into the profile's python/plugins/glmono (an installed copy is
    replaced) and record this glmono command in it. Restart QGIS afterwards; the
    algorithms appear under "glmono" in the Processing toolbox."""
    import logging

    from ..qgisplugin import install

    log = logging.getLogger("glmono")
    done = install(profile, enable=not no_enable)
    log.info("%s the QGIS plugin in %s", "replaced" if done.replaced else "installed",
             done.folder)
    if done.command:
        log.info("it runs %s (change it in Processing > Options > Providers > glmono)",
                 done.command)
    else:
        log.warning("no glmono command found to record: the plugin will look for glmono "
                    "on PATH")
    if done.enabled:
        log.info("enabled in %s; restart QGIS to load it", done.folder.parents[2])


@command.command("zip")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="The zip file (.zip).")
@click.option("--overwrite", is_flag=True, help="Replace an existing output file.")
@verbosity
@handle_errors
def zip_command(output, overwrite, verbose, quiet):
    """Build the plugin zip for QGIS's Plugins > Manage and Install Plugins > Install
    from ZIP. A plugin installed that way finds glmono on PATH, or set its path in
    Processing > Options > Providers > glmono."""
    import logging

    from ..qgisplugin import build_zip

    names = build_zip(output, overwrite=overwrite)
    logging.getLogger("glmono").info("wrote %s (%d files)", output, len(names))
