"""The DEM surface at a camera: how far above it the camera stands, the uncertainty
there, the clearance the products use, and the check that rejects a camera far under it.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass

import numpy as np

from .terrain import Terrain

log = logging.getLogger("glmono")


#: the patch of DEM centres standing above a camera is searched this many cells around it
#: (its own ground; farther up a hillside behind it is terrain it may look at)
CLEARANCE_SEARCH_CELLS = 2


@dataclass(frozen=True)
class GroundAtCamera:
    """The DEM surface at a camera's own position, its uncertainty there, and how far
    the camera stands above it (see :func:`ground_at_camera`).

    A coarse or smoothed DEM flattens summits, ridges and roofs, where cameras stand: its
    surface at the camera can lie metres above the real viewpoint. All values in metres.

    Attributes
    ----------
    surface : height of the triangulated surface at the camera's (x, y); NaN off the DEM.
    above : camera height minus surface (negative = the camera is under the surface).
    relief : max - min of the 3x3 cell centres around the centre nearest the camera.
    cell_size : the DEM's cell size there (the larger of dx, dy).
    uncertainty : the surface's own uncertainty at the camera: relief / 2, the height
        change across one cell at the local slope (the 3x3 centres span two cells; the
        true ground can stand anywhere between two centres a cell apart).
    clearance : default clearance radius (horizontal metres, Camera.clearance) for the
        products: 0 unless the camera is doubtful (under the surface, or above it by less
        than its uncertainty) AND cell centres next to it stand above it; then the
        distance to the farthest centre of the 8-connected patch of centres above the
        camera that touches its cell (searched CLEARANCE_SEARCH_CELLS cells around) plus
        half a cell, so that every triangle touching the patch is ignored.
    """

    surface: float
    above: float
    relief: float
    cell_size: float
    uncertainty: float
    clearance: float = 0.0

    @property
    def on_dem(self) -> bool:
        return bool(np.isfinite(self.surface))

    @property
    def under(self) -> bool:
        """The camera is under the DEM's surface at its own position."""
        return self.on_dem and self.above < 0

    @property
    def doubtful(self) -> bool:
        """Under the surface, or above it by less than the surface's uncertainty there."""
        return self.on_dem and self.above < self.uncertainty

    def warning(self, what: str = "the camera") -> str | None:
        """One line for a doubtful camera (None otherwise), with the numbers."""
        if not self.doubtful:
            return None
        where = (f"{-self.above:.1f} m under the DEM's surface" if self.under else
                 f"only {self.above:.1f} m above the DEM's surface")
        return (f"{what} is {where} at its own position (surface {self.surface:.1f} m; "
                f"the {self.cell_size:g} m cells around it span {self.relief:.1f} m of "
                f"relief, so the surface there is uncertain by ~{self.uncertainty:.1f} m)")

    def to_dict(self) -> dict:
        """JSON-ready numbers (NaN -> None)."""
        def num(v):
            return None if not np.isfinite(v) else round(float(v), 3)

        return {"surface": num(self.surface), "above": num(self.above),
                "relief": num(self.relief), "cell_size": num(self.cell_size),
                "uncertainty": num(self.uncertainty), "clearance": num(self.clearance)}


#: a camera under the DEM's surface by more than this AND more than the relief of the cells
#: around it is an error (a wrong height, datum or CRS), not the DEM's resolution
UNDER_TERRAIN_TOLERANCE_M = 10.0


def camera_ground(camera, terrain) -> GroundAtCamera | None:
    """:func:`ground_at_camera` of a camera over a :class:`Terrain` or a
    :class:`DemSampler`; None for other height sources (no grid)."""
    from .dem import DemSampler

    if isinstance(terrain, Terrain):
        return ground_at_camera(terrain, camera.position)
    if isinstance(terrain, DemSampler):
        return terrain.ground_at_camera(camera.position)
    return None


def resolve_clearance(camera, terrain: Terrain) -> float:
    """The clearance (metres) the render passes use for ``camera`` over ``terrain``:
    camera.clearance, or when it is None the default of :func:`ground_at_camera`."""
    if camera.clearance is not None:
        return float(camera.clearance)
    return ground_at_camera(terrain, camera.position).clearance


def check_camera_ground(camera, terrain, *, name: str = "camera",
                        dem: str | None = None) -> GroundAtCamera | None:
    """Check a camera against the DEM surface at its own position.

    Logs a warning with the numbers when the camera is doubtful (under the surface, or
    above it by less than its uncertainty) and the clearance the products use then;
    CameraError when it is more than UNDER_TERRAIN_TOLERANCE_M and the relief of the
    cells around it under the surface (a wrong height or CRS, not the DEM's resolution).
    Returns the :class:`GroundAtCamera` (None when ``terrain`` has no grid).
    """
    ground = camera_ground(camera, terrain)
    if ground is None or not ground.doubtful:
        return ground
    if -ground.above > max(UNDER_TERRAIN_TOLERANCE_M, ground.relief):
        from .errors import CameraError

        raise CameraError(f"{name}: the camera is {-ground.above:.1f} m under the terrain of "
                          f"{dem or getattr(terrain, 'source', 'the DEM')} (more than the "
                          f"{ground.relief:.1f} m of relief of the cells around it: check "
                          "its height and CRS)", input="camera")
    clearance = camera.clearance if camera.clearance is not None else ground.clearance
    if clearance > 0:
        effect = f"; the products ignore the DEM within {clearance:.1f} m of it (the clearance)"
    elif ground.under:
        effect = "; with no clearance the products see the inside of the DEM's surface there"
    else:
        effect = ""
    log.warning("%s: %s%s", name, ground.warning(), effect)
    return ground


def ground_at_camera(terrain: Terrain, position) -> GroundAtCamera:
    """The DEM surface at ``position`` (x, y, z world metres) and its uncertainty there.

    terrain : a :class:`Terrain` holding the cells around the position (a window is
    enough: the 3x3 centres around it, and :data:`CLEARANCE_SEARCH_CELLS` around for the
    clearance). Off the DEM everything is NaN and the clearance 0.
    """
    x, y, z = (float(v) for v in position[:3])
    cell = float(max(terrain.dx, terrain.dy))
    surface = float(terrain.height_at(np.array([x]), np.array([y]))[0])
    c = int(round((x - terrain.x0) / terrain.dx - 0.5))
    r = int(round((terrain.y0 - y) / terrain.dy - 0.5))
    H = terrain.heights
    near = H[max(0, r - 1):max(0, r + 2), max(0, c - 1):max(0, c + 2)]
    near = near[np.isfinite(near)] if near.size else near
    if not np.isfinite(surface) or near.size == 0:
        nan = math.nan
        return GroundAtCamera(surface=nan, above=nan, relief=nan, cell_size=cell,
                              uncertainty=nan)
    relief = float(near.max() - near.min())
    ground = GroundAtCamera(surface=surface, above=z - surface, relief=relief,
                            cell_size=cell, uncertainty=0.5 * relief)
    if not ground.doubtful:
        return ground
    return dataclasses.replace(ground, clearance=_patch_above(terrain, x, y, z, r, c))


def _patch_above(terrain: Terrain, x: float, y: float, z: float, r: int, c: int) -> float:
    """Clearance radius: farthest centre of the 8-connected patch of centres above ``z``
    around the camera (seeded by the centres of its block), plus half a cell; 0 when no
    centre there stands above the camera."""
    from scipy import ndimage

    n = CLEARANCE_SEARCH_CELLS
    rows, cols = terrain.shape
    r0, r1 = max(0, r - n), min(rows, r + n + 1)
    c0, c1 = max(0, c - n), min(cols, c + n + 1)
    above = np.nan_to_num(terrain.heights[r0:r1, c0:c1], nan=-np.inf) > z
    labels, _ = ndimage.label(above, structure=np.ones((3, 3), bool))
    fr = (terrain.y0 - y) / terrain.dy - 0.5 - r0
    fc = (x - terrain.x0) / terrain.dx - 0.5 - c0
    seeds = {int(labels[i, j]) for i in (math.floor(fr), math.floor(fr) + 1)
             for j in (math.floor(fc), math.floor(fc) + 1)
             if 0 <= i < labels.shape[0] and 0 <= j < labels.shape[1] and labels[i, j]}
    if not seeds:
        return 0.0
    ii, jj = np.nonzero(np.isin(labels, list(seeds)))
    cx = terrain.x0 + (jj + c0 + 0.5) * terrain.dx
    cy = terrain.y0 - (ii + r0 + 0.5) * terrain.dy
    return float(np.hypot(cx - x, cy - y).max() + 0.5 * max(terrain.dx, terrain.dy))
