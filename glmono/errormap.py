"""Error-map files: the photo-geometry GeoTIFF, the map on the DEM grid, a PNG preview.

The map itself is computed by :func:`glmono.uncertainty.error_map` (an
:class:`~glmono.uncertainty.ErrorMap`); these writers put it on disk, each to a temporary
name renamed when complete (:func:`glmono.io.atomic_path`).
"""

from __future__ import annotations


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


def ortho_values(cam, terrain, emap, *, scene=None):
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
    sel = np.flatnonzero(visible_cells(cam, terrain, scene=scene).ravel()
                         & np.isfinite(xyz[:, 2]))
    if sel.size:
        out[:, sel] = emap.sample(cam.project(xyz[sel])).T
    return out.reshape(-1, rows, cols)


def write_error_map_ortho(path, emap, camera, terrain, *, scene=None,
                          overwrite: bool = False) -> None:
    """The map on the DEM grid (GeoTIFF in the DEM's CRS): :func:`ortho_values`."""
    cam = camera
    import numpy as np
    import rasterio

    from .io import atomic_path
    from .uncertainty import BAND_DESCRIPTIONS

    data = ortho_values(cam, terrain, emap, scene=scene)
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
