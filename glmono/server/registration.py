"""Find camera: the project's camera from its photo, its DEM and one click on the map
(automatic registration through :func:`glmono.workflow.register_from_files`, the same
call as ``glmono register``; a mixin of glmono.server.project.Project).

The automatic GCPs go into the project's GCP table (gcps.csv) beside the hand-picked ones,
so that the user can inspect, edit or switch them off and press Calibrate; project.json
lists their names under ``auto_gcps``, and the next Find camera replaces them (the
hand-picked ones are fitted with them). A refusal (:class:`glmono.errors.RegistrationError`)
changes nothing.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError

#: defaults of the Find camera form (as ``glmono register``'s)
DEFAULTS = {"position_sigma": 10.0, "height_above_ground": 1.7, "fov": (15.0, 110.0)}
#: at most this many vertices of each skyline go to the page
SKYLINE_POINTS = 1500


def register_options(body: dict) -> dict:
    """The keyword arguments of :meth:`Registering.register` from the page's JSON body
    ``{"x", "y", "z"?, "position_sigma"?, "height_above_ground"?, "fov"?: [min, max],
    "ortho"?: a base layer's name}`` (missing or null = the default; z null = on the
    ground; ortho null = the DEM's hillshade); InputError names the field."""
    if not isinstance(body, dict):
        raise InputError("Find camera: expected a JSON object")

    def number(key, default=None):
        v = body.get(key)
        if v is None or v == "":
            if key in ("x", "y"):
                raise InputError(f"Find camera: {key} is missing (click the camera's "
                                 "position on the map)")
            return default
        return _num(v, key)

    fov = body.get("fov")
    if fov is None:
        fov = DEFAULTS["fov"]
    elif not (isinstance(fov, (list, tuple)) and len(fov) == 2):
        raise InputError("Find camera: the field of view is two numbers (MIN, MAX degrees)")
    else:
        fov = tuple(_num(f, "fov") for f in fov)
    return {"x": number("x"), "y": number("y"), "z": number("z"),
            "position_sigma": number("position_sigma", DEFAULTS["position_sigma"]),
            "height_above_ground": number("height_above_ground",
                                          DEFAULTS["height_above_ground"]),
            "fov": fov, "ortho": body.get("ortho") or None}


def _num(v, key: str) -> float:
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise InputError(f"Find camera: {key} must be a number, got {v!r}") from None
    if not math.isfinite(v):
        raise InputError(f"Find camera: {key} must be finite")
    return v


def polylines(uv: np.ndarray, step: float | None = None,
              max_points: int = SKYLINE_POINTS) -> list[list[list[float]]]:
    """A skyline (m, 2) photo px, ordered by column, as polylines for the page: broken
    where a column is missing (a gap over 3 column steps, or a NaN), thinned to about
    ``max_points`` vertices in all."""
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    ok = np.all(np.isfinite(uv), axis=1)
    if not ok.any():
        return []
    order = np.argsort(uv[:, 0], kind="stable")
    uv, ok = uv[order], ok[order]
    du = np.diff(uv[ok, 0])
    step = step if step is not None else (float(np.median(du)) if len(du) else 1.0)
    keep = max(1, int(math.ceil(ok.sum() / max_points)))
    lines, cur, last_u = [], [], None
    for i, (p, good) in enumerate(zip(uv, ok, strict=True)):
        if not good or (last_u is not None and p[0] - last_u > 3 * max(step, 1e-9)):
            if len(cur) > 1:
                lines.append(cur)
            cur, last_u = [], None
            if not good:
                continue
        if i % keep == 0 or not cur:
            cur.append([round(float(p[0]), 2), round(float(p[1]), 2)])
        last_u = p[0]
    if len(cur) > 1:
        lines.append(cur)
    return lines


class Registering:
    """Find camera of a :class:`glmono.server.project.Project`."""

    def register(self, x: float, y: float, z: float | None = None, *,
                 position_sigma: float = DEFAULTS["position_sigma"],
                 height_above_ground: float = DEFAULTS["height_above_ground"],
                 fov=DEFAULTS["fov"], ortho: str | None = None) -> dict:
        """Register the photo from the position (x, y[, z]) in the DEM's CRS (z None:
        ``height_above_ground`` over the DEM), a prior of ``position_sigma`` metres, the
        horizontal field of view searched in ``fov`` (degrees), the synthetic view that is
        matched with the photo coloured by the base layer named ``ortho`` (None: the
        DEM's hillshade). On success the camera,
        the GCP table (hand-picked + automatic) and the calibration summary are the
        project's; returns what the page draws (:attr:`last_registration`)."""
        from ..workflow import register_from_files
        from .folder import GCP_FILE

        photo = self.require_photo()
        if self.dem_path is None:
            raise InputError("the project has no DEM yet: add one")
        auto = set(self.config.get("auto_gcps") or [])
        picked = [dict(r) for r in self.gcps if r["id"] not in auto]
        position = [x, y] + ([z] if z is not None else [])
        drape = None if ortho is None else self._base_file(str(ortho))
        reg, _rgb = self.gl(register_from_files, photo, self.dem_path, position=position,
                            position_sigma=position_sigma,
                            height_above_ground=height_above_ground, fov=fov, ortho=drape,
                            gcps=self.gcp_table(picked) if picked else None,
                            dem_crs=self.config.get("dem_crs"),
                            dem_nodata=self.config.get("dem_nodata"))
        result = reg.result
        mine = {r["id"] for r in picked}
        found = [dict(row, use=row["use"] and not bool(outlier))
                 for row, outlier in zip(self.gcps_from_table(result.gcps), result.outlier,
                                         strict=True)
                 if row["id"] not in mine]
        cam = result.camera
        cam = cam.replace(calibration=dict(cam.calibration, photo=self.config.get("photo"),
                                           gcp_file=GCP_FILE))
        summary = self._calibration_summary(result)
        with self.lock:
            self.config["auto_gcps"] = [r["id"] for r in found]
            self.save_config()
            self.use_camera(cam, summary, gcps=picked + found)
            self.last_registration = {
                "position": [float(v) for v in cam.position],
                "position_prior": [float(v) for v in cam.calibration["position_prior"]],
                "skyline_rmse_px": _finite(reg.skyline_rmse_px),
                "skyline_match": _finite(reg.skyline_match),
                "ambiguity": _finite(reg.ambiguity),
                "runner_up_pan": _finite(reg.runner_up_pan),
                "auto_gcps": len(found), "hand_picked": len(picked),
                "rmse_px": _finite(result.rmse_px),
                "timings_s": dict(reg.timings),
                "photo_skyline": polylines(reg.skyline.points(),
                                           step=float(reg.skyline.scale)),
                "dem_skyline": polylines(reg.dem_skyline_uv),
                "warnings": list(result.warnings)}
        return self.last_registration


def _finite(v) -> float | None:
    return None if v is None or not math.isfinite(float(v)) else float(v)
