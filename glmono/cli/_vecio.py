"""Helpers shared by the vector commands (monoplot, project, transfer, area)."""

from __future__ import annotations

import logging

from ..errors import InputError

log = logging.getLogger("glmono")


def check_output_path(path, overwrite):
    import os

    from ..io import check_output
    from ..vectorio import VECTOR_EXTENSIONS

    if os.path.splitext(str(path))[1].lower() not in VECTOR_EXTENSIONS:
        raise InputError(f"{path}: vector output must end in "
                         f"{', '.join(sorted(VECTOR_EXTENSIONS))}")
    check_output(path, overwrite)


def report(result, what, n):
    if result.lines_split:
        log.warning("%d line(s) were split into %d pieces (no terrain under part of them, "
                    "or a depth edge / occlusion)", result.lines_split, result.pieces)
    if result.empty:
        log.warning("%d of %d feature(s) %s and were left out", len(result.empty), n, what)
