"""The wheel ships the shaders: built with `pip wheel .` and imported from elsewhere."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_wheel_contains_and_finds_its_shaders(tmp_path):
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                          str(tmp_path / "dist"), str(ROOT)], capture_output=True, text=True)
    if res.returncode != 0:
        pytest.fail(f"pip wheel failed: {res.stderr[-2000:]}")
    wheel = next((tmp_path / "dist").glob("glmono-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    shipped = {Path(n).name for n in names if n.startswith("glmono/shaders/")}
    expected = {p.name for p in (ROOT / "shaders").glob("*.glsl")}
    assert expected and expected <= shipped
    plugin = {n[len("glmono/qgis_plugin/"):] for n in names
              if n.startswith("glmono/qgis_plugin/")}  # `glmono qgis-plugin` copies it
    assert {"__init__.py", "metadata.txt", "provider.py", "algorithm.py", "spec.py",
            "runner.py", "icon.svg", "styles/viewshed.qml", "styles/error.qml",
            "styles/ortho_quality.qml"} <= plugin
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target",
                    str(target), str(wheel)], check=True)
    code = ("import glmono, sys; from glmono.gl.programs import shader_source; "
            "assert glmono.__file__.startswith(sys.argv[1]), glmono.__file__; "
            "src = shader_source('refine.glsl'); assert 'dcam_undistort' in src; "
            "from glmono.gl.context import get_context; from glmono.gl.passes import Scene;"
            "from glmono.gl.programs import build_compute; build_compute(get_context(), "
            "'refine.glsl'); print('ok')")
    res = subprocess.run([sys.executable, "-c", code, str(target)], capture_output=True,
                         text=True, cwd=tmp_path, env={"PYTHONPATH": str(target),
                                                       "PATH": "/usr/bin:/bin"})
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"
