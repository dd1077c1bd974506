"""The per-pixel error map of a photo: computed (:func:`error_map`, an :class:`ErrorMap`)
and written (the photo-geometry GeoTIFF, the map on the DEM grid, a PNG preview).

The map samples the linear ground uncertainty (glmono.uncertainty) every ``stride``
pixels, with the exact checks of glmono.uncertainty_exact (band ``linear_ok``,
``method`` sampled / auto). Files are written to a temporary name renamed when complete
(:func:`glmono.io.atomic_path`).
"""

from __future__ import annotations

import contextlib
import logging
import math
from dataclasses import dataclass

import numpy as np

from .camera import Camera
from .errors import InputError
from .progress import report
from .terrain import Terrain
from .uncertainty import BANDS, COMPONENTS, _resolve_covariance, component_bands, propagate
from .uncertainty_exact import _replace_total, exact_points, linear_check, sampled_covariance

log = logging.getLogger("glmono")


# --------------------------------------------------------------------------- the map
@dataclass(frozen=True)
class ErrorMap:
    """Per-pixel uncertainty bands of a photo, sampled every ``stride`` pixels.

    samples : (nb, nv, nu) float32: band values at photo pixels (stride·i, stride·j),
        i < nu, j < nv (the last sample may lie up to stride − 1 px past the frame);
        NaN where the sample sees no terrain.
    band_names : the nb band names (:data:`BANDS`, then :func:`component_bands` if asked).
    hit : (H, W) bool, full resolution: the pixel sees terrain.
    stride : sampling step in pixels. image_size : (W, H).
    crs_wkt : WKT of the world CRS. camera_params : parameters in the camera component.
    pixel_sigma, dem_sigma : the σ used (px, m).
    clearance : the camera's clearance the map was made with (m; Camera.clearance).

    Full resolution values come from bilinear interpolation of the samples (weights of
    samples without terrain dropped and the rest renormalised), NaN where ``hit`` is
    False: see :meth:`rows`, :meth:`band`, :meth:`sample`. Across occlusion edges the
    interpolation mixes near and far values within one stride.
    """

    samples: np.ndarray
    band_names: tuple
    hit: np.ndarray
    stride: int
    image_size: tuple
    crs_wkt: str = ""
    camera_params: tuple = ()
    pixel_sigma: float = 1.0
    dem_sigma: float = 0.0
    clearance: float | None = None

    def _interp_axis(self, arr, pos, axis):
        """Linear interpolation of arr along axis at fractional sample positions pos."""
        n = arr.shape[axis]
        i0 = np.clip(np.floor(pos).astype(np.intp), 0, max(0, n - 2))
        w = (pos - i0).astype(np.float32)
        i1 = np.minimum(i0 + 1, n - 1)
        a0 = np.take(arr, i0, axis=axis)
        a1 = np.take(arr, i1, axis=axis)
        shape = [1] * arr.ndim
        shape[axis] = len(pos)
        w = w.reshape(shape)
        return a0 * (1 - w) + a1 * w

    def rows(self, r0: int, r1: int) -> np.ndarray:
        """Full-resolution values of photo rows r0..r1−1: (nb, r1 − r0, W) float32."""
        W, _ = self.image_size
        s = self.stride
        nv = self.samples.shape[1]
        j0 = min(r0 // s, max(0, nv - 2))  # only the sample rows these photo rows need
        j1 = min(nv, (r1 - 1) // s + 2)
        part = self.samples[:, j0:j1]
        valid = np.isfinite(part[0]).astype(np.float32)
        vals = np.nan_to_num(part) * valid
        fv = np.arange(r0, r1) / s - j0
        fu = np.arange(W) / s
        num = self._interp_axis(self._interp_axis(vals, fv, 1), fu, 2)
        den = self._interp_axis(self._interp_axis(valid[None], fv, 1), fu, 2)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = num / den
        out[:, ~(self.hit[r0:r1] & (den[0] > 1e-6))] = np.nan
        return out.astype(np.float32, copy=False)

    def band(self, name: str) -> np.ndarray:
        """One band at full resolution, (H, W) float32."""
        i = self.band_names.index(name)
        sub = dataclass_replace(self, samples=self.samples[i:i + 1], band_names=(name,))
        return sub.rows(0, self.image_size[1])[0]

    def sample(self, uv) -> np.ndarray:
        """Band values (n, nb) at arbitrary pixel positions (bilinear, as :meth:`rows`);
        positions outside the frame or without terrain in any neighbouring sample are NaN.
        """
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        s = self.stride
        nb, nv, nu = self.samples.shape
        fu, fv = uv[:, 0] / s, uv[:, 1] / s
        W, H = self.image_size
        inside = np.all(np.isfinite(uv), axis=1) & (uv[:, 0] >= -0.5) & (
            uv[:, 0] <= W - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= H - 0.5)
        fu = np.clip(np.nan_to_num(fu), 0, nu - 1)
        fv = np.clip(np.nan_to_num(fv), 0, nv - 1)
        i0 = np.clip(np.floor(fu).astype(np.intp), 0, max(0, nu - 2))
        j0 = np.clip(np.floor(fv).astype(np.intp), 0, max(0, nv - 2))
        i1, j1 = np.minimum(i0 + 1, nu - 1), np.minimum(j0 + 1, nv - 1)
        wu, wv = fu - i0, fv - j0
        num = np.zeros((len(uv), nb))
        den = np.zeros(len(uv))
        for jj, ii, w in ((j0, i0, (1 - wu) * (1 - wv)), (j0, i1, wu * (1 - wv)),
                          (j1, i0, (1 - wu) * wv), (j1, i1, wu * wv)):
            v = self.samples[:, jj, ii].T.astype(float)
            good = np.isfinite(v[:, 0])
            num[good] += w[good, None] * v[good]
            den[good] += w[good]
        with np.errstate(invalid="ignore", divide="ignore"):
            out = num / den[:, None]
        out[~inside | (den <= 1e-9)] = np.nan
        return out


def dataclass_replace(obj, **changes):
    import dataclasses

    return dataclasses.replace(obj, **changes)


def sample_camera(camera: Camera, stride: int) -> Camera:
    """The camera whose pixel (i, j) is ``camera``'s pixel (stride·i, stride·j).

    Same pose and distortion; f, fy, cx, cy divided by stride; image size
    (ceil((W − 1) / stride) + 1, ceil((H − 1) / stride) + 1).
    """
    W, H = camera.image_size
    s = int(stride)
    if s == 1:
        return camera
    nu = math.ceil((W - 1) / s) + 1
    nv = math.ceil((H - 1) / s) + 1
    return camera.replace(image_size=(nu, nv), f=camera.f / s,
                          fy=None if camera.fy is None else camera.fy / s,
                          cx=camera.cx / s, cy=camera.cy / s, calibration=None)


def _sample_grid(nu: int, nv: int) -> np.ndarray:
    """(nv * nu, 2) float64 sample indices (i, j), row-major (the samples' order)."""
    jj, ii = np.mgrid[0:nv, 0:nu]
    return np.stack([ii.ravel(), jj.ravel()], axis=1).astype(float)


def hit_mask(camera: Camera, scene) -> np.ndarray:
    """(H, W) bool at full resolution: the pixel's centre sees a DEM triangle.

    Renders only the triangle-id pass (no refinement), tile by tile.
    """
    from .gl.passes import VIEW_MARGIN, ViewPass, view_tiles

    W, H = camera.image_size
    out = np.zeros((H, W), dtype=bool)
    m = VIEW_MARGIN
    with ViewPass(scene) as vp:
        for u0, v0, w, h in view_tiles(W, H):
            ids, depth = vp.render_ids(camera, u0, v0, w, h, margin=m)
            try:
                a = np.frombuffer(ids.read(), dtype=np.uint32).reshape(h + 2 * m, w + 2 * m)
            finally:
                ids.release()
                depth.release()
            out[v0:v0 + h, u0:u0 + w] = a[m:-m, m:-m] > 0
    return out


def _full_hit(camera, terrain, scene, coarse_hit, stride):
    """Full-resolution hit mask: the id pass, made exact near terrain edges.

    Where all four samples around a pixel see terrain the id pass decides; elsewhere (at
    the horizon, the DEM's border, holes) the pixel is looked up exactly, so the mask is
    the LUT's own.
    """
    from .lookup import pixel_to_world

    mask = hit_mask(camera, scene)
    H, W = mask.shape
    nv, nu = coarse_hit.shape
    allv = coarse_hit[:-1, :-1] & coarse_hit[1:, :-1] & coarse_hit[:-1, 1:] & coarse_hit[1:, 1:]
    if allv.size == 0:
        allv = np.zeros((1, 1), dtype=bool)
    jr = np.minimum(np.arange(H) // stride, allv.shape[0] - 1)
    ic = np.minimum(np.arange(W) // stride, allv.shape[1] - 1)
    check = mask & ~allv[jr][:, ic]
    v, u = np.nonzero(check)
    if v.size:
        pts = pixel_to_world(camera, terrain, np.stack([u, v], 1).astype(float), scene=scene)
        mask[v, u] = np.isfinite(pts[:, 3])
    return mask


def _map_check(camera, terrain, scene, caster, names, sig_t, pixel_sigma, dem_sigma, cov,
               stride, factor, shape):
    """linear_ok (nv, nu) float32 at the map samples from :func:`linear_check` on the grid
    of stride ``stride · factor`` (nearest check point; NaN-free: 0 where unknown).
    caster : a RayCaster of ``scene``."""
    from .lookup import compute_lut

    s = stride * factor
    coarse = compute_lut(sample_camera(camera, s), terrain, scene=scene)
    x0 = coarse.xyz.reshape(-1, 3)
    g = propagate(camera, terrain, x0, covariance=cov, pixel_sigma=pixel_sigma,
                  dem_sigma=dem_sigma)

    uv = s * _sample_grid(*coarse.hit.shape[::-1])
    ok, _ = linear_check(camera, names, sig_t, pixel_sigma, dem_sigma,
                         lambda d: exact_points(camera, names, d, uv, caster, frame=False),
                         x0, g.covariance)
    ok = ok.reshape(coarse.hit.shape).astype(np.float32)
    nv, nu = shape
    jr = np.minimum(np.rint(np.arange(nv) / factor).astype(np.intp), ok.shape[0] - 1)
    ic = np.minimum(np.rint(np.arange(nu) / factor).astype(np.intp), ok.shape[1] - 1)
    return ok[jr][:, ic]


def error_map(camera: Camera, terrain: Terrain, *, pixel_sigma: float = 1.0,
              dem_sigma: float = 0.5, stride: int = 4, components: bool = False,
              covariance="camera", scene=None, chunk: int = 250_000,
              progress=None, method: str = "linear", check: bool = True,
              check_factor: int = 8, draws: int = 200, seed: int = 0) -> ErrorMap:
    """The per-pixel error map of ``camera`` over ``terrain`` (see :class:`ErrorMap`).

    pixel_sigma : pointing σ in pixels. dem_sigma : DEM vertical σ in metres.
    stride : propagate at every stride-th pixel (exact ground points of those pixels),
        interpolate the rest. components : True (all sources), False, or a sequence of
        source names from :data:`COMPONENTS`: add those per-source bands.
    covariance : as in :func:`propagate`. When "camera" and the camera has none, the camera
        component is zero and a notice is logged.
    progress : a glmono.progress.Progress in sampled pixels that see terrain.
    method : "linear" (the linearisation everywhere, fast), "sampled" (the Monte Carlo
        covariance of the EXACT intersection under ``draws`` perturbed inputs, cast by
        the RayCaster, at every sample: ~rays = draws x samples, so for a whole map use
        a large stride) or "auto" (linear where the check passes, sampled elsewhere). The
        sampled modes add the band ``sigma_h_se``, the sampling standard error of σ_h.
    check : add the band ``linear_ok`` (1 where the linearisation agrees with the ±1σ
        exact perturbation of every input within 15 %, 0 where not): :func:`linear_check`
        on a grid ``check_factor`` times coarser than the samples (2 (k + 3) rays cast
        per check point), each sample taking its nearest check point's verdict. "auto"
        always checks.
    """
    if method not in ("linear", "sampled", "auto"):
        raise InputError(f"method must be linear, sampled or auto, got {method!r}")
    from .gl.passes import scene_for
    from .gl.raycast import RayCaster
    from .lookup import compute_lut

    stride = int(stride)
    if stride < 1:
        raise InputError(f"stride must be a positive integer, got {stride}")
    if not (pixel_sigma >= 0 and dem_sigma >= 0):
        raise InputError("pixel_sigma and dem_sigma must be >= 0")
    names, sig_t = _resolve_covariance(camera, covariance)
    if covariance == "camera" and not names:
        log.info("the camera carries no calibration covariance: the camera component of the "
                 "error is zero")
    cov = (names, sig_t) if len(names) else None
    if components is True:
        components = COMPONENTS
    check = bool(check) or method == "auto"
    band_names = BANDS + (component_bands(components) if components else ())
    band_names += (("linear_ok",) if check else ()) + (
        ("sigma_h_se",) if method != "linear" else ())
    small = sample_camera(camera, stride)
    with scene_for(terrain, camera.center, scene) as scene:
        lut = compute_lut(small, terrain, scene=scene)
        hit = lut.hit if stride == 1 else _full_hit(camera, terrain, scene, lut.hit, stride)
        nv, nu = lut.hit.shape
        samples = np.full((len(band_names), nv, nu), np.nan, dtype=np.float32)
        idx = np.flatnonzero(lut.hit.ravel())
        xyz = lut.xyz.reshape(-1, 3)
        flat = samples.reshape(len(band_names), -1)
        report(progress, 0, idx.size)
        for c0 in range(0, idx.size, chunk):
            part = idx[c0:c0 + chunk]
            g = propagate(camera, terrain, xyz[part], covariance=cov,
                          pixel_sigma=pixel_sigma, dem_sigma=dem_sigma)
            for b, name in enumerate(band_names):
                if name in ("linear_ok", "sigma_h_se"):
                    flat[b, part] = 0.0
                else:
                    flat[b, part] = g.band(name)
            report(progress, part.size, idx.size)
        # one ray caster for the check and the sampled covariance
        exact = idx.size and (check or method != "linear")
        with RayCaster(scene) if exact else contextlib.nullcontext() as caster:
            if check and idx.size:
                ok = _map_check(camera, terrain, scene, caster, names, sig_t, pixel_sigma,
                                dem_sigma, cov, stride, max(1, int(check_factor)), (nv, nu))
                flat[band_names.index("linear_ok"), idx] = ok.ravel()[idx]
            if method != "linear" and idx.size:
                todo = idx if method == "sampled" else idx[ok.ravel()[idx] < 1]
                if todo.size:
                    uv = stride * _sample_grid(nu, nv)[todo]
                    cov_s, se = sampled_covariance(
                        camera, names, sig_t, pixel_sigma, dem_sigma,
                        lambda d: exact_points(camera, names, d, uv, caster, frame=False),
                        draws, seed)
                    g = propagate(camera, terrain, xyz[todo], covariance=cov,
                                  pixel_sigma=pixel_sigma, dem_sigma=dem_sigma)
                    g = _replace_total(g, cov_s)
                    for name in ("sigma_h", "sigma_h_major", "sigma_ray"):
                        flat[band_names.index(name), todo] = g.band(name)
                    flat[band_names.index("sigma_h_se"), todo] = se
        clearance = scene.clearance(camera)
    return ErrorMap(samples, band_names, hit, stride, camera.image_size, terrain.crs_wkt(),
                    tuple(names), float(pixel_sigma), float(dem_sigma), clearance)

def _tags(emap, product):
    from .lookup import clearance_tag

    extra = {} if emap.clearance is None else {"GLMONO_CLEARANCE": clearance_tag(
        emap.clearance)}
    return dict(extra, GLMONO_CRS=emap.crs_wkt, GLMONO_PRODUCT=product,
                GLMONO_HEADLINE="sigma_h = sqrt(trace) of the horizontal covariance, metres",
                GLMONO_STRIDE=str(emap.stride), GLMONO_PIXEL_SIGMA=str(emap.pixel_sigma),
                GLMONO_DEM_SIGMA=str(emap.dem_sigma),
                GLMONO_CAMERA_PARAMS=",".join(emap.camera_params))


def write_error_map(path, emap, *, overwrite: bool = False) -> None:
    """The map in photo geometry: one float32 band per ``emap.band_names``, NaN where a
    pixel sees no terrain; no geotransform, the CRS in the GLMONO_CRS tag."""
    import warnings

    import numpy as np
    import rasterio
    from rasterio.errors import NotGeoreferencedWarning

    from .io import atomic_path
    from .uncertainty import BAND_DESCRIPTIONS

    W, H = emap.image_size
    nb = len(emap.band_names)
    from .io import GTIFF_OPTIONS

    profile = dict(GTIFF_OPTIONS, width=W, height=H, count=nb, dtype="float32", nodata=np.nan)
    with atomic_path(path, overwrite=overwrite) as tmp:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            with rasterio.open(tmp, "w", **profile) as dst:
                dst.update_tags(**_tags(emap, "error"))
                for i, name in enumerate(emap.band_names):
                    dst.set_band_description(i + 1, name)
                    dst.update_tags(i + 1, DESCRIPTION=BAND_DESCRIPTIONS[name])
                step = 512
                for r0 in range(0, H, step):
                    r1 = min(H, r0 + step)
                    dst.write(emap.rows(r0, r1), window=rasterio.windows.Window(0, r0, W,
                                                                                r1 - r0))


def ortho_values(camera, terrain, emap, *, scene=None):
    """The map's bands on the DEM grid: (nb, rows, cols) float32, NaN where unseen.

    A cell is seen as the viewshed sees it (viewshed.visible_cells: its centre, a vertex
    of the DEM mesh, by the one visibility rule of glmono.visibility); a seen cell takes
    the photo-geometry map's value where its centre projects.
    """
    import numpy as np

    from .viewshed import visible_cells

    rows, cols = terrain.shape
    xs, ys = terrain.cell_centres()
    X, Y = np.meshgrid(xs, ys)
    xyz = np.stack([X.ravel(), Y.ravel(), terrain.heights.ravel()], 1)
    out = np.full((len(emap.band_names), rows * cols), np.nan, dtype=np.float32)
    sel = np.flatnonzero(visible_cells(camera, terrain, scene=scene).ravel()
                         & np.isfinite(xyz[:, 2]))
    if sel.size:
        out[:, sel] = emap.sample(camera.project(xyz[sel])).T
    return out.reshape(-1, rows, cols)


def write_error_map_ortho(path, emap, camera, terrain, *, scene=None,
                          overwrite: bool = False) -> None:
    """The map on the DEM grid (GeoTIFF in the DEM's CRS): :func:`ortho_values`."""
    import numpy as np
    import rasterio

    from .io import atomic_path
    from .uncertainty import BAND_DESCRIPTIONS

    data = ortho_values(camera, terrain, emap, scene=scene)
    rows, cols = terrain.shape
    from .io import GTIFF_OPTIONS

    profile = dict(GTIFF_OPTIONS, width=cols, height=rows, count=data.shape[0],
                   dtype="float32", nodata=np.nan, crs=terrain.crs_wkt(),
                   transform=terrain.transform)
    with atomic_path(path, overwrite=overwrite) as tmp:
        with rasterio.open(tmp, "w", **profile) as dst:
            dst.update_tags(**_tags(emap, "error-ortho"))
            for i, name in enumerate(emap.band_names):
                dst.set_band_description(i + 1, name)
                dst.update_tags(i + 1, DESCRIPTION=BAND_DESCRIPTIONS[name])
            dst.write(data)


def write_error_preview(path, emap, *, band: str = "sigma_h", overwrite: bool = False) -> None:
    """A PNG colour map of one band over the photo frame with a colour bar in metres."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import LogNorm, Normalize

    from .io import atomic_path
    from .uncertainty import BAND_DESCRIPTIONS

    W, H = emap.image_size
    s = emap.stride
    grid = emap.samples[emap.band_names.index(band)]
    step = max(1, int(np.ceil(max(grid.shape) / 1200)))
    grid = grid[::step, ::step]
    cell = s * step
    lo, hi = np.nanpercentile(grid, [1, 99]) if np.isfinite(grid).any() else (0.0, 1.0)
    norm = LogNorm(max(lo, 1e-3), max(hi, lo * 1.01, 1e-3 * 1.01)) if lo > 0 and hi / lo > 30 \
        else Normalize(lo, max(hi, lo + 1e-9))
    fig, ax = plt.subplots(figsize=(8, 8 * H / W + 0.8), dpi=150)
    try:
        ax.set_facecolor("#dddddd")
        im = ax.imshow(grid, cmap="viridis", norm=norm, interpolation="nearest",
                       extent=(-cell / 2, grid.shape[1] * cell - cell / 2,
                               grid.shape[0] * cell - cell / 2, -cell / 2))
        ax.set_xlim(-0.5, W - 0.5)
        ax.set_ylim(H - 0.5, -0.5)
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
        ax.set_title(f"{band}: {BAND_DESCRIPTIONS[band]}\npixel σ {emap.pixel_sigma:g} px, "
                     f"DEM σ {emap.dem_sigma:g} m; grey = no terrain", fontsize=9)
        cb = fig.colorbar(im, ax=ax, shrink=0.8)
        cb.set_label("metres")
        fig.tight_layout()
        with atomic_path(path, overwrite=overwrite) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
