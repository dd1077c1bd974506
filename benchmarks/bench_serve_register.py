"""Does the web app answer while Find camera runs? GL-thread latency during a registration.

A project of the synthetic scene of tests/register_scenes.py (its true camera as
camera.json, the land cover as a base layer to match with) starts Find camera as the
page does (:meth:`glmono.server.project.Project.start_register`: a job on a thread of its
own); meanwhile a live-monoplotting request (a photo point mapped to the map, which runs
on the project's GL thread at every call) is timed every 0.1 s until the job ends.
With ``--gl-thread`` the same registration runs on the project's GL thread instead (as
before the job existed), for comparison. Prints the job's time and the latencies
(median, max).

    python benchmarks/bench_serve_register.py --size 640 480 [--gl-thread]
"""

from __future__ import annotations

import argparse
import platform
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from register_scenes import make_register_scene  # noqa: E402

from glmono.gl.context import renderer_name  # noqa: E402
from glmono.server.project import Project  # noqa: E402
from glmono.workflow import register_from_files  # noqa: E402

POINT = {"type": "Point", "coordinates": [320.0, 400.0]}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, nargs=2, default=(640, 480), metavar=("W", "H"))
    ap.add_argument("--gl-thread", action="store_true",
                    help="run the registration on the project's GL thread (as before)")
    args = ap.parse_args(argv)
    print(f"{platform.node()} · {renderer_name()} · photo {args.size[0]}x{args.size[1]}")
    with tempfile.TemporaryDirectory() as tmp:
        sc = make_register_scene(Path(tmp) / "scene", image_size=tuple(args.size))
        folder = Path(tmp) / "project"
        folder.mkdir()
        for name in ("dem.tif", "photo.png", "landcover.tif"):
            shutil.copy(sc.folder / name, folder / name)
        sc.truth.save(folder / "camera.json")
        project = Project(folder)
        try:
            project.add_base_layer(folder / "landcover.tif")
            project.counterpart_json("photo", POINT)  # the work LUT, once
            x, y, z = sc.truth.position
            if args.gl_thread:
                done = threading.Event()

                def run():
                    project.gl(register_from_files, sc.photo, sc.dem, position=[x, y, z],
                               fov=(30, 90), ortho=sc.folder / "landcover.tif")
                    done.set()

                threading.Thread(target=run, daemon=True).start()
                time.sleep(0.5)  # the registration has the GL thread

                def running():
                    return not done.is_set()
            else:
                project.start_register(x, y, z, fov=(30, 90), ortho="landcover")

                def running():
                    return project.register_status()["state"] == "running"
            t0 = time.monotonic()
            waits = []
            while running():
                t = time.monotonic()
                project.counterpart_json("photo", POINT)
                waits.append(time.monotonic() - t)
                time.sleep(0.1)
            total = time.monotonic() - t0
        finally:
            project.close()
    w = np.array(waits)
    where = "GL thread" if args.gl_thread else "job"
    print(f"{where}: registration {total:.1f} s; {len(w)} monoplot requests meanwhile, "
          f"latency median {np.median(w):.3f} s, max {w.max():.2f} s")


if __name__ == "__main__":
    main()
