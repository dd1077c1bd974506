"""The features drawn on the photo and on the map, their counterparts in the other view,
imported map layers, and GeoJSON in and out (a mixin of glmono.server.project.Project)."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..vectorio import to_crs
from .folder import GEOMETRY_TYPES, MAP_LAYER, PHOTO_LAYER, PHOTO_LAYER_MAP

log = logging.getLogger("glmono")


def geometry_from_json(doc, what="geometry"):
    """A shapely geometry from a GeoJSON geometry dict (InputError when malformed)."""
    import shapely.geometry

    if not isinstance(doc, dict) or doc.get("type") not in GEOMETRY_TYPES:
        raise InputError(f"{what}: expected a GeoJSON Point, LineString or Polygon")
    try:
        g = shapely.geometry.shape(doc)
    except (ValueError, TypeError, AttributeError, IndexError) as exc:
        raise InputError(f"{what}: malformed GeoJSON geometry ({exc})") from None
    if g.is_empty:
        raise InputError(f"{what}: the geometry is empty")
    if g.geom_type.endswith("Polygon") and not g.is_valid:
        import shapely

        g = shapely.make_valid(g)
    return g


def geometry_to_json(g):
    import shapely
    import shapely.geometry

    if g is None or g.is_empty:
        return None
    if g.has_z and not np.all(np.isfinite(shapely.get_coordinates(g, include_z=True))):
        g = shapely.force_2d(g)  # a vertex off the DEM has no height (JSON has no NaN)
    return shapely.geometry.mapping(g)


SPACES = ("photo", "map")


def check_space(space: str) -> str:
    """``space`` when it names a layer ('photo' or 'map'), else InputError."""
    if space not in SPACES:
        raise InputError(f"unknown layer {space!r} (photo or map)")
    return space


def feature_json(space: str, f: dict) -> dict:
    """A stored feature as the page sees it: its geometry and its counterpart in the
    other view as GeoJSON geometries, its class and attributes."""
    return {"fid": f["fid"], "space": space, "class": f["class"],
            "geometry": geometry_to_json(f["geometry"]),
            "counterpart": geometry_to_json(f["other"]),
            "attributes": f.get("attrs") or {}}


def import_summary(result: dict, camera_known: bool = True) -> dict:
    """The page's answer to an import into the map layer (``result`` of
    :meth:`FeatureStore.import_map_layer` / :meth:`~FeatureStore.import_label_image`):
    how many were imported and skipped, the features, and how many the camera cannot see
    (None without a camera)."""
    feats = result["features"]
    return {"imported": len(feats), "skipped": result["skipped"],
            "features": [feature_json("map", f) for f in feats],
            "hidden": sum(1 for f in feats if f["other"] is None) if camera_known else None}


class FeatureStore:
    """Drawn and imported features of a :class:`glmono.server.project.Project`."""

    def feature_lists(self) -> dict:
        """{space: [feature_json, ...]} of both layers, counterparts made where missing
        (when there is a camera)."""
        if self.camera is not None:
            self.ensure_counterparts("photo")
            self.ensure_counterparts("map")
        return {s: [feature_json(s, f) for f in self.features[s]] for s in SPACES}

    def counterpart_json(self, space: str, doc) -> dict:
        """One GeoJSON geometry drawn in ``space`` mapped to the other view (the live
        preview while drawing: photo → map by monoplotting, map → photo with the occluded
        parts removed); needs a camera."""
        self.require_camera()
        g = geometry_from_json(doc, "geometry")
        return {"geometry": geometry_to_json(self._counterpart(space, [g])[0])}

    def _check_in_photo(self, g) -> None:
        W, H = self.photo_size
        x0, y0, x1, y1 = g.bounds
        if x0 < -0.5 or y0 < -0.5 or x1 > W - 0.5 or y1 > H - 0.5:
            raise InputError(f"the geometry reaches outside the {W}x{H} photo")

    def area_table(self, by: str = "class"):
        """The surface and planimetric areas of the map's polygons (glmono.area.areas),
        summed per class (``by="class"``) or one row per feature (``"feature"``)."""
        from ..area import areas

        layer = self.world_layer()
        polys = [i for i, g in enumerate(layer.geometry)
                 if g is not None and g.geom_type.endswith("Polygon")]
        if not polys:
            raise InputError("no polygons on the map: draw some first")
        keys = None
        if by == "class":
            keys = np.array([str(layer.columns[1][i]) or "unclassified" for i in polys],
                            dtype=object)
        elif by != "feature":
            raise InputError("by: 'class' or 'feature'")
        return areas(self.terrain(), layer.geometry[polys], keys=keys,
                     key_name="class" if keys is not None else "feature")

    def feature_layer(self, space: str):
        """(Layer, file stem) of the features to export: the map's (world, DEM CRS) or the
        photo's (pixel coordinates); InputError when there are none."""
        from ..vectorio import Layer

        if check_space(space) == "map":
            layer, stem = self.world_layer(), "features"
        else:
            feats = self.features["photo"]
            layer = Layer(np.array([f["geometry"] for f in feats], dtype=object),
                          ["fid", "class"], [np.array([f["fid"] for f in feats], np.int64),
                                             np.array([f["class"] for f in feats], object)],
                          None, "Unknown")
            stem = "features_photo"
        if not len(layer):
            raise InputError("no features to export: draw some first")
        return layer, stem

    # ------------------------------------------------------------------ vectors
    def monoplot(self, geoms) -> list:
        """Photo geometries (u, v) -> world geometries (None where nothing maps)."""
        import shapely

        from ..monoplot import monoplot

        wcam, lut, s = self.work_lut()
        terrain = self.terrain()
        if s != 1:
            geoms = [shapely.transform(g, lambda c: c / s) for g in geoms]
        res = self.gl(lambda: monoplot(wcam, terrain, np.asarray(geoms, dtype=object),
                                       lut=lut, scene=self._scene_for(wcam, terrain)))
        return list(res.geometry)

    def project_geoms(self, geoms) -> list:
        """World geometries -> photo geometries (occluded parts removed)."""
        import shapely

        from ..vectors import project

        wcam, lut, s = self.work_lut()
        terrain = self.terrain()
        res = self.gl(lambda: project(wcam, terrain, np.asarray(geoms, dtype=object),
                                      lut=lut, scene=self._scene_for(wcam, terrain)))
        out = list(res.geometry)
        if s != 1:
            out = [None if g is None else shapely.transform(g, lambda c: c * s) for g in out]
        return out

    def _load_layer(self, space: str) -> list[dict]:
        from ..vectorio import read_vectors

        f = self.folder / (PHOTO_LAYER if space == "photo" else MAP_LAYER)
        if not f.exists():
            return []
        layer = read_vectors(f)
        feats = []
        for i, g in enumerate(layer.geometry):
            if g is None:
                continue
            props = {name: _plain(col[i]) for name, col in zip(layer.fields, layer.columns,
                                                                strict=True)}
            fid = int(props.get("fid") or len(feats) + 1)
            attrs = {k: _json_value(v) for k, v in props.items() if k not in ("fid", "class")}
            feats.append({"fid": fid, "class": str(props.get("class") or ""),
                          "geometry": g, "other": None, "attrs": attrs})
        return feats

    def _save_layer(self, space: str) -> None:
        from ..vectorio import Layer, write_vectors

        feats = self.features[space]
        fids = np.array([f["fid"] for f in feats], dtype=np.int64)
        classes = np.array([f["class"] for f in feats], dtype=object)
        geoms = np.array([f["geometry"] for f in feats], dtype=object)
        if space == "photo":
            write_vectors(self.folder / PHOTO_LAYER,
                          Layer(geoms, ["fid", "class"], [fids, classes], None, "Unknown"))
            if self.camera is not None:
                crs = self.terrain().crs.to_wkt()
                other = np.array([f["other"] for f in feats], dtype=object)
                write_vectors(self.folder / PHOTO_LAYER_MAP,
                              Layer(other, ["fid", "class"], [fids, classes], crs,
                                    "Unknown"))
        else:
            crs = self.terrain().crs.to_wkt()
            names, cols = _attr_columns(feats)
            write_vectors(self.folder / MAP_LAYER,
                          Layer(_same_dimension(geoms, self.terrain()), ["fid", "class", *names],
                                [fids, classes, *cols], crs, "Unknown"))

    def _counterpart(self, space: str, geoms) -> list:
        if self.camera is None:
            return [None] * len(geoms)
        return self.monoplot(geoms) if space == "photo" else self.project_geoms(geoms)

    def remonoplot_all(self) -> None:
        for space in ("photo", "map"):
            feats = self.features[space]
            if not feats:
                continue
            others = self._counterpart(space, [f["geometry"] for f in feats])
            with self.lock:
                for f, o in zip(feats, others, strict=True):
                    f["other"] = o
                self._save_layer(space)

    def ensure_counterparts(self, space: str) -> None:
        feats = [f for f in self.features[space] if f["other"] is None]
        if feats and self.camera is not None:
            for f, o in zip(feats, self._counterpart(space, [f["geometry"] for f in feats]),
                            strict=True):
                f["other"] = o

    def add_feature(self, space: str, geometry, cls: str = "") -> dict:
        """Add a feature drawn in ``space`` (a map feature needs the DEM, a photo feature
        must lie in the photo) with its counterpart in the other view."""
        check_space(space)
        if space == "map":
            self.terrain()
        elif self.photo_path is not None:
            self._check_in_photo(geometry)
        other = self._counterpart(space, [geometry])[0]
        with self.lock:
            feats = self.features[space]
            fid = max((f["fid"] for f in feats), default=0) + 1
            feat = {"fid": fid, "class": str(cls or ""), "geometry": geometry, "other": other,
                    "attrs": {}}
            feats.append(feat)
            self._save_layer(space)
            return feat

    def update_feature(self, space: str, fid: int, geometry=None, cls=None) -> dict:
        check_space(space)
        if geometry is not None and space == "photo":
            self._check_in_photo(geometry)
        feat = self._feature(space, fid)
        other = feat["other"]
        if geometry is not None:
            other = self._counterpart(space, [geometry])[0]
        with self.lock:
            if geometry is not None:
                feat["geometry"], feat["other"] = geometry, other
            if cls is not None:
                feat["class"] = str(cls)
            self._save_layer(space)
            return feat

    def delete_feature(self, space: str, fid: int) -> None:
        feat = self._feature(space, fid)
        with self.lock:
            self.features[space].remove(feat)
            self._save_layer(space)

    def _feature(self, space: str, fid: int) -> dict:
        check_space(space)
        for f in self.features[space]:
            if f["fid"] == fid:
                return f
        raise InputError(f"no feature {fid} in the {space} layer")

    def world_layer(self):
        """Every feature on the map (monoplotted photo features + map features)."""
        from ..vectorio import Layer

        self.ensure_counterparts("photo")
        geoms, fids, classes, source = [], [], [], []
        for f in self.features["photo"]:
            if f["other"] is not None:
                geoms.append(f["other"])
                fids.append(f["fid"])
                classes.append(f["class"])
                source.append("photo")
        for f in self.features["map"]:
            geoms.append(f["geometry"])
            fids.append(f["fid"])
            classes.append(f["class"])
            source.append("map")
        names, cols = _attr_columns(self.features["photo"] + self.features["map"],
                                    only=[f for f in self.features["photo"]
                                          if f["other"] is not None] + self.features["map"])
        return Layer(np.array(geoms, dtype=object), ["fid", "class", "drawn_on", *names],
                     [np.array(fids, dtype=np.int64), np.array(classes, dtype=object),
                      np.array(source, dtype=object), *cols], self.terrain().crs.to_wkt(),
                     "Unknown")

    # ------------------------------------------------------------------ imported layers
    def import_map_layer(self, files, source: str) -> dict:
        """Add the features of vector files (world CRS) to the map layer.

        Reprojected to the DEM's CRS with pyproj when theirs differs; 2-D features keep
        no Z (heights come from the DEM wherever they are used, as for drawn features),
        3-D ones keep theirs. Attributes are kept; a ``class`` attribute becomes the
        class. Features wholly outside the DEM, without geometry or of another geometry
        type are left out (counted in the result); InputError when nothing is left.
        """
        import shapely

        from ..vectorio import read_vectors

        terrain = self.terrain()
        dem_box = shapely.box(*terrain.bounds)
        skipped = {"no geometry": 0, "not a point, line or polygon": 0,
                   "outside the DEM": 0}
        new, total, bounds = [], 0, []
        for f in files:
            layer = read_vectors(f)
            label = Path(f).name
            if not len(layer):
                continue
            total += len(layer)
            if total > MAX_IMPORT_FEATURES:
                raise InputError(f"{source}: more than {MAX_IMPORT_FEATURES} features; "
                                 "import a smaller part of the layer")
            if not layer.crs:
                raise InputError(f"{label}: the layer has no CRS; save it with one (e.g. "
                                 "a .prj beside the shapefile) and import it again")
            layer = to_crs(layer, terrain.crs, label)
            for i, g in enumerate(layer.geometry):
                if g is None or shapely.is_empty(g):
                    skipped["no geometry"] += 1
                    continue
                if g.geom_type not in GEOMETRY_TYPES:
                    skipped["not a point, line or polygon"] += 1
                    continue
                if not np.all(np.isfinite(shapely.get_coordinates(g))) or \
                        not g.intersects(dem_box):
                    skipped["outside the DEM"] += 1
                    bounds.append(g.bounds)
                    continue
                if g.geom_type.endswith("Polygon") and not g.is_valid:
                    g = shapely.make_valid(g)
                attrs, cls = {}, ""
                for name, col in zip(layer.fields, layer.columns, strict=True):
                    key = name.lower()
                    if key == "class":
                        v = _json_value(col[i])
                        cls = "" if v is None else str(v)
                    elif key == "fid":
                        attrs["source_fid"] = _json_value(col[i])
                    else:
                        attrs[name] = _json_value(col[i])
                new.append({"class": cls, "geometry": g, "attrs": attrs})
        if not new:
            if total == 0:
                raise InputError(f"{source}: the layer has no features")
            if skipped["outside the DEM"] == total:
                b = np.array(bounds, float)
                with np.errstate(invalid="ignore"):
                    ext = (np.nanmin(b[:, 0]), np.nanmin(b[:, 1]), np.nanmax(b[:, 2]),
                           np.nanmax(b[:, 3]))
                x0, y0, x1, y1 = terrain.bounds
                raise InputError(
                    f"{source}: every feature lies outside the DEM (layer extent "
                    f"{ext[0]:.0f}, {ext[1]:.0f} – {ext[2]:.0f}, {ext[3]:.0f}; DEM "
                    f"{x0:.0f}, {y0:.0f} – {x1:.0f}, {y1:.0f} in {terrain.crs.name})")
            why = ", ".join(f"{n} {k}" for k, n in skipped.items() if n)
            raise InputError(f"{source}: no feature could be imported ({why})")
        out = self._append_map_features(new, source)
        return {"features": out, "skipped": {k: n for k, n in skipped.items() if n}}

    def _append_map_features(self, new: list[dict], source: str) -> list[dict]:
        """Add features {class, geometry, attrs} to the map layer (with their photo
        counterparts, attributes merged case-insensitively, imported_from = source)."""
        others = self._counterpart("map", [f["geometry"] for f in new])
        with self.lock:
            feats = self.features["map"]
            names = {k.lower(): k for f in feats for k in f.get("attrs", {})}
            fid = max((f["fid"] for f in feats), default=0)
            out = []
            for f, o in zip(new, others, strict=True):
                fid += 1
                attrs = {names.setdefault(k.lower(), k): v for k, v in f["attrs"].items()}
                attrs["imported_from"] = source
                feat = dict(f, fid=fid, other=o, attrs=attrs)
                feats.append(feat)
                out.append(feat)
            self._save_layer("map")
        return out

    def import_label_image(self, path, source: str) -> dict:
        """Classes painted on the photo (a label image of the photo's size: palette,
        one-band integer or RGB colours; glmono.labels) → one map feature per class: the
        ground the camera saw of it on the DEM's grid, class = its index (name unknown
        here), attributes colour, cells, planimetric_m2, surface_m2. Needs a camera."""
        from ..labels import label_map, label_polygons, read_label_image

        cam = self.require_camera()
        terrain = self.camera_terrain(cam)
        img = read_label_image(path, expected_size=cam.image_size)
        if not img.classes or not img.codes.any():
            raise InputError(f"{source}: the label image has no labelled pixel")

        def run():
            self._drop_scene()
            return label_polygons(label_map(cam, terrain, img), terrain)

        layer = self.gl(run)
        if not len(layer):
            raise InputError(f"{source}: no labelled pixel sees the terrain")
        new = []
        for i, g in enumerate(layer.geometry):
            attrs = {f: _json_value(c[i]) for f, c in zip(layer.fields, layer.columns,
                                                            strict=True)
                     if f not in ("class", "name")}
            new.append({"class": str(layer.column("class")[i]), "geometry": g,
                        "attrs": attrs})
        return {"features": self._append_map_features(new, source), "skipped": {}}


MAX_IMPORT_FEATURES = 20_000


def _json_value(v):
    """An attribute value as plain JSON (NaN -> None; dates and bytes -> text)."""
    v = _plain(v)
    if v is None or isinstance(v, (bool, int, str)):
        return v
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, bytes):
        return v.hex()
    if hasattr(v, "isoformat"):
        return v.isoformat()
    return str(v)


def _attr_columns(feats, only=None):
    """(names, columns) of the features' extra attributes for a vector file.

    Columns cover every attribute any of ``feats`` has; rows are ``only`` (default
    ``feats``). Whole-number columns with gaps become float (NaN), mixed ones text.
    """
    rows = feats if only is None else only
    names: list[str] = []
    for f in feats:
        for k in f.get("attrs", {}):
            if k not in names:
                names.append(k)
    cols = []
    for k in names:
        vals = [f.get("attrs", {}).get(k) for f in rows]
        present = [v for v in vals if v is not None]
        if present and all(isinstance(v, bool) for v in present) and \
                len(present) == len(vals):
            cols.append(np.array(vals, dtype=bool))
        elif present and all(isinstance(v, int) and not isinstance(v, bool)
                             for v in present) and len(present) == len(vals):
            cols.append(np.array(vals, dtype=np.int64))
        elif present and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                             for v in present):
            cols.append(np.array([np.nan if v is None else float(v) for v in vals]))
        else:
            cols.append(np.array([None if v is None else str(v) for v in vals],
                                 dtype=object))
    return names, cols


def _same_dimension(geoms, terrain):
    """2-D geometries draped on the DEM when the layer also holds 3-D ones (a vector
    file has one dimension; a 2-D geometry in a 3-D layer would read back at Z = 0)."""
    import shapely

    from ..mapped import drape

    z = [bool(shapely.has_z(g)) for g in geoms]
    if not any(z) or all(z):
        return geoms
    return np.array([g if hz else drape(g, terrain) for g, hz in zip(geoms, z, strict=True)],
                    dtype=object)


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else None


def _plain(v):
    if isinstance(v, np.generic):
        return v.item()
    return v
