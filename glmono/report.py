"""Calibration reports: the residual table (text) and the residual plot over the photo."""

from __future__ import annotations

import math
import os

import numpy as np

from .calibrate import CalibrationResult, frame_corners, gcp_hull

UNITS = {"x": "m", "y": "m", "z": "m", "pan": "deg", "tilt": "deg", "roll": "deg",
         "f": "px", "cx": "px", "cy": "px", "k1": "", "k2": "", "k3": "", "p1": "",
         "p2": "", "fy": "px"}


def residual_table(result: CalibrationResult, on_dem=None) -> str:
    """The per-GCP table, RMSEs, parameters with sigma, and warnings, as text lines.

    du, dv: projected minus measured pixel position; |r| its length; loo: |r| when the
    camera is fitted without that GCP (its leave-one-out prediction); ground m: the
    cross-range error at the GCP's distance (see :func:`glmono.calibrate.residuals_m`).
    on_dem : optional (landing_m, sigma_m) arrays from a DEM (:func:`gcp_ground_checks`):
    the distance from the GCP to where its measured pixel lands on the DEM, and the
    expected 1-sigma ground error there (sqrt(trace) of the horizontal covariance).
    """
    g = result.gcps
    width = max([2] + [len(i) for i in g.ids])
    extra = "  on DEM m  sigma m" if on_dem is not None else ""
    lines = [f"{'id':<{width}}  role     du px    dv px   |r| px   loo px  ground m{extra}"
             "  flag"]
    loo = result.loo_residuals_px
    loo = np.hypot(loo[:, 0], loo[:, 1]) if loo is not None else np.full(len(g), np.nan)
    land, sig = on_dem if on_dem is not None else (None, None)
    for k, (i, (du, dv), m, used, chk, out) in enumerate(zip(
            g.ids, result.residuals_px, result.residuals_m, g.use, result.check,
            result.outlier, strict=True)):
        role = "check" if chk and not used else "used" if used else "unused"
        flag = "OUTLIER" if out else ""
        cols = f" {land[k]:9.3f} {sig[k]:8.3f}" if on_dem is not None else ""
        loo_txt = f"{loo[k]:8.2f}" if np.isfinite(loo[k]) else f"{'':8}"
        lines.append(f"{i:<{width}}  {role:<6} {du:8.2f} {dv:8.2f} {math.hypot(du, dv):8.2f}"
                     f" {loo_txt} {m:9.3f}{cols}  {flag}")
    lines.append("")
    lines.append((f"leave-one-out {result.loo_rmse_px:.3f} px (what a new point can "
                  "expect); " if result.loo_rmse_px is not None else "")
                 + f"RMSE {result.rmse_px:.3f} px over {g.n_used} GCPs"
                 + (f"; check points {result.check_rmse_px:.3f} px"
                    if result.check_rmse_px is not None else ""))
    lines.append(f"sigma0 {result.sigma0:.3f} (unit weight), redundancy {result.redundancy},"
                 f" start: {result.start_method}")
    if result.outlier.any():
        lines.append("outliers (not fitted): " + ", ".join(g.ids[result.outlier]))
    cal = result.camera.calibration or {}
    if (cal.get("overlap_factor") or 1.0) > 1.0:
        lines.append(f"relief matches share their patches: the {g.n_used} GCPs count as "
                     f"{cal['independent_gcps']} independent ones in the lens choice and "
                     f"the sigmas (x{cal['overlap_factor']:.2f} on the covariance)")
    for step in cal.get("selection") or []:
        verb = "freed" if step["freed"] else "kept fixed"
        lines.append(f"lens terms {step['group']}: {verb} ({step['reason']})")
    prior = cal.get("terrain_prior")
    if prior and prior.get("on_dem"):
        where = "under" if prior["under_m"] > 0 else "above"
        lines.append(f"terrain: camera {abs(prior['under_m']):.1f} m {where} the DEM's "
                     f"surface (uncertain there by {prior['sigma_m']:.1f} m); the terrain "
                     f"prior {'acts' if prior['active'] else 'does not act'}")
    elif prior:
        lines.append("terrain: the camera stands off the DEM (beside it, or over a hole in "
                     "it); the terrain prior does not apply")
    cam = result.camera
    values = dict(zip(("x", "y", "z"), cam.position, strict=True))
    values.update(pan=cam.pan, tilt=cam.tilt, roll=cam.roll, f=cam.f, cx=cam.cx, cy=cam.cy,
                  k1=cam.k1, k2=cam.k2, k3=cam.k3, p1=cam.p1, p2=cam.p2, fy=cam.focal_y)
    lines.append("parameters (free and held ones with sigma):")
    for name, value in values.items():
        sig = result.sigma.get(name)
        tail = f" +- {sig:.4g}" if sig is not None else " (fixed)"
        if name in result.held:
            tail += " (held at its default)"
        if name == "fy" and sig is None and cam.fy is None:
            tail = " (= f: square pixels)"
        lines.append(f"  {name:<4} {value:16.6f}{tail} {UNITS[name]}")
    offset = true_north_offset(cam)
    if offset is not None and abs(offset) >= TRUE_NORTH_NOTE_DEG:
        lines.append(f"pan is from grid north of {cam.crs}; from true north the view's "
                     f"azimuth is {(cam.pan + offset) % 360:.3f} deg (the meridian "
                     f"convergence here: {offset:+.3f} deg)")
    for w in result.warnings:
        lines.append(f"warning: {w}")
    return "\n".join(lines)


#: residual_table names the view's true-north azimuth when grid and true north differ by
#: at least this much (degrees): polar stereographic CRSs, UTM far from its meridian
TRUE_NORTH_NOTE_DEG = 0.5


def true_north_offset(camera) -> float | None:
    """Degrees to add to ``camera.pan`` (from grid north, DESIGN.md) for the view's
    azimuth from true north at the camera (the meridian convergence: -5.4 at 50.4 W in
    EPSG:3413, +24.5 at 24.5 E in EPSG:3996); None without a projected CRS."""
    from pyproj import CRS, Transformer

    try:
        crs = CRS.from_user_input(camera.crs)
        if crs.is_geographic:
            return None
        geo = crs.geodetic_crs
        to_geo = Transformer.from_crs(crs, geo, always_xy=True)
        from_geo = Transformer.from_crs(geo, crs, always_xy=True)
        x, y = (float(v) for v in camera.position[:2])
        lon, lat = to_geo.transform(x, y)
        x2, y2 = from_geo.transform(lon, lat + (1e-4 if lat < 89.9 else -1e-4))
    except Exception:  # no CRS, or one pyproj cannot place the camera in
        return None
    if not all(math.isfinite(v) for v in (x2, y2)):
        return None
    north = math.degrees(math.atan2(x2 - x, y2 - y)) if lat < 89.9 else \
        math.degrees(math.atan2(x - x2, y - y2))
    return -north


def gcp_ground_checks(result: CalibrationResult, terrain) -> tuple[np.ndarray, np.ndarray]:
    """Per GCP, with a DEM: (landing_m, sigma_m).

    landing_m : 3-D distance (m) from the GCP's world position to where the ray of its
        MEASURED pixel meets the DEM (NaN when it meets no terrain);
    sigma_m : the expected 1-sigma horizontal ground error of a point picked there
        (camera covariance and the GCP's sigma_px pointing; sqrt(trace), metres).
    """
    from .lookup import pixel_to_world
    from .uncertainty import ground_sigma_at

    g = result.gcps
    cam = result.camera
    pts = pixel_to_world(cam, terrain, g.uv)
    landing = np.linalg.norm(pts[:, :3] - g.xyz, axis=1)
    sigma = ground_sigma_at(cam, terrain, g.uv, pixel_sigma=g.sigma_px).sigma_h
    return landing, np.asarray(sigma, dtype=float)


def _nice_scale(raw: float) -> float:
    """The 1, 2, 5 × 10^k value nearest below ``raw`` (>= 1)."""
    if not raw > 1:
        return 1.0
    k = math.floor(math.log10(raw))
    for m in (5, 2, 1):
        if m * 10 ** k <= raw:
            return float(m * 10 ** k)
    return float(10 ** k)


def plot_residuals(path: str | os.PathLike, result: CalibrationResult, *, photo=None,
                   overwrite: bool = True) -> None:
    """Write a PNG: the photo (or a blank frame), GCPs and magnified residual vectors.

    Fitted GCPs in blue, check points in orange, outliers as red crosses; each arrow goes
    from the measured pixel towards the projected one, magnified by the factor in the
    legend (chosen so the largest arrow spans about a tenth of the frame). A dashed line
    outlines the GCPs' convex hull: outside it the lens model is extrapolated; each
    frame corner carries the camera's predicted error there (1 sigma, px).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .io import atomic_path

    W, H = result.camera.image_size
    g = result.gcps
    fig, ax = plt.subplots(figsize=(12, 12 * H / W + 0.8), dpi=100)
    try:
        if photo is not None:
            from PIL import Image, ImageOps

            Image.MAX_IMAGE_PIXELS = None
            with Image.open(photo) as im:
                im.draft("RGB", (2400, 2400))  # JPEG: decode at a reduced scale
                im = ImageOps.exif_transpose(im) if im.format != "TIFF" else im
                im.thumbnail((2400, 2400))
                ax.imshow(np.asarray(im.convert("RGB")), extent=(-0.5, W - 0.5, H - 0.5, -0.5))
        else:
            ax.add_patch(plt.Rectangle((-0.5, -0.5), W, H, color="0.92"))
        hull = gcp_hull(g.uv[g.use])
        if len(hull) >= 3:  # where the GCPs reach; outside it the lens is extrapolated
            ax.add_patch(plt.Polygon(hull, closed=True, fill=False, linestyle="--",
                                     linewidth=1.2, edgecolor="yellow" if photo else "0.3",
                                     label="GCP coverage (hull): the lens model is "
                                           "extrapolated outside"))
        corner_err = result.camera.calibration.get("corner_error_px") or []
        for (u, v), e in zip(frame_corners(result.camera), corner_err, strict=False):
            if e is not None:  # the camera's predicted error (1 sigma) at that corner
                ax.annotate(f"predicted ±{e:.1f} px", (u, v), fontsize=8,
                            xytext=(6 if u < 0 else -6, -6 if v < 0 else 6),
                            textcoords="offset points", ha="left" if u < 0 else "right",
                            va="top" if v < 0 else "bottom",
                            color="yellow" if photo is not None else "0.2")
        r = result.residuals_px
        longest = float(np.nanmax(np.hypot(r[:, 0], r[:, 1]))) if len(r) else 0.0
        scale = _nice_scale(0.1 * max(W, H) / longest) if longest > 0 else 1.0
        groups = [(g.use, "tab:blue", "fitted GCP"),
                  (result.check & ~g.use & ~result.outlier, "tab:orange", "check point"),
                  (result.outlier, "red", "outlier (not fitted)")]
        for mask, colour, label in groups:
            if not mask.any():
                continue
            uv = g.uv[mask]
            ax.quiver(uv[:, 0], uv[:, 1], r[mask, 0] * scale, r[mask, 1] * scale,
                      color=colour, angles="xy", scale_units="xy", scale=1, width=0.003)
            marker = "x" if colour == "red" else "o"
            ax.scatter(uv[:, 0], uv[:, 1], s=28, marker=marker, color=colour,
                       edgecolors="white" if marker == "o" else None, linewidths=0.6,
                       label=f"{label} ({int(mask.sum())})", zorder=3)
            for (u, v), name in zip(uv, g.ids[mask], strict=True):
                ax.annotate(name, (u, v), xytext=(4, -4), textcoords="offset points",
                            fontsize=7, color="white" if photo is not None else "black")
        ax.plot([], [], " ", label=f"arrows: residual x {scale:g} (measured -> model)")
        ax.set_xlim(-0.5, W - 0.5)
        ax.set_ylim(H - 0.5, -0.5)
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
        title = (f"leave-one-out {result.loo_rmse_px:.2f} px, "
                 if result.loo_rmse_px is not None else "")
        title += f"RMSE {result.rmse_px:.2f} px ({g.n_used} GCPs)"
        if result.check_rmse_px is not None:
            title += f", check points {result.check_rmse_px:.2f} px"
        ax.set_title(title)
        ax.legend(loc="lower right", fontsize=8, framealpha=0.85)
        fig.tight_layout()
        with atomic_path(path, overwrite) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)


def plot_registration(path: str | os.PathLike, reg, photo_rgb: np.ndarray, *,
                      overwrite: bool = True) -> None:
    """Write the registration report (PNG): the photo with the detected skyline (yellow),
    the DEM's skyline at the solution (red), the automatic GCPs coloured by residual, the
    printed frame and caption strips left out by themselves (tinted magenta), and below
    it the heading score curve with the chosen and the runner-up heading."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .io import atomic_path

    cam = reg.result.camera
    W, H = cam.image_size
    fig = plt.figure(figsize=(12, 12 * H / W + 3.2), dpi=100)
    ax = fig.add_axes([0.06, 0.30, 0.92, 0.66])
    cx = fig.add_axes([0.06, 0.06, 0.92, 0.17])
    try:
        ax.imshow(photo_rgb, extent=(-0.5, W - 0.5, H - 0.5, -0.5))
        printed = reg.print_mask
        if printed is not None and printed.bands:
            from matplotlib.patches import Patch

            tint = np.zeros((H, W, 4))
            tint[printed.mask] = (1.0, 0.0, 1.0, 0.3)
            ax.imshow(tint, extent=(-0.5, W - 0.5, H - 0.5, -0.5))
            ax.contour(np.arange(W), np.arange(H), printed.mask.astype(float),
                       levels=[0.5], colors="magenta", linewidths=1.0)
            ax.add_artist(ax.legend(handles=[Patch(facecolor=(1, 0, 1, 0.3),
                                                   edgecolor="magenta", label="left out: "
                                                   + printed.summary())],
                                    loc="upper left", fontsize=8, framealpha=0.85))
        sk = reg.skyline.points()
        if len(sk):
            ax.plot(sk[:, 0], sk[:, 1], ".", ms=2.5, color="yellow",
                    label="skyline detected in the photo")
        dem = reg.dem_skyline_uv
        if len(dem):
            ax.plot(dem[:, 0], dem[:, 1], ".", ms=1.5, color="red",
                    label="DEM skyline at the solution")
        g = reg.result.gcps
        if len(g):
            r = np.hypot(*reg.result.residuals_px.T)
            sc = ax.scatter(g.uv[:, 0], g.uv[:, 1], c=np.minimum(r, 5.0), cmap="viridis",
                            s=18, edgecolors="white", linewidths=0.4, vmin=0, vmax=5,
                            label=f"automatic GCPs ({len(g)})")
            fig.colorbar(sc, ax=ax, fraction=0.025, pad=0.01, label="GCP residual (px)")
        ax.set_xlim(-0.5, W - 0.5)
        ax.set_ylim(H - 0.5, -0.5)
        rm = reg.result.rmse_px
        ax.set_title(f"pan {cam.pan:.2f}°  tilt {cam.tilt:.2f}°  roll {cam.roll:.2f}°  "
                     f"f {cam.f:.0f} px  |  skyline RMS {reg.skyline_rmse_px:.2f} px "
                     f"({100 * reg.skyline_match:.0f} % matched)"
                     + (f"  |  GCP RMSE {rm:.2f} px" if rm == rm else ""))
        ax.legend(loc="lower right", fontsize=8, framealpha=0.85)
        cx.plot(reg.heading_pan, np.maximum(reg.heading_score, 0), color="0.3", lw=1)
        cx.axvline(cam.pan, color="red", lw=1, label=f"chosen {cam.pan:.1f}°")
        if reg.runner_up_pan is not None:
            cx.axvline(reg.runner_up_pan, color="tab:orange", lw=1, ls="--",
                       label=f"runner-up {reg.runner_up_pan:.1f}° "
                             f"(ambiguity {reg.ambiguity:.2f})")
        cx.set_xlim(0, 360)
        cx.set_ylim(0, 1.02)
        cx.set_xlabel("heading (pan, degrees)")
        cx.set_ylabel("skyline score")
        cx.legend(loc="upper right", fontsize=8)
        with atomic_path(path, overwrite) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
