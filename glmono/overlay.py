"""Photo overlays: photo-space vectors drawn over the photo, coloured by an attribute."""

from __future__ import annotations

import numpy as np
import shapely


def draw_overlay(path, photo_path, layer, *, by=None, overwrite=True, dpi=100) -> None:
    """Draw a photo-space :class:`glmono.vectorio.Layer` (pixels, v down) over the photo
    into a PNG, one colour per value of field ``by`` with a legend (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MPath
    from PIL import Image

    from .io import atomic_path

    img = np.asarray(Image.open(photo_path))
    H, W = img.shape[:2]
    keys = layer.column(by) if by is not None else np.array(["features"] * len(layer))
    values = list(dict.fromkeys(keys.tolist()))
    cmap = plt.get_cmap("tab10" if len(values) <= 10 else "tab20")
    fig = plt.figure(figsize=(W / dpi, H / dpi), dpi=dpi)
    ax = fig.add_axes([0, 0, 1, 1])
    ax.imshow(img, extent=(-0.5, W - 0.5, H - 0.5, -0.5))
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    ax.axis("off")
    for g, k in zip(layer.geometry, keys, strict=True):
        if g is None or g.is_empty:
            continue
        colour = cmap(values.index(k) % cmap.N)
        for p in shapely.get_parts(g):
            t = shapely.get_type_id(p)
            if t == 3:
                verts, codes = [], []
                for ring in [p.exterior, *p.interiors]:
                    c = np.asarray(ring.coords)[:, :2]
                    verts.append(c)
                    codes += [MPath.MOVETO] + [MPath.LINETO] * (len(c) - 2) + [MPath.CLOSEPOLY]
                ax.add_patch(PathPatch(MPath(np.vstack(verts), codes), facecolor=(*colour[:3],
                                       0.35), edgecolor=colour, lw=1.5))
            elif t == 1:
                c = np.asarray(p.coords)
                ax.plot(c[:, 0], c[:, 1], color=colour, lw=2)
            elif t == 0:
                ax.plot(p.x, p.y, "o", color=colour, ms=5)
    handles = [plt.Line2D([], [], color=cmap(i % cmap.N), lw=6) for i in range(len(values))]
    ax.legend(handles, [str(v) for v in values], title=by, loc="upper right",
              framealpha=0.8)
    with atomic_path(path, overwrite=overwrite) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    plt.close(fig)
