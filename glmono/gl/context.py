"""The ONE place where glmono creates OpenGL contexts.

A headless context through EGL: Mesa's llvmpipe software rasteriser on any machine (no GPU,
no display), or a GPU when EGL offers one. One context per thread is created lazily and
reused (context creation costs ~0.2 s); :func:`release_context` drops it. An EGL context
is current in the thread that made it only, so a thread that renders (the web server's GL
worker, say) gets its own; single-threaded programs see one context per process.
"""

from __future__ import annotations

import logging
import threading

from ..errors import RenderError

log = logging.getLogger("glmono")

_MISSING_LIBS = ("cannot create a headless OpenGL context: EGL or Mesa is missing. On "
                 "Debian/Ubuntu install them with: apt-get install libegl1 libegl-mesa0 "
                 "libgl1-mesa-dri")
_local = threading.local()
_made = 0  # contexts this process has made through get_context (all threads)


def create_context():
    """A new standalone moderngl context (OpenGL 4.5 core) through EGL.

    Raises RenderError with the packages to install when EGL/Mesa cannot be loaded.
    """
    try:
        import moderngl
    except ImportError as exc:  # pragma: no cover - a broken install
        raise RenderError(f"moderngl is not installed ({exc}); pip install moderngl") from None
    try:
        ctx = moderngl.create_context(standalone=True, backend="egl", require=450)
    except Exception as exc:
        text = str(exc).lower()
        if any(s in text for s in ("libegl", "cannot open shared object", "egl", "mesa")):
            raise RenderError(_MISSING_LIBS + f" ({str(exc).splitlines()[0]})") from None
        raise RenderError(f"cannot create an OpenGL 4.5 context through EGL: {exc}") \
            from None
    log.debug("OpenGL: %s, %s", ctx.info.get("GL_RENDERER"), ctx.info.get("GL_VERSION"))
    return ctx


def get_context():
    """This thread's shared context, created on first use."""
    global _made
    ctx = getattr(_local, "context", None)
    if ctx is None:
        ctx = _local.context = create_context()
        _made += 1
    return ctx


def release_framebuffer(fbo) -> None:
    """Release a framebuffer after binding the context's default one (0) in its place.

    moderngl restores "the bound framebuffer" whenever it makes a new one; a released
    framebuffer left bound would then be rebound by its deleted name, which is
    GL_INVALID_OPERATION (a GL error every later pass would carry)."""
    ctx = fbo.ctx
    rest = getattr(ctx, "_glmono_rest_fbo", None)
    if rest is None:
        rest = ctx.detect_framebuffer(0)
        ctx._glmono_rest_fbo = rest
    rest.use()
    fbo.release()


def current_context():
    """This thread's shared context if get_context has made one, else None."""
    return getattr(_local, "context", None)


def contexts_made() -> int:
    """How many contexts get_context has made in this process (any thread)."""
    return _made


def release_context() -> None:
    """Release this thread's context (a later :func:`get_context` makes a new one)."""
    ctx = getattr(_local, "context", None)
    if ctx is not None:
        ctx.release()
        _local.context = None


def renderer_name() -> str:
    """The GL renderer string, e.g. 'llvmpipe (LLVM 15.0.6, 256 bits)'."""
    return str(get_context().info.get("GL_RENDERER"))


class GLResources:
    """Mixin for objects that own GL objects: keep them in ``self._objects``; ``release``
    (or leaving the ``with`` block) releases every one of them once."""

    _objects: list

    def release(self) -> None:
        for obj in getattr(self, "_objects", []):
            obj.release()
        self._objects = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()
