"""The QGIS plugin (qgis_plugin/glmono): its algorithm table against the real CLI, the
runner against the real glmono command, `glmono qgis-plugin install/zip`, and — with
Debian's QGIS installed (CI installs it) — qgis_process and PyQGIS runs on the demo scene
that must write the same files as the CLI.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import run_cli
from glmono.qgis_plugin import runner, spec  # the plugin's modules that import no QGIS

import glmono
from glmono.cli.main import SUBCOMMANDS, cli

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = ROOT / "qgis_plugin" / "glmono"
GLMONO = str(Path(sys.executable).parent / "glmono")
#: subcommands that are not Processing algorithms (front ends and tools of their own)
NOT_ALGORITHMS = {"demo", "serve", "batch", "qgis-plugin"}
#: parameters whose QGIS default differs from the CLI's on purpose: the error map on the
#: DEM grid, so that it lands in the map
QGIS_DEFAULTS = {("error", "ORTHO_GRID"): True}


def _qgis_python():
    """QGIS's Python (Debian's /usr/bin/python3, or $GLMONO_QGIS_PYTHON) if it has PyQGIS."""
    for exe in (os.environ.get("GLMONO_QGIS_PYTHON"), "/usr/bin/python3"):
        if exe and os.path.exists(exe) and subprocess.run(
                [exe, "-c", "import qgis.core"], capture_output=True).returncode == 0:
            return exe
    return None


#: Debian's qgis_process wrapper adds --noversioncheck, which 3.22 rejects: the binary
QGIS_PROCESS = shutil.which("qgis_process.bin") or shutil.which("qgis_process")
QGIS_PYTHON = _qgis_python()
needs_qgis = pytest.mark.skipif(
    QGIS_PROCESS is None or QGIS_PYTHON is None,
    reason="QGIS is not installed (apt-get install qgis python3-qgis; .ci/install does)")


# --------------------------------------------------------------------------- the table
def _click_command(name):
    import click

    return cli.get_command(click.Context(cli), name)


def test_every_command_is_an_algorithm():
    algorithms = {c.name for c in spec.COMMANDS}
    commands = {name for name in cli.list_commands(None) if name not in NOT_ALGORITHMS}
    missing = commands - algorithms
    assert not missing, (f"glmono {', '.join(sorted(missing))}: no QGIS algorithm; add a "
                         "Command to qgis_plugin/glmono/spec.py")
    assert algorithms <= set(SUBCOMMANDS)
    assert {"calibrate", "render", "lut", "ortho", "viewshed", "monoplot", "project",
            "transfer", "area", "error"} <= algorithms


@pytest.mark.parametrize("command", spec.COMMANDS, ids=lambda c: c.name)
def test_parameters_follow_the_cli(command):
    """Names (CLI's in upper case, - -> _), kinds, choices, defaults and arity match the
    click command, and every CLI option except -v/-q/--overwrite is a parameter."""
    import click

    cmd = _click_command(command.name)
    args = [p for p in cmd.params if isinstance(p, click.Argument)]
    opts = {o: p for p in cmd.params if isinstance(p, click.Option)
            for o in p.opts + p.secondary_opts}
    positional = [p for p in command.params if p.cli is None]
    # a metavar of alternatives (VECTORS|LABELS): named by the first
    assert [p.name for p in positional] == [(a.metavar or a.name).split("|")[0].upper()
                                            for a in args]
    covered = set()
    for p in command.params:
        if p.cli is None:
            continue
        assert p.cli in opts, f"{command.name}: {p.cli} is not an option of the CLI"
        o = opts[p.cli]
        covered.add(o.name)
        longest = max(o.opts, key=len)
        assert p.name == spec.cli_to_name(longest) == spec.cli_to_name(p.cli)
        assert p.optional == (not o.required) or p.kind == "bool" or p.default is not None
        if p.kind == "bool":
            assert o.is_flag
            assert (p.off_cli is not None) == bool(o.secondary_opts)
            if p.off_cli:
                assert o.secondary_opts == [p.off_cli]
        if p.kind in ("enum", "enums"):
            choices = tuple(o.type.choices) if p.kind == "enum" else \
                tuple(_components_choices())
            assert p.choices == choices
        if p.kind == "numbers":  # a (min, max) count: one value holding the numbers
            assert o.nargs == (1 if isinstance(p.count, tuple) else p.count)
        if p.kind == "extent":
            assert o.nargs == 4
        if p.kind == "triples":
            assert o.multiple and o.nargs == 3
        if p.kind == "files":
            assert (o.nargs == p.count and not o.multiple) if p.count else o.multiple
        if p.kind in ("number", "int", "enum", "bool") and p.default is not None:
            expected = QGIS_DEFAULTS.get((command.name, p.name),
                                         o.get_default(click.Context(cmd), call=False))
            assert p.default == expected, f"{command.name} {p.name}: default"
    offered = {o.name for o in set(opts.values())
               if max(o.opts, key=len) not in spec.NOT_PARAMETERS}
    assert offered == covered, f"{command.name}: CLI options not offered in QGIS"


def _components_choices():
    from glmono.uncertainty import COMPONENTS

    return COMPONENTS


def _sample(p):
    """A value of the kind the algorithm resolves for p, and what click should parse."""
    k = p.kind
    if k in ("raster", "vector", "layer", "file", "raster_out", "vector_out", "file_out"):
        return f"/data/{p.name.lower()}.x", f"/data/{p.name.lower()}.x"
    if k == "files":
        return ["/a.jpg", "/b.json"], ("/a.jpg", "/b.json")
    if k == "crs":
        return "EPSG:32633", "EPSG:32633"
    if k == "extent":
        return (1.0, 2.0, 3.5, 4.0), (1.0, 2.0, 3.5, 4.0)
    if k == "number":
        v = p.maximum if p.maximum is not None and p.maximum < 1.25 else 1.25
        return v, v
    if k == "int":
        return 7, 7
    if k == "bool":
        return not p.default, not p.default
    if k == "enum":
        return p.choices[-1], p.choices[-1]
    if k == "enums":
        return list(p.choices[:2]), ",".join(p.choices[:2])
    if k == "numbers":
        nums = [float(i + 1) for i in range(max(np.atleast_1d(p.count)))]
        if isinstance(p.count, tuple):  # one option value (register's --position)
            return ", ".join(map(str, nums)), " ".join(str(int(x)) for x in nums)
        return ", ".join(map(str, nums)), tuple(nums)
    if k == "triples":
        return "f 1480 50; k1 0 0.1", (("f", 1480.0, 50.0), ("k1", 0.0, 0.1))
    return "name=id", "name=id"  # string, field


@pytest.mark.parametrize("command", spec.COMMANDS, ids=lambda c: c.name)
def test_command_line_parses_as_intended(command):
    """spec.command_line's arguments, parsed by the real click command, give back every
    value (so the subprocess gets what the dialog said)."""
    cmd = _click_command(command.name)
    values, expected = {}, {}
    for p in command.params:
        values[p.name], expected[p.name] = _sample(p)
    argv = spec.command_line(command, values)
    assert argv[0] == command.name and "--overwrite" in argv
    ctx = cmd.make_context(command.name, argv[1:])
    by_cli = {}
    for param in cmd.params:
        by_cli.update({o: param.name for o in getattr(param, "opts", [])})
    for p in command.params:
        key = by_cli[p.cli] if p.cli else next(
            a.name for a in cmd.params
            if (getattr(a, "metavar", None) or a.name).split("|")[0].upper() == p.name)
        got = ctx.params[key]
        want = expected[p.name]
        if isinstance(got, tuple) and got and isinstance(got[0], tuple):
            got = tuple(tuple(x) for x in got)
        assert got == want, f"{command.name} {p.name}: {got!r} != {want!r}"


def test_labels_are_short_and_name_real_parameters():
    for (name, param), text in spec.LABELS.items():
        spec.BY_NAME[name].param(param)  # exists
        assert len(text) <= 80
    assert all(len(spec.label(c, p)) <= 90 for c in spec.COMMANDS for p in c.params)


def test_command_line_leaves_unset_values_to_the_cli():
    ortho = spec.BY_NAME["ortho"]
    argv = spec.command_line(ortho, {"PHOTO": "p.jpg", "CAMERA": "c.json", "DEM": "d.tif",
                                     "OUTPUT": "o.tif", "NO_CURVATURE": False})
    assert argv == ["ortho", "p.jpg", "c.json", "--dem", "d.tif", "--output", "o.tif",
                    "--overwrite"]
    with pytest.raises(ValueError, match="^PHOTO: required$"):
        spec.command_line(ortho, {"CAMERA": "c.json", "DEM": "d.tif", "OUTPUT": "o.tif"})
    with pytest.raises(ValueError, match="POSITION: expected 3 numbers"):
        spec.command_line(spec.BY_NAME["calibrate"], {"GCPS": "g.csv", "OUTPUT": "c.json",
                                                      "POSITION": "1 2"})
    with pytest.raises(ValueError, match="PRIOR: expected NAME VALUE SIGMA"):
        spec.parse_triples("f 1480", "PRIOR")


def test_metadata():
    from configparser import ConfigParser

    meta = ConfigParser()
    meta.read(PLUGIN / "metadata.txt", encoding="utf-8")
    general = meta["general"]
    assert general["name"] == "glmono"
    assert general["hasProcessingProvider"] == "yes"
    assert general["qgisMinimumVersion"] == "3.22"
    assert general["version"] == glmono.__version__
    assert (PLUGIN / general["icon"]).is_file()
    styles = {p.style for c in spec.COMMANDS for p in c.params if p.style}
    assert styles == {"viewshed.qml", "error.qml", "ortho_quality.qml"}
    assert all((PLUGIN / "styles" / s).is_file() for s in styles)


def test_progress_lines():
    assert runner.parse_progress("ortho:  45%|####5     | 9/20 [00:01<00:02,  5.30tile/s]") \
        == ("ortho", 45.0)
    assert runner.parse_progress("error: 1234px [00:01, 987.61px/s]") == ("error", None)
    assert runner.parse_progress("wrote o.tif: 386 x 324 cells of 10 m") is None
    assert runner.error_message(["x", "Error: dem.tif: no CRS", "y"], 1) == "dem.tif: no CRS"
    assert runner.error_message(["Segmentation fault"], -11) == \
        "glmono exited with code -11: Segmentation fault"


# --------------------------------------------------------------------------- the demo scene
@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The demo scene (`glmono demo`'s inputs, a 600 x 400 photo) with a camera
    calibrated by the CLI, and the CLI's own products for the comparisons."""
    from glmono.cli.demo import run_cli
    from glmono.demo import make_scene

    folder = tmp_path_factory.mktemp("demo")
    scene = make_scene(folder, image_size=(600, 400))
    cli_dir = folder / "cli"
    cli_dir.mkdir()
    run_cli(["calibrate", scene.gcps, "--photo", scene.photo, "--dem", scene.dem,
             "--no-loo", "-o", folder / "camera.json"])
    return scene, cli_dir


def _cli_product(demo, name, args):
    """Run glmono (in this process) once per product; returns the output path."""
    from glmono.cli.demo import run_cli

    _, cli_dir = demo
    out = cli_dir / name
    if not out.exists():
        run_cli([str(a) for a in args] + ["-o", out])
    return out


class Recorder:
    """A QgsProcessingFeedback stand-in for the runner (the same method names)."""

    def __init__(self, cancel_at_progress=False):
        self.events, self.cancel_at_progress, self.cancelled = [], cancel_at_progress, False

    def isCanceled(self):  # noqa: N802
        return self.cancelled

    def setProgress(self, p):  # noqa: N802
        self.events.append(("progress", p))
        if self.cancel_at_progress:
            self.cancelled = True

    def __getattr__(self, name):  # setProgressText, pushInfo, pushWarning, ...
        if name.startswith(("push", "set", "report")):
            return lambda *a: self.events.append((name, *a))
        raise AttributeError(name)


def test_runner_reports_progress_and_log(demo, tmp_path):
    scene, _ = demo
    fb = Recorder()
    out = tmp_path / "lut.tif"
    runner.run(["lut", scene.folder / "camera.json", "--dem", scene.dem, "-o", out], fb,
               GLMONO)
    assert out.exists()
    kinds = [e[0] for e in fb.events]
    assert kinds[0] == "pushCommandInfo" and fb.events[0][1].split()[1] == "lut"
    assert ("setProgressText", "glmono lut") in fb.events
    progress = [e[1] for e in fb.events if e[0] == "progress"]
    assert progress[-1] == 100.0 and progress == sorted(progress)
    assert any(e[0] == "pushInfo" and e[1].startswith("wrote ") for e in fb.events)
    assert not any(e[0] == "pushInfo" and "%|" in e[1] for e in fb.events)  # bars parsed


def test_runner_cancel_stops_glmono_and_leaves_no_file(demo, tmp_path):
    scene, _ = demo
    out = tmp_path / "ortho.tif"
    fb = Recorder(cancel_at_progress=True)  # at the bar's first line, before any tile
    with pytest.raises(runner.Cancelled, match="cancelled"):  # 50 M cells: ~10 s to run
        runner.run(["ortho", scene.photo, scene.folder / "camera.json", "--dem", scene.dem,
                    "--res", "0.5", "-o", out], fb, GLMONO)
    assert fb.cancelled
    assert list(tmp_path.iterdir()) == []  # neither the output nor a temporary file


def test_runner_failure_is_glmonos_one_line_message(demo, tmp_path):
    scene, _ = demo
    args = ["viewshed", scene.folder / "camera.json", "--dem", scene.photo, "-o",
            tmp_path / "v.tif"]
    res = subprocess.run([GLMONO, *map(str, args)], capture_output=True, text=True)
    line = res.stderr.strip().splitlines()[-1]
    assert res.returncode == 1 and line.startswith("Error: ")
    fb = Recorder()
    with pytest.raises(runner.GlmonoFailed) as info:
        runner.run(args, fb, GLMONO)
    assert str(info.value) == line[len("Error: "):]
    assert not (tmp_path / "v.tif").exists()


def test_find_glmono(tmp_path, monkeypatch):
    monkeypatch.setenv(runner.ENV_COMMAND, GLMONO)
    assert runner.find_glmono() == GLMONO
    assert runner.find_glmono(GLMONO) == GLMONO
    with pytest.raises(runner.GlmonoNotFound, match="Processing options"):
        runner.find_glmono(str(tmp_path / "nowhere" / "glmono"))
    env = runner.child_environment({"PYTHONHOME": "/qgis", "PYTHONPATH": "/qgis", "A": "1"})
    assert env["A"] == "1" and "PYTHONHOME" not in env and "PYTHONPATH" not in env
    assert env["GLMONO_PROGRESS"] == "1"


# --------------------------------------------------------------------------- install / zip
def test_install_into_a_profile(tmp_path):
    profile = tmp_path / "profile"
    (profile / "QGIS").mkdir(parents=True)
    ini = profile / "QGIS" / "QGIS3.ini"
    ini.write_text("[General]\nfoo=bar\n\n[PythonPlugins]\nprocessing=true\nglmono=false\n")
    runner_ = CliRunner()
    res = runner_.invoke(cli, ["qgis-plugin", "install", "--profile", str(profile)])
    assert res.exit_code == 0, res.output
    dest = profile / "python" / "plugins" / "glmono"
    shipped = sorted(p.relative_to(PLUGIN).as_posix() for p in PLUGIN.rglob("*")
                     if p.is_file() and "__pycache__" not in p.parts)
    installed = sorted(p.relative_to(dest).as_posix() for p in dest.rglob("*") if p.is_file())
    assert installed == sorted(shipped + ["glmono_command.txt"])
    assert (dest / "glmono_command.txt").read_text().strip() == GLMONO
    assert ini.read_text() == ("[General]\nfoo=bar\n\n[PythonPlugins]\nprocessing=true\n"
                               "glmono=true\n")
    (dest / "stale.py").write_text("")
    res = runner_.invoke(cli, ["qgis-plugin", "install", "--profile", str(profile),
                               "--no-enable"])
    assert res.exit_code == 0 and "replaced" in res.output
    assert not (dest / "stale.py").exists()
    assert sorted(p.name for p in dest.parent.iterdir()) == ["glmono"]  # no temporaries
    res = runner_.invoke(cli, ["qgis-plugin", "install", "--profile", str(tmp_path / "no")])
    assert res.exit_code == 1
    assert res.output.strip().splitlines()[-1].startswith("Error: ") and "no such" in res.output


def test_install_default_profile_honours_qgis_custom_config_path(tmp_path, monkeypatch):
    monkeypatch.setenv("QGIS_CUSTOM_CONFIG_PATH", str(tmp_path))
    (tmp_path / "profiles").mkdir()
    (tmp_path / "profiles" / "profiles.ini").write_text("[core]\ndefaultProfile=work\n")
    res = run_cli("qgis-plugin", "install", "-q")
    assert res.exit_code == 0, res.output
    assert (tmp_path / "profiles" / "work" / "python" / "plugins" / "glmono" /
            "metadata.txt").is_file()
    assert "glmono=true" in (tmp_path / "profiles" / "work" / "QGIS" / "QGIS3.ini").read_text()


def test_zip(tmp_path):
    out = tmp_path / "glmono-qgis.zip"
    res = run_cli("qgis-plugin", "zip", "-o", str(out))
    assert res.exit_code == 0, res.output
    names = zipfile.ZipFile(out).namelist()
    assert all(n.startswith("glmono/") for n in names)
    assert {"glmono/__init__.py", "glmono/metadata.txt", "glmono/provider.py",
            "glmono/styles/viewshed.qml"} <= set(names)
    assert not any("__pycache__" in n or n.endswith("glmono_command.txt") for n in names)
    res = run_cli("qgis-plugin", "zip", "-o", str(out))
    assert res.exit_code == 1 and "--overwrite" in res.output
    res = run_cli("qgis-plugin", "zip", "-o", str(tmp_path / "p.tar"))
    assert res.exit_code == 1 and ".zip" in res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["glmono-qgis.zip"]


# --------------------------------------------------------------------------- in QGIS
@pytest.fixture(scope="module")
def qgis_env(tmp_path_factory):
    """A fresh QGIS configuration (QGIS_CUSTOM_CONFIG_PATH) with the plugin installed by
    `glmono qgis-plugin install` and enabled by `qgis_process plugins enable`."""
    root = tmp_path_factory.mktemp("qgis")
    profile = root / "profiles" / "default"
    profile.mkdir(parents=True)
    subprocess.run([GLMONO, "qgis-plugin", "install", "--profile", str(profile),
                    "--no-enable", "-q"], check=True)
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen", QGIS_CUSTOM_CONFIG_PATH=str(root),
               XDG_RUNTIME_DIR=str(root))
    env.pop(runner.ENV_COMMAND, None)
    res = subprocess.run([QGIS_PROCESS, "plugins", "enable", "glmono"], env=env,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    return env, profile


def _qgis_process(env, *args):
    res = subprocess.run([QGIS_PROCESS, "--json", *args], env=env, capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return json.loads(res.stdout[res.stdout.index("{"):])


@needs_qgis
@pytest.mark.slow
def test_qgis_process_lists_every_algorithm(qgis_env):
    env, _ = qgis_env
    listing = _qgis_process(env, "list")
    algs = listing["providers"]["glmono"]["algorithms"]
    assert sorted(algs) == sorted(f"glmono:{c.name}" for c in spec.COMMANDS)


def _same_raster(a, b):
    import rasterio

    with rasterio.open(a) as x, rasterio.open(b) as y:
        assert (x.width, x.height, x.count, x.dtypes) == (y.width, y.height, y.count, y.dtypes)
        assert x.transform == y.transform
        assert x.crs == y.crs and x.crs is not None
        assert x.nodata == y.nodata or (np.isnan(x.nodata) and np.isnan(y.nodata))
        np.testing.assert_array_equal(x.read(), y.read())
        assert x.descriptions == y.descriptions


@needs_qgis
@pytest.mark.slow
def test_qgis_process_ortho_writes_the_clis_file(qgis_env, demo, tmp_path):
    env, _ = qgis_env
    scene, _ = demo
    cam = scene.folder / "camera.json"
    bounds = (416000.0, 6719000.0, 419000.0, 6721000.0)
    ref = _cli_product(demo, "ortho.tif", [
        "ortho", scene.photo, cam, "--dem", scene.dem, "--res", "20", "--resampling",
        "nearest", "--bounds", *bounds, "--quality", demo[1] / "quality.tif"])
    out = _qgis_process(env, "run", "glmono:ortho", "--",
                        f"PHOTO={scene.photo}", f"CAMERA={cam}", f"DEM={scene.dem}",
                        "RES=20", "RESAMPLING=0",
                        f"BOUNDS={bounds[0]},{bounds[2]},{bounds[1]},{bounds[3]} [EPSG:32632]",
                        f"QUALITY={tmp_path / 'quality.tif'}",
                        f"OUTPUT={tmp_path / 'ortho.tif'}")
    assert out["results"]["OUTPUT"] == str(tmp_path / "ortho.tif")
    _same_raster(ref, tmp_path / "ortho.tif")
    _same_raster(demo[1] / "quality.tif", tmp_path / "quality.tif")


@needs_qgis
@pytest.mark.slow
def test_qgis_process_viewshed_writes_the_clis_file(qgis_env, demo, tmp_path):
    env, _ = qgis_env
    scene, _ = demo
    cam = scene.folder / "camera.json"
    ref = _cli_product(demo, "viewshed.tif", ["viewshed", cam, "--dem", scene.dem,
                                              "--dem-crs", "EPSG:32632"])
    _qgis_process(env, "run", "glmono:viewshed", "--", f"CAMERA={cam}", f"DEM={scene.dem}",
                  "DEM_CRS=EPSG:32632", f"OUTPUT={tmp_path / 'viewshed.tif'}")
    _same_raster(ref, tmp_path / "viewshed.tif")


@needs_qgis
@pytest.mark.slow
def test_qgis_process_monoplot_writes_the_clis_file(qgis_env, demo, tmp_path):
    import shapely
    from pyproj import CRS

    from glmono.vectorio import read_vectors

    env, _ = qgis_env
    scene, _ = demo
    cam = scene.folder / "camera.json"
    ref = _cli_product(demo, "mapped.gpkg", ["monoplot", cam, scene.drawn, "--dem",
                                             scene.dem])
    _qgis_process(env, "run", "glmono:monoplot", "--", f"CAMERA={cam}",
                  f"VECTORS={scene.drawn}", f"DEM={scene.dem}",
                  f"OUTPUT={tmp_path / 'mapped.gpkg'}")
    a, b = read_vectors(ref), read_vectors(tmp_path / "mapped.gpkg")
    assert a.crs == b.crs and CRS.from_user_input(a.crs).to_epsg() == 32632
    assert a.fields == b.fields and len(a) == len(b) == 3
    for x, y in zip(a.columns, b.columns, strict=True):
        np.testing.assert_array_equal(x, y)
    assert all(shapely.equals_exact(g, h, 1e-9) for g, h in zip(a.geometry, b.geometry,
                                                                  strict=True))
    assert shapely.has_z(np.asarray(b.geometry)).all()


@needs_qgis
@pytest.mark.slow
def test_qgis_process_calibrate_writes_the_clis_camera(qgis_env, demo, tmp_path):
    env, _ = qgis_env
    scene, _ = demo
    out = tmp_path / "camera.json"
    _qgis_process(env, "run", "glmono:calibrate", "--", f"GCPS={scene.gcps}",
                  f"PHOTO={scene.photo}", f"DEM={scene.dem}", "NO_LOO=true",
                  f"OUTPUT={out}")
    ref = json.loads((scene.folder / "camera.json").read_text())
    got = json.loads(out.read_text())
    for key in ("image_size", "crs", "curvature", "refraction"):
        assert got[key] == ref[key]
    for key in ("position", "pan", "tilt", "roll", "f", "principal_point"):
        np.testing.assert_allclose(got[key], ref[key], rtol=1e-9, atol=1e-9)
    for key, value in ref["distortion"].items():
        assert got["distortion"][key] == pytest.approx(value, abs=1e-12)
    assert got["calibration"]["rmse_px"] == pytest.approx(ref["calibration"]["rmse_px"],
                                                          rel=1e-9)


@needs_qgis
@pytest.mark.slow
def test_pyqgis_processing_run_with_layers(qgis_env, demo, tmp_path):
    """processing.run / runAndLoadResults with layer objects: the outputs load in their
    CRS with the plugin's styles, a Processing model chains calibrate and viewshed, and
    a bad input is a Processing error carrying glmono's one-line message, without a
    traceback."""
    import rasterio

    env, profile = qgis_env
    scene, _ = demo
    res = subprocess.run([QGIS_PYTHON, str(ROOT / "tests" / "pyqgis_checks.py"),
                          str(profile / "python" / "plugins"), str(scene.folder),
                          str(tmp_path)], env=env, capture_output=True, text=True,
                         timeout=600)
    facts_line = [s for s in res.stdout.splitlines() if s.startswith("FACTS ")]
    assert res.returncode == 0 and facts_line, res.stdout[-3000:] + res.stderr[-3000:]
    facts = json.loads(facts_line[0][len("FACTS "):])
    assert facts["algorithms"] == sorted(f"glmono:{c.name}" for c in spec.COMMANDS)

    vs = facts["viewshed"]
    assert vs["crs"] == "EPSG:32632" and vs["renderer"] == "paletted"
    assert vs["classes"] == [[0.0, "not seen"], [1.0, "seen"], [255.0, "no DEM (nodata)"]]
    assert vs["use_source_nodata"] is False  # the style shows 255 as its class
    assert vs["progress"] == 100.0
    assert vs["log"][0].startswith("COMMAND ") and " viewshed " in vs["log"][0]
    assert any(s.startswith("INFO wrote ") for s in vs["log"])

    err = facts["error"]
    assert err["crs"] == "EPSG:32632" and err["renderer"] == "singlebandpseudocolor"
    assert err["band"] == 1 and err["suffix"] == " m" and ["ramp", "", " m"] in err["legend"]
    with rasterio.open(tmp_path / "error.tif") as src:
        assert src.descriptions[0] == "sigma_h" and src.crs.to_epsg() == 32632
        sigma = src.read(1)
    lo, hi = np.nanpercentile(sigma, [2, 98])
    # the ramp is fitted to the 2nd-98th percentile (QGIS's histogram: within 2 % of range)
    assert err["minimum"] == pytest.approx(lo, abs=0.02 * (hi - lo))
    assert err["maximum"] == pytest.approx(hi, abs=0.02 * (hi - lo))
    assert err["items"][0][0] == err["minimum"] and err["items"][-1][0] == \
        pytest.approx(err["maximum"])

    q = facts["quality"]
    assert q["crs"] == q["ortho_crs"] == "EPSG:32632"
    assert q["renderer"] == "singlebandpseudocolor" and q["suffix"] == " m"
    assert q["band"] == 3  # the ground size of a photo pixel (m)
    with rasterio.open(tmp_path / "quality.tif") as src:
        assert src.descriptions[2] == "pixel_ground_size_m"
        lo, hi = np.nanpercentile(src.read(3), [2, 98])
    assert q["minimum"] == pytest.approx(lo, abs=0.02 * (hi - lo))
    assert q["maximum"] == pytest.approx(hi, abs=0.02 * (hi - lo))

    # the model calibrate -> viewshed writes the CLI's viewshed of the CLI's camera
    assert facts["model"]["children"] == ["cal", "vs"]
    assert facts["model"]["result"] == str(tmp_path / "model_viewshed.tif")
    ref = _cli_product(demo, "viewshed.tif", ["viewshed", scene.folder / "camera.json",
                                              "--dem", scene.dem, "--dem-crs", "EPSG:32632"])
    _same_raster(ref, tmp_path / "model_viewshed.tif")

    mp = facts["monoplot"]
    assert mp["crs"] == "EPSG:32632" and mp["count"] == 3
    assert ".gpkg" in mp["command"][0] and "memory" not in mp["command"][0]

    assert facts["setting"] == "glmono viewshed: fake glmono ran viewshed"

    bad = facts["bad"]
    cli_res = subprocess.run([GLMONO, "viewshed", str(scene.folder / "camera.json"),
                              "--dem", str(scene.photo), "-o", str(tmp_path / "x.tif")],
                             capture_output=True, text=True)
    line = cli_res.stderr.strip().splitlines()[-1][len("Error: "):]
    assert bad["raised"] is not None and line in bad["raised"]
    assert not bad["exists"]
    assert bad["raised"] == f"glmono viewshed: {line}"  # one line, nothing else
    log = "\n".join(bad["log"])
    assert "Traceback" not in log and "File \"" not in log and "Warning" not in log
