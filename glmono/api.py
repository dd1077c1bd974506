"""The shape of glmono's public functions (one rule, checked by tests/test_workflow.py).

* A product takes ``(camera, terrain, data, *, options)``: the camera, the terrain it
  looks at, then the product's own input (a photo, photo positions, geometries, a label
  image; none for the LUT, the viewshed and the error map); every option is keyword-only.
  ``orthorectify(camera, terrain, photo, res=2.0)``, ``monoplot(camera, terrain, lines)``.
  A product without a camera takes the terrain first: ``areas(terrain, polygons)``.
* A writer takes ``(path, result, *, options)``: ``write_lut(path, lut)``,
  ``write_viewshed(path, result, overwrite=True)``, ``plot_residuals(path, result)``,
  ``draw_overlay(path, photo_path, layer)``; a writer that computes what it writes
  takes ``(path, camera, terrain, data, *, options)`` (``write_ortho``,
  ``write_lut_blocks``), and so do the workflow's ``make_x(output, camera, terrain, data,
  *, options)``.
* A function that estimates a camera takes its observations first
  (``calibrate(gcps, image_size)``, ``register(photo, terrain, position)``,
  ``reorient(photo, reference_photo, reference_camera)``); one that works on a result
  already made takes that result first (``label_polygons(label_map, terrain)``,
  ``fill_heights(gcp_table, terrain)``, ``synthetic_view(lut, terrain)``), as a method of
  it would. Their options are keyword-only too.
* Long work reports through one ``progress`` callable (glmono.progress).
* Tile sizes have one name per meaning: ``map_tile`` (an output window on the map grid,
  its side in cells), ``photo_tile`` (a photo texture tile, its side in photo pixels),
  ``lut_tile`` (the block of photo pixels a LUT is refined in, its side in pixels).

Calls in the order before (``orthorectify(photo, camera, terrain)``,
``write_lut(lut, path)``) raise a TypeError that gives the new order
(:func:`require_camera`, :func:`require_path`) rather than a confusing failure later.
"""

from __future__ import annotations

import os


def require_camera(camera, call: str) -> None:
    """TypeError unless ``camera`` is a glmono Camera; ``call`` is the function's
    signature as it reads now (the message gives it)."""
    from .camera import Camera

    if not isinstance(camera, Camera):
        raise TypeError(f"{call}: the camera comes first, got {type(camera).__name__} "
                        "(products take camera, terrain, then their data)")


def require_path(path, call: str) -> None:
    """TypeError unless ``path`` is a str or os.PathLike (a writer's first argument);
    ``call`` is the function's signature as it reads now."""
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"{call}: the output path comes first, got {type(path).__name__} "
                        "(writers take the path, then what they write)")


def require_terrain(terrain, call: str) -> None:
    """TypeError unless ``terrain`` is a glmono Terrain (the first argument of the
    products without a camera, such as areas); ``call`` as :func:`require_camera`."""
    from .terrain import Terrain

    if not isinstance(terrain, Terrain):
        raise TypeError(f"{call}: the terrain comes first, got {type(terrain).__name__} "
                        "(terrain, then the geometries)")
