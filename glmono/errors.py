"""The one root error class of glmono and its families.

Every error that glmono raises on purpose derives from :class:`GlmonoError`, mixed with
the built-in class that fits (as rasterio does), so callers can catch either.

An error about one input names it in the library's own terms in :attr:`GlmonoError.input`
(the keyword of the function that takes it: ``"dem_crs"``, ``"res"``, ``"bounds"``,
``"max_distance"``, ``"overwrite"``, ...) and never names a front end's control: the
message says what is wrong, each front end says where to fix it with :func:`worded` and
its own names (the CLI its flags, ``glmono batch`` its manifest columns, the web app the
fields of its Project dialog).
"""

from __future__ import annotations


class GlmonoError(Exception):
    """Root of all errors raised by glmono on purpose.

    input : the library name of the input the error is about (see the module docstring),
    or None when it is about no single input.
    """

    def __init__(self, *args, input: str | None = None):
        super().__init__(*args)
        self.input = input

    def __reduce__(self):  # keep ``input`` through pickling (Dask workers)
        return _rebuild, (type(self), self.args, self.input)


def _rebuild(cls, args, input):
    return cls(*args, input=input)


class CameraError(GlmonoError, ValueError):
    """A camera file or camera parameters are missing, malformed or invalid."""


class DemError(GlmonoError, ValueError):
    """A DEM cannot be read, has no CRS, is all nodata, or does not fit the request."""


class GcpError(GlmonoError, ValueError):
    """A GCP table is malformed or cannot support the requested adjustment."""


class CalibrationError(GlmonoError, RuntimeError):
    """The camera adjustment failed to find an acceptable solution."""


class InputError(GlmonoError, ValueError):
    """Any other bad user input: photos, vectors, options, output paths."""


class ManifestError(InputError):
    """A batch manifest that cannot be run (named row, named problem)."""


class RenderError(GlmonoError, RuntimeError):
    """The OpenGL renderer is unavailable or failed."""


class RegistrationError(GlmonoError, RuntimeError):
    """Automatic registration found no camera it can vouch for (no sky, an ambiguous or
    unmatched skyline); the message says what to give instead."""


def worded(exc: BaseException, names: dict[str, str]) -> str:
    """``exc``'s message in a front end's words: where its input is in ``names``, the
    front end's name for that input is added, as ``"NAME: message"``, or through the
    name's own ``{message}`` placeholder (e.g. ``"{message} (--overwrite replaces it)"``).
    Unchanged when the error has no input, the front end has no name for it, or the
    message already says it."""
    message = str(exc)
    name = names.get(getattr(exc, "input", None) or "")
    if not name:
        return message
    if "{message}" in name:
        return name.format(message=message)
    return message if name in message else f"{name}: {message}"
