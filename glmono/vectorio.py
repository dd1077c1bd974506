"""Vector layers and their files: :class:`Layer` (geometries, attribute columns, CRS),
:func:`read_vectors` and :func:`write_vectors` through pyogrio (GeoPackage, Shapefile,
GeoJSON, FlatGeobuf).

Photo-space layers hold pixel coordinates (u, v), v DOWN, and no CRS; QGIS shows an
un-georeferenced photo with y = −row, so files drawn there hold (u, −v): read and write
them with ``qgis_y=True`` (:func:`flip_y`).
"""

from __future__ import annotations

import logging
import os
import warnings
from dataclasses import dataclass, field

import numpy as np
import shapely

from .errors import InputError

log = logging.getLogger("glmono")

VECTOR_EXTENSIONS = {".gpkg": "GPKG", ".shp": "ESRI Shapefile", ".geojson": "GeoJSON",
                     ".json": "GeoJSON", ".fgb": "FlatGeobuf"}


@dataclass
class Layer:
    """Features of one vector layer.

    geometry : (n,) object array of shapely geometries (None or empty = no geometry).
    fields : attribute names; columns : one (n,) array per field (same order).
    crs : WKT or authority string of the world CRS; None for photo-space layers.
    geometry_type : OGR layer type of the source (e.g. 'Polygon'), kept for empty layers.
    """

    geometry: np.ndarray
    fields: list[str] = field(default_factory=list)
    columns: list[np.ndarray] = field(default_factory=list)
    crs: str | None = None
    geometry_type: str = "Unknown"

    def __len__(self) -> int:
        return len(self.geometry)

    def column(self, name: str, source: str = "layer") -> np.ndarray:
        if name not in self.fields:
            raise InputError(f"{source}: no field {name!r} (fields: "
                             f"{', '.join(self.fields) or 'none'})")
        return self.columns[self.fields.index(name)]

    def replace(self, geometry, keep=None, crs=...) -> Layer:
        """A layer with new geometries; ``keep`` (bool (n,)) selects features."""
        geometry = np.asarray(geometry, dtype=object)
        cols = self.columns
        if keep is not None:
            keep = np.asarray(keep, dtype=bool)
            geometry = geometry[keep]
            cols = [c[keep] for c in cols]
        return Layer(geometry, list(self.fields), list(cols),
                     self.crs if crs is ... else crs, self.geometry_type)

    def with_columns(self, new: dict) -> Layer:
        """A layer with fields added (or replaced): {name: (n,) array}."""
        fields, cols = list(self.fields), list(self.columns)
        for name, values in new.items():
            values = np.asarray(values)
            if name in fields:
                cols[fields.index(name)] = values
            else:
                fields.append(name)
                cols.append(values)
        return Layer(self.geometry, fields, cols, self.crs, self.geometry_type)


def flip_y(geometry):
    """Swap between photo (u, v) and QGIS's (u, −v) form (its own inverse)."""
    return shapely.transform(geometry, lambda c: c * [1.0, -1.0])


def read_vectors(path, qgis_y: bool = False) -> Layer:
    """Read a vector file with pyogrio (all attributes kept).

    qgis_y : the file is a photo-space layer drawn in QGIS on the un-georeferenced photo
    (y = −row): y is negated on reading so the layer is in (u, v).
    """
    import pyogrio.raw
    from pyogrio.errors import DataLayerError, DataSourceError

    name = os.fspath(path)
    if not os.path.exists(name):
        raise InputError(f"{name}: vector file not found")
    try:
        meta, _fids, wkb, data = pyogrio.raw.read(name)
    except (DataSourceError, DataLayerError, OSError, RuntimeError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{name}: not a readable vector file ({first})") from None
    geoms = shapely.from_wkb(wkb) if wkb is not None else np.full(len(data[0]) if data
                                                                  else 0, None)
    geoms = np.asarray(geoms, dtype=object)
    if qgis_y and len(geoms):
        geoms = flip_y(geoms)
    return Layer(geoms, [str(f) for f in meta["fields"]], [np.asarray(c) for c in data],
                 meta.get("crs"), meta.get("geometry_type") or "Unknown")


def _layer_type(geoms, fallback: str, z: bool) -> str:
    present = [g for g in geoms if g is not None and not shapely.is_empty(g)]
    kinds = {shapely.get_type_id(g) for g in present}
    families = {0: "Point", 4: "Point", 1: "LineString", 5: "LineString", 3: "Polygon",
                6: "Polygon"}
    fam = {families.get(k, "Unknown") for k in kinds}
    if not present:
        base = fallback.replace(" Z", "").replace("3D ", "")
    elif len(fam) == 1 and "Unknown" not in fam:
        (f,) = fam
        multi = any(k in (4, 5, 6) for k in kinds)
        base = ("Multi" + f) if multi else f
    else:
        base = "Unknown"
    if base == "Unknown":
        return base
    return base + (" Z" if z else "")


def write_vectors(path, layer: Layer, *, overwrite: bool = True, qgis_y: bool = False,
                  metadata: dict | None = None) -> None:
    """Write a layer atomically; the format comes from the extension (.gpkg, .shp,
    .geojson, .fgb). Attributes, CRS and Z are written. An empty layer gives an empty,
    valid file and a notice. qgis_y : write photo-space geometries as (u, −v).
    metadata : {name: text} layer metadata (e.g. GLMONO_CLEARANCE), written where the
    format holds it (GeoPackage)."""
    import pyogrio.raw

    from .io import atomic_path

    name = os.fspath(path)
    ext = os.path.splitext(name)[1].lower()
    if ext not in VECTOR_EXTENSIONS:
        raise InputError(f"{name}: vector output must end in "
                         f"{', '.join(sorted(VECTOR_EXTENSIONS))}")
    geoms = np.asarray(layer.geometry, dtype=object)
    if qgis_y and len(geoms):
        geoms = flip_y(geoms)
    present = [g for g in geoms if g is not None and not shapely.is_empty(g)]
    z = any(shapely.has_z(g) for g in present) if present else " Z" in layer.geometry_type
    gtype = _layer_type(geoms, layer.geometry_type, z)
    if not len(geoms):
        log.warning("%s: no features to write; the output is an empty layer", name)
    wkb = np.asarray(shapely.to_wkb(geoms, output_dimension=3 if z else 2), dtype=object)
    if ext == ".shp" and gtype == "Unknown" and present:
        raise InputError(f"{name}: a shapefile holds one geometry type but the layer mixes "
                         "points, lines and polygons; write .gpkg or .geojson instead")
    if ext == ".shp" and gtype.startswith("Multi"):
        gtype = gtype[5:]  # shapefiles do not tell single and multi apart
    with atomic_path(name, overwrite=overwrite) as tmp:
        with warnings.catch_warnings():  # photo-space layers have no CRS on purpose
            warnings.filterwarnings("ignore", message=".*'crs' was not provided")
            pyogrio.raw.write(os.fspath(tmp), wkb, list(layer.columns), list(layer.fields),
                              layer=os.path.splitext(os.path.basename(name))[0],
                              driver=VECTOR_EXTENSIONS[ext], geometry_type=gtype,
                              crs=layer.crs,
                              promote_to_multi=gtype.startswith("Multi") or None,
                              layer_metadata=metadata if metadata and ext == ".gpkg"
                              else None)
        if ext == ".shp":  # move the sidecars (.dbf, .shx, .prj, .cpg) along
            dest = os.path.splitext(name)[0]
            for side in (".dbf", ".shx", ".prj", ".cpg"):
                src = os.path.splitext(os.fspath(tmp))[0] + side
                if os.path.exists(src):
                    os.replace(src, dest + side)


def to_crs(layer, crs, source):
    """A world layer's geometries transformed into ``crs`` (anything pyproj reads); a
    layer without a CRS is taken to be in it (with a warning). InputError for a CRS
    pyproj does not know, coordinates that do not transform, or a geographic layer
    whose coordinates are no longitudes/latitudes. source : the layer's name, for
    messages."""
    from pyproj import CRS, Transformer
    from pyproj.exceptions import CRSError

    if layer.crs is None:
        log.warning("%s: the layer has no CRS; assuming the DEM's", source)
        return layer
    try:
        a = CRS.from_user_input(layer.crs)
    except CRSError:
        raise InputError(f"{source}: the layer's CRS is not one pyproj knows") from None
    b = CRS.from_user_input(crs)
    if a.is_geographic:
        _check_lon_lat(layer, a, source)
    if a == b:
        return layer
    t = Transformer.from_crs(a, b, always_xy=True)

    def fn(c):
        if c.shape[1] == 3:
            return np.column_stack(t.transform(c[:, 0], c[:, 1], c[:, 2]))
        return np.column_stack(t.transform(c[:, 0], c[:, 1]))

    geoms = np.array([None if g is None else shapely.transform(g, fn, include_z=shapely.has_z(g))
                      for g in layer.geometry], dtype=object)
    present = [g for g in geoms if g is not None and not shapely.is_empty(g)]
    if present and not np.all(np.isfinite(shapely.get_coordinates(present))):
        raise InputError(f"{source}: the coordinates cannot be transformed from {a.name} to "
                         f"{b.name} (is the layer's CRS right?)")
    log.info("%s: transformed from %s to %s", source, a.name, b.name)
    return layer.replace(geoms, crs=b.to_wkt())


def _check_lon_lat(layer, crs, source):
    """A layer in a geographic CRS whose coordinates are no longer/latitudes (typically a
    GeoJSON of projected coordinates, which by the GeoJSON rules is WGS 84) -> InputError."""

    present = [g for g in layer.geometry if g is not None and not shapely.is_empty(g)]
    if not present:
        return
    xy = shapely.get_coordinates(present)
    if np.any(~np.isfinite(xy)) or np.any(np.abs(xy[:, 0]) > 360) or \
            np.any(np.abs(xy[:, 1]) > 90):
        raise InputError(f"{source}: the layer's CRS is {crs.name} (geographic) but its "
                         "coordinates are not longitudes/latitudes; a GeoJSON without a "
                         "'crs' member is WGS 84 by the GeoJSON rules: save the layer with "
                         "its CRS (e.g. as GeoPackage)")


def write_shapefile_zip(path, layer: Layer, stem: str, *, force_3d: bool = False) -> None:
    """``layer`` as a zip of Shapefiles, one per geometry type (a Shapefile holds one):
    ``{stem}_points.shp``, ``_linestrings``, ``_polygons`` with their sidecars; written in
    the zip's folder, then zipped. force_3d : write Z (0 where a geometry has none)."""
    import zipfile
    from pathlib import Path

    path = Path(path)
    kinds = {"Point": [], "LineString": [], "Polygon": []}
    for i, g in enumerate(layer.geometry):
        kinds.get(g.geom_type.replace("Multi", ""), []).append(i)
    geoms = shapely.force_3d(layer.geometry) if force_3d else layer.geometry
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for kind, idx in kinds.items():
            if not idx:
                continue
            keep = np.zeros(len(layer), bool)
            keep[idx] = True
            shp = path.parent / f"{stem}_{kind.lower()}s.shp"
            write_vectors(shp, layer.replace(geoms, keep=keep))
            for side in path.parent.glob(shp.stem + ".*"):
                zf.write(side, side.name)
