"""Loading steps shared by the subcommands: camera files and the DEM window they see."""

from __future__ import annotations

import logging

import numpy as np

from ..camera import Camera
from ..errors import CameraError

log = logging.getLogger("glmono")

#: a camera more than this far below the DEM surface under it is rejected (metres); a
#: surface model's roof can stand a little above a camera mounted on its edge
UNDER_TERRAIN_TOLERANCE_M = 10.0


def load_camera(path, no_curvature: bool = False) -> Camera:
    """Camera.load, with --no-curvature applied (warning if it was calibrated with it)."""
    cam = Camera.load(path)
    if no_curvature and cam.curvature:
        if cam.calibration:
            log.warning("%s: the camera was calibrated with Earth curvature on; "
                        "--no-curvature turns it off for this run", path)
        cam = cam.replace(curvature=False)
    return cam


def load_terrain(camera: Camera, camera_path, dem_path, dem_crs=None, max_distance=None):
    """The DEM window the camera sees; rejects a camera far under the terrain."""
    from ..terrain import load_dem_for_camera

    terrain = load_dem_for_camera(dem_path, camera, dem_crs=dem_crs,
                                  max_distance=max_distance)
    ground = float(terrain.height_at(np.array([camera.position[0]]),
                                     np.array([camera.position[1]]))[0])
    if np.isfinite(ground) and camera.position[2] < ground - UNDER_TERRAIN_TOLERANCE_M:
        raise CameraError(f"{camera_path}: the camera is {ground - camera.position[2]:.1f} m "
                          f"under the terrain of {dem_path} (check its height and CRS)")
    return terrain
