"""The one root error class of glmono and its families.

Every error that glmono raises on purpose derives from :class:`GlmonoError`, mixed with
the built-in class that fits (as rasterio does), so callers can catch either. The CLI
turns any GlmonoError into one line on stderr and a non-zero exit.
"""


class GlmonoError(Exception):
    """Root of all errors raised by glmono on purpose."""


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


class RenderError(GlmonoError, RuntimeError):
    """The OpenGL renderer is unavailable or failed."""


class RegistrationError(GlmonoError, RuntimeError):
    """Automatic registration found no camera it can vouch for (no sky, an ambiguous or
    unmatched skyline); the message says what to give instead."""
