"""The project's GCP table as the user edits it: rows of gcps.csv, checked, numbered,
imported and saved (a mixin of glmono.server.project.Project)."""

from __future__ import annotations

import csv
import logging
import math
from pathlib import Path

import numpy as np

from ..errors import GcpError, InputError
from .folder import GCP_FILE, write_text_atomic

log = logging.getLogger("glmono")


class GcpTable:
    """GCP editing of a :class:`glmono.server.project.Project`."""

    # ------------------------------------------------------------------ GCPs
    def _load_gcps(self) -> list[dict]:
        from ..gcps import read_gcps

        f = self.folder / GCP_FILE
        if not f.exists():
            return []
        return self.gcps_from_table(read_gcps(f))

    @staticmethod
    def gcps_from_table(table) -> list[dict]:
        rows = []
        for i in range(len(table)):
            z = float(table.xyz[i, 2])
            rows.append({"id": str(table.ids[i]), "u": float(table.uv[i, 0]),
                         "v": float(table.uv[i, 1]), "x": float(table.xyz[i, 0]),
                         "y": float(table.xyz[i, 1]), "z": z if math.isfinite(z) else None,
                         "use": bool(table.use[i]), "sigma_px": float(table.sigma_px[i]),
                         "patch_px": float(table.patches[i])})
        return rows

    def gcp_table(self, rows=None):
        from ..gcps import GcpTable

        rows = self.gcps if rows is None else rows
        return GcpTable.from_arrays(
            [[r["u"], r["v"]] for r in rows],
            [[r["x"], r["y"], np.nan if r.get("z") is None else r["z"]] for r in rows],
            ids=[r["id"] for r in rows], use=[r["use"] for r in rows],
            sigma_px=[r.get("sigma_px", 1.0) for r in rows], source="GCPs",
            patch_px=[r.get("patch_px") or 0.0 for r in rows])

    def gcp_csv(self, rows=None) -> str:
        import io

        rows = self.gcps if rows is None else rows
        sigma = any(abs(r.get("sigma_px", 1.0) - 1.0) > 1e-12 for r in rows)
        # the side of a relief match's patch (glmono register's automatic GCPs)
        patch = any(r.get("patch_px") for r in rows)
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["id", "u", "v", "x", "y", "z", "use"] + (["sigma_px"] if sigma else [])
                   + (["patch_px"] if patch else []))
        for r in rows:
            w.writerow([r["id"], f"{r['u']:.3f}", f"{r['v']:.3f}", f"{r['x']:.3f}",
                        f"{r['y']:.3f}", "" if r["z"] is None else f"{r['z']:.3f}",
                        int(bool(r["use"]))]
                       + ([f"{r.get('sigma_px', 1.0):g}"] if sigma else [])
                       + ([f"{r.get('patch_px') or 0.0:g}"] if patch else []))
        return buf.getvalue()

    def save_gcps(self) -> None:
        write_text_atomic(self.folder / GCP_FILE, self.gcp_csv())

    def _check_gcp(self, row: dict, others: list[dict]) -> dict:
        from ..gcps import check_in_frame

        for k in ("u", "v", "x", "y"):
            try:
                row[k] = float(row[k])
            except (KeyError, TypeError, ValueError):
                raise GcpError(f"GCP {row.get('id', '?')}: {k} must be a number") from None
            if not math.isfinite(row[k]):
                raise GcpError(f"GCP {row.get('id', '?')}: {k} must be finite")
        row["id"] = str(row.get("id") or "").strip()
        if not row["id"]:
            raise GcpError("a GCP needs a name")
        if any(o["id"] == row["id"] for o in others):
            raise GcpError(f"GCP name {row['id']!r} is already used")
        row["use"] = bool(row.get("use", True))
        row["sigma_px"] = float(row.get("sigma_px") or 1.0)
        row["patch_px"] = float(row.get("patch_px") or 0.0)
        table = self.gcp_table([row])
        if self.photo_path is not None:
            check_in_frame(table, self.photo_size)
        if row.get("z") is None:
            row["z"] = self.height_at(row["x"], row["y"]) if self.dem_path else None
            if row["z"] is None:
                raise GcpError(f"GCP {row['id']}: ({row['x']:.2f}, {row['y']:.2f}) is off "
                               "the DEM (or in a hole): no height for it")
        else:
            row["z"] = float(row["z"])
        return row

    def next_gcp_id(self) -> str:
        used = {r["id"] for r in self.gcps}
        i = len(self.gcps) + 1
        while f"p{i}" in used:
            i += 1
        return f"p{i}"

    def add_gcp(self, row: dict) -> dict:
        with self.lock:
            row = dict(row)
            if not row.get("id"):
                row["id"] = self.next_gcp_id()
            row = self._check_gcp(row, self.gcps)
            self.gcps.append(row)
            self.save_gcps()
            return row

    def update_gcp(self, gid: str, changes: dict) -> dict:
        with self.lock:
            idx = self._gcp_index(gid)
            row = dict(self.gcps[idx])
            moved_xy = any(k in changes and changes[k] != row[k] for k in ("x", "y"))
            moved_uv = any(k in changes and changes[k] != row[k] for k in ("u", "v"))
            row.update({k: v for k, v in changes.items()
                        if k in ("id", "u", "v", "x", "y", "z", "use", "sigma_px")})
            if moved_uv or moved_xy:
                row["patch_px"] = 0.0  # placed by hand: a point, no longer a relief match
            if moved_xy and "z" not in changes:
                row["z"] = None  # moved on the map: height from the DEM again
            row = self._check_gcp(row, self.gcps[:idx] + self.gcps[idx + 1:])
            self.gcps[idx] = row
            self.save_gcps()
            return row

    def delete_gcp(self, gid: str) -> None:
        with self.lock:
            del self.gcps[self._gcp_index(gid)]
            self.save_gcps()

    def _gcp_index(self, gid: str) -> int:
        for i, r in enumerate(self.gcps):
            if r["id"] == gid:
                return i
        raise InputError(f"no GCP named {gid!r}")

    def import_gcps(self, path: Path, replace: bool = True) -> int:
        from ..gcps import fill_heights, read_gcps

        table = read_gcps(path)
        if self.dem_path is not None:
            table = fill_heights(table, self.terrain())
        rows = self.gcps_from_table(table)
        with self.lock:
            base = [] if replace else list(self.gcps)
            new = []
            for r in rows:
                new.append(self._check_gcp(r, base + new))
            self.gcps = base + new
            self.save_gcps()
        return len(rows)
