"""glmono.workflow: one workflow under every front end.

The same inputs through the CLI, ``glmono batch`` and the web app's exports give the same
files; no library module imports the CLI; no library error names a command-line flag,
each front end words the input an error is about in its own terms.
"""

from __future__ import annotations

import ast
import pickle
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli

from glmono.errors import DemError, GlmonoError, InputError, ManifestError, worded

PACKAGE = Path(__file__).resolve().parents[1] / "glmono"
LIBRARY = [p for p in PACKAGE.rglob("*.py") if "cli" not in p.relative_to(PACKAGE).parts]
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z-]+")


def _imports(tree, path):
    """Absolute names of the modules that ``path``'s import statements name."""
    package = ["glmono", *path.relative_to(PACKAGE).parts[:-1]]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            yield mod
            yield from (f"{mod}.{a.name}" for a in node.names)


def test_no_library_module_imports_the_cli():
    assert len(LIBRARY) > 30
    bad = {str(p.relative_to(PACKAGE)): sorted(m for m in _imports(ast.parse(p.read_text()), p)
                                               if m == "glmono.cli" or
                                               m.startswith("glmono.cli."))
           for p in LIBRARY}
    assert {k: v for k, v in bad.items() if v} == {}


def _raised_text(node):
    """The string pieces of a raise statement's exception."""
    for sub in ast.walk(node.exc):
        if isinstance(sub, ast.Constant) and isinstance(sub.value, str):
            yield sub.value


def test_no_library_error_names_a_flag():
    raises = 0
    named = []
    for p in LIBRARY:
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.Raise) and node.exc is not None:
                raises += 1
                text = "".join(_raised_text(node))
                # the web app may tell how to restart its own launcher (glmono serve)
                if FLAG.search(text) and "glmono serve" not in text:
                    named.append(f"{p.name}:{node.lineno}: {text}")
    assert raises > 150  # the scan sees the library's raises
    assert named == []


def test_no_library_error_names_a_command():
    """Nor a front end's command ("use glmono calibrate"): the web app's user has none to
    type; each front end says how it goes on (the CLI its commands, the web app its
    panels). Only the web app names its own launcher, glmono serve."""
    from glmono.cli.main import SUBCOMMANDS

    commands = re.compile(rf"\bglmono ({'|'.join(SUBCOMMANDS)})\b")
    named = []
    for p in LIBRARY:
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.Raise) and node.exc is not None:
                hit = commands.search("".join(_raised_text(node)))
                if hit and not (hit.group(1) == "serve" and "server" in p.parts):
                    named.append(f"{p.name}:{node.lineno}: {hit.group(0)}")
    assert len(commands.pattern) > 60  # the CLI's commands are known
    assert named == []


def test_a_registration_refusal_is_worded_by_each_front_end():
    """The library's refusal names no front end; the CLI adds its flags and glmono
    calibrate, the web app its GCP panel and mask upload, glmono batch its column."""
    from glmono.batch_manifest import COLUMNS
    from glmono.cli.options import FLAGS
    from glmono.errors import RegistrationError
    from glmono.server.folder import FIELDS

    exc = RegistrationError("the photo shows too little sky", input="gcps")
    assert worded(exc, FLAGS) == ("the photo shows too little sky (--gcps GCPS.csv, "
                                  "--mask MASK.png; or pick GCPs by hand and run glmono "
                                  "calibrate)")
    web = worded(exc, FIELDS)
    assert web.startswith("the photo shows too little sky (here: pick a few GCPs by hand")
    assert "Mask…" in web and "glmono" not in web and not FLAG.search(web)
    assert worded(exc, COLUMNS) == "manifest column gcps: the photo shows too little sky"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _top_level_names(tree) -> set[str]:
    """The names a module defines itself: functions, classes and assignments at module
    level (inside module-level if/try/with blocks too); imported names are not counted."""
    names: set[str] = set()

    def visit(body):
        for n in body:
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names.add(n.name)
            elif isinstance(n, ast.Assign):
                names.update(s.id for t in n.targets for s in ast.walk(t)
                             if isinstance(s, ast.Name))
            elif isinstance(n, (ast.AnnAssign, ast.AugAssign)) and \
                    isinstance(n.target, ast.Name):
                names.add(n.target.id)
            elif isinstance(n, (ast.If, ast.Try, ast.With)):
                for block in (n.body, getattr(n, "orelse", []), getattr(n, "finalbody", []),
                              *(h.body for h in getattr(n, "handlers", []))):
                    visit(block)

    visit(tree.body)
    return names


def test_imports_name_the_module_that_defines_the_name():
    """Every ``from glmono.X import name`` in the package, the tests, the benchmarks and the
    examples names the module that defines ``name`` (or a submodule), never one that
    merely imports it from elsewhere; only the package itself (``from glmono import …``,
    the public path) re-exports. The tests' helper modules (``from scenes import …``,
    ``from conftest import …``) are held to the same rule."""
    root = PACKAGE.parent
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    modules.update({p.stem: p for p in (root / "tests").glob("*.py")})
    defined = {m: _top_level_names(ast.parse(p.read_text())) for m, p in modules.items()}
    files = [p for d in ("glmono", "tests", "benchmarks", "examples")
             for p in (root / d).rglob("*.py")]
    checked, bad = 0, []
    for p in files:
        own = _module_name(p).split(".") if p.is_relative_to(PACKAGE) else []
        package = own if p.name == "__init__.py" else own[:-1]
        for node in ast.walk(ast.parse(p.read_text())):
            if not isinstance(node, ast.ImportFrom):
                continue
            base = package[:len(package) - node.level + 1] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            if mod == "glmono" or mod not in modules:
                continue
            for a in node.names:
                checked += 1
                if a.name not in defined[mod] and f"{mod}.{a.name}" not in modules:
                    bad.append(f"{p.relative_to(root)}:{node.lineno}: {a.name} from {mod}")
    assert checked > 500  # the scan sees the imports
    assert bad == []


def test_errors_carry_their_input_through_pickling():
    exc = DemError("dem.tif: the DEM has no CRS", input="dem_crs")
    back = pickle.loads(pickle.dumps(exc))
    assert type(back) is DemError and back.input == "dem_crs" and str(back) == str(exc)
    assert isinstance(ManifestError("x"), InputError)
    assert GlmonoError("no input").input is None


def test_each_front_end_words_the_input():
    from glmono.batch_manifest import COLUMNS
    from glmono.cli.options import FLAGS
    from glmono.dem import load_dem
    from glmono.server.folder import FIELDS

    exc = InputError("out.tif: output exists", input="overwrite")
    assert worded(exc, FLAGS) == "out.tif: output exists (--overwrite replaces it)"
    res = InputError("the cell size must be positive", input="res")
    assert worded(res, FLAGS) == "--res: the cell size must be positive"
    assert worded(res, COLUMNS) == "manifest column res: the cell size must be positive"
    assert worded(res, {}) == str(res)
    assert worded(ValueError("plain"), FLAGS) == "plain"
    # a DEM without a CRS, read by the library: no flag; each front end names its own
    import rasterio

    dem = Path(__file__).parent / "_nocrs.tif"
    try:
        with rasterio.open(dem, "w", driver="GTiff", width=4, height=4, count=1,
                           dtype="float32", transform=rasterio.transform.from_origin(
                               0, 40, 10, 10)) as dst:
            dst.write(np.ones((1, 4, 4), np.float32))
        with pytest.raises(DemError) as err:
            load_dem(dem)
    finally:
        dem.unlink(missing_ok=True)
    assert err.value.input == "dem_crs" and not FLAG.search(str(err.value))
    assert worded(err.value, FLAGS).startswith("--dem-crs: ")
    assert "manifest column dem_crs" in worded(err.value, COLUMNS)
    assert "Project dialog's DEM CRS field" in worded(err.value, FIELDS)


def test_check_options_names_each_input():
    from glmono.workflow import check_options

    for kw, name in [({"res": 0}, "res"), ({"res": float("nan")}, "res"),
                     ({"bounds": (1, 0, 0, 1)}, "bounds"), ({"stride": 0}, "stride"),
                     ({"stride": 1.5}, "stride"), ({"pixel_sigma": -1}, "pixel_sigma"),
                     ({"dem_sigma": float("inf")}, "dem_sigma"), ({"draws": 1}, "draws"),
                     ({"max_distance": -5}, "max_distance"),
                     ({"memory_limit": 0}, "memory_limit")]:
        with pytest.raises(InputError) as err:
            check_options(**kw)
        assert err.value.input == name, kw
    check_options(res=2.0, bounds=(0, 0, 1, 1), stride=2, pixel_sigma=0, dem_sigma=0.5,
                  draws=2, max_distance=10, memory_limit=1)


# ------------------------------------------------------------ same files, every front end

@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    from glmono.demo import make_scene

    return make_scene(tmp_path_factory.mktemp("workflow") / "scene")


def _read(path):
    import rasterio

    with rasterio.open(path) as src:
        return src.read(), src.transform, src.crs, src.profile["dtype"]


def _same_file(a, b):
    da, ta, ca, ka = _read(a)
    db, tb, cb, kb = _read(b)
    assert (da.shape, ta, ca, ka) == (db.shape, tb, cb, kb), (a, b)
    assert np.array_equal(da, db), (a, b)


@pytest.mark.slow
def test_cli_batch_and_web_app_write_the_same_files(demo, tmp_path):
    """The demo scene's ortho and viewshed, made from the same photo, camera and DEM by
    ``glmono ortho``/``glmono viewshed``, by ``glmono batch`` and by the web app's
    exports: bit for bit the same files (data, grid, CRS, sample type)."""
    pytest.importorskip("distributed")
    pytest.importorskip("fastapi")
    from serve_helpers import app_client

    cam = demo.folder / "truth_camera.json"
    cli_dir = tmp_path / "cli"
    cli_dir.mkdir()
    for args in (["ortho", demo.photo, cam, "--dem", demo.dem, "-o", cli_dir / "ortho.tif"],
                 ["viewshed", cam, "--dem", demo.dem, "-o", cli_dir / "viewshed.tif"]):
        r = run_cli(*args, "-q")
        assert r.exit_code == 0, r.output

    manifest = tmp_path / "jobs.csv"
    manifest.write_text(f"id,photo,camera,dem,products\nj,{demo.photo},{cam},{demo.dem},"
                        "ortho;viewshed\n")
    r = run_cli("batch", str(manifest), "-o", str(tmp_path / "batch"),
                "--workers", "1", "-q")
    assert r.exit_code == 0, r.output

    web = tmp_path / "web"
    web.mkdir()
    for name in ("photo.jpg", "dem.tif"):
        shutil.copy(demo.folder / name, web / name)
    shutil.copy(cam, web / "camera.json")
    downloads = tmp_path / "downloads"
    downloads.mkdir()
    with app_client(web) as client:
        for name in ("ortho.tif", "viewshed.tif"):
            res = client.get(f"/api/export/{name}")
            assert res.status_code == 200, res.text
            (downloads / name).write_bytes(res.content)

    for name in ("ortho.tif", "viewshed.tif"):
        _same_file(cli_dir / name, tmp_path / "batch" / "j" / name)
        _same_file(cli_dir / name, downloads / name)
    data = _read(cli_dir / "ortho.tif")[0]
    seen = _read(cli_dir / "viewshed.tif")[0][0]
    assert data[-1].mean() > 0.2 * 255 and (seen == 1).mean() > 0.2  # not empty files


# ------------------------------------------------------------------ the API's shape
def _library_functions():
    """(qualified name, function) of every public module-level function defined in a
    library module (glmono.cli left out: its functions are click commands)."""
    import importlib
    import inspect
    import pkgutil

    import glmono

    for info in pkgutil.walk_packages(glmono.__path__, "glmono."):
        if info.name.startswith("glmono.cli"):
            continue
        mod = importlib.import_module(info.name)
        for name, fn in vars(mod).items():
            if (not name.startswith("_") and inspect.isfunction(fn)
                    and fn.__module__ == info.name):
                yield f"{info.name}.{name}", fn


def _params(fn):
    import inspect

    return list(inspect.signature(fn).parameters.values())


def _positional(fn):
    return [p.name for p in _params(fn)
            if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]


#: products that must keep the shape (camera, terrain[, data], *, options)
PRODUCTS = {
    "glmono.lookup.compute_lut": None, "glmono.lookup.iter_lut": None,
    "glmono.lookup.pixel_to_world": "uv", "glmono.ortho.orthorectify": "photo",
    "glmono.ortho.iter_ortho": "photo", "glmono.ortho.ortho_grid": None,
    "glmono.viewshed.viewshed": None, "glmono.viewshed.visible_cells": None,
    "glmono.errormap.error_map": None, "glmono.errormap.ortho_values": "emap",
    "glmono.monoplot.monoplot": "geometries", "glmono.vectors.project": "geometries",
    "glmono.labels.label_map": "labels", "glmono.uncertainty.propagate": "xyz",
    "glmono.uncertainty.ground_sigma_at": "uv", "glmono.uncertainty.vertex_sigma": "uv",
    "glmono.uncertainty_exact.ground_sigma_exact": "uv",
    "glmono.register.auto_gcps": "photo_rgb",
}


def test_products_take_camera_terrain_data_then_keyword_options():
    """Every function whose first parameters are (camera, terrain) has at most one more
    positional parameter (its data) and keyword-only options; no function takes the
    terrain before the camera; the named products keep that shape; the workflow's
    make_x take (output, camera, terrain, data, *, options)."""
    funcs = dict(_library_functions())
    assert set(PRODUCTS) <= set(funcs)
    bad = {}
    for name, fn in funcs.items():
        pos = _positional(fn)
        if pos[:2] == ["camera", "terrain"] and len(pos) > 3:
            bad[name] = pos
        if "camera" in pos and "terrain" in pos and pos.index("camera") > pos.index("terrain"):
            bad[name] = pos
        if name.startswith("glmono.workflow.make_") and "camera" in pos:
            if pos[:3] != ["output", "camera", "terrain"] or len(pos) > 4:
                bad[name] = pos
    assert bad == {}
    for name, data in PRODUCTS.items():
        assert _positional(funcs[name]) == ["camera", "terrain"] + ([data] if data else [])
    for name in ("glmono.area.areas", "glmono.area.surface_area"):
        assert _positional(funcs[name])[0] == "terrain"


def test_writers_take_the_path_first_and_keyword_options():
    """write_x(path, result, ...): every public write_* and plot_* function's (and the
    overlay's and the demo's figure's) first parameter is ``path``, and ``overwrite``
    (where it has one) is keyword-only."""
    writers = {n: fn for n, fn in _library_functions()
               if n.rsplit(".", 1)[1].startswith(("write_", "plot_"))
               or n in ("glmono.overlay.draw_overlay", "glmono.demo.summary_figure")}
    assert {"glmono.lookup.write_lut", "glmono.ortho.write_ortho",
            "glmono.viewshed.write_viewshed", "glmono.batch.write_results",
            "glmono.register.write_gcps_csv", "glmono.report.plot_residuals"} <= set(writers)
    bad = {n: [p.name for p in _params(fn)] for n, fn in writers.items()
           if _params(fn)[0].name != "path" or any(
               p.name == "overwrite" and p.kind != p.KEYWORD_ONLY for p in _params(fn))}
    assert bad == {}


def test_the_order_before_gives_a_type_error_naming_the_new_one(tmp_path):
    from scenes import hills, hills_camera

    from glmono.area import areas
    from glmono.lookup import Lut, write_lut
    from glmono.ortho import orthorectify, write_ortho
    from glmono.photo import Photo
    from glmono.workflow import make_ortho

    terrain = hills(20, 20, 10.0)
    cam = hills_camera(image_size=(40, 30), f=30.0)
    photo = Photo(np.zeros((30, 40, 3), np.uint8), ("red", "green", "blue"))
    with pytest.raises(TypeError, match=r"orthorectify\(camera, terrain, photo.*camera "
                                        r"comes first, got Photo"):
        orthorectify(photo, cam, terrain)
    with pytest.raises(TypeError, match=r"write_ortho\(path, camera, terrain, photo"):
        write_ortho(tmp_path / "o.tif", photo, cam, terrain)
    with pytest.raises(TypeError, match=r"make_ortho\(output, camera, terrain, photo"):
        make_ortho(tmp_path / "o.tif", photo, cam, terrain)
    lut = Lut(np.full((30, 40, 4), np.nan), terrain.crs_wkt(), None, 10.0)
    with pytest.raises(TypeError, match=r"write_lut\(path, lut.*path comes first, got Lut"):
        write_lut(lut, tmp_path / "lut.npz")
    with pytest.raises(TypeError, match=r"areas\(terrain, geometries.*got list"):
        areas([], terrain)
    with pytest.raises(TypeError, match="positional argument"):  # options: keyword-only
        orthorectify(cam, terrain, photo, 2.0)
    assert list(tmp_path.iterdir()) == []


def test_one_progress_convention():
    """glmono.progress: progress(n, total) from the library; open_bar opens the front
    end's bar at the first call with the total it brings, bar_progress adapts a bar."""
    from glmono.progress import bar_progress, open_bar, report

    class Bar:
        def __init__(self, total=None, desc="", unit=""):
            self.total, self.desc, self.unit, self.n, self.closed = total, desc, unit, 0, False

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.closed = True

        def update(self, n=1):
            self.n += n

    made = []

    def factory(**kw):
        made.append(Bar(**kw))
        return made[-1]

    with open_bar(factory, "lut", "px") as prog:
        assert made == []  # nothing shown before the work reports
        report(prog, 0, 12)
        report(prog, 5, 12)
        report(prog, 7, 12)
    assert [(b.total, b.desc, b.unit, b.n, b.closed) for b in made] == [
        (12, "lut", "px", 12, True)]
    with open_bar(None, "lut", "px") as prog:
        assert prog is None
    report(None, 3, 4)  # silent
    bar = Bar(total=100)
    p = bar_progress(bar)
    p(3, None)
    p(2, 40)
    assert (bar.total, bar.n) == (40, 5)
