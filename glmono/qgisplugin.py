"""The QGIS plugin that glmono ships: where it is, installing it into a profile, zipping it.

The plugin's source is the repository's ``qgis_plugin/glmono/`` folder, installed with
the package as ``glmono.qgis_plugin`` (package data: nothing here imports it, and it
never imports glmono). :func:`install` copies it into a QGIS profile's
``python/plugins/glmono``, records the glmono command that installed it (so the plugin
finds a glmono inside a virtual environment) and marks it enabled in the profile's
``QGIS/QGIS3.ini``; :func:`build_zip` makes the zip QGIS's plugin manager installs.
"""

from __future__ import annotations

import os
import shutil
import sys
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path

from .errors import InputError

#: the plugin's folder name (= its module name in QGIS)
PLUGIN_NAME = "glmono"
#: written into the installed plugin: the glmono command (see qgis_plugin/glmono/runner.py)
COMMAND_FILE = "glmono_command.txt"
#: never copied or zipped
_IGNORED = ("__pycache__", "*.pyc", COMMAND_FILE)


def plugin_source() -> Path:
    """The plugin folder shipped with glmono (holds metadata.txt)."""
    from importlib import resources

    try:
        folder = Path(str(resources.files("glmono.qgis_plugin")))
    except ModuleNotFoundError:  # an editable install made before the plugin existed
        folder = Path(__file__).resolve().parents[1] / "qgis_plugin" / PLUGIN_NAME
    if not (folder / "metadata.txt").is_file():
        raise InputError(f"{folder}: the QGIS plugin is missing from this glmono "
                         "installation (reinstall glmono)")
    return folder


def profiles_root() -> Path:
    """QGIS's folder of user profiles: $QGIS_CUSTOM_CONFIG_PATH/profiles when set (as
    QGIS does), else the platform's QGIS3/profiles."""
    custom = os.environ.get("QGIS_CUSTOM_CONFIG_PATH")
    if custom:
        return Path(custom) / "profiles"
    home = Path.home()
    if sys.platform == "win32":
        base = Path(os.environ.get("APPDATA", home / "AppData" / "Roaming"))
    elif sys.platform == "darwin":
        base = home / "Library" / "Application Support"
    else:
        base = Path(os.environ.get("XDG_DATA_HOME") or home / ".local" / "share")
    return base / "QGIS" / "QGIS3" / "profiles"


def default_profile() -> Path:
    """The user's default QGIS profile (profiles.ini's defaultProfile, else 'default')."""
    root = profiles_root()
    name = "default"
    ini = root / "profiles.ini"
    if ini.is_file():
        for line in ini.read_text(encoding="utf-8", errors="replace").splitlines():
            key, _, value = line.partition("=")
            if key.strip() == "defaultProfile" and value.strip():
                name = value.strip()
    return root / name


def glmono_command() -> str | None:
    """The glmono executable running now (beside this Python, e.g. in a venv), or None."""
    exe = "glmono.exe" if sys.platform == "win32" else "glmono"
    beside = Path(sys.executable).parent / exe
    if beside.is_file():
        return str(beside)
    argv0 = Path(sys.argv[0]) if sys.argv and sys.argv[0] else None
    if argv0 is not None and argv0.name.startswith("glmono") and argv0.is_file():
        return str(argv0.resolve())
    return shutil.which("glmono")


@dataclass(frozen=True)
class Installed:
    """What :func:`install` did: the plugin folder, the recorded glmono command (or None),
    whether an older copy was replaced and whether the plugin was enabled."""

    folder: Path
    command: str | None
    replaced: bool
    enabled: bool


def install(profile: str | os.PathLike | None = None, enable: bool = True,
            command: str | None = None) -> Installed:
    """Copy the plugin into ``profile``/python/plugins/glmono (default: the user's
    default profile, made if QGIS never ran); an installed glmono plugin is replaced as
    a whole (copied beside it, then swapped). command : the glmono command to record
    (default: :func:`glmono_command`). enable : mark it enabled in QGIS/QGIS3.ini.
    """
    if profile is None:
        profile_dir = default_profile()
        profile_dir.mkdir(parents=True, exist_ok=True)
    else:
        profile_dir = Path(profile)
        if not profile_dir.is_dir():
            raise InputError(f"{profile_dir}: no such folder (give a QGIS profile folder, "
                             "e.g. .../QGIS3/profiles/default)", input="profile")
    plugins = profile_dir / "python" / "plugins"
    plugins.mkdir(parents=True, exist_ok=True)
    dest = plugins / PLUGIN_NAME
    if dest.exists() and not (dest / "metadata.txt").is_file():
        raise InputError(f"{dest}: exists and is not a QGIS plugin; move it away first")
    command = command if command is not None else glmono_command()
    tmp = plugins / f".{PLUGIN_NAME}.tmp-{uuid.uuid4().hex[:8]}"
    old = plugins / f".{PLUGIN_NAME}.old-{uuid.uuid4().hex[:8]}"
    try:
        shutil.copytree(plugin_source(), tmp, ignore=shutil.ignore_patterns(*_IGNORED))
        if command:
            (tmp / COMMAND_FILE).write_text(command + "\n", encoding="utf-8")
        replaced = dest.exists()
        if replaced:
            os.replace(dest, old)
        os.replace(tmp, dest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)
    if enable:
        enable_in_profile(profile_dir)
    return Installed(dest, command, replaced, enable)


def enable_in_profile(profile_dir: Path, name: str = PLUGIN_NAME) -> Path:
    """Set ``name=true`` under [PythonPlugins] of the profile's QGIS/QGIS3.ini (where QGIS
    keeps which plugins are on), editing only that line; returns the ini path."""
    ini = Path(profile_dir) / "QGIS" / "QGIS3.ini"
    ini.parent.mkdir(parents=True, exist_ok=True)
    lines = ini.read_text(encoding="utf-8").splitlines() if ini.is_file() else []
    entry = f"{name}=true"
    start = next((i for i, s in enumerate(lines) if s.strip() == "[PythonPlugins]"), None)
    if start is None:
        lines += ([""] if lines and lines[-1].strip() else []) + ["[PythonPlugins]", entry]
    else:
        end = next((i for i in range(start + 1, len(lines))
                    if lines[i].startswith("[")), len(lines))
        hit = next((i for i in range(start + 1, end)
                    if lines[i].split("=", 1)[0].strip() == name), None)
        if hit is None:
            lines.insert(start + 1, entry)
        else:
            lines[hit] = entry
    tmp = ini.with_name(f".{ini.name}.tmp-{uuid.uuid4().hex[:8]}")
    tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    os.replace(tmp, ini)
    return ini


def build_zip(path: str | os.PathLike, overwrite: bool = False) -> list[str]:
    """Write the plugin zip (one top folder ``glmono/``) that QGIS's plugin manager
    installs ("Install from ZIP"); returns the archive's member names."""
    from .io import atomic_path

    if not str(path).lower().endswith(".zip"):
        raise InputError(f"{path}: the plugin archive must be a .zip file")
    source = plugin_source()
    names = []
    with atomic_path(path, overwrite=overwrite) as tmp:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            for file in sorted(source.rglob("*")):
                rel = file.relative_to(source)
                if file.is_dir() or any(rel.match(p) or p in rel.parts for p in _IGNORED):
                    continue
                name = f"{PLUGIN_NAME}/{rel.as_posix()}"
                zf.write(file, name)
                names.append(name)
    return names
