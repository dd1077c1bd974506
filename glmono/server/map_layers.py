"""The map's rasters: the hillshade, the orthophoto and the base layers, as tile
pyramids in the DEM's CRS (a mixin of glmono.server.project.Project)."""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io import atomic_path
from .folder import CACHE

log = logging.getLogger("glmono")


class MapLayers:
    """Map rasters of a :class:`glmono.server.project.Project`."""

    # ------------------------------------------------------------------ map rasters
    def _cache_file(self, name: str) -> Path:
        d = self.folder / CACHE
        d.mkdir(exist_ok=True)
        return d / name

    def _hillshade_file(self) -> Path:
        import rasterio

        from ..render import hillshade

        t = self.terrain()
        out = self._cache_file("hillshade.tif")
        stamp = self._cache_file("hillshade.json")
        key = json.dumps([str(self.dem_path), os.stat(self.dem_path).st_mtime_ns])
        if out.exists() and stamp.exists() and stamp.read_text() == key:
            return out
        shade = hillshade(t)
        grey = np.clip(40 + 215 * np.nan_to_num(shade, nan=0.0), 0, 255).astype(np.uint8)
        alpha = np.where(np.isfinite(t.heights), 255, 0).astype(np.uint8)
        with atomic_path(out) as tmp, rasterio.open(
                tmp, "w", driver="GTiff", width=t.shape[1], height=t.shape[0], count=4,
                dtype="uint8", crs=t.crs.to_wkt(), transform=t.transform, tiled=True,
                blockxsize=256, blockysize=256) as dst:
            dst.write(np.stack([grey, grey, grey, alpha]))
        stamp.write_text(key)
        return out

    def _ortho_file(self) -> Path:
        out = self._cache_file("ortho.tif")
        if not out.exists():
            if self.camera is None:
                raise InputError("no orthophoto yet: calibrate the camera first")
            self.write_ortho(out)
        return out

    def write_ortho(self, path: Path) -> None:
        """The orthophoto with the CLI's defaults (workflow.make_ortho)."""
        from ..workflow import DEFAULT_MEMORY_LIMIT, make_ortho

        cam = self.require_camera()
        photo = self.require_photo()
        terrain = self.camera_terrain(cam, memory_limit=DEFAULT_MEMORY_LIMIT)
        self.gl(make_ortho, path, cam, terrain, photo, overwrite=True)

    def write_viewshed(self, path: Path) -> None:
        """The camera's viewshed on the DEM grid (workflow.make_viewshed)."""
        from ..workflow import make_viewshed

        cam = self.require_camera()
        terrain = self.camera_terrain(cam)
        self.gl(make_viewshed, path, [cam], self.dem_path, dem_crs=self.config.get("dem_crs"),
                overwrite=True, terrains=[terrain], dem_nodata=self.config.get("dem_nodata"))

    def _base_file(self, name: str) -> Path:
        for layer in self.config["base_layers"]:
            if layer["name"] == name:
                return self._warped(layer)
        raise InputError(f"no base layer {name!r}")

    def _warped(self, layer: dict) -> Path:
        """The base layer in the DEM's CRS (a warped copy in the cache when it differs)."""
        import rasterio
        from rasterio.vrt import WarpedVRT

        src_path = self.path(layer["path"])
        t = self.terrain()
        with rasterio.open(src_path) as src:
            if src.crs is not None and src.crs.to_wkt() and \
                    rasterio.crs.CRS.from_wkt(t.crs.to_wkt()) == src.crs and \
                    src.transform.b == 0 and src.transform.d == 0:
                return src_path
            out = self._cache_file(f"base-{layer['name']}.tif")
            if out.exists() and out.stat().st_mtime_ns >= src_path.stat().st_mtime_ns:
                return out
            with WarpedVRT(src, crs=rasterio.crs.CRS.from_wkt(t.crs.to_wkt())) as vrt, \
                    atomic_path(out) as tmp:
                profile = dict(driver="GTiff", width=vrt.width, height=vrt.height,
                               count=vrt.count, dtype=vrt.dtypes[0], crs=vrt.crs,
                               transform=vrt.transform, nodata=vrt.nodata, tiled=True,
                               blockxsize=256, blockysize=256)
                with rasterio.open(tmp, "w", **profile) as dst:
                    dst.write(vrt.read())
        return out

    def add_base_layer(self, path: Path) -> dict:
        import rasterio
        from rasterio.errors import RasterioIOError

        from .tiles import _quiet

        try:
            with _quiet(), rasterio.open(path) as src:
                crs, transform = src.crs, src.transform
        except RasterioIOError:
            raise InputError(f"{path.name}: not a raster GDAL can read") from None
        if crs is None or transform.is_identity:
            raise InputError(f"{path.name}: the raster is not georeferenced (no CRS or "
                             "geotransform); add a georeferenced GeoTIFF")
        name = path.stem
        with self.lock:
            names = {b["name"] for b in self.config["base_layers"]}
            base, i = name, 2
            while name in names:
                name, i = f"{base}-{i}", i + 1
            entry = {"name": name, "path": self.rel(path)}
            self.config["base_layers"].append(entry)
            self.save_config()
        try:
            self.map_layer_info(f"base:{name}")
        except Exception:
            with self.lock:
                self.config["base_layers"].remove(entry)
                self.save_config()
            raise
        return entry

    def remove_base_layer(self, name: str) -> None:
        with self.lock:
            before = len(self.config["base_layers"])
            self.config["base_layers"] = [b for b in self.config["base_layers"]
                                          if b["name"] != name]
            if len(self.config["base_layers"]) == before:
                raise InputError(f"no base layer {name!r}")
            self.save_config()
            self._pyramids.pop(f"base:{name}", None)

    def map_layer_info(self, key: str) -> dict:
        import rasterio

        pyr = self.pyramid(key)
        info = pyr.info()
        with rasterio.open(pyr.source) as src:
            tr = src.transform
        info.update(id=key, transform=[tr.a, tr.b, tr.c, tr.d, tr.e, tr.f])
        return info

    def map_layers(self) -> list[dict]:
        out = []
        if self.dem_path is None or self.dem_error() is not None:
            return out
        out.append(dict(self.map_layer_info("hillshade"), name="Hillshade (DEM)"))
        for b in self.config["base_layers"]:
            try:
                out.append(dict(self.map_layer_info("base:" + b["name"]), name=b["name"]))
            except Exception as exc:  # a base layer file that went missing
                log.warning("base layer %s: %s", b["name"], exc)
        if self.camera is not None and self.photo_path is not None:
            out.append(dict(self.map_layer_info("ortho"), name="Orthophoto"))
        return out
