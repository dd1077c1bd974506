"""Ground control point (GCP) tables: reading, CRS transform, heights from a DEM, checks.

A GCP ties a photo pixel (u, v) to a world point (x, y, z). Pixels follow DESIGN.md:
u right, v down, (0, 0) = centre of the top-left pixel. World coordinates are metres in
the target CRS (the DEM's); z is the true height (curvature is the camera model's job).

Files:

* CSV with a header ``id,u,v,x,y,z`` plus optional ``use`` (1/0; 0 = check point,
  reported but not fitted) and ``sigma_px`` (pixel standard deviation, default 1).
  Other names through a mapping ``"name=id,x_img=u,..."``; the Finse naming
  (name, x_img, y_img, x_world, y_world, z_world, lstsq_IO) is recognised by itself.
  An empty z cell or a missing z column means "take z from the DEM".
* GeoJSON: Point features, the point's coordinates give x, y (and z if present);
  properties give id, u, v and optionally use and sigma_px (the same mapping applies).

Every problem is a :class:`~glmono.errors.GcpError` whose message names the file.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
from dataclasses import dataclass, replace

import numpy as np

from .errors import GcpError

log = logging.getLogger("glmono")

REQUIRED = ("id", "u", "v", "x", "y")
OPTIONAL = ("z", "use", "sigma_px", "patch_px")

#: words a ``use`` cell may hold besides 1 / 0 (as spreadsheets write booleans)
USE_WORDS = {"true": 1.0, "false": 0.0, "yes": 1.0, "no": 0.0}

#: column names of the Finse file (projimdem's GCP tables), recognised without a mapping
FINSE_COLUMNS = {"name": "id", "x_img": "u", "y_img": "v", "x_world": "x",
                 "y_world": "y", "z_world": "z", "lstsq_IO": "use"}


@dataclass(frozen=True)
class GcpTable:
    """A table of n ground control points.

    Attributes
    ----------
    ids : (n,) str array, unique names.
    uv : (n, 2) float64 pixels (u right, v down, (0, 0) = centre of the top-left pixel).
    xyz : (n, 3) float64 world metres (x easting, y northing, z true height); z is NaN
        until filled from a DEM (:func:`fill_heights`).
    use : (n,) bool, True = fitted, False = check point.
    sigma_px : (n,) float64, standard deviation of the pixel measurement (px, > 0).
    source : file name (or a label) used in error messages.
    crs : CRS of xyz as a string, or None when unknown (taken to be the target CRS).
    patch_px : (n,) float64 or None. 0 for a point measured on its own (hand-picked, a
        SIFT keypoint); > 0 the side (px) of the photo patch a relief match was found
        on (``glmono register``). Such patches overlap (they step by half their side),
        so matches closer than a side share their errors: the calibration counts one
        per cell of that side as independent (:func:`independent_rows`). None = all 0.
    """

    ids: np.ndarray
    uv: np.ndarray
    xyz: np.ndarray
    use: np.ndarray
    sigma_px: np.ndarray
    source: str = "GCPs"
    crs: str | None = None
    patch_px: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def n_used(self) -> int:
        return int(np.count_nonzero(self.use))

    def subset(self, mask) -> GcpTable:
        """The rows where ``mask`` (bool (n,) or indices) selects."""
        return replace(self, ids=self.ids[mask], uv=self.uv[mask], xyz=self.xyz[mask],
                       use=self.use[mask], sigma_px=self.sigma_px[mask],
                       patch_px=None if self.patch_px is None else self.patch_px[mask])

    @property
    def patches(self) -> np.ndarray:
        """(n,) float64: ``patch_px`` with None read as all 0 (point measurements)."""
        return np.zeros(len(self)) if self.patch_px is None else self.patch_px

    def with_use(self, use) -> GcpTable:
        """A copy with the ``use`` flags replaced (bool (n,))."""
        return replace(self, use=np.asarray(use, dtype=bool).copy())

    @classmethod
    def from_arrays(cls, uv, xyz, ids=None, use=None, sigma_px=None, source="GCPs",
                    crs=None, patch_px=None) -> GcpTable:
        """Build a table from arrays (ids default to "1".."n", all used, sigma 1 px,
        point measurements: ``patch_px`` 0)."""
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        xyz = np.asarray(xyz, dtype=float).reshape(-1, 3)
        n = len(uv)
        if len(xyz) != n:
            raise GcpError(f"{source}: {n} pixel positions but {len(xyz)} world points")
        ids = np.array([str(i + 1) for i in range(n)] if ids is None else
                       [str(i) for i in ids])
        use = np.ones(n, bool) if use is None else np.asarray(use, dtype=bool)
        sigma = np.ones(n) if sigma_px is None else np.asarray(sigma_px, dtype=float)
        patch = None if patch_px is None else np.asarray(patch_px, dtype=float).reshape(n)
        if patch is not None and not patch.any():
            patch = None
        table = cls(ids=ids, uv=uv, xyz=xyz, use=use.copy(), sigma_px=sigma.copy(),
                    source=source, crs=crs, patch_px=None if patch is None else patch.copy())
        check_table(table)
        return table


# ---------------------------------------------------------------------- reading
def parse_column_mapping(text: str | None) -> dict[str, str]:
    """``"name=id,x_img=u"`` → ``{"name": "id", "x_img": "u"}`` (file column → field)."""
    if not text:
        return {}
    mapping = {}
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        if "=" not in item:
            raise GcpError(f"the column mapping: '{item}' is not of the form "
                           "file_column=field", input="columns")
        src, dst = (s.strip() for s in item.split("=", 1))
        if dst not in REQUIRED + OPTIONAL:
            raise GcpError(f"the column mapping: unknown field '{dst}' (fields: "
                           f"{', '.join(REQUIRED + OPTIONAL)})", input="columns")
        mapping[src] = dst
    return mapping


def read_gcps(path: str | os.PathLike, columns: str | dict | None = None) -> GcpTable:
    """Read a GCP table from CSV or GeoJSON (by extension: .json/.geojson = GeoJSON).

    ``columns`` maps file column names to the fields id, u, v, x, y, z, use, sigma_px,
    patch_px (see :class:`GcpTable`; a dict or the ``"a=b,c=d"`` text of ``--columns``).
    Without it, the Finse naming is recognised automatically. The table is checked
    (:func:`check_table`); heights may still be NaN (see :func:`fill_heights`).
    """
    name = os.fspath(path)
    mapping = parse_column_mapping(columns) if isinstance(columns, str) or columns is None \
        else dict(columns)
    if not os.path.isfile(name):
        raise GcpError(f"{name}: GCP file not found")
    if os.path.getsize(name) == 0:
        raise GcpError(f"{name}: the GCP file is empty (0 bytes)")
    try:
        decimal_comma = False
        if name.lower().endswith((".json", ".geojson")):
            header, rows = _geojson_rows(name)
        else:
            lines = _text_lines(name)
            skip = 0  # comment lines above the header
            while skip < len(lines) and lines[skip].lstrip().startswith("#"):
                skip += 1
            lines = lines[skip:]
            try:
                dialect = csv.Sniffer().sniff("".join(lines[:50])[:4096], delimiters=",;\t")
            except csv.Error:
                dialect = csv.excel
            reader = csv.reader(lines, dialect)
            header = [h.strip() for h in next(reader, [])]
            rows = [(i + 2 + skip, r) for i, r in enumerate(reader)
                    if any(c.strip() for c in r)]
            decimal_comma = dialect.delimiter != ","
    except (OSError, UnicodeError, json.JSONDecodeError) as exc:
        raise GcpError(f"{name}: cannot read GCP file ({exc})") from None
    return _table_from_rows(name, header, rows, mapping, decimal_comma)


def _text_lines(name: str) -> list[str]:
    """The lines of a text file (line ends kept) as spreadsheets write them: UTF-8 (with or
    without a byte-order mark), UTF-16 with its mark ("Unicode text"), else the Windows
    code page 1252 (a Latin-1 superset: the numbers are ASCII in every one of them)."""
    with open(name, "rb") as fh:
        raw = fh.read()
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        text = raw.decode("utf-16")
    else:
        try:
            text = raw.decode("utf-8-sig")
        except UnicodeDecodeError:
            text = raw.decode("cp1252", errors="replace")
    return text.splitlines(keepends=True)


def _geojson_rows(name: str):
    with open(name, encoding="utf-8") as fh:
        doc = json.load(fh)
    feats = doc.get("features") if isinstance(doc, dict) else None
    if not isinstance(feats, list):
        raise GcpError(f"{name}: not a GeoJSON FeatureCollection")
    header: list[str] = ["x", "y", "z"]
    records = []
    for i, feat in enumerate(feats):
        geom = (feat or {}).get("geometry") or {}
        if geom.get("type") != "Point":
            raise GcpError(f"{name}: feature {i} is not a Point")
        coords = list(geom.get("coordinates") or []) + [""] * 3
        props = dict(feat.get("properties") or {})
        for key in props:
            if key not in header:
                header.append(key)
        records.append((i, {"x": coords[0], "y": coords[1], "z": coords[2], **props}))
    rows = [(f"feature {i}", ["" if rec.get(h) is None else str(rec.get(h, ""))
                              for h in header]) for i, rec in records]
    return header, rows


def _table_from_rows(name, header, rows, mapping, decimal_comma: bool = False) -> GcpTable:
    """The GcpTable of a file's header and (where, cells) rows; ``decimal_comma``: the
    cells are not comma-separated, so a number may have a decimal comma (12,5: the CSV
    of a spreadsheet in a locale that writes one, with ';' between cells)."""
    if not mapping and set(FINSE_COLUMNS) <= set(header):
        mapping = dict(FINSE_COLUMNS)
    unknown = [c for c in mapping if c not in header]
    if unknown:
        raise GcpError(f"{name}: mapped column(s) {', '.join(unknown)} not in the header "
                       f"({', '.join(header)})")
    fields = REQUIRED + OPTIONAL
    # an unmapped name is matched without regard to case (ID, U, V, X, Y, Z)
    field_of = {h: mapping.get(h, h if h in fields or h.lower() not in fields
                               else h.lower()) for h in header}
    index = {}
    for i, h in enumerate(header):
        fld = field_of[h]
        if fld in REQUIRED + OPTIONAL:
            if fld in index:
                raise GcpError(f"{name}: two columns give the field '{fld}'")
            index[fld] = i
    missing = [f for f in REQUIRED if f not in index]
    if missing:
        raise GcpError(f"{name}: missing column(s) {', '.join(missing)} (the header has "
                       f"{', '.join(header) or 'nothing'}; map the names, e.g. "
                       f"'name=id,x_img=u')", input="columns")
    if not rows:
        raise GcpError(f"{name}: no GCP rows")

    def cell(row, fld):
        i = index.get(fld)
        return row[i].strip() if i is not None and i < len(row) else ""

    def number(where, row, fld, default=None):
        text = cell(row, fld)
        if text == "" and default is not None:
            return default
        if decimal_comma and text.count(",") == 1 and "." not in text:
            text = text.replace(",", ".")
        try:
            value = float(text)
        except ValueError:
            raise GcpError(f"{name}: row {where}, column '{header[index[fld]]}': "
                           f"{text!r} is not a number") from None
        if not math.isfinite(value):
            raise GcpError(f"{name}: row {where}, column '{header[index[fld]]}': "
                           f"{text!r} is not a finite number")
        return value

    ids, uv, xyz, use, sigma, patch = [], [], [], [], [], []
    for where, row in rows:
        ident = cell(row, "id")
        if not ident:
            raise GcpError(f"{name}: row {where}: empty id")
        ids.append(ident)
        uv.append([number(where, row, "u"), number(where, row, "v")])
        xyz.append([number(where, row, "x"), number(where, row, "y"),
                    number(where, row, "z", default=math.nan)])
        word = cell(row, "use").lower()  # a spreadsheet's TRUE / FALSE too
        flag = USE_WORDS[word] if word in USE_WORDS else number(where, row, "use",
                                                                default=1.0)
        if flag not in (0.0, 1.0):
            raise GcpError(f"{name}: row {where}, column '{header[index['use']]}': use "
                           f"must be 1 or 0, got {cell(row, 'use')!r}")
        use.append(flag == 1.0)
        sigma.append(number(where, row, "sigma_px", default=1.0))
        patch.append(number(where, row, "patch_px", default=0.0))
    return GcpTable.from_arrays(uv, xyz, ids=ids, use=use, sigma_px=sigma, source=name,
                                patch_px=patch)


# ---------------------------------------------------------------------- checks
def check_table(table: GcpTable) -> None:
    """Unique ids, positive finite sigma_px; raises GcpError naming the file."""
    ids, counts = np.unique(table.ids, return_counts=True)
    dup = ids[counts > 1]
    if len(dup):
        raise GcpError(f"{table.source}: duplicate GCP id(s) {', '.join(map(str, dup))}")
    bad = ~(np.isfinite(table.sigma_px) & (table.sigma_px > 0))
    if bad.any():
        raise GcpError(f"{table.source}: sigma_px must be positive, see GCP(s) "
                       f"{', '.join(table.ids[bad])}")
    bad = ~(np.isfinite(table.patches) & (table.patches >= 0))
    if bad.any():
        raise GcpError(f"{table.source}: patch_px must be 0 (a point) or a patch side in "
                       f"pixels, see GCP(s) {', '.join(table.ids[bad])}")


def independent_rows(table: GcpTable, rows: np.ndarray | None = None) -> np.ndarray:
    """(n,) bool: of the rows ``rows`` (bool (n,); default the used ones), those a choice
    that counts GCPs as independent (a leave-one-out, a covariance's count) should see:
    every point measurement (``patch_px`` 0) and, of the relief matches, one per cell of
    their patch's side (:func:`one_per_cell`: the first in the table's order). Relief
    patches step by half their side (glmono.register_match), so each photo pixel lies in
    about 4 of them and n matches carry the information of about n / 4 independent
    ones."""
    rows = np.asarray(table.use if rows is None else rows, bool)
    side = table.patches
    out = rows & (side <= 0)
    for s in np.unique(side[rows & (side > 0)]):
        idx = np.flatnonzero(rows & (side == s))
        out[idx[one_per_cell(table.uv[idx], s)]] = True
    return out


def one_per_cell(photo_uv: np.ndarray, cell: float) -> np.ndarray:
    """Indices (sorted) of the first of the points (n, 2) in each square cell of side
    ``cell`` px of a grid from the frame's corner."""
    key = (photo_uv[:, 0] // cell).astype(int) * 100000 + (photo_uv[:, 1] // cell).astype(int)
    _, first = np.unique(key, return_index=True)
    return np.sort(first)


def check_in_frame(table: GcpTable, image_size) -> None:
    """All pixels inside the frame u in [-0.5, W-0.5], v in [-0.5, H-0.5]."""
    W, H = image_size
    u, v = table.uv[:, 0], table.uv[:, 1]
    out = (u < -0.5) | (u > W - 0.5) | (v < -0.5) | (v > H - 0.5)
    if out.any():
        shown = 5
        names = ", ".join(f"{i} ({a:g}, {b:g})" for i, a, b in
                          list(zip(table.ids[out], u[out], v[out], strict=True))[:shown])
        if out.sum() > shown:
            names += f" and {int(out.sum()) - shown} more"
        hint, about = "", None
        if out.mean() > 0.5:  # most of them: picked on a photo of another size?
            hint = (f"; the pixels span u {u.min():g}..{u.max():g}, v {v.min():g}.."
                    f"{v.max():g}: were they picked on a copy of the photo of another size?")
            about = "image_size"
        raise GcpError(f"{table.source}: pixel position(s) outside the {W}x{H} image "
                       f"frame: {names}{hint}", input=about)


def spread_ratio(points) -> float:
    """Second over first singular value of the centred points (0 = all on a line)."""
    p = np.asarray(points, dtype=float)
    if len(p) < 2:
        return 0.0
    s = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    return float(s[1] / s[0]) if s[0] > 0 else 0.0


#: spread ratio below which points count as (nearly) on one line
COLLINEAR_RATIO = 1e-3


def check_geometry(table: GcpTable, n_free: int, n_prior: int = 0,
                   free_names=None) -> None:
    """Enough used GCPs for ``n_free`` parameters, not all on one line.

    Each used GCP gives two observations, each prior one. The adjustment needs at least
    as many observations as free parameters and at least 3 GCPs (2 when the position is
    fixed or has a prior).
    """
    used = table.subset(table.use)
    n = len(used)
    free_txt = f" ({', '.join(free_names)})" if free_names else ""
    need = max(3 if n_prior < 3 else 2, math.ceil(max(n_free - n_prior, 0) / 2))
    if n < need:
        raise GcpError(f"{table.source}: {n} GCP(s) with use=1 for {n_free} free "
                       f"parameters{free_txt}: need at least {need} GCPs, or fix "
                       "parameters or give priors", input="fixed")
    if spread_ratio(used.uv) < COLLINEAR_RATIO:
        raise GcpError(f"{table.source}: the GCPs lie (nearly) on one line in the image; "
                       "add points off that line")
    if spread_ratio(used.xyz) < COLLINEAR_RATIO:
        raise GcpError(f"{table.source}: the GCPs lie (nearly) on one line in the world; "
                       "add points off that line")


def check_world_crs(table: GcpTable, crs=None, bounds=None) -> None:
    """The GCPs' world coordinates fit the world they are used in (GcpError otherwise,
    input "gcp_crs"): not degrees where ``crs`` is in metres (longitude/latitude given
    without their CRS), and with ``bounds`` (left, bottom, right, top; the DEM's) not
    all farther from them than the bounds' own diagonal (a CRS mix-up: a camera beside
    a clipped DEM still has GCPs on or near it)."""
    from pyproj import CRS

    x, y = table.xyz[:, 0], table.xyz[:, 1]
    try:
        projected = crs is not None and not CRS.from_user_input(crs).is_geographic
    except Exception:
        projected = False
    if projected and np.all(np.abs(x) <= 180) and np.all(np.abs(y) <= 90) \
            and max(np.ptp(x), np.ptp(y)) < 5:
        raise GcpError(f"{table.source}: the GCPs' x, y ({x.min():g}..{x.max():g}, "
                       f"{y.min():g}..{y.max():g}) look like longitude and latitude in "
                       f"degrees, but the world CRS {crs} is in metres: give the GCPs' "
                       "CRS (e.g. EPSG:4326)", input="gcp_crs")
    if bounds is None:
        return
    left, bottom, right, top = bounds
    gap = np.hypot(np.maximum.reduce([left - x, np.zeros_like(x), x - right]),
                   np.maximum.reduce([bottom - y, np.zeros_like(y), y - top]))
    if gap.min() > np.hypot(right - left, top - bottom):
        raise GcpError(f"{table.source}: the GCPs lie {gap.min() / 1000:,.1f} km or more "
                       f"from the DEM ({left:.0f}..{right:.0f}, {bottom:.0f}..{top:.0f}"
                       f"{f' in {crs}' if crs else ''}): check the GCPs' CRS",
                       input="gcp_crs")


def _swapped_lonlat(lon, lat, area) -> bool:
    """Points given as (lon, lat) that lie outside a CRS's area of use (pyproj AreaOfUse,
    degrees; 1° of slack, 10° in longitude) while (lat, lon) lie inside it."""
    def inside(a, b):
        west, east = area.west - 10.0, area.east + 10.0
        ok_lon = (a >= west) & (a <= east) if area.west <= area.east else \
            (a >= west) | (a <= east)  # across the antimeridian
        return ok_lon & (b >= area.south - 1.0) & (b <= area.north + 1.0)

    return bool(not inside(lon, lat).all() and inside(lat, lon).all())


# ---------------------------------------------------------------------- CRS and heights
def transform_gcps(table: GcpTable, src_crs, dst_crs) -> GcpTable:
    """World coordinates from ``src_crs`` to ``dst_crs`` (pyproj, one Transformer).

    x, y are transformed (always_xy: easting/longitude first); z is kept as it is
    (heights are taken to be in the DEM's vertical datum already).
    """
    from pyproj import CRS, Transformer
    from pyproj.exceptions import CRSError

    try:
        src, dst = CRS.from_user_input(src_crs), CRS.from_user_input(dst_crs)
    except CRSError as exc:
        raise GcpError(f"{table.source}: unknown CRS ({exc})") from None
    if src == dst:
        return replace(table, crs=dst.to_string())
    if src.is_geographic and dst.area_of_use is not None \
            and _swapped_lonlat(table.xyz[:, 0], table.xyz[:, 1], dst.area_of_use):
        raise GcpError(f"{table.source}: the GCPs' x, y read as longitude, latitude lie "
                       f"outside the area of {dst_crs}, and as latitude, longitude inside "
                       "it: x must be the longitude (east), y the latitude (north)",
                       input="gcp_crs")
    transformer = Transformer.from_crs(src, dst, always_xy=True)
    x, y = transformer.transform(table.xyz[:, 0], table.xyz[:, 1])
    xyz = np.column_stack([x, y, table.xyz[:, 2]])
    if not np.all(np.isfinite(xyz[:, :2])):
        bad = ~np.all(np.isfinite(xyz[:, :2]), axis=1)
        raise GcpError(f"{table.source}: GCP(s) {', '.join(table.ids[bad])} cannot be "
                       f"transformed from {src_crs} to {dst_crs}")
    return replace(table, xyz=xyz, crs=dst.to_string())


def fill_heights(table: GcpTable, terrain) -> GcpTable:
    """GCPs without z take the DEM height at (x, y).

    ``terrain`` is anything with ``height_at(x, y) -> (n,)`` (NaN outside or in holes),
    e.g. :func:`glmono.dem.load_dem`'s Terrain. Raises GcpError when a GCP without z
    falls off the DEM, or when heights are missing and no DEM is given.
    """
    missing = ~np.isfinite(table.xyz[:, 2])
    if not missing.any():
        return table
    if terrain is None:
        raise GcpError(f"{table.source}: GCP(s) {', '.join(table.ids[missing])} have no z; "
                       "give a DEM to take heights from", input="dem")
    z = np.asarray(terrain.height_at(table.xyz[missing, 0], table.xyz[missing, 1]),
                   dtype=float)
    if not np.all(np.isfinite(z)):
        off = table.ids[missing][~np.isfinite(z)]
        raise GcpError(f"{table.source}: GCP(s) {', '.join(off)} have no z and lie off the "
                       "DEM (or in a hole)")
    xyz = table.xyz.copy()
    xyz[missing, 2] = z
    _warn_bends(table.ids[missing], xyz[missing], terrain, table.source)
    return replace(table, xyz=xyz)


#: fill_heights warns when the DEM's surface bends by more than this (metres) within a
#: cell of a GCP whose height it gives (a cliff, a calving front, a sharp ridge)
BEND_WARN_M = 10.0


def _warn_bends(ids, xyz, terrain, source) -> None:
    """One warning naming the GCPs whose DEM height sits where the surface bends sharply:
    the largest second difference of the heights one cell either side (in x or y), the
    change of slope across two cells, which is of the order of how far the triangulated
    surface can be from the real ground there (0 on any plane; a waterline GCP 5 m
    inside a 40 m glacier front on a 20 m grid: 20 m, its height then 30 m too high).
    Needs the DEM's cell size (a Terrain or DemSampler); NaN neighbours are skipped."""
    if hasattr(terrain, "cell_size"):
        step = max(terrain.cell_size)
    elif hasattr(terrain, "dx") and hasattr(terrain, "dy"):
        step = max(terrain.dx, terrain.dy)
    else:
        return
    x, y, z = xyz.T
    h = [np.asarray(terrain.height_at(x + dx, y + dy), float)
         for dx, dy in ((step, 0), (-step, 0), (0, step), (0, -step))]
    with np.errstate(invalid="ignore"):
        bend = np.fmax(np.abs(h[0] + h[1] - 2 * z), np.abs(h[2] + h[3] - 2 * z))
    sharp = np.flatnonzero(bend > BEND_WARN_M)
    if sharp.size:
        names = ", ".join(f"{ids[i]} ({bend[i]:.0f} m)" for i in sharp)
        log.warning("%s: GCP(s) %s take their height from the DEM where its surface bends "
                    "sharply within a cell (a cliff, front or ridge): their heights are "
                    "uncertain by about that much; give their z where it is known",
                    source, names)
