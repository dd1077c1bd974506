"""glmono demo: build a realistic synthetic scene and run the whole workflow on it."""

from __future__ import annotations

import click

from .options import handle_errors, verbosity


@click.command("demo")
@click.argument("outdir", required=False, default="glmono-demo",
                type=click.Path(file_okay=False))
@verbosity
@handle_errors
def command(outdir, verbose, quiet):
    """Make a synthetic scene in OUTDIR (default ./glmono-demo) and run every step.

    The scene: fractal terrain in UTM 32N, a land-cover texture, a camera with lens
    distortion that the solver is not told, a photo rendered from it, GCPs with 0.5 px
    noise and polygons drawn on the photo. The workflow: calibrate from the GCPs alone,
    render the alignment check, LUT, ortho, viewshed, monoplot, area and error map, then
    the camera again from its position alone (register, no GCPs); each step is
    reported against the known truth. All outputs open in QGIS.
    """
    import json
    from pathlib import Path

    from ..demo import make_scene, run_workflow

    folder = Path(outdir)
    echo = (lambda *a: None) if quiet else click.echo
    scene = make_scene(folder)
    report = run_workflow(scene, run_cli, echo=echo)
    (folder / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    echo(f"report: {folder / 'report.json'}")


def run_cli(args: list[str]) -> None:
    """Run one glmono subcommand in this process, as the shell would (its stdout hidden;
    warnings and errors still reach stderr)."""
    import contextlib
    import io

    from ..errors import GlmonoError
    from .main import cli

    try:
        with contextlib.redirect_stdout(io.StringIO()):
            cli.main([str(a) for a in args], prog_name="glmono", standalone_mode=False)
    except SystemExit as exc:
        if exc.code:
            raise GlmonoError(f"demo step failed: glmono {' '.join(map(str, args))}") \
                from None
