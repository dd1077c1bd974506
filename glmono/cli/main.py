"""The ``glmono`` command: one click group, one module per subcommand (like rasterio's rio).

Each subcommand lives in ``glmono/cli/<name>.py`` (``-`` in a name is ``_`` there) and
exposes a click command named ``command``; :data:`SUBCOMMANDS` lists them. Modules are
imported when the group is built, but heavy libraries are imported inside the command
functions so ``glmono --help`` is fast.
"""

from __future__ import annotations

import importlib

import click

#: subcommand modules in glmono/cli, in the order ``--help`` shows them
SUBCOMMANDS = ["demo", "calibrate", "register", "reorient", "render", "lut", "ortho",
               "viewshed", "monoplot", "project", "transfer", "area", "error", "batch", "serve",
               "qgis-plugin"]


def _module(name: str) -> str:
    """The module of a subcommand: its name with - as _ (qgis-plugin -> qgis_plugin)."""
    return name.replace("-", "_")


class GlmonoGroup(click.Group):
    """Loads the subcommands that exist; a missing module is simply not offered."""

    def list_commands(self, ctx):
        return [name for name in SUBCOMMANDS if self.get_command(ctx, name) is not None]

    def get_command(self, ctx, name):
        if name not in SUBCOMMANDS:
            return None
        try:
            module = importlib.import_module(f"glmono.cli.{_module(name)}")
        except ModuleNotFoundError as exc:
            if exc.name == f"glmono.cli.{_module(name)}":
                return None
            raise
        return module.command


@click.group(cls=GlmonoGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="glmono")
def cli():
    """Georeference single oblique photographs against a DEM.

    Calibrate a camera from ground control points, then map every photo pixel to the
    ground and every piece of ground into the photo through a headless OpenGL renderer
    (EGL + Mesa llvmpipe; no GPU needed).
    """


if __name__ == "__main__":  # pragma: no cover
    cli()
