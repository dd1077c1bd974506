"""glmono register and calibrate on the real Finse webcam degraded like an old photo.

Builds, from ../shared/data/finse (never copied into the repository), in OUTDIR
(default /tmp/probe):

* photos: grey; sepia (grey, contrast 0.55, brown cast, grain sigma 6 grey levels,
  JPEG 75); a cream frame 4 % of the width around the photo with a dark caption strip
  and text under it (``cv2.putText``); downscaled to 1000 px wide (INTER_AREA); and the
  combination sepia + frame + caption + downscaled ("photochrom"), also with two people
  in the foreground rising above the skyline, and as a 3000 px wide scan (INTER_CUBIC);
  a trimmed print (the left 28 % and the top 10 % cut off: the principal point far from
  the picture's centre) and aerial haze (visibility 6 km, through the lookup of the
  camera calibrated from the 45 GCPs), each alone and as a photochrom;
* DEMs: the 4 m DSM averaged (rasterio ``Resampling.average``) to 10 m and 25 m cells;

and runs ``glmono register`` on each case (the measured position, sigma 2 m, unless the
case says otherwise: Z left out, so the camera stands ``--height-above-ground`` 1.7 m
over the DSM, which has the roof the webcam is on; or the default sigma 10 m). Per case:
registered or the refusal's line, the RMS / median / max pixel distance of the 45
surveyed GCPs (which register never sees) from where the registered camera projects
them (their pixel coordinates carried through the frame offset and the scale, those
left in the frame; the RMS
also in the original photo's pixels, ``rms_full``), the ambiguity, the number of
automatic GCPs, the camera position, the wall time. ``--calibrate`` also runs
``glmono calibrate`` on the GCPs (the 42 use=1 fitted, 3 check points; default settings,
no initial values) with each DEM, and with --robust on the 4 m DSM: fit RMSE,
leave-one-out RMSE, whether every fold returned a camera, the outliers; ``--peer`` the
plain scipy pinhole + k1, k2 fit (tests/peer_calibration.py, principal point at the
centre) leave-one-out on the same 42 points.

    python benchmarks/bench_register_degraded.py [--cases original sepia ...] [-j 2]
        [--calibrate] [--peer] [--outdir /tmp/probe]
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FINSE = ROOT / ".." / "shared" / "data" / "finse"
PHOTO = FINSE / "2019-05-24_12-00_ori.jpg"
DSM = FINSE / "time_lapse_finse_DSM_midfilled.tif"
GCPS = FINSE / "GCPs_pointagev4.csv"
POSITION = (419169.2, 6718421.3, 1212.47)
COLUMNS = "name=id,x_img=u,y_img=v,x_world=x,y_world=y,z_world=z,lstsq_IO=use"
GLMONO = str(Path(sys.executable).with_name("glmono"))


@dataclass(frozen=True)
class Case:
    """One register run: the photo variant, the DEM cell size (m), the position options."""

    name: str
    photo: str = "original"
    dem: int = 4
    z: bool = True
    sigma: float | None = 2.0   # None: the command's default (10 m)


CASES = [
    Case("original"),
    Case("grey", "grey"),
    Case("sepia", "sepia"),
    Case("frame+caption", "frame"),
    Case("1000px", "small"),
    Case("photochrom", "photochrom"),
    Case("dem10", dem=10),
    Case("dem25", dem=25),
    Case("no-z", z=False),
    Case("sigma10", sigma=None),
    Case("photochrom+dem25", "photochrom", dem=25),
    Case("photochrom+dem25+no-z+sigma10", "photochrom", dem=25, z=False, sigma=None),
    Case("photochrom+people", "photochrom_people"),
    Case("photochrom 3000px", "photochrom_large"),
    Case("haze", "haze"),
    Case("haze+photochrom", "haze_photochrom"),
    Case("crop", "crop"),
    Case("crop+photochrom", "crop_photochrom"),
]


# --- photo variants: each returns the image and the GCP pixel map (scale, offset) ----

def _grey(rgb):
    g = rgb.astype(float) @ [0.299, 0.587, 0.114]
    return np.repeat(g[..., None], 3, axis=2).clip(0, 255).astype(np.uint8)


def _sepia(rgb, rng):
    """Grey, contrast 0.55 about mid-grey, a brown cast, grain (6 grey levels)."""
    g = rgb.astype(float) @ [0.299, 0.587, 0.114]
    g = 128.0 + 0.55 * (g - 128.0) + rng.normal(0.0, 6.0, g.shape)
    cast = np.array([1.07, 0.95, 0.78])
    return (g[..., None] * cast + np.array([12.0, 6.0, 0.0])).clip(0, 255).astype(np.uint8)


def _jpeg(rgb, quality):
    import cv2

    ok, buf = cv2.imencode(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1].copy()


def _frame(rgb, border_frac=0.04, caption_frac=0.07):
    """A cream border around the photo, a dark caption strip with text under it.
    Returns the print and the photo's (column, row) offset in it."""
    import cv2

    H, W = rgb.shape[:2]
    b = int(round(border_frac * W))
    strip = int(round(caption_frac * H))
    out = np.empty((H + 2 * b + strip, W + 2 * b, 3), np.uint8)
    out[:] = (236, 228, 206)
    out[b:b + H, b:b + W] = rgb
    y0 = b + H + b // 3
    out[y0:y0 + strip, b:b + W] = (40, 32, 26)
    scale = strip / 45.0
    cv2.putText(out, "Finse. Hardangerjokulen from the station  No. 1919", (b + strip // 2,
                y0 + int(strip * 0.7)), cv2.FONT_HERSHEY_TRIPLEX, scale, (225, 215, 190),
                max(1, int(round(scale * 1.5))), cv2.LINE_AA)
    return out[:y0 + strip + b // 2], (b, b)


def _haze(rgb, visibility_m=6000.0, colour=(206, 212, 220)):
    """Aerial haze: each terrain pixel blended towards ``colour`` by 1 - exp(-3 d / V),
    d its distance (m) through the exact lookup of the camera that glmono calibrate
    fits to the 45 GCPs, V the meteorological visibility (5 % contrast left at V: the
    far range at 5-8 km keeps 5-15 % of its contrast, the near ground ~90 %); the sky
    as it is."""
    from glmono.dem import load_dem
    from glmono.lookup import compute_lut
    from glmono.workflow import calibrate_from_files

    cam = calibrate_from_files(GCPS, size=(1920, 1080), columns=COLUMNS, loo=False,
                               ground_checks=False).result.camera
    depth = compute_lut(cam, load_dem(DSM, dem_crs="EPSG:32632")).data[..., 3]
    a = np.where(np.isfinite(depth), 1.0 - np.exp(-3.0 * np.nan_to_num(depth) /
                                                  visibility_m), 0.0)[..., None]
    return (rgb * (1.0 - a) + np.array(colour, float) * a).round().astype(np.uint8)


def _crop(rgb, left=0.28, top=0.10):
    """A trimmed print: the left ``left`` and the top ``top`` of the frame cut off, so
    the lens's principal point lies far from the picture's centre (here 269 px left
    and 54 px above it). Returns the crop and the (column, row) offset of its corner."""
    H, W = rgb.shape[:2]
    x0, y0 = int(round(left * W)), int(round(top * H))
    return rgb[y0:, x0:].copy(), (x0, y0)


def _small(rgb, width=1000):
    import cv2

    s = width / rgb.shape[1]
    size = (width, int(round(rgb.shape[0] * s)))
    how = cv2.INTER_AREA if s < 1 else cv2.INTER_CUBIC
    return cv2.resize(rgb, size, interpolation=how), s


def _with_people(rgb):
    """Two people in the foreground whose heads and shoulders rise above the skyline
    (tests/register_scenes.add_people_against_the_sky over the photo's own detected
    skyline, at 30 and 36 % of the width)."""
    sys.path.insert(0, str(ROOT / "tests"))
    from register_scenes import add_people_against_the_sky

    from glmono.print_mask import detect_print_mask
    from glmono.skyline import detect_skyline

    out = rgb.copy()
    add_people_against_the_sky(out, detect_skyline(rgb, detect_print_mask(rgb).mask).points())
    return out


def make_photo(kind: str, rgb: np.ndarray):
    """(image, scale, offset): GCP pixel (u, v) -> (u, v) * scale + offset.

    Pixel centres: a frame shifts them by its width; a resize by s maps the centre
    u to (u + 0.5) s - 0.5."""
    rng = np.random.default_rng(16)
    scale, off = 1.0, np.zeros(2)
    if kind == "original":
        return rgb, scale, off
    if kind == "grey":
        return _grey(rgb), scale, off
    width = 1000
    if kind in ("haze", "haze_photochrom"):
        rgb = _haze(rgb)
        if kind == "haze":
            return rgb, scale, off
        kind = "photochrom"
    if kind in ("crop", "crop_photochrom"):
        rgb, (x0, y0) = _crop(rgb)
        off = np.array([-x0, -y0], float)
        if kind == "crop":
            return rgb, scale, off
        kind = "photochrom"
    if kind == "photochrom_people":
        rgb, kind = _with_people(rgb), "photochrom"
    if kind == "photochrom_large":  # a high-resolution scan of the print
        kind, width = "photochrom", 3000
    img = _jpeg(_sepia(rgb, rng), 75) if kind in ("sepia", "photochrom") else rgb
    if kind in ("frame", "photochrom"):
        img, (bx, by) = _frame(img)
        off = off + np.array([bx, by], float)
    if kind in ("small", "photochrom"):
        img, s = _small(img, width)
        scale, off = s, (off + 0.5) * s - 0.5
    if kind == "photochrom":
        img = _jpeg(img, 75)
    return img, scale, off


def make_dem(cell: int, outdir: Path) -> Path:
    """The DSM averaged to ``cell`` m cells (its nodata tag honoured), EPSG:32632."""
    if cell == 4:
        return DSM
    import rasterio
    from rasterio.warp import Resampling, reproject

    out = outdir / f"dsm_{cell}m.tif"
    if out.exists():
        return out
    with rasterio.open(DSM) as src:
        data = src.read(1)
        l, b, r, t = src.bounds
        w, h = int((r - l) // cell), int((t - b) // cell)
        transform = rasterio.transform.from_origin(l, t, cell, cell)
        dst = np.full((h, w), -9999.0)
        reproject(data, dst, src_transform=src.transform, src_crs="EPSG:32632",
                  dst_transform=transform, dst_crs="EPSG:32632", src_nodata=src.nodata,
                  dst_nodata=-9999.0, resampling=Resampling.average)
    prof = dict(driver="GTiff", width=w, height=h, count=1, dtype="float64",
                crs="EPSG:32632", transform=transform, nodata=-9999.0)
    with rasterio.open(out, "w", **prof) as dst_f:
        dst_f.write(dst, 1)
    return out


def _gcps():
    from glmono.gcps import read_gcps

    return read_gcps(GCPS, columns=COLUMNS)


def register_case(case: Case, photos: dict, outdir: Path) -> dict:
    from glmono.camera import Camera

    path, scale, off = photos[case.photo]
    out = outdir / f"{case.name}.json"
    pos = [str(v) for v in (POSITION if case.z else POSITION[:2])]
    cmd = [GLMONO, "register", str(path), "--dem", str(make_dem(case.dem, outdir)),
           "--position", *pos, "-o", str(out), "--overwrite", "-q"]
    if case.dem == 4:
        cmd += ["--dem-crs", "EPSG:32632"]
    if case.sigma is not None:
        cmd += ["--position-sigma", str(case.sigma)]
    t0 = time.perf_counter()
    run = subprocess.run(cmd, capture_output=True, text=True)
    row = {"case": case.name, "wall_s": time.perf_counter() - t0, "rc": run.returncode}
    if run.returncode != 0:
        row["refused"] = (run.stderr.strip().splitlines() or ["(no message)"])[-1]
        return row
    cam = Camera.load(out)
    g = _gcps()
    uv = g.uv * scale + off
    inside = np.all((uv >= -0.5) & (uv <= np.array(cam.image_size) - 0.5), axis=1)
    d = np.hypot(*(cam.project(g.xyz[inside]) - uv[inside]).T)  # the GCPs in the frame
    cal = cam.calibration or {}
    # also in the original photo's pixels (/ scale), to compare across sizes
    row.update(rms=float(np.sqrt(np.mean(d * d))), median=float(np.median(d)),
               rms_full=float(np.sqrt(np.mean(d * d))) / scale,
               max=float(d.max()), ambiguity=cal.get("ambiguity"),
               n_auto=len(cal.get("auto_gcps") or []), n_gcps=int(inside.sum()),
               mask=[b["kind"] for b in (cal.get("auto_mask") or {}).get("bands", [])],
               centre=[round(float(c), 2) for c in cam.center],
               scale=scale)
    return row


def calibrate_case(cell: int, outdir: Path, robust: bool = False) -> dict:
    """glmono calibrate on the 45 GCPs (default settings: the 42 use=1 fitted, 3 check
    points; the DEM, no initial values); ``robust``: with --robust."""
    out = outdir / f"calibrate_{cell}m{'_robust' if robust else ''}.json"
    cmd = [GLMONO, "calibrate", str(GCPS), "--photo", str(PHOTO), "--columns", COLUMNS,
           "--dem", str(make_dem(cell, outdir)), "-o", str(out), "--overwrite", "-q"]
    if cell == 4:
        cmd += ["--dem-crs", "EPSG:32632"]
    if robust:
        cmd.append("--robust")
    t0 = time.perf_counter()
    run = subprocess.run(cmd, capture_output=True, text=True)
    row = {"dem_m": cell, "robust": robust, "rc": run.returncode,
           "wall_s": time.perf_counter() - t0}
    if run.returncode != 0:
        row["refused"] = (run.stderr.strip().splitlines() or ["(no message)"])[-1]
        return row
    doc = json.loads(out.read_text())
    cal = doc.get("calibration", {})
    used = [g for g in cal["gcps"] if g["used"]]
    row.update({k: cal.get(k) for k in ("rmse_px", "loo_rmse_px", "check_rmse_px", "free")})
    row["loo_folds"] = f"{sum(g['loo_residual_px'] is not None for g in used)}/{len(used)}"
    row["outliers"] = [g["id"] for g in cal["gcps"] if g["outlier"]]
    row["terrain_prior"] = cal.get("terrain_prior")
    row["warnings"] = cal.get("warnings")
    return row


def peer_loo() -> dict:
    """The plain scipy pinhole + k1, k2 fit (principal point at the centre), LOO on the
    use=1 GCPs, started from glmono's own fit's pose (a favour to the peer)."""
    sys.path.insert(0, str(ROOT / "tests"))
    from peer_calibration import fit, leave_one_out, project

    from glmono.workflow import calibrate_from_files

    g = _gcps()
    keep = np.asarray(g.use, bool)
    cam = calibrate_from_files(GCPS, size=(1920, 1080), columns=COLUMNS, loo=False,
                               ground_checks=False).result.camera
    start = [*cam.center, cam.pan, cam.tilt, cam.roll, cam.f]
    uv, xyz = g.uv[keep], g.xyz[keep]
    p = fit(uv, xyz, (1920, 1080), start)
    fit_r = project(p, xyz.copy(), (1920, 1080)) - uv
    loo = leave_one_out(uv, xyz, (1920, 1080), start)
    return {"peer_fit_rmse": float(np.sqrt(np.mean(np.sum(fit_r ** 2, 1)))),
            "peer_loo_rmse": float(np.sqrt(np.mean(np.sum(loo ** 2, 1)))), "n": int(keep.sum())}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    names = [c.name for c in CASES]
    ap.add_argument("--cases", nargs="*", choices=names, default=names)
    ap.add_argument("--outdir", type=Path, default=Path("/tmp/probe"))
    ap.add_argument("-j", "--jobs", type=int, default=2)
    ap.add_argument("--calibrate", action="store_true")
    ap.add_argument("--peer", action="store_true")
    args = ap.parse_args(argv)
    if not PHOTO.exists():
        sys.exit(f"Finse data not found: {FINSE}")
    from PIL import Image

    args.outdir.mkdir(parents=True, exist_ok=True)
    print(f"{platform.node()} {platform.machine()}, {len(args.cases)} register cases")
    rgb = np.asarray(Image.open(PHOTO).convert("RGB"))
    cases = [c for c in CASES if c.name in args.cases]
    photos = {}
    for kind in sorted({c.photo for c in cases}):
        img, s, off = make_photo(kind, rgb)
        p = PHOTO if kind == "original" else args.outdir / f"{kind}.png"
        if kind != "original":
            Image.fromarray(img).save(p)
        photos[kind] = (p, s, off)
    for cell in sorted({c.dem for c in cases} | ({4, 10, 25} if args.calibrate else set())):
        make_dem(cell, args.outdir)
    with ThreadPoolExecutor(args.jobs) as pool:
        for row in pool.map(lambda c: register_case(c, photos, args.outdir), cases):
            print(json.dumps(row), flush=True)
        if args.calibrate:
            runs = [(c, False) for c in (4, 10, 25)] + [(4, True)]
            for row in pool.map(lambda c: calibrate_case(c[0], args.outdir, c[1]), runs):
                print(json.dumps(row), flush=True)
    if args.peer:
        print(json.dumps(peer_loo()), flush=True)


if __name__ == "__main__":
    main()
