"""Loading steps shared by the subcommands: camera files and the DEM window they see."""

from __future__ import annotations

import logging

from ..camera import Camera

log = logging.getLogger("glmono")


def load_camera(path, no_curvature: bool = False) -> Camera:
    """Camera.load, with --no-curvature applied (and a warning when it had curvature on)."""
    cam = Camera.load(path)
    if no_curvature and cam.curvature:
        how = "was calibrated" if cam.calibration else "is set"
        log.warning("%s: the camera %s with Earth curvature on; --no-curvature turns it off "
                    "for this run", path, how)
        cam = cam.replace(curvature=False)
    return cam


def load_terrain(dem_path, cameras, camera_paths=None, dem_crs=None, max_distance=None,
                 memory_limit=None, lod=None):
    """The DEM window that the camera(s) see; each camera checked against the surface at
    its position (terrain.check_camera_ground: a warning with the numbers when it stands
    under it or within its uncertainty, an error when it is far under).

    cameras : a Camera or a list; camera_paths : their files, for messages.
    memory_limit : bytes (--memory-limit); given, the window is read at a level of detail
    (terrain.load_dem_for_cameras: decimated where that moves no surface point by more
    than terrain.LOD_BOUND_PX in the photo, and as much as the budget needs). lod : force
    (True) or refuse (False) the level of detail; None = on with a memory_limit.
    """
    from ..terrain import check_camera_ground, load_dem_for_cameras

    cameras = list(cameras) if isinstance(cameras, (list, tuple)) else [cameras]
    if camera_paths is None:
        camera_paths = ["camera"] * len(cameras)
    elif not isinstance(camera_paths, (list, tuple)):
        camera_paths = [camera_paths]
    terrain = load_dem_for_cameras(dem_path, cameras, dem_crs=dem_crs,
                                   max_distance=max_distance,
                                   lod=memory_limit is not None if lod is None else lod,
                                   memory_limit=memory_limit)
    for camera, path in zip(cameras, camera_paths, strict=True):
        check_camera_ground(terrain, camera, path, dem_path)
    return terrain
