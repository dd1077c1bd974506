"""Find camera: the project's camera from its photo, its DEM and one click on the map
(automatic registration through :func:`glmono.workflow.register_from_files`, the same
call as ``glmono register``; a mixin of glmono.server.project.Project).

A registration runs as a *job* on a thread of its own (:class:`RegisterJob`), not on the
project's GL thread: that thread gets its own GL context (glmono.gl.context makes one per
thread), so tiles, read-outs and live monoplotting go on answering while it runs; the page
polls the job's progress (the stages of glmono.register.STAGES, through the
glmono.progress convention) and may cancel it. One job at a time.

The automatic GCPs go into the project's GCP table (gcps.csv) beside the hand-picked ones,
so that the user can inspect, edit or switch them off and press Calibrate; project.json
lists their names under ``auto_gcps`` and where the run put the camera, with its
position prior's σ, under ``register_position`` ([x, y, z, σ]), and the next Find camera
replaces them (the hand-picked ones are fitted with them). A Calibrate of a table that
still fits automatic GCPs keeps that position as the registration does
(:meth:`Registering.position_kept`). A
mask (pixels to ignore, as ``glmono register --mask``) is a file of the project
(``register_mask`` in project.json) used by every Find camera until removed. A refusal
(:class:`glmono.errors.RegistrationError`) changes nothing.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time

import numpy as np

from ..errors import GlmonoError, InputError, worded

log = logging.getLogger("glmono")

#: defaults of the Find camera form (as ``glmono register``'s)
DEFAULTS = {"position_sigma": 10.0, "height_above_ground": 1.7, "fov": (15.0, 110.0)}
#: the position σ (m) of "hold the position": as ``glmono register --position-sigma
#: 0.01`` (the calibration then keeps the position where it is given; the joint skyline
#: fit moves it by millimetres at most)
HELD_POSITION_SIGMA_M = 0.01
#: at most this many vertices of each skyline go to the page
SKYLINE_POINTS = 1500


def register_options(body: dict) -> dict:
    """The keyword arguments of :meth:`Registering.start_register` from the page's JSON
    body ``{"x", "y", "z"?, "position_sigma"?, "hold_position"?: bool,
    "height_above_ground"?, "fov"?: [min, max], "ortho"?: a base layer's name}`` (missing
    or null = the default; z null = on the ground; hold_position true = the position
    held, σ :data:`HELD_POSITION_SIGMA_M`, whatever position_sigma says; ortho null = the
    DEM's hillshade); InputError names the field."""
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
    hold = body.get("hold_position")
    if hold not in (None, True, False):
        raise InputError("Find camera: hold_position is true or false")
    sigma = HELD_POSITION_SIGMA_M if hold else number("position_sigma",
                                                      DEFAULTS["position_sigma"])
    return {"x": number("x"), "y": number("y"), "z": number("z"),
            "position_sigma": sigma,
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



class Cancelled(Exception):
    """Raised inside a registration whose job was cancelled (at its next stage)."""


@dataclasses.dataclass
class RegisterJob:
    """One Find camera run: its progress in stages (glmono.register.STAGES; ``total`` is
    None while the photo and the DEM are read), then its outcome: ``result`` (what the
    page needs: registration, calibration, camera, GCPs, map layers) or ``error`` (the
    one-line reason, in the web app's words). ``state``: running, done, failed or
    cancelled."""

    id: int
    started: float = dataclasses.field(default_factory=time.monotonic)
    state: str = "running"
    done: int = 0
    total: int | None = None
    error: str | None = None
    result: dict | None = None
    seconds: float | None = None  # how long it ran, once finished
    cancel: threading.Event = dataclasses.field(default_factory=threading.Event)

    def status(self, result: bool = True) -> dict:
        """The job as the page polls it: id, state, done of total stages, the stage in
        progress, seconds so far, and the error or (``result``) the result's fields."""
        from ..register import STAGES

        running = self.state == "running"
        stage = None
        if running:
            stage = ("reading the photo and the DEM" if self.total is None else
                     STAGES[self.done] if self.done < len(STAGES) else "saving")
        seconds = time.monotonic() - self.started if running else self.seconds
        return {"id": self.id, "state": self.state, "done": self.done, "total": self.total,
                "stage": stage, "elapsed_s": round(seconds, 1), "error": self.error,
                **((self.result or {}) if result else {})}

    def bar(self, total=None, desc: str = "", unit: str = ""):
        """A bar factory of the glmono.progress convention (``factory(total=, desc=,
        unit=)``) whose bar counts into this job."""
        return _JobBar(self, total)


class _JobBar:
    """The tqdm-like bar of a :class:`RegisterJob` (``total``, ``update(n)``, a context
    manager); an update of a cancelled job raises :class:`Cancelled`."""

    def __init__(self, job: RegisterJob, total):
        self.job = job
        self.total = total

    @property
    def total(self):
        return self.job.total

    @total.setter
    def total(self, value):
        self.job.total = value

    def update(self, n: int) -> None:
        self.job.done += n
        if self.job.cancel.is_set():
            raise Cancelled

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


class Registering:
    """Find camera of a :class:`glmono.server.project.Project`: its job, its mask and
    the position prior it leaves for Calibrate."""

    def _init_registering(self) -> None:
        import concurrent.futures

        # the registration's own thread (and so its own GL context): the GL thread of
        # tiles, read-outs and monoplotting stays free while it runs
        self._register_executor = concurrent.futures.ThreadPoolExecutor(
            1, thread_name_prefix="register")
        self.register_job: RegisterJob | None = None
        self._register_jobs = 0

    def _close_registering(self) -> None:
        """Cancel a running job (it stops at its next stage), release the thread's GL
        context and end the thread."""
        from ..gl.context import release_context

        if self.register_job is not None:
            self.register_job.cancel.set()
        self._register_executor.submit(release_context)
        self._register_executor.shutdown(wait=True)

    # ------------------------------------------------------------------ the job
    def start_register(self, x: float, y: float, z: float | None = None, *,
                       position_sigma: float = DEFAULTS["position_sigma"],
                       height_above_ground: float = DEFAULTS["height_above_ground"],
                       fov=DEFAULTS["fov"], ortho: str | None = None) -> dict:
        """Start registering the photo from the position (x, y[, z]) in the DEM's CRS (z
        None: ``height_above_ground`` over the DEM), a prior of ``position_sigma``
        metres, the horizontal field of view searched in ``fov`` (degrees), the
        synthetic view matched with the photo coloured by the base layer named ``ortho``
        (None: the DEM's hillshade), the project's mask if it has one. Returns the new
        job's status (:meth:`RegisterJob.status`); InputError while another runs. On
        success the camera, the GCP table (hand-picked + automatic) and the calibration
        summary become the project's and the job's result holds what the page draws
        (:attr:`last_registration`)."""
        photo = self.require_photo()
        dem = self.dem_path
        if dem is None:
            raise InputError("the project has no DEM yet: add one")
        drape = None if ortho is None else self._base_file(str(ortho))
        mask = self.register_mask_path
        with self.lock:
            job = self.register_job
            if job is not None and job.state == "running":
                raise InputError(f"Find camera is already running ({job.status()['stage']}"
                                 "): wait for it, or cancel it")
            self._register_jobs += 1
            job = self.register_job = RegisterJob(self._register_jobs)
            inputs = self._register_inputs()
            auto = set(self.config.get("auto_gcps") or [])
            picked = [dict(r) for r in self.gcps if r["id"] not in auto]
        kwargs = dict(position=[x, y] + ([z] if z is not None else []),
                      position_sigma=position_sigma,
                      height_above_ground=height_above_ground, fov=fov, ortho=drape,
                      mask=mask, gcps=self.gcp_table(picked) if picked else None,
                      dem_crs=self.config.get("dem_crs"),
                      dem_nodata=self.config.get("dem_nodata"), progress=job.bar)
        self._register_executor.submit(self._run_register, job, photo, dem, inputs,
                                       {r["id"] for r in picked} | auto, kwargs)
        return job.status()

    def register_status(self, result: bool = True) -> dict:
        """The status of the last Find camera job (``{"state": "idle"}`` when none ran;
        ``result``: with the result's fields once done)."""
        job = self.register_job
        return {"state": "idle"} if job is None else job.status(result)

    def cancel_register(self) -> dict:
        """Cancel the running job (it stops at its next stage, changing nothing)."""
        job = self.register_job
        if job is None or job.state != "running":
            raise InputError("Find camera is not running")
        job.cancel.set()
        return job.status()

    def _register_inputs(self) -> tuple:
        return tuple(self.config.get(k) for k in ("photo", "dem", "dem_crs", "register_mask"))

    def _run_register(self, job: RegisterJob, photo, dem, inputs, known: set,
                      kwargs) -> None:
        """The job, on the registration's thread: nothing escapes it (the page reads
        the outcome from the job)."""
        from ..workflow import register_from_files
        from .folder import FIELDS, internal_error_message

        try:
            if job.cancel.is_set():
                raise Cancelled
            reg, _rgb = register_from_files(photo, dem, **kwargs)
            job.result = self._use_registration(reg, inputs, known)
            job.state = "done"
        except Cancelled:
            job.error, job.state = "Find camera was cancelled: nothing changed", "cancelled"
        except GlmonoError as exc:
            job.error, job.state = worded(exc, FIELDS), "failed"
        except Exception as exc:  # a bug: one line to the page, the traceback to the log
            log.exception("internal error in Find camera")
            job.error, job.state = internal_error_message(exc), "failed"
        finally:
            job.seconds = time.monotonic() - job.started

    def _use_registration(self, reg, inputs: tuple, known: set) -> dict:
        """Make a registration the project's (camera, GCP table: the hand-picked rows,
        those added while it ran included, then the automatic ones; the position prior
        for Calibrate); InputError when the photo, the DEM or the mask changed while it
        ran. Returns the job's result."""
        from .folder import GCP_FILE

        result = reg.result
        found = [dict(row, use=row["use"] and not bool(outlier))
                 for row, outlier in zip(self.gcps_from_table(result.gcps), result.outlier,
                                         strict=True)
                 if row["id"] not in known]
        cam = result.camera
        cam = cam.replace(calibration=dict(cam.calibration, photo=inputs[0],
                                           gcp_file=GCP_FILE))
        summary = self._calibration_summary(result)
        with self.lock:
            if self._register_inputs() != inputs:
                raise InputError("the photo, the DEM or the mask changed while Find camera "
                                 "ran: nothing kept; press Find camera again")
            auto = set(self.config.get("auto_gcps") or [])
            picked = [dict(r) for r in self.gcps if r["id"] not in auto]
            mine = {r["id"] for r in picked}
            found = [r for r in found if r["id"] not in mine]
            self.config["auto_gcps"] = [r["id"] for r in found]
            # Calibrate keeps the position where Find camera put it (under the prior's
            # σ), not at the prior: the registration may have moved it (its height scan,
            # the GCPs; on the Finse webcam 2.7 m up from the measured position), and
            # held at the prior the same GCPs gave 40.8 px on the 45 surveyed ones
            # against Find camera's 5.9 px
            prior = [float(v) for v in cam.calibration["position_prior"]]
            self.config["register_position"] = [*map(float, cam.position), prior[3]]
            self.save_config()
            self.use_camera(cam, summary, gcps=picked + found)
            self.last_registration = {
                "position": [float(v) for v in cam.position],
                "position_prior": prior,
                "skyline_rmse_px": _finite(reg.skyline_rmse_px),
                "skyline_match": _finite(reg.skyline_match),
                "ambiguity": _finite(reg.ambiguity),
                "runner_up_pan": _finite(reg.runner_up_pan),
                "auto_gcps": len(found), "hand_picked": len(picked),
                "masked": inputs[3] is not None,
                # a printed frame or caption register found and left out (glmono.print_mask)
                "auto_mask": cam.calibration.get("auto_mask"),
                "rmse_px": _finite(result.rmse_px),
                "timings_s": dict(reg.timings),
                "photo_skyline": polylines(reg.skyline.points(),
                                           step=float(reg.skyline.scale)),
                "dem_skyline": polylines(reg.dem_skyline_uv),
                "warnings": list(result.warnings)}
            return {"registration": self.last_registration,
                    "calibration": self.last_calibration, "camera": cam.to_dict(),
                    "gcps": self.gcps, "next_gcp_id": self.next_gcp_id()}

    # ------------------------------------------------------------------ the mask
    @property
    def register_mask_path(self):
        """The project's Find camera mask (white = pixels to ignore), or None."""
        return self.path(self.config.get("register_mask"))

    def set_register_mask(self, path) -> dict:
        """Use the image ``path`` as the Find camera mask (as ``glmono register --mask``:
        non-zero pixels are ignored, any size, stretched to the photo); InputError when
        it is no image, hides the whole photo, or there is no photo."""
        from ..skyline import read_mask

        self.require_photo()
        mask = read_mask(path, self.photo_size)
        if mask.all():
            raise InputError(f"{path.name}: the mask hides the whole photo (white pixels "
                             "are ignored, black ones used)")
        with self.lock:
            self.config["register_mask"] = self.rel(path)
            self.save_config()
        return self.register_mask_info()

    def remove_register_mask(self) -> None:
        """Find camera without a mask again (the file stays in the folder)."""
        with self.lock:
            if not self.config.get("register_mask"):
                raise InputError("Find camera has no mask")
            self.config["register_mask"] = None
            self.save_config()

    def register_mask_info(self) -> dict | None:
        name = self.config.get("register_mask")
        return None if not name else {"name": name}

    # ------------------------------------------------------------------ Calibrate
    def position_kept(self) -> list[float] | None:
        """Where Find camera put the camera, with its position prior's σ, [x, y, z, σ],
        while the GCP table still fits automatic GCPs (None otherwise)."""
        prior = self.config.get("register_position")
        auto = set(self.config.get("auto_gcps") or [])
        if not prior or not any(r["use"] and r["id"] in auto for r in self.gcps):
            return None
        return [float(v) for v in prior]

    def calibrate_keeping_position(self, table, prior, free, **common):
        """Calibrate ``table`` (glmono.workflow.calibrate_from_files, ``common`` its
        options) under Find camera's position prior ``[x, y, z, σ]``, as the registration
        does: with the position held at the prior and with it free under it, the free
        one only when the GCPs support it (glmono.register.position_supported: automatic
        GCPs on distant terrain do not say where the camera is, and freed they let it
        drift). With ``free`` given the user's choice is fitted, under the prior. The
        lens selection frees a group only on a leave-one-out gain beyond its standard
        error (AUTO_GCP_MIN_GAIN_SE): automatic GCPs are dense matches whose errors are
        not independent, and on the demo's 30 GCPs the principal point was freed on a
        gain of 0.088 +- 0.106. Returns (the Calibrated, a one-line note on the
        position for the page)."""
        from ..errors import CalibrationError, GcpError
        from ..register import AUTO_GCP_MIN_GAIN_SE, position_supported
        from ..workflow import calibrate_from_files

        x, y, z, sigma = prior
        priors = {"position": (x, y, z, sigma)}
        if free:
            done = calibrate_from_files(table, free=free, priors=priors, **common)
            return done, f"the position under Find camera's prior (σ {sigma:g} m)"
        common = dict(common, min_gain_se=AUTO_GCP_MIN_GAIN_SE)
        held = calibrate_from_files(table, fixed="position",
                                    initial={"x": x, "y": y, "z": z}, **common)
        try:
            loose = calibrate_from_files(table, priors=priors, **common)
        except (CalibrationError, GcpError):
            loose = None
        if loose is not None and position_supported(held.result, loose.result):
            moved = float(np.linalg.norm(loose.camera.center - np.array([x, y, z])))
            return loose, (f"the GCPs move the position {moved:.2f} m from Find camera's "
                           f"(prior σ {sigma:g} m)")
        return held, ("the position held at Find camera's: the GCPs do not say where the "
                      "camera is (add hand-picked GCPs near it to free it)")


def _finite(v) -> float | None:
    return None if v is None or not math.isfinite(float(v)) else float(v)
