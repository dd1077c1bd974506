"""Label rasters: classes painted on the photo → map polygons, classified maps → photo.

A *label image* has the photo's size and one class per pixel: an indexed-colour
(palette) PNG/TIFF, a single-band integer image, or an RGB(A) image whose distinct
colours are the classes. Internally its pixels become *codes*: 0 = unlabelled (index 0,
or the ``nodata`` value / colour, or a transparent pixel), 1..n = the n classes in
:attr:`LabelImage.classes` order.

Photo → map (:func:`label_map`, :func:`label_polygons`): the codes are mapped onto a
north-up map grid through the orthophoto engine (glmono.ortho) with NEAREST sampling:
each cell takes the class of the photo pixel whose centre is nearest to the exact
projection of the cell centre's DEM surface point, and only when the camera saw that
point: the one visibility rule of every product (glmono.visibility, the top-down pass's
test against the view depth map), then, for the labelled cells only, a float64 check
along the ray of the cells that rule lets through within its tolerance although the
exact surface hides them (:func:`_hidden_labelled`: the back of a crest seen at a
grazing angle; measured on the ridge scene: +0.4..0.7 % of area otherwise). The class
grid is vectorised with rasterio.features.shapes, so the classes' polygons are a clean
coverage by construction (shared cell edges, no slivers, no overlaps, holes where the
ground is hidden) with vertices on the grid's cell corners and true heights (Z from the
DEM's triangulated surface). Their resolution is the grid's cell size (--res, default
the DEM's): a boundary lies within half a cell of where the camera model puts it.

Why the map grid and not photo-pixel outlines mapped vertex by vertex through the LUT
(the pixel-level way, glmono.monoplot.monoplot of each region): at a silhouette the
pixel-level outline follows the silhouette pixels' edges and loses up to one pixel's
footprint of the seen ground, where the map grid tests every cell (measured against an
independent ray caster in benchmarks/bench_labels.py and tests/test_labels.py, see the
README); far away both are exact per sample; the map grid's cost does not grow with the
number of regions, and its coverage is clean by construction.

Map → photo (:func:`drape_labels`): each photo pixel takes the class of the map cell
under its exact LUT point (nearest cell); pixels that see no ground or ground without a
class get 0.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import numpy as np

from .errors import InputError

log = logging.getLogger("glmono")

#: more distinct values than this (colours of an RGB image above all) is not a label image
MAX_CLASSES = 1000
#: label rasters glmono writes: extensions
LABEL_IMAGE_EXTENSIONS = (".png", ".tif", ".tiff")


@dataclass(frozen=True)
class LabelClass:
    """One class of a label image or raster.

    index : the class value written out (the pixel value of an indexed / integer image;
        1.. in colour order, or the class table's order, for an RGB image).
    name : from the class table, or None.
    colour : '#rrggbb' (the palette's, the RGB colour, or the table's), or None.
    rgb : the (r, g, b) that defines the class in an RGB label image, else None.
    """

    index: int
    name: str | None = None
    colour: str | None = None
    rgb: tuple[int, int, int] | None = None


@dataclass(frozen=True)
class LabelImage:
    """A label image in photo geometry.

    codes : (H, W) uint8 or uint16; 0 = unlabelled, k = classes[k - 1].
    classes : the classes present (or listed in the class table).
    kind : 'palette', 'index' or 'rgb'. path : the file it came from.
    """

    codes: np.ndarray
    classes: tuple[LabelClass, ...]
    kind: str
    path: str = ""

    @property
    def size(self) -> tuple[int, int]:
        """(W, H) in pixels."""
        return (self.codes.shape[1], self.codes.shape[0])

    def values(self, codes: np.ndarray, fill: int = 0) -> np.ndarray:
        """Class indices of ``codes`` (int64), ``fill`` where unlabelled (code 0)."""
        lut = np.array([fill] + [c.index for c in self.classes], dtype=np.int64)
        return lut[codes]


def _hex(rgb) -> str:
    return "#{:02x}{:02x}{:02x}".format(*(int(c) for c in rgb[:3]))


def _parse_colour(text: str, source: str) -> tuple[int, int, int]:
    s = text.strip()
    try:
        if s.startswith("#") and len(s) == 7:
            return tuple(int(s[i:i + 2], 16) for i in (1, 3, 5))
        parts = [int(p) for p in s.replace(";", " ").replace(",", " ").split()]
        if len(parts) == 3 and all(0 <= p <= 255 for p in parts):
            return tuple(parts)
    except ValueError:
        pass
    raise InputError(f"{source}: {text!r} is not a colour (#rrggbb or 'r g b')")


def read_class_table(path) -> list[tuple[object, str | None, str | None]]:
    """A class table: CSV with a header and columns ``value`` (an integer index, or a
    colour '#rrggbb' / 'r g b' for RGB label images), ``name`` and optionally
    ``colour``. Returns [(value, name, colour)], value an int or an (r, g, b) tuple."""
    import csv

    name = os.fspath(path)
    if not os.path.isfile(name):
        raise InputError(f"{name}: class table not found", input="classes")
    with open(name, newline="", encoding="utf-8-sig") as fh:
        rows = list(csv.DictReader(fh))
    if not rows or "value" not in rows[0] or "name" not in rows[0]:
        raise InputError(f"{name}: a class table needs the columns value,name "
                         "(optionally colour)", input="classes")
    out, seen = [], set()
    for i, r in enumerate(rows, start=2):
        v = (r.get("value") or "").strip()
        if not v:
            raise InputError(f"{name}: line {i}: empty value", input="classes")
        try:
            value = int(v)
        except ValueError:
            value = _parse_colour(v, f"{name}: line {i}")
        if value in seen:
            raise InputError(f"{name}: line {i}: value {v} listed twice", input="classes")
        seen.add(value)
        colour = (r.get("colour") or r.get("color") or "").strip()
        colour = _hex(_parse_colour(colour, f"{name}: line {i}")) if colour else None
        out.append((value, (r.get("name") or "").strip() or None, colour))
    return out


def _with_gdal(name: str, fn):
    """fn(rasterio dataset) for an image file (no not-georeferenced warning); None when
    GDAL cannot read it."""
    import warnings

    import rasterio
    from rasterio.errors import NotGeoreferencedWarning, RasterioIOError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            with rasterio.open(name) as src:
                return fn(src)
    except RasterioIOError:
        return None


def _with_pillow(name: str, fn):
    """fn(PIL image) unless Pillow cannot read the file or it is a TIFF (GDAL reads
    TIFFs: any sample type, colour maps); else None."""
    from PIL import Image, UnidentifiedImageError

    Image.MAX_IMAGE_PIXELS = None
    try:
        with Image.open(name) as img:
            if img.format != "TIFF":
                return fn(img)
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        if isinstance(exc, InputError):
            raise
    return None


def _colormap(src):
    try:
        return src.colormap(1)
    except ValueError:
        return None


def _read_pixels(name: str):
    """(array (H, W) or (H, W, 3|4) integer, palette {index: (r, g, b)} or None,
    transparent indices set) from Pillow, or from GDAL for what Pillow cannot read."""
    got = _with_pillow(name, lambda img: _from_pillow(img, name))
    if got is not None:
        return got

    def read(src):
        if src.count not in (1, 3, 4):
            raise InputError(f"{name}: a label image has 1 band (indices) or 3-4 (RGB "
                             f"colours), not {src.count}")
        cmap = _colormap(src) if src.count == 1 else None
        return src.read(), {int(k): tuple(v[:3]) for k, v in cmap.items()} if cmap else None

    got = _with_gdal(name, read)
    if got is None:
        raise InputError(f"{name}: not a readable image (neither Pillow nor GDAL can read "
                         "it)")
    arr, palette = got
    if arr.dtype.kind not in "ui":
        raise InputError(f"{name}: a label image needs integer pixel values, not "
                         f"{arr.dtype}")
    if arr.shape[0] == 1:
        return arr[0], palette, set()
    return np.ascontiguousarray(arr.transpose(1, 2, 0)), None, set()


def _from_pillow(img, name):
    mode = img.mode
    if mode == "P":
        arr = np.asarray(img)
        raw = img.getpalette() or []
        palette = {i: tuple(raw[3 * i:3 * i + 3]) for i in range(len(raw) // 3)}
        tr = img.info.get("transparency")
        if isinstance(tr, int):
            transparent = {tr}
        elif isinstance(tr, bytes):
            transparent = {i for i, a in enumerate(tr) if a == 0}
        else:
            transparent = set()
        return arr, palette, transparent
    if mode == "PA":
        a = np.asarray(img.convert("RGBA"))
        return a, None, set()
    if mode in ("1", "L", "I", "I;16", "I;16B", "I;16L"):
        return np.asarray(img).astype(np.int64), None, set()
    if mode in ("RGB", "RGBA", "LA"):
        return np.asarray(img.convert("RGBA" if "A" in mode else "RGB")), None, set()
    if mode == "F":
        raise InputError(f"{name}: a label image needs integer pixel values, not floats")
    return np.asarray(img.convert("RGB")), None, set()


def _too_many(name, n, what):
    hint = (" — it looks like a photo, not a label image (pass the painted classes; "
            "save them without smoothing, as PNG, not JPEG)" if what == "colours" else "")
    return InputError(f"{name}: {n} distinct {what}, more than the {MAX_CLASSES} classes a "
                      f"label image may have{hint}")


def read_label_image(path, expected_size=None, classes=None, nodata=None,
                     unlabelled_zero: bool = True) -> LabelImage:
    """Read a label image (see the module docstring) as a :class:`LabelImage`.

    expected_size : (W, H) the camera's image_size (another size is an InputError).
    classes : a class table (path, or :func:`read_class_table`'s rows); every value in
        the image must be listed (else InputError); listed classes absent from the
        image are kept (with a notice).
    nodata : the unlabelled value instead of 0: an int, or for RGB images a colour
        ('#rrggbb', 'r g b' or a tuple). Transparent pixels are always unlabelled.
    unlabelled_zero : value 0 / black means unlabelled when no nodata is given (False:
        every value is a class, e.g. a palette image orthorectified as it is).
    """
    name = os.fspath(path)
    if not os.path.isfile(name):
        raise InputError(f"{name}: label image not found")
    if os.path.splitext(name)[1].lower() in (".jpg", ".jpeg"):
        raise InputError(f"{name}: a label image must be PNG or TIFF (JPEG compression "
                         "blurs the class boundaries into new values)")
    arr, palette, transparent = _read_pixels(name)
    H, W = arr.shape[:2]
    if expected_size is not None and (W, H) != tuple(expected_size):
        raise InputError(f"{name}: the label image is {W}x{H} pixels but the camera's "
                         f"image_size is {expected_size[0]}x{expected_size[1]} (a label "
                         "image must have the photo's size)")
    table = read_class_table(classes) if isinstance(classes, str | os.PathLike) else classes
    if arr.ndim == 3:
        return _rgb_labels(arr, name, table, nodata, unlabelled_zero)
    kind = "palette" if palette else "index"
    if nodata is not None and not isinstance(nodata, int | np.integer):
        raise InputError(f"{name}: the unlabelled value must be an integer for an indexed "
                         "label image", input="nodata")
    unl = set(transparent)
    if nodata is not None:
        unl.add(int(nodata))
    elif unlabelled_zero:
        unl.add(0)
    values, inverse = np.unique(arr, return_inverse=True)
    inverse = inverse.reshape(arr.shape)
    is_class = ~np.isin(values, list(unl)) if unl else np.ones(len(values), bool)
    if is_class.sum() > MAX_CLASSES:
        raise _too_many(name, int(is_class.sum()), "values")
    found = [int(v) for v in values[is_class]]
    if table is not None:
        _check_table(name, table, found, int)
        entries = [(v, nm, col) for v, nm, col in table if v not in unl]
    else:
        entries = [(v, None, None) for v in found]
    cls = tuple(LabelClass(int(v), nm, col or (_hex(palette[v]) if palette and v in palette
                                                 else None)) for v, nm, col in entries)
    code_of = {c.index: k + 1 for k, c in enumerate(cls)}
    per_value = np.array([code_of.get(int(v), 0) for v in values], dtype=np.int64)
    return LabelImage(_codes(per_value[inverse], len(cls)), cls, kind, name)


def _codes(codes: np.ndarray, n: int) -> np.ndarray:
    return codes.astype(np.uint8 if n < 256 else np.uint16)


def _check_table(name, table, found, typ):
    listed = [v for v, _, _ in table]
    if any(not isinstance(v, typ) for v in listed):
        want = "integer values" if typ is int else "colours (#rrggbb)"
        raise InputError(f"{name}: the class table does not match the label image: its "
                         f"values must be {want} for this image", input="classes")
    missing = [v for v in found if v not in set(listed)]
    if missing:
        shown = ", ".join(_hex(v) if typ is tuple else str(v) for v in missing[:5])
        more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
        raise InputError(f"{name}: the class table does not match the label image: "
                         f"value(s) {shown}{more} are in the image but not in the table",
                         input="classes")
    absent = [v for v in listed if v not in set(found)]
    if absent:
        log.info("%s: %d class(es) of the table do not occur in the image", name,
                 len(absent))


def _rgb_labels(arr, name, table, nodata, unlabelled_zero) -> LabelImage:
    rgb = arr[..., :3].astype(np.uint32)
    key = (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]
    if arr.shape[2] == 4:
        key = np.where(arr[..., 3] == 0, np.uint32(1 << 24), key)  # transparent
    values, inverse = np.unique(key, return_inverse=True)
    inverse = inverse.reshape(key.shape)
    unl = {1 << 24}
    if nodata is not None:
        c = nodata if isinstance(nodata, tuple) else _parse_colour(str(nodata), "--nodata")
        unl.add((c[0] << 16) | (c[1] << 8) | c[2])
    elif unlabelled_zero:
        unl.add(0)
    is_class = ~np.isin(values, list(unl))
    if is_class.sum() > MAX_CLASSES:
        raise _too_many(name, int(is_class.sum()), "colours")
    found = [(int(v) >> 16, (int(v) >> 8) & 255, int(v) & 255) for v in values[is_class]]
    if table is not None:
        _check_table(name, table, found, tuple)
        entries = [(v, nm) for v, nm, _ in table]
    else:
        entries = [(v, None) for v in found]
    cls = tuple(LabelClass(k + 1, nm, _hex(v), tuple(v)) for k, (v, nm) in enumerate(entries))
    code_of = {(c.rgb[0] << 16) | (c.rgb[1] << 8) | c.rgb[2]: k + 1 for k, c in enumerate(cls)}
    per_value = np.array([code_of.get(int(v), 0) for v in values], dtype=np.int64)
    return LabelImage(_codes(per_value[inverse], len(cls)), cls, "rgb", name)


def is_label_image_path(path) -> bool:
    """A raster image (a label image) rather than a vector file, by its extension."""
    return os.path.splitext(os.fspath(path))[1].lower() in (".png", ".tif", ".tiff", ".gif",
                                                            ".bmp", ".jpg", ".jpeg")


def is_palette_image(path) -> bool:
    """True for an indexed-colour (palette) PNG/GIF or a one-band TIFF with a colour map."""
    name = os.fspath(path)
    mode = _with_pillow(name, lambda img: img.mode)
    if mode is not None:
        return mode == "P"
    return bool(_with_gdal(name, lambda src: src.count == 1 and bool(_colormap(src))))


# ======================================================================== photo → map
@dataclass(frozen=True)
class LabelMap:
    """Classes on a map grid.

    codes : (rows, cols) as :attr:`LabelImage.codes` (0 = unlabelled or not seen).
    seen : (rows, cols) bool, the camera saw the cell's ground point.
    grid : glmono.grids.OutputGrid; crs : pyproj CRS; classes : as the label image's.
    """

    codes: np.ndarray
    seen: np.ndarray
    grid: object
    crs: object
    classes: tuple[LabelClass, ...]


def label_map(camera, terrain, labels: LabelImage, *, res=None, bounds=None,
              max_distance: float | None = None, map_tile: int | None = None,
              exact: bool = True) -> LabelMap:
    """The classes of ``labels`` on a map grid (nearest sampling through the orthophoto
    engine; see the module docstring). res, bounds, max_distance, map_tile : as
    glmono.ortho.orthorectify's (default grid: the DEM's cells the camera sees). exact :
    drop the labelled cells that the ortho's depth tolerance keeps but the exact surface
    hides (_hidden_labelled)."""
    from .ortho import orthorectify
    from .photo import Photo

    if labels.size != tuple(camera.image_size):
        raise InputError(f"{labels.path}: the label image is {labels.size[0]}x"
                         f"{labels.size[1]} pixels but the camera's image_size is "
                         f"{camera.image_size[0]}x{camera.image_size[1]}")
    photo = Photo(labels.codes[..., None], ("gray",), labels.path)
    o = orthorectify(camera, terrain, photo, res=res, bounds=bounds,
                     max_distance=max_distance, resampling="nearest", map_tile=map_tile)
    codes = np.where(o.alpha, o.data[0], 0).astype(labels.codes.dtype)
    seen = o.alpha
    if exact:
        hidden = _hidden_labelled(camera, terrain, o.grid, codes)
        codes[hidden] = 0
        seen = seen & ~hidden
    return LabelMap(codes, seen, o.grid, o.crs, labels.classes)


#: exact visibility: a labelled cell whose depth lies outside the range of the LUT's at
#: the 4 pixel centres around it by more than this (metres + fraction of the depth), or
#: with a depth edge among them, is checked along its ray
DOUBT_TOL_M = 0.05
DOUBT_TOL_REL = 1e-4
#: ... and is hidden when the DEM surface rises this far (m) above the segment from the
#: camera to it, sampled every RAY_STEP DEM cells (the last 0.1 m before it excluded)
HIDE_TOL_M = 1e-3
RAY_STEP = 0.25
OCCLUDER_MARGIN = 3.0


def _hidden_labelled(camera, terrain, grid, codes, lut=None) -> np.ndarray:
    """(rows, cols) bool: labelled cells that the ortho's depth tolerance let through
    but that the exact surface hides (e.g. the back of a ridge just behind its crest,
    seen at a grazing angle). Cells whose depth lies within the LUT's depths at the 4
    pixel centres around their projection (no depth edge among them) are seen; the
    others are tested on the CPU in float64: the triangulated
    surface (true heights minus the camera's curvature drop) sampled along the segment
    from the camera to the cell's surface point must stay below it.
    lut : the camera's glmono.lookup.Lut over ``terrain`` (computed when None)."""
    from .lookup import compute_lut
    from .monoplot import DEFAULT_DEPTH_JUMP

    rr, cc = np.nonzero(codes)
    hidden = np.zeros(codes.shape, dtype=bool)
    if not rr.size:
        return hidden
    lut = lut if lut is not None else compute_lut(camera, terrain)
    x = grid.left + (cc + 0.5) * grid.res_x
    y = grid.top - (rr + 0.5) * grid.res_y
    p = np.column_stack([x, y, terrain.height_at(x, y)])
    uv, depth = camera.project(p, return_depth=True)
    W, H = camera.image_size
    # the depths of the 4 pixel centres around the projection: P on the continuous
    # surface between them (their range, no depth edge among them) is seen
    u0 = np.clip(np.floor(uv[:, 0]), 0, W - 2).astype(np.intp)
    v0 = np.clip(np.floor(uv[:, 1]), 0, H - 2).astype(np.intp)
    d4 = np.stack([lut.depth[v0, u0], lut.depth[v0, u0 + 1], lut.depth[v0 + 1, u0],
                   lut.depth[v0 + 1, u0 + 1]])
    tol = DOUBT_TOL_M + DOUBT_TOL_REL * depth
    with np.errstate(invalid="ignore"):
        lo, hi = d4.min(axis=0), d4.max(axis=0)
        smooth = hi <= lo * (1.0 + DEFAULT_DEPTH_JUMP)
        doubt = ~(smooth & (depth >= lo - tol) & (depth <= hi + tol))
    idx = np.flatnonzero(doubt)
    if idx.size:
        # what hides P is the nearer surface the 4 pixels see (around depth lo) or the
        # ground just in front of P: the ray is sampled in those two windows, each
        # OCCLUDER_MARGIN cells + 1 % of the depth deep (a feature thinner than a pixel
        # between the 4 pixels' rays, elsewhere on the ray, is below the LUT's resolution)
        d = depth[idx]
        near = np.where(np.isfinite(lo[idx]), lo[idx], d)
        m = OCCLUDER_MARGIN * max(terrain.dx, terrain.dy) + 0.01 * near
        hid = _blocked(camera, terrain, p[idx], np.clip((near - m) / d, 0, 1),
                       np.clip((near + m) / d, 0, 1))
        hid |= _blocked(camera, terrain, p[idx], np.clip(1 - m / d, 0, 1), np.ones(len(d)))
        hidden[rr[idx[hid]], cc[idx[hid]]] = True
    return hidden


def _blocked(camera, terrain, p, t0, t1, chunk: int = 2 ** 22) -> np.ndarray:
    """(n,) bool: the surface rises above the segment camera → p (n, 3) (true heights)
    by more than HIDE_TOL_M, sampled every RAY_STEP DEM cells between the fractions t0
    and t1 (n,) of the segment (0 = the camera, 1 = p)."""
    C = np.asarray(camera.center, dtype=float)
    c = camera.curvature_coefficient
    rel = p - C
    rel[:, 2] -= c * (rel[:, 0] ** 2 + rel[:, 1] ** 2)  # apparent height of p
    t0 = np.asarray(t0, dtype=float)
    span = np.maximum(np.asarray(t1, dtype=float) - t0, 0.0)
    n_s = np.maximum(2, np.ceil(span * np.hypot(rel[:, 0], rel[:, 1]) /
                                (RAY_STEP * min(terrain.dx, terrain.dy)))).astype(np.int64)
    t_end = 1.0 - 0.1 / np.maximum(np.linalg.norm(rel, axis=1), 0.1)
    out = np.zeros(len(p), dtype=bool)
    ends = np.cumsum(n_s)
    start = 0
    while start < len(p):  # groups of points whose samples fit the chunk
        base = ends[start] - n_s[start]
        stop = max(start + 1, int(np.searchsorted(ends, base + chunk, side="right")))
        k = n_s[start:stop]
        owner = np.repeat(np.arange(stop - start), k)
        t = (np.arange(int(k.sum())) - np.repeat(np.cumsum(k) - k, k) + 0.5) / k[owner]
        t = np.minimum(t0[start:stop][owner] + t * span[start:stop][owner],
                       t_end[start:stop][owner])
        q = rel[start:stop][owner] * t[:, None]
        ground = terrain.height_at(q[:, 0] + C[0], q[:, 1] + C[1]) - C[2] \
            - c * (q[:, 0] ** 2 + q[:, 1] ** 2)
        with np.errstate(invalid="ignore"):
            above = ground - q[:, 2] > HIDE_TOL_M
        out[start:stop] = np.bincount(owner[above], minlength=stop - start) > 0
        start = stop
    return out


def _class_geometries(codes: np.ndarray, transform, n: int) -> list:
    """Per code 1..n: a shapely (Multi)Polygon of its cells (None when it has none);
    cell-edge outlines from rasterio.features.shapes (4-connected)."""
    import shapely
    from rasterio.features import shapes

    src = codes if codes.dtype in (np.uint8, np.uint16) else codes.astype(np.int32)
    regions = [(shapely.geometry.shape(g), int(v))
               for g, v in shapes(src, mask=codes > 0, connectivity=4, transform=transform)]
    parts: dict[int, list] = {}
    for face, value in zip(*_noded(regions), strict=True):
        parts.setdefault(value, []).append(face)
    out = []
    for k in range(1, n + 1):
        p = parts.get(k)
        out.append(None if not p else p[0] if len(p) == 1 else shapely.multipolygons(p))
    return out


def _noded(regions):
    """The regions [(polygon, value)] with every vertex of a neighbour that lies on their
    boundary inserted (the boundaries noded together and polygonized again), so that
    neighbouring classes share identical edges vertex for vertex (a valid coverage in
    GEOS's sense: shapely.coverage_is_valid). Returns (faces, values)."""
    import shapely

    if len(regions) < 2:
        return [g for g, _ in regions], [v for _, v in regions]
    polys = np.array([g for g, _ in regions], dtype=object)
    lines = shapely.union_all(shapely.boundary(polys))  # noded at every vertex
    faces = np.asarray(shapely.get_parts(shapely.polygonize(shapely.get_parts(lines))))
    # each face is one region (or a hole of unlabelled cells): find it by an inner point
    tree = shapely.STRtree(polys)
    pts = shapely.point_on_surface(faces)
    fi, ri = tree.query(pts, predicate="within")
    order = np.argsort(fi, kind="stable")
    fi, ri = fi[order], ri[order]
    values = [regions[r][1] for r in ri]
    return list(faces[fi]), values


def label_polygons(lmap: LabelMap, terrain):
    """One feature per class present: a (Multi)Polygon Z in the DEM's CRS (the seen cells
    of the class; vertices on cell corners, Z = true height of the DEM surface) with the
    fields class, name, colour, cells, planimetric_m2 and surface_m2 (summed over the
    cells: glmono.area.cell_surface_areas).
    Returns a glmono.vectorio.Layer."""
    from .vectorio import Layer

    geoms = _class_geometries(lmap.codes, lmap.grid.transform, len(lmap.classes))
    keep = [k for k, g in enumerate(geoms) if g is not None]
    counts = np.bincount(lmap.codes.ravel(), minlength=len(lmap.classes) + 1)[1:]
    g2 = np.array([geoms[k] for k in keep], dtype=object)
    plan, surf = class_areas(lmap.codes, lmap.grid, terrain, len(lmap.classes))
    cls = [lmap.classes[k] for k in keep]
    g3 = np.array([_drape(g, terrain) for g in g2], dtype=object)
    cols = {
        "class": np.array([c.index for c in cls], dtype=np.int64),
        "name": np.array([c.name for c in cls], dtype=object),
        "colour": np.array([c.colour for c in cls], dtype=object),
        "cells": counts[keep].astype(np.int64),
        "planimetric_m2": plan[keep] if len(keep) else np.zeros(0),
        "surface_m2": surf[keep] if len(keep) else np.zeros(0),
    }
    return Layer(g3, list(cols), list(cols.values()), lmap.crs.to_wkt(), "MultiPolygon Z")


def class_areas(codes: np.ndarray, grid, terrain, n: int):
    """(planimetric, surface) m² per code 1..n ((n,) arrays) of a class grid, summed cell
    by cell (glmono.area.cell_surface_areas: the same surface area as glmono.area gives
    for the cells' polygons)."""
    from .area import cell_surface_areas

    cell = cell_surface_areas(terrain, grid)
    flat = codes.ravel().astype(np.intp)
    plan = np.bincount(flat, minlength=n + 1)[1:n + 1] * grid.res_x * grid.res_y
    surf = np.bincount(flat, weights=cell.ravel(), minlength=n + 1)[1:n + 1]
    return plan.astype(float), surf


def _drape(geometry, terrain):
    """Z = true height of the DEM surface at every vertex; corners of the outermost cells
    (beyond the mesh, which ends at the outermost cell centres) take the height at the
    nearest point of the mesh's extent."""
    import shapely

    g2 = shapely.force_2d(geometry)
    xy = shapely.get_coordinates(g2)
    left, bottom, right, top = terrain.surface_bounds
    z = terrain.height_at(np.clip(xy[:, 0], left, right), np.clip(xy[:, 1], bottom, top))
    return shapely.set_coordinates(shapely.force_3d(g2), np.column_stack([xy, z]))


# ====================================================================== label rasters
def _nodata_for(indices, dtype_max=255) -> int:
    used = set(int(i) for i in indices)
    for v in (0, dtype_max):
        if v not in used:
            return v
    free = [v for v in range(dtype_max, -1, -1) if v not in used]
    return free[0] if free else -1


def write_label_raster(path, lmap: LabelMap, *, overwrite: bool = False,
                       tags: dict | None = None) -> None:
    """A classified GeoTIFF of ``lmap``: one band of class indices (uint8 when they fit,
    else uint16), nodata where not seen or unlabelled, the classes' colours as its colour
    map, their names in the tag GLMONO_CLASSES (JSON), GLMONO_PRODUCT=label-ortho, and
    ``tags`` ({name: text}, e.g. GLMONO_CLEARANCE)."""
    import json

    import rasterio
    from rasterio.crs import CRS as RioCRS

    from .io import GTIFF_OPTIONS, atomic_path

    idx = [c.index for c in lmap.classes]
    dtype = "uint8" if all(0 <= i <= 254 for i in idx) else "uint16"
    if any(i < 0 or i > 65534 for i in idx):
        raise InputError(f"{path}: class indices must lie in 0..65534 to be written")
    nodata = _nodata_for(idx, 255 if dtype == "uint8" else 65535)
    lut = np.array([nodata] + idx, dtype=np.int64)
    values = lut[lmap.codes].astype(dtype)
    g = lmap.grid
    profile = dict(GTIFF_OPTIONS, width=g.width, height=g.height, count=1, dtype=dtype,
                   crs=RioCRS.from_wkt(lmap.crs.to_wkt()), transform=g.transform,
                   nodata=nodata)
    with atomic_path(path, overwrite=overwrite) as tmp:
        with rasterio.open(tmp, "w", **profile) as dst:
            dst.write(values, 1)
            cmap = {c.index: _rgb(c.colour) + (255,) for c in lmap.classes if c.colour}
            if cmap and dtype == "uint8":
                dst.write_colormap(1, cmap)
            dst.set_band_description(1, "class")
            dst.update_tags(GLMONO_PRODUCT="label-ortho", GLMONO_CLASSES=json.dumps(
                {str(c.index): c.name for c in lmap.classes if c.name}), **(tags or {}))


def _rgb(colour: str) -> tuple[int, int, int]:
    return tuple(int(colour[i:i + 2], 16) for i in (1, 3, 5))


def read_label_raster(path):
    """A classified map raster (GeoTIFF: one integer band; nodata = no class) as
    (values (rows, cols) int64 with -1 where no class, transform, crs (rasterio),
    classes {index: LabelClass})."""
    import json

    from .io import open_raster

    name = os.fspath(path)
    with open_raster(name) as src:
        if src.count != 1 or np.dtype(src.dtypes[0]).kind not in "ui":
            raise InputError(f"{name}: a classified map has one band of integer classes "
                             f"(it has {src.count} band(s) of {src.dtypes[0]})")
        if src.crs is None:
            raise InputError(f"{name}: the classified map has no CRS")
        t = src.transform
        if t.b != 0 or t.d != 0:
            raise InputError(f"{name}: rotated rasters are not supported")
        data = src.read(1, masked=True)
        try:
            cmap = src.colormap(1)
        except ValueError:
            cmap = {}
        names = json.loads(src.tags().get("GLMONO_CLASSES", "{}") or "{}")
        crs, transform = src.crs, src.transform
    values = data.filled(0).astype(np.int64)
    values[np.ma.getmaskarray(data)] = -1
    present = np.unique(values[values >= 0])
    classes = {int(v): LabelClass(int(v), names.get(str(int(v))),
                                  _hex(cmap[int(v)]) if int(v) in cmap else None)
               for v in present}
    return values, transform, crs, classes


def class_layer(path):
    """(glmono.vectorio.Layer of one polygon per class, class values (n,)) of a classified
    raster (:func:`read_label_raster`), in the raster's CRS."""
    from .vectorio import Layer

    values, transform, crs, _ = read_label_raster(path)
    geoms, present = raster_class_polygons(values, transform)
    return Layer(np.array(geoms, dtype=object), crs=crs.to_wkt()), np.array(present)


def raster_class_polygons(values: np.ndarray, transform) -> tuple[list, list[int]]:
    """(geometries, class indices): one (Multi)Polygon per class of a class raster
    (values -1 = no class), from rasterio.features.shapes."""
    codes, present = dense_codes(values)
    return _class_geometries(codes, transform, len(present)), present


def dense_codes(values: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """(codes, present): a class raster's values (int, -1 = no class) as codes 0 (no
    class), 1..n for its n distinct class values ``present`` (sorted)."""
    present = [int(v) for v in np.unique(values[values >= 0])]
    code_of = np.zeros(int(values.max()) + 2 if values.size else 1, dtype=np.int32)
    code_of[np.array(present, dtype=np.intp) + 1] = np.arange(1, len(present) + 1)
    return code_of[values + 1], present


# ======================================================================== map → photo
def drape_labels(lut, map_path, dem_crs_wkt: str):
    """Classes of a classified map raster in photo geometry, exact per pixel.

    Each pixel that sees ground (``lut``, glmono.lookup.Lut) takes the class of the map
    cell containing its exact LUT point (x, y transformed to the map's CRS with pyproj);
    0 where the pixel sees no ground (sky, off the DEM) or the map has no class there.
    Returns (values (H, W) int64, classes {index: LabelClass}). A map that uses 0 as a
    class is an InputError (0 is the 'no class' value of the photo labels).
    """
    from pyproj import CRS, Transformer

    values, t, crs, classes = read_label_raster(map_path)
    name = os.fspath(map_path)
    if 0 in classes:
        raise InputError(f"{name}: the map uses 0 as a class; 0 means 'no class' in photo "
                         "labels (set the map's nodata to 0 or recode the class)")
    hit = lut.hit
    x, y = lut.x[hit], lut.y[hit]
    src_crs = CRS.from_wkt(crs.to_wkt())
    if dem_crs_wkt and not src_crs.equals(CRS.from_wkt(dem_crs_wkt)):
        x, y = Transformer.from_crs(CRS.from_wkt(dem_crs_wkt), src_crs,
                                    always_xy=True).transform(x, y)
    col = np.floor((np.asarray(x) - t.c) / t.a)
    row = np.floor((np.asarray(y) - t.f) / t.e)
    rows, cols = values.shape
    ok = (col >= 0) & (col < cols) & (row >= 0) & (row < rows)
    v = np.zeros(len(col), dtype=np.int64)
    v[ok] = values[row[ok].astype(np.intp), col[ok].astype(np.intp)]
    v[v < 0] = 0
    out = np.zeros(hit.shape, dtype=np.int64)
    out[hit] = v
    return out, classes


def write_label_image(path, values: np.ndarray, classes: dict, *, overwrite: bool = False):
    """A label image in photo geometry: a palette PNG (or a one-band TIFF with a colour
    map) when the values fit 8 bits, else 16-bit; 0 = no class (black). Colours are the
    classes' own, or distinct ones generated for classes without a colour."""
    import warnings

    from .io import atomic_path

    name = os.fspath(path)
    ext = os.path.splitext(name)[1].lower()
    if ext not in LABEL_IMAGE_EXTENSIONS:
        raise InputError(f"{name}: a label image must be written as .png or .tif")
    top = int(values.max()) if values.size else 0
    eight = top <= 255
    palette = {0: (0, 0, 0)}
    for k, v in enumerate(sorted(classes)):
        c = classes[v].colour
        palette[v] = _rgb(c) if c else _generated_colour(k)
    with atomic_path(name, overwrite=overwrite) as tmp:
        if ext == ".png":
            from PIL import Image

            if eight:
                img = Image.fromarray(values.astype(np.uint8), mode="P")
                flat = [0] * 768
                for v, c in palette.items():
                    flat[3 * v:3 * v + 3] = list(c)
                img.putpalette(flat)
            else:
                img = Image.fromarray(values.astype(np.uint16))
            img.save(tmp)
        else:
            import rasterio
            from rasterio.errors import NotGeoreferencedWarning

            from .io import GTIFF_OPTIONS

            H, W = values.shape
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", NotGeoreferencedWarning)
                with rasterio.open(tmp, "w", **dict(GTIFF_OPTIONS, width=W, height=H,
                                                     count=1, dtype="uint8" if eight
                                                     else "uint16")) as dst:
                    dst.write(values.astype(dst.dtypes[0]), 1)
                    if eight:
                        dst.write_colormap(1, {v: c + (255,) for v, c in palette.items()})
                    dst.update_tags(GLMONO_PRODUCT="photo-labels")
    if not eight:
        log.warning("%s: class values above 255: written as a 16-bit image without "
                    "colours", name)


def _generated_colour(k: int) -> tuple[int, int, int]:
    """A distinct colour for the k-th class (golden-angle hues)."""
    import colorsys

    r, g, b = colorsys.hsv_to_rgb((k * 0.381966) % 1.0, 0.75, 0.95)
    return int(r * 255), int(g * 255), int(b * 255)
