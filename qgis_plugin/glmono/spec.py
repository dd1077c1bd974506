"""The glmono commands as Processing algorithms, described as data (no QGIS import here).

Each :class:`Command` lists the command's positional arguments and options as
:class:`Param` entries, in the order the algorithm dialog shows them. A parameter's QGIS
name is the CLI's, upper-cased with ``-`` → ``_`` (``--dem-crs`` → ``DEM_CRS``); a
positional argument is named by its metavar (``PHOTO``, ``CAMERA``). ``kind`` picks the
QGIS parameter type (see :data:`KINDS`). :func:`command_line` turns the values the
algorithm read into the ``glmono`` argument list.

Adding a command is one :class:`Command` entry in :data:`COMMANDS`; the test suite checks
every entry against the real click command (names, flags, choices, defaults).
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: parameter kinds and the QGIS parameter class each one becomes (algorithm.py)
KINDS = {
    "raster": "QgsProcessingParameterRasterLayer (a layer or a file; its source path)",
    "vector": "QgsProcessingParameterFeatureSource (exported to a GeoPackage if needed)",
    "layer": "QgsProcessingParameterMapLayer: a raster (its file) or a vector (as vector)",
    "file": "QgsProcessingParameterFile (ext: the file filter)",
    "files": "QgsProcessingParameterMultipleLayers of files (the option repeated; with "
             "`count`, that many files after one option)",
    "crs": "QgsProcessingParameterCrs (passed as its authority id, else WKT)",
    "extent": "QgsProcessingParameterExtent (reprojected to the DEM's CRS)",
    "number": "QgsProcessingParameterNumber, double",
    "int": "QgsProcessingParameterNumber, integer",
    "bool": "QgsProcessingParameterBoolean (a flag, or --x/--no-x with off_cli)",
    "enum": "QgsProcessingParameterEnum of choices (the choice passed by name)",
    "enums": "QgsProcessingParameterEnum, several choices (passed comma separated)",
    "string": "QgsProcessingParameterString",
    "numbers": "QgsProcessingParameterString of `count` numbers (spaces or commas; a "
               "(min, max) count: one option value of that many numbers)",
    "triples": "QgsProcessingParameterString of NAME VALUE SIGMA groups (`;` between)",
    "field": "QgsProcessingParameterField of the vector parameter `parent`",
    "raster_out": "QgsProcessingParameterRasterDestination (loaded, styled with `style`)",
    "vector_out": "QgsProcessingParameterVectorDestination (loaded)",
    "file_out": "QgsProcessingParameterFileDestination (ext: the file filter)",
}
OUTPUT_KINDS = ("raster_out", "vector_out", "file_out")


@dataclass(frozen=True)
class Param:
    """One argument or option of a command.

    cli : the option (``--dem-crs``), or None for a positional argument (then ``name``
    is required). off_cli : the negative flag of a ``--x/--no-x`` boolean. ext : file
    filter for file kinds, e.g. ``"GeoTIFF (*.tif *.tiff)"``. choices : enum values as the
    CLI spells them. count : how many numbers a ``numbers`` parameter takes (or a (min,
    max) range), how many files a ``files`` one (0 = any, the option repeated). style : the
    .qml in styles/ applied to a raster output when it loads. parent : the vector
    parameter a ``field`` belongs to. The dialog's label is the help without its final
    period, or a shorter one from :data:`LABELS`; the help is the tooltip.
    """

    cli: str | None
    kind: str
    help: str
    name: str = ""
    optional: bool = False
    default: object = None
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple = ()
    count: int | tuple = 0
    ext: str = ""
    off_cli: str | None = None
    style: str | None = None
    parent: str | None = None
    advanced: bool = False

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown parameter kind {self.kind!r}")
        if not self.name:
            if self.cli is None:
                raise ValueError("a positional argument needs a name")
            object.__setattr__(self, "name", cli_to_name(self.cli))

    @property
    def is_output(self) -> bool:
        return self.kind in OUTPUT_KINDS


@dataclass(frozen=True)
class Command:
    """One glmono subcommand as a Processing algorithm (id ``glmono:<name>``)."""

    name: str
    display: str
    group: str
    help: str
    params: tuple = field(default_factory=tuple)

    def param(self, name: str) -> Param:
        return next(p for p in self.params if p.name == name)


def cli_to_name(cli: str) -> str:
    """``--dem-crs`` → ``DEM_CRS``; ``-o/--output`` style input is not expected."""
    return cli.lstrip("-").upper().replace("-", "_")


# --------------------------------------------------------------------------- shared pieces
GEOTIFF = "GeoTIFF (*.tif *.tiff)"
CAMERA_FILE = "glmono camera (*.json)"
GCP_FILE = "GCP tables (*.csv *.geojson *.json)"
PNG = "PNG image (*.png)"


def camera(name="CAMERA", help="Camera file written by glmono calibrate (camera.json)."):
    return Param(None, "file", help, name=name, ext=CAMERA_FILE)


def dem_nodata():
    """--dem-nodata (glmono.cli.options.dem_nodata_option)."""
    return Param("--dem-nodata", "number", "Height value of missing DEM cells (for a file "
                 "that declares none, e.g. -9999).", optional=True, advanced=True)


def no_curvature():
    """--no-curvature (glmono.cli.options.dem_options, calibrate, register)."""
    return Param("--no-curvature", "bool", "Turn off Earth curvature and refraction.",
                 default=False, advanced=True)


def dem_params(max_distance=True):
    """--dem, --dem-crs, --dem-nodata[, --no-curvature, --max-distance, --clearance]
    (glmono.cli.options.dem_options; area takes the first three)."""
    ps = [Param("--dem", "raster", "Digital elevation model (any GDAL raster)."),
          Param("--dem-crs", "crs", "CRS of a DEM file that carries none.", optional=True),
          dem_nodata()]
    if max_distance:
        ps += [no_curvature(),
               Param("--max-distance", "number",
                     "Ignore terrain farther than this from the camera (metres).",
                     optional=True, minimum=0.0, advanced=True),
               Param("--clearance", "number", "Ignore the DEM within this distance of the "
                     "camera (m; 0 = off; default: from the DEM).", optional=True,
                     minimum=0.0, advanced=True)]
    return tuple(ps)


MEMORY = Param("--memory-limit", "number",
               "Working-memory budget in MiB; larger work is tiled or decimated to fit.",
               default=4096.0, minimum=1.0, advanced=True)
QGIS_Y = Param("--qgis-y", "bool", "Photo vectors use QGIS's y = -row (drawn in QGIS on "
               "the un-georeferenced photo).", default=False)


# --------------------------------------------------------------------------- the commands
COMMANDS: tuple[Command, ...] = (
    Command("calibrate", "Calibrate camera from GCPs", "Camera",
            "Fit a camera (pose, focal length, distortion) to ground control points and "
            "write camera.json. The residual table goes to the log.",
            (Param(None, "file", "GCP table: CSV id,u,v,x,y,z[,use][,sigma_px] or GeoJSON.",
                   name="GCPS", ext=GCP_FILE),
             Param("--photo", "raster", "The photo (only its size is read; also the "
                   "report's background).", optional=True),
             Param("--image-size", "numbers", "Image size W H in pixels when no photo is "
                   "given.", optional=True, count=2),
             Param("--dem", "raster", "DEM: heights for GCPs without z, and a check against "
                   "cameras under the terrain.", optional=True),
             Param("--dem-crs", "crs", "CRS of a DEM file that carries none.", optional=True),
             dem_nodata(),
             Param("--crs", "crs", "World CRS of the camera (default: the DEM's, else the "
                   "GCPs').", optional=True),
             Param("--gcp-crs", "crs", "CRS of the GCP world coordinates.", optional=True),
             Param("--position-crs", "crs", "CRS of the initial and prior position (e.g. "
                   "EPSG:4326: X = longitude, Y = latitude).", optional=True,
                   advanced=True),
             Param("--columns", "string", "Column names, e.g. name=id,x_img=u,y_img=v,"
                   "x_world=x,y_world=y,z_world=z,lstsq_IO=use", optional=True),
             Param("--free", "string", "Free parameters, comma separated (x,y,z,pan,tilt,"
                   "roll,f,cx,cy,k1,k2,k3,p1,p2, position, orientation, distortion, all). "
                   "Default: chosen from the number of GCPs.", optional=True),
             Param("--fix", "string", "Parameters to hold at their initial values.",
                   optional=True),
             Param("--position", "numbers", "Initial camera position X Y Z (metres, world "
                   "CRS).", optional=True, count=3),
             Param("--pan", "number", "Initial pan (degrees).", optional=True,
                   minimum=-360.0, maximum=360.0),
             Param("--tilt", "number", "Initial tilt (degrees).", optional=True,
                   minimum=-90.0, maximum=90.0),
             Param("--roll", "number", "Initial roll (degrees).", optional=True,
                   minimum=-180.0, maximum=180.0),
             Param("--f", "number", "Initial focal length (pixels).", optional=True,
                   minimum=0.0),
             Param("--init", "file", "camera.json with initial values (the values above "
                   "override it).", optional=True, ext=CAMERA_FILE),
             Param("--prior-position", "numbers", "Prior on the position: X Y Z SIGMA "
                   "(metres).", optional=True, count=4, advanced=True),
             Param("--prior", "triples", "Priors on parameters: NAME VALUE SIGMA, several "
                   "separated by ';' (e.g. f 1480 50; k1 0 0.1).", optional=True,
                   advanced=True),
             Param("--robust", "bool", "Flag outlier GCPs and fit without them.",
                   default=False),
             Param("--use-all", "bool", "Fit every GCP, also those with use=0.",
                   default=False),
             no_curvature(),
             Param("--no-loo", "bool", "Skip the leave-one-out diagnostic.", default=False,
                   advanced=True),
             Param("--report", "file_out", "Residual plot over the photo (PNG).",
                   optional=True, ext=PNG),
             Param("--output", "file_out", "Camera file (camera.json).", ext=CAMERA_FILE))),
    Command("register", "Register photo to DEM (no GCPs)", "Camera",
            "Find the camera of the photo from the DEM and a rough position, without GCPs: "
            "skyline matched with a panorama of the DEM, then a synthetic view with the "
            "photo. Refuses, with one line saying what to give, when it cannot register "
            "with confidence.",
            (Param(None, "raster", "The photo.", name="PHOTO"),
             Param("--dem", "raster", "Digital elevation model (any GDAL raster)."),
             Param("--dem-crs", "crs", "CRS of a DEM file that carries none.", optional=True),
             dem_nodata(),
             Param("--position", "numbers", "Camera position X Y [Z] (the DEM's CRS, or "
                   "POSITION_CRS); without Z the camera stands HEIGHT_ABOVE_GROUND over the "
                   "DEM.", optional=True, count=(2, 3)),
             Param("--position-sigma", "number", "Standard deviation of the position "
                   "(metres).", default=10.0, minimum=0.0),
             Param("--position-crs", "crs", "CRS of the position (e.g. EPSG:4326: X = "
                   "longitude, Y = latitude).", optional=True),
             Param("--position-from-exif", "bool", "Take the position from the photo's EXIF "
                   "GPS tags.", default=False),
             Param("--height-above-ground", "number", "Camera height over the DEM when Z is "
                   "not given (metres).", default=1.7),
             Param("--fov", "numbers", "Horizontal field-of-view search range MIN MAX "
                   "(degrees; default 15 110).", optional=True, count=2, advanced=True),
             Param("--gcps", "file", "Hand-picked GCPs fitted with the automatic ones.",
                   optional=True, ext=GCP_FILE),
             Param("--gcp-crs", "crs", "CRS of the GCP world coordinates (default: the "
                   "DEM's).", optional=True, advanced=True),
             Param("--columns", "string", "GCP column mapping, e.g. name=id,x_img=u.",
                   optional=True, advanced=True),
             Param("--ortho", "raster", "A georeferenced image that colours the synthetic "
                   "view (default: the DEM's hillshade).", optional=True),
             Param("--mask", "raster", "Image whose white pixels are ignored (frame, "
                   "caption, people).", optional=True),
             Param("--no-auto-mask", "bool", "Do not look for a printed frame, caption "
                   "strip or burnt-in text (a timestamp) to leave out.", default=False,
                   advanced=True),
             no_curvature(),
             Param("--max-distance", "number", "Ignore terrain farther than this from the "
                   "position (metres).", optional=True, minimum=0.0, advanced=True),
             Param("--report", "file_out", "PNG: skylines, automatic GCPs, heading scores.",
                   optional=True, ext=PNG),
             MEMORY,
             Param("--output", "file_out", "Camera file (camera.json).", ext=CAMERA_FILE))),
    Command("reorient", "Re-orient a time-lapse frame", "Camera",
            "The frame's own pan, tilt and roll against a calibrated reference frame of the "
            "same camera (position and lens kept). Fails rather than writing a wrong camera "
            "(fog, covered lens, another scene).",
            (Param(None, "raster", "The frame.", name="PHOTO"),
             Param("--reference", "files", "The reference frame and its calibrated "
                   "camera.json, in this order.", count=2),
             Param("--mask", "raster", "Image of the photo's size: features only where it is "
                   "not 0.", optional=True),
             Param("--dem", "raster", "DEM (optional): drop features on the sky, weight "
                   "distant terrain.", optional=True),
             Param("--dem-crs", "crs", "CRS of a DEM file that carries none.", optional=True),
             dem_nodata(),
             Param("--output", "file_out", "Camera file (camera.json).", ext=CAMERA_FILE))),
    Command("render", "Synthetic view (alignment check)", "Camera",
            "Render the DEM as the camera sees it (photo size, distortion, occlusion), "
            "optionally blended with the photo, draped with a raster, with GCP markers.",
            (camera(), *dem_params(),
             Param("--photo", "raster", "Blend the synthetic view with this photo.",
                   optional=True),
             Param("--blend", "number", "Weight of the synthetic view when blending with the "
                   "photo.", default=0.5, minimum=0.0, maximum=1.0),
             Param("--drape", "raster", "Drape this georeferenced raster (ortho, scanned map) "
                   "on the terrain.", optional=True),
             Param("--drape-labels", "raster", "Instead, write the classes of this classified "
                   "map raster as a label image in photo geometry (0 = no ground or class).",
                   optional=True),
             Param("--gcps", "file", "Mark these GCPs: observed pixel (ring) and projected "
                   "world position (cross).", optional=True, ext=GCP_FILE),
             Param("--columns", "string", "GCP column mapping, e.g. name=id,x_img=u.",
                   optional=True),
             Param("--no-edges", "bool", "Do not draw silhouettes and skyline.",
                   default=False),
             Param("--output", "file_out", "The view (PNG, JPEG or TIFF).",
                   ext="PNG image (*.png);;JPEG image (*.jpg *.jpeg);;TIFF (*.tif *.tiff)"))),
    Command("lut", "Pixel to world lookup table", "Photo geometry",
            "Per-pixel world X, Y, Z of the photo (float64, NaN where a pixel sees no "
            "terrain), in photo geometry.",
            (camera(), *dem_params(),
             Param("--output", "file_out", "LUT file (.tif or .npz).",
                   ext="GeoTIFF (*.tif *.tiff);;NumPy (*.npz)"),
             MEMORY)),
    Command("ortho", "Orthophoto", "Map products",
            "Orthophoto of the photo on the DEM, only where the camera saw it (alpha 0 = "
            "not seen), in the DEM's CRS, aligned to its grid.",
            (Param(None, "raster", "The photo.", name="PHOTO"), camera(), *dem_params(),
             Param("--output", "raster_out", "Orthophoto (GeoTIFF)."),
             Param("--res", "number", "Cell size in metres (default: the DEM's).",
                   optional=True, minimum=0.0),
             Param("--bounds", "extent", "Extent (default: the part of the DEM the camera "
                   "sees).", optional=True),
             Param("--resampling", "enum", "Photo sampling (default: bilinear; nearest for a "
                   "palette label image); area averages the photo over each cell's "
                   "footprint.", choices=("nearest", "bilinear", "area"), optional=True),
             Param("--quality", "raster_out", "Quality bands: distance (m), incidence angle "
                   "(deg), ground size of a photo pixel (m).", optional=True,
                   style="ortho_quality.qml"),
             Param("--cog", "bool", "Write a Cloud Optimized GeoTIFF.", default=False,
                   advanced=True),
             MEMORY)),
    Command("viewshed", "Viewshed", "Map products",
            "The DEM cells the camera sees inside its frame: 1 = seen, 0 = not seen, "
            "255 = no DEM. Other cameras: the cells all of them see.",
            (camera(), *dem_params(),
             Param("--output", "raster_out", "Viewshed (uint8 GeoTIFF).",
                   style="viewshed.qml"),
             Param("--intersect", "files", "Other cameras: keep the cells seen by all.",
                   optional=True))),
    Command("monoplot", "Monoplot (photo vectors to map)", "Vectors",
            "Points, lines and polygons drawn on the photo (pixel coordinates) mapped onto "
            "the DEM, in its CRS with true heights as Z.",
            (camera(), Param(None, "layer", "Vectors drawn on the photo (pixels), or a label "
                             "image of the photo's size.", name="VECTORS"), *dem_params(),
             Param("--output", "vector_out", "Georeferenced 3D vectors."),
             QGIS_Y,
             Param("--depth-jump", "number", "Relative depth step between neighbouring "
                   "pixels that counts as an edge.", default=0.05, minimum=0.0,
                   advanced=True),
             Param("--sigma", "bool", "Add each feature's expected 1-sigma ground error "
                   "(fields sigma_h_med_m, sigma_h_max_m).", default=False),
             Param("--pixel-sigma", "number", "Pointing precision of the drawing (pixels), "
                   "for the sigma fields.", default=1.0, minimum=0.0, advanced=True),
             Param("--dem-sigma", "number", "Vertical DEM error (metres), for the sigma "
                   "fields.", default=0.0, minimum=0.0, advanced=True),
             Param("--classes", "file", "Label image: CSV table value,name[,colour].",
                   optional=True, ext="CSV (*.csv)"),
             Param("--nodata", "string", "Label image: the unlabelled value (default 0 / "
                   "black), a colour #rrggbb for RGB images.", optional=True),
             Param("--res", "number", "Label image: cell size (m) of the map grid the "
                   "classes are vectorised on (default: the DEM's).", optional=True,
                   minimum=0.0))),
    Command("project", "Project map vectors into the photo", "Vectors",
            "World points, lines and polygons (2D: draped on the DEM; 3D: at their Z) "
            "projected into the photo, in pixel coordinates; hidden parts removed.",
            (camera(), Param(None, "vector", "Map vectors.", name="VECTORS"), *dem_params(),
             Param("--output", "vector_out", "Photo vectors (pixel coordinates, no CRS)."),
             Param("--qgis-y", "bool", "Write y = -row (QGIS's un-georeferenced form).",
                   default=False),
             Param("--overlay", "raster", "Also draw the result over this photo.",
                   optional=True),
             Param("--overlay-output", "file_out", "The overlay PNG (default: OUTPUT with "
                   ".png).", optional=True, ext=PNG),
             Param("--by", "field", "Colour the overlay by this field.", optional=True,
                   parent="VECTORS"))),
    Command("transfer", "Transfer vectors between photos", "Vectors",
            "Vectors drawn on photo A, monoplotted onto the DEM and projected into photo B "
            "(what B cannot see removed).",
            (camera("CAMERA_A", "Camera of photo A."), camera("CAMERA_B", "Camera of photo B."),
             Param(None, "vector", "Vectors drawn on photo A (pixels).", name="VECTORS"),
             *dem_params(),
             Param("--output", "vector_out", "Vectors in photo B (pixels)."),
             Param("--qgis-y", "bool", "Input and output use y = -row (QGIS).",
                   default=False))),
    Command("area", "Planimetric and surface areas", "Vectors",
            "Planimetric and surface area of each polygon, or of each class, optionally "
            "inside a viewshed, with percentages (CSV).",
            (Param(None, "layer", "Polygons (map coordinates), or a classified GeoTIFF (one "
                   "integer band).", name="VECTORS"),
             *dem_params(max_distance=False),
             Param("--mask", "raster", "Viewshed GeoTIFF (1 = seen): also give areas inside "
                   "it.", optional=True),
             Param("--by", "field", "Group (dissolve) polygons by this field.",
                   optional=True, parent="VECTORS"),
             Param("--output", "file_out", "Table (CSV).", ext="CSV (*.csv)"))),
    Command("error", "Ground uncertainty map", "Map products",
            "Per-pixel 1-sigma ground position uncertainty (metres) from the calibration "
            "covariance, the pointing precision and the DEM error; band 1 = sigma_h.",
            (camera(), *dem_params(),
             Param("--output", "raster_out", "Error map (float32 GeoTIFF).",
                   style="error.qml"),
             Param("--ortho-grid", "bool", "Write the map on the DEM grid (in the DEM's CRS) "
                   "instead of in photo geometry.", default=True),
             Param("--components", "enums", "Add per-source bands.", optional=True,
                   choices=("camera", "pixel", "dem")),
             Param("--pixel-sigma", "number", "Pointing precision of a point drawn on the "
                   "photo (pixels, 1 sigma).", default=1.0, minimum=0.0),
             Param("--dem-sigma", "number", "Vertical error of the DEM (metres, 1 sigma).",
                   default=0.5, minimum=0.0),
             Param("--stride", "int", "Propagate at every STRIDE-th pixel and interpolate "
                   "the rest.", default=4, minimum=1, advanced=True),
             Param("--method", "enum", "linear (fast), sampled (Monte Carlo of the exact "
                   "intersection) or auto.", choices=("linear", "sampled", "auto"),
                   default="linear"),
             Param("--draws", "int", "Monte Carlo draws of the sampled method.", default=200,
                   minimum=2, advanced=True),
             Param("--check", "bool", "Add the band linear_ok (1 where the linear sigma "
                   "passed the exact +-1 sigma check).", default=True, off_cli="--no-check",
                   advanced=True),
             Param("--preview", "file_out", "Also write a PNG colour map of sigma_h.",
                   optional=True, ext=PNG))),
)

#: short dialog labels where the help is too long for one
LABELS = {
    ("calibrate", "DEM"): "DEM (heights of GCPs without z; checks the camera's height)",
    ("calibrate", "COLUMNS"): "Column names of the GCP table (e.g. name=id,x_img=u,...)",
    ("calibrate", "FREE"): "Free parameters, comma separated (default: from the GCP count)",
    ("calibrate", "PRIOR"): "Priors: NAME VALUE SIGMA; NAME VALUE SIGMA; ...",
    ("register", "POSITION"): "Camera position X Y [Z] (without Z: HEIGHT_ABOVE_GROUND over "
                              "the DEM)",
    ("render", "DRAPE_LABELS"): "Classified map raster: write its classes as a label image",
    ("ortho", "RESAMPLING"): "Photo sampling (default: bilinear; nearest for a label image)",
    ("ortho", "QUALITY"): "Quality bands: distance, incidence angle, pixel ground size",
    ("monoplot", "SIGMA"): "Add each feature's 1-sigma ground error (sigma_h_med_m, ...)",
    ("monoplot", "NODATA"): "Label image: the unlabelled value (default 0 / black)",
    ("monoplot", "RES"): "Label image: cell size of the map grid (m; default: the DEM's)",
}


def label(command: Command, p: Param) -> str:
    """The parameter's label in the algorithm dialog."""
    return LABELS.get((command.name, p.name)) or p.help.rstrip(".")


#: flags every algorithm passes and that are not parameters: outputs are replaced (the
#: Processing dialog has already asked), progress and notices reach the log
ALWAYS = ("--overwrite",)
#: CLI options that are deliberately not offered as parameters
NOT_PARAMETERS = ("--overwrite", "--verbose", "--quiet", "--help")

BY_NAME = {c.name: c for c in COMMANDS}


def command_line(cmd: Command, values: dict) -> list[str]:
    """The glmono argument list (without the executable) for ``values``.

    values : parameter name → a Python value already resolved by the algorithm: a path
    (str) for file/layer/output kinds, a CRS string, (left, bottom, right, top) for an
    extent, a number, a bool, the choice string for an enum, a list of choices for
    ``enums``, a list of paths for ``files``, a string for ``numbers`` / ``triples`` /
    ``string`` / ``field``. Missing or None values are left out (the CLI default).
    Raises ValueError with a one-line message naming the parameter for bad text values.
    """
    positional, options = [], []
    for p in cmd.params:
        v = values.get(p.name)
        if p.cli is None:
            if v is None or v == "":
                raise ValueError(f"{p.name}: required")
            positional.append(str(v))
            continue
        options += _option(p, v)
    return [cmd.name, *positional, *options, *ALWAYS]


def _option(p: Param, v) -> list[str]:
    if v is None or (isinstance(v, (str, list, tuple)) and len(v) == 0):
        if p.kind == "bool" or p.optional or p.default is not None:
            return []
        raise ValueError(f"{p.name}: required")
    if p.kind == "bool":
        return [p.cli] if v else [p.off_cli] if p.off_cli else []
    if p.kind == "extent":
        return [p.cli, *(_num(x) for x in v)]
    if p.kind == "files":
        if p.count:
            if len(v) != p.count:
                raise ValueError(f"{p.name}: expected {p.count} files, got {len(v)}")
            return [p.cli, *map(str, v)]
        return [s for path in v for s in (p.cli, str(path))]
    if p.kind == "enums":
        return [p.cli, ",".join(v)]
    if p.kind == "numbers":
        nums = parse_numbers(v, p.count, p.name)
        return [p.cli, *(_num(x) for x in nums)]
    if p.kind == "triples":
        out = []
        for name, value, sigma in parse_triples(v, p.name):
            out += [p.cli, name, _num(value), _num(sigma)]
        return out
    if p.kind in ("number", "int"):
        return [p.cli, _num(v) if p.kind == "number" else str(int(v))]
    return [p.cli, str(v)]


def _num(x) -> str:
    """A number as the CLI reads it: shortest round-trip form, integral values without
    '.0' (so integer options such as --image-size parse)."""
    text = repr(float(x))
    return text[:-2] if text.endswith(".0") else text


def parse_numbers(text, count, name: str) -> list[float]:
    """``"1 2 3"`` or ``"1, 2, 3"`` → floats; ValueError unless there are ``count`` (an
    int, or a (min, max) range)."""
    lo, hi = count if isinstance(count, tuple) else (count, count)
    want = f"{lo}" if lo == hi else f"{lo} to {hi}"
    parts = str(text).replace(",", " ").split()
    try:
        nums = [float(s) for s in parts]
    except ValueError:
        raise ValueError(f"{name}: expected {want} numbers, got {text!r}") from None
    if not lo <= len(nums) <= hi:
        raise ValueError(f"{name}: expected {want} numbers, got {text!r}")
    return nums


def parse_triples(text, name: str) -> list[tuple[str, float, float]]:
    """``"f 1480 50; k1 0 0.1"`` → [("f", 1480.0, 50.0), ("k1", 0.0, 0.1)]."""
    out = []
    for group in str(text).split(";"):
        if not group.strip():
            continue
        parts = group.replace(",", " ").split()
        try:
            if len(parts) != 3:
                raise ValueError
            out.append((parts[0], float(parts[1]), float(parts[2])))
        except ValueError:
            raise ValueError(f"{name}: expected NAME VALUE SIGMA groups separated by ';', "
                             f"got {group.strip()!r}") from None
    return out
