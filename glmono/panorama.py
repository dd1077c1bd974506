"""The DEM's skyline all round a position: a 360° panorama rendered once with the GL engine.

Four pinhole views (pan 0, 90, 180, 270°, level, 90° wide) are rendered by the exact view
pass (:func:`glmono.lookup.compute_lut`) from the position. In each view column the first
pixel that sees terrain (from the top) marks the skyline; its ray gives the direction
(azimuth, apparent elevation: curvature and refraction included as the camera model has
them) and its LUT entry the world point. The four views are merged and resampled on a
uniform azimuth grid, so that every orientation hypothesis of the registration is a
resampling of this table, not a new render.

Angles in degrees: azimuth clockwise from grid north (like pan), elevation above the
horizontal (like tilt).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera import DEFAULT_REFRACTION, Camera
from .progress import report
from .terrain import Terrain

#: azimuth step of the panorama (degrees)
AZ_STEP = 0.05
#: the views see elevations up to this (degrees); a skyline above it is clipped
EL_LIMIT = 40.0
#: view width in pixels (90° each)
VIEW_WIDTH = 1024


@dataclass(frozen=True)
class Panorama:
    """The DEM's skyline seen from ``position``.

    position : (3,) world metres. az : (n,) azimuth grid, degrees, step AZ_STEP from 0.
    el : (n,) apparent elevation of the skyline (degrees); NaN where no terrain is seen
        or the skyline is above EL_LIMIT. xyz : (n, 3) the skyline's world points (TRUE
        heights). distance : (n,) horizontal distance to them (m).
    """

    position: np.ndarray
    az: np.ndarray
    el: np.ndarray
    xyz: np.ndarray
    distance: np.ndarray

    def elevation_at(self, az) -> np.ndarray:
        """Skyline elevation (degrees) at azimuths ``az`` (any shape; linear between grid
        points, NaN next to a gap)."""
        az = np.asarray(az, dtype=float)
        bad = ~np.isfinite(az)
        az = np.mod(np.where(bad, 0.0, az), 360.0)
        n = len(self.az)
        x = az / AZ_STEP
        i0 = np.floor(x).astype(int) % n
        i1 = (i0 + 1) % n
        t = x - np.floor(x)
        return np.where(bad, np.nan, self.el[i0] * (1 - t) + self.el[i1] * t)


def view_cameras(position, curvature: bool = True, refraction: float = DEFAULT_REFRACTION,
                 crs=None) -> list[Camera]:
    """The four 90° pinhole views of the panorama (level, pan 0/90/180/270)."""
    f = VIEW_WIDTH / 2.0
    # at the views' edges (45° off axis) an elevation e lies at f tan(e) / cos(45°)
    half = f * math.tan(math.radians(EL_LIMIT)) / math.cos(math.radians(45.0))
    H = int(2 * math.ceil(half))
    return [Camera(image_size=(VIEW_WIDTH, H), position=tuple(position), pan=p, tilt=0.0,
                   roll=0.0, f=f, curvature=curvature, refraction=refraction, crs=crs)
            for p in (0.0, 90.0, 180.0, 270.0)]


def directions(camera: Camera, uv) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth and apparent elevation (degrees) of the rays of pixels uv (n, 2)."""
    d = camera.rays(uv)
    az = np.degrees(np.arctan2(d[:, 0], d[:, 1])) % 360.0
    el = np.degrees(np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1])))
    return az, el


def render_panorama(terrain: Terrain, position, *, curvature: bool = True,
                    refraction: float = DEFAULT_REFRACTION, scene=None,
                    progress=None) -> Panorama:
    """Render the skyline panorama of ``terrain`` from ``position`` (see the module).
    progress : a glmono.progress.Progress in views (four)."""
    from .gl.passes import scene_for
    from .lookup import compute_lut

    C = np.asarray(position, dtype=float)
    azs, els, pts = [], [], []
    views = view_cameras(C, curvature, refraction)
    with scene_for(terrain, C, scene) as scene:
        report(progress, 0, len(views))
        for cam in views:
            lut = compute_lut(cam, terrain, scene=scene)
            hit = lut.hit
            W, H = cam.image_size
            cols = np.flatnonzero(hit.any(axis=0))
            top = np.argmax(hit[:, cols], axis=0)
            keep = top > 0  # the skyline is inside the view
            cols, top = cols[keep], top[keep]
            # the boundary between the last sky pixel and the first terrain pixel
            uv = np.column_stack([cols, top - 0.5]).astype(float)
            az, el = directions(cam, uv)
            # only the central 90° of each view (they overlap slightly at the corners)
            off = (az - cam.pan + 180.0) % 360.0 - 180.0
            sel = np.abs(off) <= 45.0 + 1e-9
            azs.append(az[sel])
            els.append(el[sel])
            pts.append(lut.xyz[top[sel], cols[sel]])
            report(progress, 1, len(views))
    az = np.concatenate(azs) if azs else np.zeros(0)
    el = np.concatenate(els) if els else np.zeros(0)
    xyz = np.concatenate(pts) if pts else np.zeros((0, 3))
    grid = np.arange(0.0, 360.0, AZ_STEP)
    n = len(grid)
    out_el = np.full(n, np.nan)
    out_xyz = np.full((n, 3), np.nan)
    if len(az):
        order = np.argsort(az)
        az, el, xyz = az[order], el[order], xyz[order]
        # wrap round so the interpolation is circular
        az_w = np.concatenate([az[-1:] - 360.0, az, az[:1] + 360.0])
        el_w = np.concatenate([el[-1:], el, el[:1]])
        out_el = np.interp(grid, az_w, el_w)
        # gaps wider than 3 grid steps between measured directions are unknown
        idx = np.searchsorted(az_w, grid)
        gap = az_w[np.clip(idx, 1, len(az_w) - 1)] - az_w[np.clip(idx - 1, 0, len(az_w) - 1)]
        out_el[gap > 3 * AZ_STEP + 0.2] = np.nan
        near = np.clip(np.searchsorted(az, grid), 0, len(az) - 1)
        out_xyz = xyz[near]
        out_xyz[~np.isfinite(out_el)] = np.nan
    dist = np.hypot(out_xyz[:, 0] - C[0], out_xyz[:, 1] - C[1])
    return Panorama(position=C, az=grid, el=out_el, xyz=out_xyz, distance=dist)
