"""Running the ``glmono`` command for a Processing algorithm (no QGIS import here).

:func:`run` starts ``glmono <command> ...`` as a subprocess with ``GLMONO_PROGRESS=1``
(its tqdm bars on stderr even though stderr is a pipe), and reports to a feedback object
with QgsProcessingFeedback's methods (``setProgress`` 0–100, ``setProgressText``,
``pushInfo``, ``pushWarning``, ``pushConsoleInfo``, ``pushCommandInfo``,
``isCanceled``): tqdm lines become progress, ``Warning: ...`` lines warnings, other
stderr lines log lines, stdout (tables) console text. On Cancel the process gets SIGTERM
(glmono then removes its temporary files, so no partial output is left) and
:class:`Cancelled` is raised; a failed run raises :class:`GlmonoFailed` carrying
glmono's one-line ``Error: ...`` message.
"""

from __future__ import annotations

import os
import queue
import re
import shlex
import shutil
import subprocess
import sys
import threading
from pathlib import Path

#: the file `glmono qgis-plugin install` writes beside this module: the glmono command
#: that installed the plugin (e.g. inside a virtual environment)
RECORDED_COMMAND = Path(__file__).with_name("glmono_command.txt")
#: environment variable that names the glmono command (overrides PATH)
ENV_COMMAND = "GLMONO_COMMAND"
#: the end of a tqdm line: "[00:01<00:02, 5.30tile/s]" or "[00:01, 987px/s]"
_TQDM_TAIL = re.compile(r"\[\d+:\d\d(?::\d\d)?(?:<[^\],]*)?(?:,[^\]]*)?\]\s*$")
_TQDM_PERCENT = re.compile(r"(\d{1,3})%\|")
#: Python variables of QGIS's own interpreter that would break another Python
_FOREIGN_ENV = ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "PYTHONEXECUTABLE",
                "VIRTUAL_ENV")


class GlmonoFailed(Exception):
    """glmono exited with an error; ``str()`` is its one-line message."""


class GlmonoNotFound(GlmonoFailed):
    """No glmono command could be found."""


class Cancelled(Exception):
    """The user cancelled; the subprocess was stopped."""


def find_glmono(configured: str | None = None) -> str:
    """The glmono executable: the Processing setting, else $GLMONO_COMMAND, else the
    command that installed the plugin, else ``glmono`` on PATH, else a virtual
    environment in the usual places (~/.venv, ~/venv, ~/.local/bin)."""
    candidates = [configured, os.environ.get(ENV_COMMAND)]
    if RECORDED_COMMAND.is_file():
        candidates.append(RECORDED_COMMAND.read_text(encoding="utf-8").strip())
    for c in candidates:
        if c and c.strip():
            found = shutil.which(c.strip()) or (c.strip() if Path(c.strip()).is_file()
                                                else None)
            if found:
                return found
            if c is configured:
                raise GlmonoNotFound(f"the glmono command set in the Processing options "
                                     f"({c}) does not exist")
    found = shutil.which("glmono")
    if found:
        return found
    exe = "glmono.exe" if sys.platform == "win32" else "glmono"
    sub = "Scripts" if sys.platform == "win32" else "bin"
    home = Path.home()
    for venv in (home / ".venv", home / "venv", home / ".local"):
        p = venv / sub / exe
        if p.is_file():
            return str(p)
    raise GlmonoNotFound("the glmono command was not found: install glmono (pip install "
                         "glmono), then run `glmono qgis-plugin install`, or set its path "
                         "in Processing > Options > Providers > glmono")


def child_environment(base: dict | None = None) -> dict:
    """The environment for glmono: QGIS's Python variables removed, progress bars on."""
    env = dict(os.environ if base is None else base)
    for key in _FOREIGN_ENV:
        env.pop(key, None)
    # Python's own warnings (a library's) off: glmono's warnings come through its log
    env.update(GLMONO_PROGRESS="1", PYTHONIOENCODING="utf-8", PYTHONUNBUFFERED="1",
               PYTHONWARNINGS="ignore")
    return env


def parse_progress(line: str):
    """A tqdm status line → (description, percent or None); None if not a tqdm line."""
    if not _TQDM_TAIL.search(line):
        return None
    m = _TQDM_PERCENT.search(line)
    desc = line.split(": ", 1)[0].strip() if ": " in line else ""
    return desc, (float(m.group(1)) if m else None)


def error_message(stderr_lines, returncode: int) -> str:
    """glmono's one-line error (its last ``Error: ...`` line, without the prefix)."""
    for line in reversed(stderr_lines):
        if line.startswith("Error: "):
            return line[len("Error: "):].strip()
    tail = next((s for s in reversed(stderr_lines) if s.strip()), "")
    return f"glmono exited with code {returncode}" + (f": {tail.strip()}" if tail else "")


def _pump(stream, kind, out: queue.Queue):
    """Queue a text stream's lines; universal newlines split tqdm's carriage returns."""
    for line in iter(stream.readline, ""):
        if line.strip():
            out.put((kind, line.rstrip("\n")))
    out.put((kind, None))


def run(argv: list[str], feedback, executable: str | None = None, poll_s: float = 0.1,
        terminate_wait_s: float = 10.0) -> list[str]:
    """Run ``glmono *argv`` reporting to ``feedback``; returns glmono's stdout lines.

    Raises GlmonoFailed (message = glmono's one-line error) on a non-zero exit,
    Cancelled when ``feedback.isCanceled()`` turned true (the process is terminated,
    then killed after ``terminate_wait_s``).
    """
    exe = executable or find_glmono()
    cmd = [exe, *map(str, argv)]
    if hasattr(feedback, "pushCommandInfo"):
        feedback.pushCommandInfo(subprocess.list2cmdline(cmd) if sys.platform == "win32"
                                 else shlex.join(cmd))
    try:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                stdin=subprocess.DEVNULL, text=True, encoding="utf-8",
                                errors="replace", env=child_environment(),
                                creationflags=getattr(subprocess, "CREATE_NO_WINDOW", 0))
    except OSError as exc:
        raise GlmonoFailed(f"cannot start {exe}: {exc.strerror or exc}") from None
    lines: queue.Queue = queue.Queue()
    threads = [threading.Thread(target=_pump, args=(s, k, lines), daemon=True)
               for s, k in ((proc.stdout, "out"), (proc.stderr, "err"))]
    for t in threads:
        t.start()
    stdout, stderr, open_streams, cancelled, asked, stage = [], [], 2, False, False, None
    while open_streams:
        if not asked and feedback.isCanceled():
            asked = True  # a run that has already ended is not undone
            cancelled = _stop(proc, terminate_wait_s)
        try:
            kind, line = lines.get(timeout=poll_s)
        except queue.Empty:
            continue
        if line is None:
            open_streams -= 1
        elif kind == "out":
            stdout.append(line)
            feedback.pushConsoleInfo(line)
        else:
            stage = _stderr_line(line, feedback, stderr, stage)
    code = proc.wait()
    for t in threads:
        t.join(timeout=1.0)
    proc.stdout.close()
    proc.stderr.close()
    if cancelled:
        raise Cancelled(f"glmono {argv[0]}: cancelled (no output written)")
    if code != 0:
        raise GlmonoFailed(error_message(stderr, code))
    feedback.setProgress(100.0)
    return stdout


def _stderr_line(line, feedback, stderr, stage):
    """Route one stderr line; returns the current progress stage (tqdm description)."""
    prog = parse_progress(line)
    if prog is not None:
        desc, pct = prog
        if desc and desc != stage:
            feedback.setProgressText(f"glmono {desc}")
            stage = desc
        if pct is not None:
            feedback.setProgress(min(100.0, max(0.0, pct)))
        return stage
    stderr.append(line)
    if line.startswith("Warning: "):
        if hasattr(feedback, "pushWarning"):
            feedback.pushWarning(line[len("Warning: "):])
        else:  # QGIS < 3.16
            feedback.reportError(line, False)
    elif not line.startswith("Error: "):
        feedback.pushInfo(line)
    return stage


def _stop(proc, wait_s) -> bool:
    """SIGTERM (glmono unwinds like Ctrl-C and removes its temporary files), then kill;
    False if the process had already ended."""
    if proc.poll() is not None:
        return False
    proc.terminate()
    try:
        proc.wait(timeout=wait_s)
    except subprocess.TimeoutExpired:
        proc.kill()
    return True
