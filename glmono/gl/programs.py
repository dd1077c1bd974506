"""Loads GLSL programs from ``shaders/`` (shipped in the wheel as ``glmono.shaders``).

One file per program; stages are split with ``#if defined VERTEX_SHADER`` /
``FRAGMENT_SHADER`` / ``COMPUTE_SHADER`` blocks (moderngl-window's convention). A line
``#include "name.glsl"`` pastes a shared file (the camera model) once.
"""

from __future__ import annotations

import functools
import re
from importlib import resources

from ..errors import RenderError

_INCLUDE = re.compile(r'^\s*#include\s+"([^"]+)"\s*$', re.M)
VERSION = "#version 450 core\n"


@functools.cache
def shader_source(name: str) -> str:
    """The text of ``shaders/<name>`` with its #include lines resolved."""
    try:
        text = resources.files("glmono.shaders").joinpath(name).read_text()
    except (FileNotFoundError, ModuleNotFoundError) as exc:
        raise RenderError(f"shader {name} not found in the glmono installation ({exc})") \
            from None
    return _INCLUDE.sub(lambda m: shader_source(m.group(1)), text)


def _stage(source: str, define: str, defines: dict | None = None) -> str:
    extra = "".join(f"#define {k} {v}\n" for k, v in (defines or {}).items())
    return f"{VERSION}#define {define}\n{extra}#line 1\n{source}"


def _cached(ctx, key, make):
    """The program ``key`` of this context, compiled once by make(): programs live as long
    as their context (llvmpipe compiles a program's machine code at its first use, ~0.1 s
    for the larger ones, so every pass reuses them). Users set every uniform they read
    before each use and never release a program."""
    if not isinstance(ctx.extra, dict):
        ctx.extra = {}
    cache = ctx.extra.setdefault("glmono_programs", {})
    if key not in cache:
        cache[key] = make()
    return cache[key]


def build_program(ctx, name: str, defines: dict | None = None):
    """The vertex+fragment program of one file (compiled once per context, see _cached).

    defines : compile-time constants ({"NAME": value} → ``#define NAME value``), for
    variants: llvmpipe runs every side of a run-time branch, so choices that are fixed for
    a whole pass are better made when compiling.
    """
    def make():
        src = shader_source(name)
        try:
            return ctx.program(vertex_shader=_stage(src, "VERTEX_SHADER", defines),
                               fragment_shader=_stage(src, "FRAGMENT_SHADER", defines))
        except Exception as exc:
            raise RenderError(f"shader {name} failed to compile: {exc}") from None

    return _cached(ctx, (name, tuple(sorted((defines or {}).items()))), make)


def build_compute(ctx, name: str):
    """The compute program of one file (compiled once per context, see _cached)."""
    def make():
        src = shader_source(name)
        try:
            return ctx.compute_shader(_stage(src, "COMPUTE_SHADER"))
        except Exception as exc:
            raise RenderError(f"shader {name} failed to compile: {exc}") from None

    return _cached(ctx, (name, "compute"), make)
