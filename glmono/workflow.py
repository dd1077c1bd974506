"""The workflow every front end runs: the CLI, ``glmono batch``, ``glmono serve`` and the demo.

A front end only translates its inputs (flags, manifest cells, form fields) into the
calls below and presents what they return; the steps themselves are written once here:

* :func:`load_camera`, :func:`open_terrain`: a camera file and the DEM window it needs
  (the level of detail and memory budget, the check against a camera under the terrain);
* :func:`check_options`: the one validation of the product options (cell size, bounds,
  stride, sigmas, distance, memory budget);
* :func:`calibrate_from_files`: read the GCP table, transform it, fill its heights from
  the DEM, calibrate, check the GCPs on the ground and stamp the camera;
* :func:`prepare_reference`, :func:`reorient_frame`: a time-lapse frame's own rotation
  against a calibrated reference frame (:mod:`glmono.reorient`);
* :func:`make_ortho`, :func:`make_lut`, :func:`make_viewshed`, :func:`make_error_map`,
  :func:`make_monoplot`, :func:`make_label_polygons`, :func:`make_label_ortho`,
  :func:`make_photo_labels`: compute a product and write its file(s).

Errors carry the input they are about (:attr:`glmono.errors.GlmonoError.input`, the
keyword names used here); each front end words them (:func:`glmono.errors.worded`).

Progress: ``progress`` is a bar factory, ``progress(total=..., desc=..., unit=...)``
returning a context manager whose ``update(n)`` advances it (a tqdm is one); None runs
silently. Below this layer every function takes the one glmono.progress.Progress
callable; glmono.progress.open_bar joins the two.

Argument order (glmono.api): ``make_x(output, camera, terrain, data, *, options)``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .api import require_camera
from .camera import Camera
from .errors import CameraError, InputError
from .progress import open_bar, report

log = logging.getLogger("glmono")

#: default working-memory budget of a product, bytes (photo and DEM textures, render
#: targets, read-back buffers); larger work is tiled, or the DEM decimated (LOD)
DEFAULT_MEMORY_LIMIT = 4096 * 2 ** 20
#: the bands an error map can split into per source
ERROR_SOURCES = ("camera", "pixel", "dem")


# ------------------------------------------------------------------------ inputs

def load_camera(path, *, no_curvature: bool = False, clearance: float | None = None) -> Camera:
    """Camera.load; ``no_curvature`` turns Earth curvature and refraction off for this run
    (with a warning when the camera had them on); ``clearance`` (metres, Camera.clearance)
    sets the camera's own ground that every pass ignores (None: derived from the DEM, 0:
    none)."""
    cam = Camera.load(path)
    if clearance is not None:
        if not (_finite(clearance) and clearance >= 0):
            raise InputError(f"the clearance must be a number of metres >= 0 (0 = off), got "
                             f"{clearance}", input="clearance")
        cam = cam.replace(clearance=float(clearance))
    if no_curvature and cam.curvature:
        how = "was calibrated" if cam.calibration else "is set"
        log.warning("%s: the camera %s with Earth curvature on; curvature is turned off "
                    "for this run", path, how)
        cam = cam.replace(curvature=False)
    return cam


def check_under_terrain(terrain, cameras, camera_paths=None, dem=None) -> None:
    """Each camera checked against the surface at its position (ground.check_camera_ground:
    a warning with the numbers when it stands under it or within its uncertainty,
    CameraError when it is far under)."""
    from .ground import check_camera_ground

    cameras = _as_list(cameras)
    paths = _as_list(camera_paths) if camera_paths is not None else ["camera"] * len(cameras)
    seen = set()
    for camera, path in zip(cameras, paths, strict=True):
        if (camera.position, path) not in seen:  # once per position (all_round_cameras)
            seen.add((camera.position, path))
            check_camera_ground(camera, terrain, name=path, dem=dem)


def open_terrain(dem, cameras, *, camera_paths=None, dem_crs=None, max_distance=None,
                 memory_limit: int | None = None, lod: bool | None = None,
                 dem_nodata: float | None = None):
    """The DEM window that the camera(s) see, each camera checked against the surface
    (:func:`check_under_terrain`).

    cameras : a Camera or a list; camera_paths : their files, for messages.
    memory_limit : bytes; given, the window is read at a level of detail
    (dem.load_dem_for_cameras: decimated where that moves no surface point by more
    than lod.LOD_BOUND_PX in the photo, and as much as the budget needs). lod : force
    (True) or refuse (False) the level of detail; None = on with a memory_limit.
    dem_nodata : a value marking missing DEM cells besides the file's own nodata
    (dem.load_dem).
    """
    from .dem import load_dem_for_cameras

    cameras = _as_list(cameras)
    terrain = load_dem_for_cameras(dem, cameras, dem_crs=dem_crs, max_distance=max_distance,
                                   lod=memory_limit is not None if lod is None else lod,
                                   memory_limit=memory_limit, nodata=dem_nodata)
    check_under_terrain(terrain, cameras, camera_paths, dem)
    return terrain


def image_size(*, photo=None, size=None, camera: Camera | None = None) -> tuple[int, int]:
    """(W, H) from the photo file (its header only), a given size, or a camera's."""
    if photo is not None and size:
        raise InputError("give either the photo or the image size, not both",
                         input="image_size")
    if photo is not None:
        from .photo import photo_size

        return photo_size(photo)
    if size:
        if min(size) <= 0:
            raise InputError(f"the image size must be positive, got {tuple(size)}",
                             input="image_size")
        return tuple(int(s) for s in size)
    if camera is not None:
        return camera.image_size
    raise InputError("give the photo or its size", input="image_size")


def parse_components(text) -> tuple[str, ...]:
    """Error-map sources from "all", a comma list or a sequence; () for None."""
    if text is None or text is False or (not isinstance(text, str) and not len(text)):
        return ()
    if text is True or text == "all":
        return ERROR_SOURCES
    parts = text.split(",") if isinstance(text, str) else list(text)
    sources = tuple(c.strip() for c in parts if c.strip())
    bad = [c for c in sources if c not in ERROR_SOURCES]
    if bad or not sources:
        raise InputError(f"unknown error source(s) {bad or text!r}; choose from "
                         f"{','.join(ERROR_SOURCES)}", input="components")
    return sources


def check_options(*, res=None, bounds=None, dem=None, dem_crs=None, max_distance=None,
                  stride=None, pixel_sigma=None, dem_sigma=None, draws=None,
                  memory_limit=None) -> None:
    """The one validation of product options (InputError naming the input); None = not
    given. res : cell size (m); bounds : (left, bottom, right, top) in the DEM's CRS,
    checked against the DEM's extent when ``dem`` is given; stride : pixels (>= 1);
    pixel_sigma : px, dem_sigma : m (>= 0); draws : Monte Carlo draws (>= 2);
    memory_limit : bytes (> 0)."""
    from .dem import check_max_distance, dem_extent

    if res is not None and not (_finite(res) and res > 0):
        raise InputError(f"the cell size must be a positive number of metres, got {res}",
                         input="res")
    check_max_distance(max_distance)
    if stride is not None and not (isinstance(stride, (int, np.integer)) and stride >= 1):
        raise InputError(f"the stride must be a positive integer, got {stride}",
                         input="stride")
    for name, value in (("pixel_sigma", pixel_sigma), ("dem_sigma", dem_sigma)):
        if value is not None and not (_finite(value) and value >= 0):
            raise InputError(f"the {name.replace('_', ' ')} must be >= 0, got {value}",
                             input=name)
    if draws is not None and not draws >= 2:
        raise InputError(f"the number of draws must be at least 2, got {draws}",
                         input="draws")
    if memory_limit is not None and not (_finite(memory_limit) and memory_limit > 0):
        raise InputError(f"the memory limit must be a positive number, got {memory_limit}",
                         input="memory_limit")
    if bounds:
        left, bottom, right, top = bounds
        if not (right > left and top > bottom):
            raise InputError(f"the bounds need left < right and bottom < top, got "
                             f"{tuple(bounds)}", input="bounds")
        if dem is not None:
            _, (dl, db, dr, dt) = dem_extent(dem, dem_crs)
            if right <= dl or left >= dr or top <= db or bottom >= dt:
                raise InputError(f"{dem}: the bounds {left} {bottom} {right} {top} lie "
                                 f"outside the DEM ({dl} {db} {dr} {dt})", input="bounds")


# ------------------------------------------------------------------- calibration

@dataclass(frozen=True)
class Calibrated:
    """What :func:`calibrate_from_files` returns.

    result : the CalibrationResult; camera : the fitted camera stamped with its GCP file
    (and, with a DEM, each GCP's landing_m and ground_sigma_m in calibration.gcps);
    ground : (landing_m, sigma_m) per GCP (report.gcp_ground_checks) or None.
    """

    result: object
    camera: Camera
    ground: tuple | None


def calibrate_from_files(gcps, *, photo=None, size=None, dem=None, dem_crs=None,
                         dem_nodata: float | None = None,
                         terrain=None, crs=None, gcp_crs=None, position_crs=None,
                         columns=None,
                         use_all: bool = False, init: Camera | None = None, initial=None,
                         priors=None, free=None, fixed=None, robust: bool = False,
                         curvature: bool = True, loo: bool = True,
                         ground_checks: bool = True, gcp_file=None,
                         min_gain_se: float | None = None) -> Calibrated:
    """Read, transform, fill heights, calibrate, stamp: the calibration of every front end.

    gcps : a GCP file (CSV/GeoJSON, ``columns`` maps its names) or a GcpTable.
    photo / size / init : where the image size comes from (:func:`image_size`).
    dem, dem_crs, dem_nodata : heights for GCPs without z and the check against cameras
    under the terrain, sampled without reading a large DEM whole (dem.DemSampler); or
    ``terrain`` when already loaded. crs : the camera's world CRS (default: the DEM's,
    else init's). gcp_crs : the CRS of the GCPs' world coordinates (transformed).
    initial : {name: value} starting values over init's; priors : {name: (value, sigma)}.
    position_crs : the CRS of initial["position"] and priors["position"] (x, y
    transformed to the camera's CRS, z kept: a GNSS-surveyed camera in EPSG:4326).
    ground_checks : with a DEM, where each GCP's measured ray lands (needs GL).
    gcp_file : the name stamped in calibration.gcp_file (default: the GCP file's path).
    min_gain_se : the lens selection's least margin (glmono.calibrate.calibrate).
    """
    from .calibrate import calibrate, camera_values
    from .gcps import GcpTable, check_world_crs, fill_heights, read_gcps, transform_gcps

    W, H = image_size(photo=photo, size=size, camera=init)
    if terrain is None and dem is not None:
        from .dem import DemSampler

        terrain = DemSampler(dem, dem_crs=dem_crs, crs=crs, nodata=dem_nodata)
    target = terrain.crs.to_string() if terrain is not None else crs
    if target is None and init is not None:
        target = init.crs
    table = gcps if isinstance(gcps, GcpTable) else read_gcps(gcps, columns)
    if gcp_crs is not None:
        if target is None:
            raise InputError(f"{table.source}: the GCPs' CRS needs a target CRS (a DEM or "
                             "the camera's CRS)", input="crs")
        table = transform_gcps(table, gcp_crs, target)
    check_world_crs(table, target, getattr(terrain, "bounds", None))
    table = fill_heights(table, terrain)
    if use_all:
        table = table.with_use(np.ones(len(table), bool))
    start: dict = {}
    if init is not None:
        start.update(camera_values(init))  # square pixels stay square (no fixed fy)
    start.update(initial or {})
    priors = dict(priors or {})
    if position_crs is not None:
        start, priors = _positions_to(target, position_crs, start, priors)
    result = calibrate(table, (W, H), free=free, fixed=fixed, initial=start,
                       priors=priors, robust=robust, terrain=terrain,
                       curvature=curvature, crs=target, loo=loo, min_gain_se=min_gain_se)
    source = str(gcps) if gcp_file is None and not isinstance(gcps, GcpTable) else gcp_file
    record = dict(result.camera.calibration, gcp_file=str(source or table.source))
    ground = None
    if ground_checks and dem is not None:
        from .dem import load_dem_for_cameras
        from .report import gcp_ground_checks

        # the terrain the GCPs' rays cross: out to 1.5x the farthest GCP
        reach = 1.5 * float(np.max(np.hypot(*(table.xyz[:, :2]
                                              - result.camera.center[:2]).T)))
        view = load_dem_for_cameras(dem, result.camera, dem_crs=dem_crs,
                                    max_distance=reach + 100.0, nodata=dem_nodata)
        ground = gcp_ground_checks(result, view)
        record["gcps"] = [dict(entry, landing_m=_json_num(land), ground_sigma_m=_json_num(s))
                          for entry, land, s in zip(record["gcps"], *ground, strict=True)]
    return Calibrated(result, result.camera.replace(calibration=record), ground)


def _positions_to(target, position_crs, start: dict, priors: dict) -> tuple[dict, dict]:
    """(start, priors) with their "position" x, y moved from ``position_crs`` to the
    world CRS ``target`` (InputError, input "position_crs", without a target or for a CRS
    pyproj does not know)."""
    from pyproj import CRS, Transformer

    if target is None:
        raise InputError("a position in another CRS needs the world CRS (a DEM or the "
                         "camera's CRS)", input="crs")
    try:
        transformer = Transformer.from_crs(CRS.from_user_input(position_crs),
                                           CRS.from_user_input(target), always_xy=True)
    except Exception:
        raise InputError(f"not a CRS: {position_crs!r}", input="position_crs") from None
    start, priors = dict(start), dict(priors)
    for values in (start, priors):
        if values.get("position") is not None:
            p = [float(v) for v in values["position"]]
            x, y = transformer.transform(p[0], p[1])
            if not (math.isfinite(x) and math.isfinite(y)):
                raise InputError(f"the position {p[0]:g} {p[1]:g} cannot be transformed "
                                 f"from {position_crs} to {target}", input="position_crs")
            values["position"] = (x, y, *p[2:])
    return start, priors


def save_camera(path, camera: Camera, *, overwrite: bool = False) -> None:
    """Write camera.json atomically (InputError when it exists and not ``overwrite``)."""
    from .io import check_output

    check_output(path, overwrite)
    camera.save(path)


def prepare_reference(reference_photo, reference_camera, *, mask=None, dem=None,
                      dem_crs=None, no_curvature: bool = False,
                      dem_nodata: float | None = None):
    """The reference frame of a time-lapse, prepared once for re-orienting its frames
    (:class:`glmono.reorient.Reference`: its features, and with a DEM the weights that
    drop the sky and favour distant terrain). reference_camera : its camera.json."""
    from .reorient import Reference

    camera = load_camera(reference_camera, no_curvature=no_curvature)
    terrain = None
    if dem is not None:
        terrain = open_terrain(dem, camera, camera_paths=reference_camera, dem_crs=dem_crs,
                               dem_nodata=dem_nodata)
    ref = Reference.prepare(reference_photo, camera, mask=mask, terrain=terrain)
    return dataclasses.replace(ref, name=os.fspath(reference_photo),
                               camera_path=os.fspath(reference_camera))


def reorient_frame(photo, reference, output=None, *, overwrite: bool = False):
    """Re-orient one frame against a prepared reference (:func:`prepare_reference`);
    writes its camera.json to ``output`` when given. Returns the ReorientResult;
    CalibrationError when the frame cannot be aligned (nothing written)."""
    from .reorient import reorient

    if output is not None:
        from .io import check_output

        check_output(output, overwrite)
    result = reorient(photo, reference)
    if output is not None:
        save_camera(output, result.camera, overwrite=overwrite)
    return result


def register_position(photo, dem, *, position=None, position_crs=None,
                      from_exif: bool = False, height_above_ground: float = 1.7,
                      dem_crs=None, dem_nodata=None, max_distance=None,
                      fov=(15.0, 110.0), photo_size=None, curvature: bool = True,
                      memory_limit: int | None = DEFAULT_MEMORY_LIMIT):
    """The camera position (x, y, z) in the DEM's CRS and the DEM window around it.

    position : 2 or 3 numbers (x y [z]) in the DEM's CRS or ``position_crs``; without z
    the camera stands ``height_above_ground`` over the DEM. from_exif : take it from
    the photo's EXIF GPS tags (longitude, latitude, altitude) instead. dem_nodata : a
    value marking missing DEM cells besides the file's own nodata.

    The DEM is read by :func:`open_terrain`, as for every other command, for the cameras
    of :func:`all_round_cameras` (``fov``; ``photo_size`` (W, H), default the photo
    header's): the window all round the position (out to ``max_distance``), at the
    level of detail that moves no surface point by more than terrain.LOD_BOUND_PX at the
    longest focal length searched, and at least as coarse as ``memory_limit`` (bytes;
    None: no level of detail) needs; the position is checked against the surface (a
    warning when doubtful, CameraError, input "position", when far under it).
    """
    from .dem import DemSampler, dem_extent
    from .errors import CameraError

    if from_exif and position is not None:
        raise InputError("give either a position or take it from EXIF, not both",
                         input="position")
    if from_exif:
        lon, lat, alt = exif_position(photo)
        values, position_crs = [lon, lat] + ([alt] if alt is not None else []), "EPSG:4326"
    elif position is not None:
        values = [float(v) for v in position]
    else:
        raise InputError("give the camera position (X Y [Z], or take it from EXIF)",
                         input="position")
    if not _finite(height_above_ground):
        raise InputError(f"the height above ground must be a number of metres, got "
                         f"{height_above_ground}", input="height_above_ground")
    if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values):
        raise InputError("the position takes 2 or 3 numbers (X Y [Z]), got "
                         f"{' '.join(map(str, values))}", input="position")
    dem_crs_obj, bounds = dem_extent(dem, dem_crs)
    x, y = values[0], values[1]
    if position_crs is not None:
        from pyproj import CRS, Transformer

        try:
            src = CRS.from_user_input(position_crs)
        except Exception:
            raise InputError(f"not a CRS: {position_crs!r}", input="position_crs") from None
        x, y = Transformer.from_crs(src, dem_crs_obj, always_xy=True).transform(x, y)
    left, bottom, right, top = bounds
    # a camera may stand off the DEM (on a moraine beside a DEM clipped to its glacier)
    # when its height is given and the DEM is near; farther than the DEM's own size is
    # a CRS mix-up
    gap = math.hypot(max(left - x, 0.0, x - right), max(bottom - y, 0.0, y - top))
    if gap > 0 and (len(values) < 3 or gap > math.hypot(right - left, top - bottom)):
        near = len(values) < 3 and gap <= math.hypot(right - left, top - bottom)
        raise InputError(f"the position {x:.2f} {y:.2f} is outside the DEM {dem} "
                         f"({left:.0f}..{right:.0f}, {bottom:.0f}..{top:.0f}); "
                         + ("give Z (the DEM has no height there)" if near else
                            "check its CRS and the DEM's"), input="position")
    if max_distance is not None and not (max_distance > 0):
        raise InputError(f"the maximum distance must be positive, got {max_distance}",
                         input="max_distance")
    if len(values) == 3:
        z = values[2]
    else:
        ground = float(DemSampler(dem, dem_crs=dem_crs, nodata=dem_nodata)
                       .height_at(np.array([x]), np.array([y]))[0])
        if not math.isfinite(ground):
            raise InputError(f"the DEM has no height at the position {x:.2f} {y:.2f}; "
                             "give Z", input="position")
        z = ground + height_above_ground
    xyz = np.array([x, y, z])
    size = photo_size if photo_size is not None else image_size(photo=photo)
    cameras = all_round_cameras(xyz, size, fov, crs=dem_crs_obj.to_string(),
                                curvature=curvature)
    try:
        terrain = open_terrain(dem, cameras, camera_paths=["the position"] * len(cameras),
                               dem_crs=dem_crs, max_distance=max_distance,
                               memory_limit=memory_limit, dem_nodata=dem_nodata)
    except CameraError as exc:  # the camera is the position here
        exc.input = "position"
        raise
    return xyz, terrain


#: the cameras of all_round_cameras: headings (deg), half the horizontal and vertical
#: field of view of each (deg)
ALL_ROUND_PANS = (0.0, 90.0, 180.0, 270.0)
ALL_ROUND_HALF_FOV = (50.0, 60.0)


def all_round_cameras(position, image_size, fov, *, crs=None,
                      curvature: bool = True) -> list[Camera]:
    """The cameras a registration may be: four pinhole cameras at ``position`` looking
    level at ALL_ROUND_PANS, each ALL_ROUND_HALF_FOV wide (together: all round, from 60°
    down to 60° up), at the longest focal length of the horizontal field-of-view range
    ``fov`` (min, max degrees) for a photo of ``image_size`` (W, H) — the finest scale
    at which any hypothesis sees the DEM: the DEM window and level of detail of
    :func:`open_terrain` for a registration."""
    lo, hi = (float(v) for v in fov)
    if not (0 < lo < hi < 180):
        from .errors import RegistrationError

        raise RegistrationError(f"the field of view range needs 0 < MIN < MAX < 180 "
                                f"degrees, got {tuple(fov)}", input="fov")
    f = (image_size[0] / 2.0) / math.tan(math.radians(lo) / 2.0)
    w, h = (int(math.ceil(2 * f * math.tan(math.radians(a)))) for a in ALL_ROUND_HALF_FOV)
    return [Camera(image_size=(w, h), position=tuple(float(v) for v in position), pan=pan,
                   tilt=0.0, roll=0.0, f=f, crs=crs, curvature=curvature)
            for pan in ALL_ROUND_PANS]


def exif_position(photo):
    """(longitude, latitude, altitude or None) from a photo's EXIF GPS tags."""
    from PIL import Image

    try:
        with Image.open(photo) as im:
            gps = im.getexif().get_ifd(0x8825)
    except OSError as exc:
        raise InputError(f"{photo}: cannot read EXIF ({exc})", input="photo") from None
    if not gps or 2 not in gps or 4 not in gps:
        raise InputError(f"{photo}: the photo has no EXIF GPS position; give the position",
                         input="position")

    def degrees(dms, ref):
        d, m, sec = (float(v) for v in dms)
        value = d + m / 60.0 + sec / 3600.0
        return -value if str(ref).upper() in ("S", "W") else value

    lat = degrees(gps[2], gps.get(1, "N"))
    lon = degrees(gps[4], gps.get(3, "E"))
    alt = float(gps[6]) * (-1.0 if gps.get(5) == 1 else 1.0) if 6 in gps else None
    return lon, lat, alt


def register_from_files(photo, dem, *, position=None, position_crs=None,
                        from_exif: bool = False, position_sigma: float = 10.0,
                        height_above_ground: float = 1.7, fov=(15.0, 110.0), gcps=None,
                        gcp_crs=None, columns=None, ortho=None, mask=None, auto_mask: bool = True,
                        curvature: bool = True, dem_crs=None, dem_nodata=None, max_distance=None,
                        memory_limit: int | None = DEFAULT_MEMORY_LIMIT, progress=None):
    """Read the photo, the DEM around the position (:func:`register_position`: through
    :func:`open_terrain`, ``memory_limit`` bytes), the mask and any GCPs (a file, with
    ``columns``, or a GcpTable; in ``gcp_crs``, default the DEM's), then
    :func:`glmono.register.register_photo` (which also leaves out a printed frame and
    caption it finds, unless ``auto_mask`` is False): the registration of every front
    end. Returns (the :class:`glmono.register.Registration`,
    the photo as (H, W, 3) uint8)."""
    from .photo import read_photo
    from .register import register_photo
    from .skyline import read_mask

    rgb = read_photo(photo).as_rgb8()
    H, W = rgb.shape[:2]
    mask_px = read_mask(mask, (W, H)) if mask else None
    xyz, terrain = register_position(photo, dem, position=position,
                                     position_crs=position_crs, from_exif=from_exif,
                                     height_above_ground=height_above_ground,
                                     dem_crs=dem_crs, dem_nodata=dem_nodata,
                                     max_distance=max_distance, fov=fov,
                                     photo_size=(W, H), curvature=curvature,
                                     memory_limit=memory_limit)
    table = None
    if gcps is not None:
        from .gcps import GcpTable, check_world_crs, fill_heights, read_gcps, transform_gcps

        table = gcps if isinstance(gcps, GcpTable) else read_gcps(gcps, columns)
        if gcp_crs is not None:
            table = transform_gcps(table, gcp_crs, terrain.crs)
        check_world_crs(table, terrain.crs.to_string(), terrain.bounds)
        table = fill_heights(table, terrain)
    with open_bar(progress, "register", "stage") as prog:
        reg = register_photo(rgb, terrain, xyz, position_sigma=position_sigma, fov=fov,
                             gcps=table, drape_path=ortho, mask=mask_px,
                             auto_mask=auto_mask, curvature=curvature, crs=terrain.crs.to_string(),
                             progress=prog)
    return reg, rgb


def registration_gcp_path(output) -> Path:
    """Where the automatic GCPs of a registration written to ``output`` go."""
    out = Path(output)
    return out.with_name(out.stem + "_gcps.csv")


def save_registration(output, reg, *, photo=None, overwrite: bool = False) -> Camera:
    """Write a registration: camera.json (``output``) and its GCPs beside it as a CSV
    that ``glmono calibrate`` reads (when it has any). Returns the camera written."""
    from .io import check_output
    from .register import write_gcps_csv

    csv_path = registration_gcp_path(output)
    check_output(output, overwrite)
    check_output(csv_path, overwrite)
    cam = reg.result.camera
    record = dict(cam.calibration, photo=None if photo is None else str(photo),
                  gcp_file=str(csv_path) if reg.auto_gcps is not None else None)
    if reg.auto_gcps is not None:
        write_gcps_csv(csv_path, reg.result, overwrite=overwrite)
    cam = cam.replace(calibration=record)
    cam.save(output)
    return cam


# ----------------------------------------------------------------------- products

def open_photo_for(photo, camera: Camera):
    """A photo path (or an open Photo/PhotoFile, returned as is) checked against the
    camera's image size; a TIFF is opened by tile (photo.open_photo)."""
    from .photo import open_photo

    if isinstance(photo, (str, os.PathLike)):
        return open_photo(photo, expected_size=camera.image_size)
    return photo


def make_ortho(output, camera: Camera, terrain, photo, *, res=None, bounds=None,
               max_distance=None, resampling: str = "bilinear", quality=None,
               cog: bool = False, overwrite: bool = False,
               memory_limit: int = DEFAULT_MEMORY_LIMIT, grid=None, scene=None,
               source=None, progress=None):
    """Orthophoto of ``photo`` (path or Photo) into ``output`` (and ``quality``, a path);
    the terrain as :func:`open_terrain` read it. Returns the OutputGrid."""
    from .ortho import map_tile_for, write_ortho

    require_camera(camera, "make_ortho(output, camera, terrain, photo, *, res, ...)")
    check_options(res=res, bounds=bounds, max_distance=max_distance,
                  memory_limit=memory_limit)
    photo = open_photo_for(photo, camera)
    with open_bar(progress, "ortho", "tile") as prog:
        return write_ortho(output, camera, terrain, photo, res=res, bounds=bounds or None,
                           max_distance=max_distance, resampling=resampling,
                           quality_path=quality, cog=cog, overwrite=overwrite,
                           map_tile=map_tile_for(memory_limit, photo=photo,
                                                 terrain=terrain, resampling=resampling),
                           progress=prog, grid=grid, scene=scene, source=source)


def lut_summary(lut, cam) -> dict:
    """hit/pixels and the distance range (m) of a LUT's hits, the range sampled on
    every 4th pixel each way: cheap next to the LUT itself."""
    hit = np.isfinite(lut.data[..., 3])
    stats = dict(hit=int(hit.sum()), pixels=hit.size)
    sample = lut.data[::4, ::4]
    seen = np.isfinite(sample[..., 3])
    if seen.any():
        d = np.linalg.norm(sample[seen][:, :3] - cam.center, axis=1)
        stats.update(dmin=float(d.min()), dmax=float(d.max()))
    elif stats["hit"]:
        d = np.linalg.norm(lut.xyz[hit] - cam.center, axis=1)
        stats.update(dmin=float(d.min()), dmax=float(d.max()))
    return stats


def check_lut_output(output, camera: Camera, *, memory_limit: int = DEFAULT_MEMORY_LIMIT,
                     overwrite: bool = False) -> bool:
    """InputError unless ``output`` can take the camera's LUT; True when the LUT fits in
    a quarter of ``memory_limit`` (else it is streamed, which only a TIFF can be)."""
    from .io import check_output
    from .lookup import LUT_BYTES_PER_PIXEL

    check_output(output, overwrite)
    check_options(memory_limit=memory_limit)
    if not str(output).lower().endswith((".tif", ".tiff", ".npz")):
        raise InputError(f"{output}: the LUT must be written as .tif, .tiff or .npz",
                         input="output")
    W, H = camera.image_size
    in_memory = W * H * LUT_BYTES_PER_PIXEL <= memory_limit // 4
    if not in_memory and str(output).lower().endswith(".npz"):
        raise InputError(f"{output}: a {W}x{H} LUT needs "
                         f"{W * H * LUT_BYTES_PER_PIXEL / 2**30:.1f} GiB in memory for .npz, "
                         "more than a quarter of the memory limit; write a .tif (streamed) "
                         "or raise the limit", input="memory_limit")
    return in_memory


def make_lut(output, camera: Camera, terrain, *, overwrite: bool = False,
             memory_limit: int = DEFAULT_MEMORY_LIMIT, scene=None, progress=None) -> dict:
    """The per-pixel lookup table into ``output`` (.tif/.tiff or .npz); one larger than a
    quarter of ``memory_limit`` is computed and written block by block (TIFF only).
    Returns :func:`lut_summary`'s statistics."""
    from .lookup import compute_lut, lut_tile_for, write_lut, write_lut_blocks

    in_memory = check_lut_output(output, camera, memory_limit=memory_limit,
                                 overwrite=overwrite)
    W, H = camera.image_size
    lut_tile = lut_tile_for(memory_limit)
    with open_bar(progress, "lut", "px") as prog:
        if in_memory:
            lut = compute_lut(camera, terrain, progress=prog, lut_tile=lut_tile, scene=scene)
            stats = lut_summary(lut, camera)
        else:
            log.info("%d x %d LUT written block by block (tiles of %d px)", W, H, lut_tile)
            stats = write_lut_blocks(output, camera, terrain, overwrite=overwrite,
                                     lut_tile=lut_tile, progress=prog)
    if in_memory:
        write_lut(output, lut, overwrite=overwrite)
    return stats


def make_viewshed(output, cameras, dem, *, dem_crs=None, max_distance=None,
                  overwrite: bool = False, terrains=None, scenes=None, progress=None,
                  dem_nodata: float | None = None):
    """The (shared) viewshed of ``cameras`` on the DEM's grid into ``output``; returns
    the viewshed.Viewshed. terrains / scenes : the cameras' DEM windows
    (:func:`open_terrain`) or their GL scenes, when already made."""
    from .io import check_output
    from .viewshed import shared_viewshed, write_viewshed

    cameras = _as_list(cameras)
    check_output(output, overwrite)
    check_options(max_distance=max_distance)
    with open_bar(progress, "viewshed", "camera") as prog:
        result = shared_viewshed(cameras, dem, dem_crs=dem_crs, max_distance=max_distance,
                                 terrains=terrains, scenes=scenes, progress=prog,
                                 dem_nodata=dem_nodata)
    write_viewshed(output, result, overwrite=overwrite)
    return result


def check_error_map_output(output, preview=None, *, overwrite: bool = False) -> None:
    """InputError unless ``output`` (.tif/.tiff) and ``preview`` (.png or None) can be
    written."""
    from .io import check_output

    check_output(output, overwrite)
    if not str(output).lower().endswith((".tif", ".tiff")):
        raise InputError(f"{output}: the error map must be written as .tif or .tiff",
                         input="output")
    if preview is not None:
        check_output(preview, overwrite)
        if not str(preview).lower().endswith(".png"):
            raise InputError(f"{preview}: the preview must be a .png file", input="preview")


def make_error_map(output, camera: Camera, terrain, *, pixel_sigma: float = 1.0,
                   dem_sigma: float = 0.5, stride: int = 4, components=(),
                   method: str = "linear", check: bool = True, draws: int = 200,
                   ortho_grid: bool = False, preview=None, overwrite: bool = False,
                   require_seen: bool = False, scene=None, progress=None):
    """The per-pixel ground uncertainty map (errormap.error_map) into ``output``
    (.tif: photo geometry, or on the DEM grid with ``ortho_grid``), and a PNG ``preview``
    of sigma_h. components : sources to add bands for (:func:`parse_components`).
    require_seen : InputError (nothing written) when no pixel sees the terrain, else a
    warning and an all-NaN map. Returns the ErrorMap."""
    from .errormap import error_map, write_error_map, write_error_map_ortho, write_error_preview
    from .uncertainty import covariance_from_camera

    check_error_map_output(output, preview, overwrite=overwrite)
    check_options(stride=stride, pixel_sigma=pixel_sigma, dem_sigma=dem_sigma,
                  draws=draws)
    sources = parse_components(components)
    names, _ = covariance_from_camera(camera)
    if not names:
        if sources and set(sources) <= {"camera"}:
            raise CameraError("the camera has no calibration covariance "
                              "(calibration.covariance); its error component needs one",
                              input="components")
        log.warning("no calibration covariance in the camera: its component of the "
                    "error is zero (calibrate it to get one)")
    from .gl.passes import scene_for

    with scene_for(terrain, camera.center, scene) as sc:
        with open_bar(progress, "error", "px") as prog:
            emap = error_map(camera, terrain, pixel_sigma=pixel_sigma, dem_sigma=dem_sigma,
                             stride=stride, components=sources or False, scene=sc,
                             progress=prog, method=method, check=check, draws=draws)
        if not emap.hit.any():
            what = (f"no pixel of the photo sees the terrain of {terrain.source} (sky, or "
                    "the DEM is out of view")
            if require_seen:
                raise InputError(what + ": check the camera and the DEM's CRS)",
                                 input="camera")
            log.warning("%s): the error map is empty (all NaN)", what)
        if ortho_grid:
            write_error_map_ortho(output, emap, camera, terrain, scene=sc,
                                  overwrite=overwrite)
        else:
            write_error_map(output, emap, overwrite=overwrite)
    if preview is not None:
        write_error_preview(preview, emap, overwrite=overwrite)
    return emap


def feature_sigma(camera, terrain, photo_geometries, *, pixel_sigma, dem_sigma):
    """(median, max) 1-sigma horizontal ground error (m) of each feature, over the
    vertices drawn on the photo (camera covariance, pointing, DEM; see
    glmono.uncertainty.vertex_sigma). NaN where no vertex sees terrain."""
    import shapely

    from .uncertainty import covariance_from_camera, vertex_sigma

    names, _ = covariance_from_camera(camera)
    cov = "camera" if names else None
    uv, owner = shapely.get_coordinates(np.asarray(photo_geometries, dtype=object),
                                        return_index=True)
    n = len(photo_geometries)
    sig = vertex_sigma(camera, terrain, uv, covariance=cov, pixel_sigma=pixel_sigma,
                       dem_sigma=dem_sigma)["sigma_h"] if len(uv) else np.zeros(0)
    med = np.full(n, np.nan)
    top = np.full(n, np.nan)
    for i in range(n):
        s = sig[owner == i]
        s = s[np.isfinite(s)]
        if s.size:
            med[i], top[i] = np.median(s), s.max()
    return med, top


def make_monoplot(output, camera: Camera, terrain, vectors, *, qgis_y: bool = False,
                  depth_jump: float = 0.05, sigma: bool = False, pixel_sigma: float = 1.0,
                  dem_sigma: float = 0.0, overwrite: bool = False, scene=None):
    """Monoplot the photo-space vector file ``vectors`` onto the terrain into ``output``
    (DEM CRS, true heights as Z); sigma adds sigma_h_med_m / sigma_h_max_m per feature
    (:func:`feature_sigma`). Returns (the input Layer, the mapped.MappedLayer)."""
    from .monoplot import monoplot
    from .vectorio import read_vectors, write_vectors

    check_options(pixel_sigma=pixel_sigma, dem_sigma=dem_sigma)
    layer = read_vectors(vectors, qgis_y=qgis_y)
    res = monoplot(camera, terrain, layer.geometry, depth_jump=depth_jump, scene=scene)
    keep = np.array([g is not None for g in res.geometry], dtype=bool)
    out = layer.replace(res.geometry, keep=keep, crs=terrain.crs.to_wkt())
    if sigma:
        med, top = feature_sigma(camera, terrain, layer.geometry, pixel_sigma=pixel_sigma,
                                 dem_sigma=dem_sigma)
        out = out.with_columns({"sigma_h_med_m": med[keep], "sigma_h_max_m": top[keep]})
    write_vectors(output, out, overwrite=overwrite, metadata=clearance_metadata(camera, terrain))
    return layer, res


# ------------------------------------------------------------------- label images
def make_label_polygons(output, camera: Camera, terrain, labels, *, classes=None,
                        nodata=None, res=None, max_distance=None, overwrite: bool = False,
                        progress=None):
    """Classes painted on the photo → map polygons (glmono.labels): the label image
    ``labels`` (path, the photo's size; ``classes`` a class table path, ``nodata`` the
    unlabelled value or colour) on a map grid of ``res`` (default the DEM's), one
    MultiPolygon Z per class into the vector file ``output``. Returns (LabelMap, Layer)."""
    from .labels import label_map, label_polygons, read_label_image
    from .vectorio import write_vectors

    check_options(res=res, max_distance=max_distance)
    img = read_label_image(labels, expected_size=camera.image_size, classes=classes,
                           nodata=nodata)
    if not img.classes or not img.codes.any():
        raise InputError(f"{labels}: the label image has no labelled pixel", input="labels")
    with open_bar(progress, "labels", "step") as prog:
        report(prog, 0, 2)
        lmap = label_map(camera, terrain, img, res=res, max_distance=max_distance)
        report(prog, 1, 2)
        layer = label_polygons(lmap, terrain)
        report(prog, 1, 2)
    if not len(layer):
        log.warning("%s: no labelled pixel sees terrain", labels)
    write_vectors(output, layer, overwrite=overwrite,
                  metadata=clearance_metadata(camera, terrain))
    return lmap, layer


def make_label_ortho(output, camera: Camera, terrain, labels, *, res=None, bounds=None,
                     max_distance=None, overwrite: bool = False, progress=None):
    """A classified orthophoto of a palette (label) image ``labels``: its indices
    (nearest sampling) on the map grid, its palette as the colour map, nodata where not
    seen (glmono.labels.write_label_raster). Returns the LabelMap."""
    from .labels import label_map, read_label_image, write_label_raster

    require_camera(camera, "make_label_ortho(output, camera, terrain, labels, *, res, ...)")
    check_options(res=res, bounds=bounds, max_distance=max_distance)
    img = read_label_image(labels, expected_size=camera.image_size, unlabelled_zero=False)
    with open_bar(progress, "ortho", "step") as prog:
        report(prog, 0, 1)
        lmap = label_map(camera, terrain, img, res=res, bounds=bounds or None,
                         max_distance=max_distance)
        report(prog, 1, 1)
    write_label_raster(output, lmap, overwrite=overwrite,
                       tags=clearance_metadata(camera, terrain))
    return lmap


def make_photo_labels(output, camera: Camera, terrain, classified_map, *, lut=None,
                      overwrite: bool = False, progress=None):
    """A classified map raster → a label image in photo geometry into ``output`` (palette
    PNG or TIFF; glmono.labels.drape_labels: exact per LUT pixel, 0 = no ground or no
    class). Returns (values (H, W), classes)."""
    from .labels import drape_labels, write_label_image
    from .lookup import compute_lut

    if lut is None:
        with open_bar(progress, "labels", "px") as prog:
            lut = compute_lut(camera, terrain, progress=prog)
    values, classes = drape_labels(lut, classified_map, terrain.crs_wkt())
    write_label_image(output, values, classes, overwrite=overwrite)
    return values, classes


def class_area_table(path, terrain):
    """The glmono.area.AreaTable of a classified raster (one integer band) per class
    value, summed cell by cell (glmono.labels.class_areas); None when the raster is in
    another CRS than the terrain (then clip its polygons: glmono.labels.class_layer)."""
    from pyproj import CRS

    from .area import AreaTable
    from .grids import OutputGrid
    from .labels import class_areas, dense_codes, read_label_raster

    values, t, crs, _ = read_label_raster(path)
    if t.e >= 0 or not CRS.from_wkt(crs.to_wkt()).equals(terrain.crs):
        return None
    grid = OutputGrid(t.c, t.f, t.a, -t.e, values.shape[1], values.shape[0])
    codes, present = dense_codes(values)
    plan, surf = class_areas(codes, grid, terrain, len(present))
    return AreaTable("class", present, plan, surf, None, None, np.zeros(len(present)))


def clearance_metadata(cameras, terrain) -> dict:
    """{"GLMONO_CLEARANCE": metres} of the camera(s) over ``terrain`` (comma separated):
    the clearance a product was made with, for its metadata."""
    from .ground import resolve_clearance
    from .lookup import clearance_tag

    return {"GLMONO_CLEARANCE": ",".join(clearance_tag(resolve_clearance(c, terrain))
                                         for c in _as_list(cameras))}


# ------------------------------------------------------------------------- helpers

def _as_list(x) -> list:
    return list(x) if isinstance(x, (list, tuple)) else [x]


def _finite(x) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def _json_num(x) -> float | None:
    """A JSON-safe float (None for NaN)."""
    return float(x) if math.isfinite(float(x)) else None
