"""A camera on a summit under a coarse DEM's surface (issue 23), before and after the
clearance.

    .venv/bin/python examples/summit/run.py [OUTPUT_FOLDER]

Builds a synthetic 25 m DEM of a sharp summit (3000 m, valleys at ~2000 m, mountains
~2 km out) and a camera 8 m under the summit cell's surface looking out over the
valleys: what a photochrom taken from a summit and a 25 m national DEM give. Then runs
``glmono lut`` and ``glmono render`` twice, with ``--clearance 0`` (the camera blind:
every ray meets the inside of the hill) and with the default clearance derived from the
DEM, and puts the two renders side by side in OUTPUT_FOLDER/summit_clearance.png
(the picture in glmono's README). OUTPUT_FOLDER defaults to ./summit-out.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

CELL = 25.0
N = 200
X0, Y0 = 419000.0, 6719000.0


def summit_dem(path: Path) -> tuple[float, float]:
    """Write the DEM GeoTIFF; returns the summit cell's centre (x, y)."""
    import rasterio
    from rasterio.transform import from_origin

    sx, sy = X0 + (N // 2 + 0.5) * CELL, Y0 - (N // 2 + 0.5) * CELL
    xs = X0 + (np.arange(N) + 0.5) * CELL
    ys = Y0 - (np.arange(N) + 0.5) * CELL
    dx, dy = np.meshgrid(xs - sx, ys - sy)
    r = np.hypot(dx, dy)
    z = (2000 + 1000 * np.exp(-r / 600) + 700 * np.exp(-((r - 2000) / 400) ** 2)
         + 40 * np.sin(dx / 300) * np.sin(dy / 370) + 15 * np.sin(dx / 90 + dy / 130))
    with rasterio.open(path, "w", driver="GTiff", width=N, height=N, count=1,
                       dtype="float64", crs="EPSG:32632",
                       transform=from_origin(X0, Y0, CELL, CELL)) as dst:
        dst.write(z, 1)
    return sx, sy


def main(out: Path) -> None:
    from PIL import Image, ImageDraw

    from glmono.camera import Camera
    from glmono.cli.demo import run_cli

    out.mkdir(parents=True, exist_ok=True)
    dem = out / "summit.tif"
    sx, sy = summit_dem(dem)
    cam = Camera(image_size=(640, 400), position=(sx, sy, 2992.0), pan=60.0, tilt=-20.0,
                 roll=1.0, f=450.0, k1=-0.08, crs="EPSG:32632")
    cam.save(out / "camera.json")
    panels = []
    for name, extra in (("blind", ["--clearance", "0"]), ("clearance", [])):
        print(f"glmono lut camera.json --dem summit.tif {' '.join(extra)}", flush=True)
        run_cli(["lut", out / "camera.json", "--dem", dem, *extra, "-o",
                 out / f"lut_{name}.tif", "--overwrite"])
        print(f"glmono render camera.json --dem summit.tif {' '.join(extra)}", flush=True)
        run_cli(["render", out / "camera.json", "--dem", dem, *extra, "-o",
                 out / f"render_{name}.png", "--overwrite"])
        panels.append(Image.open(out / f"render_{name}.png").convert("RGB"))
    W, H = cam.image_size
    both = Image.new("RGB", (2 * W + 10, H + 28), "white")
    draw = ImageDraw.Draw(both)
    for i, (panel, label) in enumerate(zip(panels, (
            "--clearance 0: the camera sees the inside of its hill",
            "default clearance (12.5 m, from the DEM): the valleys"), strict=True)):
        both.paste(panel, (i * (W + 10), 28))
        draw.text((i * (W + 10) + 4, 8), label, fill="black")
    both.save(out / "summit_clearance.png")
    print("wrote", out / "summit_clearance.png")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("summit-out"))
