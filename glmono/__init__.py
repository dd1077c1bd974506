"""glmono: georeference single oblique photographs against a DEM.

A small public API for notebooks and scripts (every name is documented with units,
shapes and conventions; see ``help(glmono.Camera)`` for pan, tilt and roll)::

    import glmono
    terrain = glmono.load_dem("dem.tif", dem_crs="EPSG:32632")
    gcps = glmono.read_gcps("gcps.csv")
    result = glmono.calibrate(gcps, (1920, 1080), terrain=terrain)
    camera = result.camera
    lut = glmono.compute_lut(camera, terrain)        # (H, W) world X, Y, Z, depth
    x, y, z, depth = lut.data[540, 960]              # the ground seen by pixel (960, 540)

The front ends' workflow (a camera's DEM window with its level of detail and the check
against a camera under the terrain, calibration from files, each product written to its
file) is :mod:`glmono.workflow`; ``glmono.open_terrain`` and ``glmono.calibrate_from_files``
are its two entry points most scripts need. Every function has one argument order,
``(camera, terrain, data, *, options)`` for products and ``(path, result, *, options)``
for writers (:mod:`glmono.api`), and one progress callable (:mod:`glmono.progress`).

Names are imported on first use, so ``import glmono`` is quick; ``calibrate``,
``monoplot``, ``register``, ``reorient`` and ``viewshed`` share their names with their
modules and are bound at import.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_NAMES = {
    "Camera": "camera", "PARAMETER_NAMES": "camera",
    "Terrain": "terrain", "load_dem": "terrain", "load_dem_for_cameras": "terrain",
    "GcpTable": "gcps", "read_gcps": "gcps", "fill_heights": "gcps",
    "transform_gcps": "gcps",
    "calibrate": "calibrate", "CalibrationResult": "calibrate",
    "reorient": "reorient", "ReorientResult": "reorient",
    "register": "register", "register_photo": "register", "Registration": "register",
    "Lut": "lookup", "compute_lut": "lookup", "pixel_to_world": "lookup",
    "visible_pixels": "lookup", "read_lut": "lookup", "write_lut": "lookup",
    "read_photo": "photo", "orthorectify": "ortho", "write_ortho": "ortho",
    "monoplot": "monoplot", "viewshed": "viewshed", "write_viewshed": "viewshed",
    "shared_viewshed": "viewshed", "Viewshed": "viewshed", "Ortho": "ortho",
    "project": "vectors", "transfer": "vectors",
    "read_vectors": "vectorio", "write_vectors": "vectorio",
    "areas": "area", "error_map": "errormap", "ground_sigma_at": "uncertainty",
    "ErrorMap": "errormap", "GroundUncertainty": "uncertainty",
    "Layer": "vectorio", "MappedLayer": "mapped",
    "read_label_image": "labels", "label_map": "labels", "label_polygons": "labels",
    "drape_labels": "labels", "LabelImage": "labels", "LabelMap": "labels",
    "open_terrain": "workflow", "calibrate_from_files": "workflow",
    "register_from_files": "workflow",
    "GlmonoError": "errors", "CameraError": "errors", "DemError": "errors",
    "GcpError": "errors", "CalibrationError": "errors", "InputError": "errors",
    "RenderError": "errors", "ManifestError": "errors", "RegistrationError": "errors",
}

__all__ = sorted(_NAMES)

# the functions, not the submodules of the same name, are the package's attributes
from .calibrate import calibrate  # noqa: E402, F401
from .monoplot import monoplot  # noqa: E402, F401
from .register import register  # noqa: E402, F401
from .reorient import reorient  # noqa: E402, F401
from .viewshed import viewshed  # noqa: E402, F401


def __getattr__(name: str):
    if name in _NAMES:
        module = importlib.import_module(f".{_NAMES[name]}", __name__)
        value = getattr(module, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'glmono' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_NAMES))
