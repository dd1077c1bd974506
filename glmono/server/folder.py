"""The project folder's layout: its file names (see glmono.server.project) and the
web app's words for the library's inputs; text written atomically."""

from __future__ import annotations

from pathlib import Path

from ..io import atomic_path

PROJECT_FILE = "project.json"
GCP_FILE = "gcps.csv"
CAMERA_FILE = "camera.json"
PHOTO_LAYER = "drawn_photo.geojson"
PHOTO_LAYER_MAP = "drawn_photo_map.gpkg"
MAP_LAYER = "drawn_map.gpkg"
CACHE = ".glmono-cache"
PHOTO_EXTENSIONS = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".webp")
#: LUTs and synthetic views are computed on a camera sampled down to about this many
#: pixels (a 300 MP scan would need 10 GB for a full LUT); below it, on the full camera
WORK_PIXELS = 4_000_000
#: the web app's words for the library's inputs (GlmonoError.input): its controls
FIELDS = {
    "dem_crs": "{message}: enter it in the Project dialog's DEM CRS field (the CRS box "
               "next to DEM…) and upload the DEM again",
    "dem_nodata": "{message} (the nodata box next to DEM…)",
    "overwrite": "{message}",
    "position": "{message} (Find camera: click the camera's position on the map)",
    "position_sigma": "{message} (the position σ box of Find camera)",
    "height_above_ground": "{message} (the height box of Find camera)",
    "fov": "{message} (Find camera: widen the field of view range, or pick a few GCPs by "
           "hand with Add GCP)",
    "gcps": "{message} (here: pick a few GCPs by hand with Add GCP, then Find camera "
            "again or Calibrate; a mask: Mask… in the Find camera panel)",
}
GEOMETRY_TYPES = ("Point", "LineString", "Polygon", "MultiPoint", "MultiLineString",
                  "MultiPolygon")


def internal_error_message(exc: BaseException) -> str:
    """An unexpected error in one line for the page (the traceback goes to the log)."""
    text = str(exc)
    return f"internal error: {type(exc).__name__}: {text.splitlines()[0] if text else ''}"


def write_text_atomic(path: Path, text: str) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        fh.write(text)
