"""Progress reporting: the one convention of every glmono function that does long work.

Library functions (glmono.lookup, .ortho, .viewshed, .errormap, .panorama, .register,
.batch, ...) take ``progress=None`` (silent) or a :data:`Progress` callable::

    progress(n, total)

called each time ``n`` more units of work are finished; ``total`` is the number of units
of the whole call (None where it cannot be known in advance). A function calls
``progress(0, total)`` once, as soon as it knows its total, before the first unit. Each
function's docstring names its unit: photo pixels (LUT), output windows (orthophoto),
sampled pixels (error map), cameras (viewshed), views (panorama), stages (registration),
products (batch). Example: ``progress=lambda n, total: print(n, "of", total)``.

The workflow layer (glmono.workflow) and the front ends show it as a tqdm bar: they pass
a *bar factory* ``factory(total=, desc=, unit=)`` returning a context-managed bar with
``update(n)`` (``tqdm.tqdm`` itself, or glmono.cli.options.progress); :func:`open_bar`
turns it into a Progress and :func:`bar_progress` adapts one open bar.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable

#: ``progress(n, total)``: n more units done, of ``total`` (None: not known)
Progress = Callable[[int, "int | None"], None]


def report(progress: Progress | None, n: int, total: int | None = None) -> None:
    """``progress(n, total)`` unless ``progress`` is None."""
    if progress is not None:
        progress(n, total)


def bar_progress(bar) -> Progress:
    """The Progress of an open tqdm-like ``bar`` (``update(n)``; ``total`` is set, and
    the bar refreshed, when a call brings a new one)."""

    def progress(n: int, total: int | None = None) -> None:
        if total is not None and getattr(bar, "total", None) != total:
            bar.total = total
            if hasattr(bar, "refresh"):
                bar.refresh()
        if n:
            bar.update(n)

    return progress


@contextlib.contextmanager
def open_bar(factory, desc: str = "", unit: str = "it"):
    """Context manager yielding a Progress that shows the work on a bar of ``factory``
    (``factory(total=, desc=, unit=)``, see the module docstring), or None when
    ``factory`` is None. The bar opens at the first call, with the total it brings (so a
    bar whose total is known only inside the work still shows a percentage), and closes
    on exit."""
    if factory is None:
        yield None
        return
    with contextlib.ExitStack() as stack:
        bar = None

        def progress(n: int, total: int | None = None) -> None:
            nonlocal bar
            if bar is None:
                bar = bar_progress(stack.enter_context(
                    factory(total=total, desc=desc, unit=unit)))
            bar(n, total)

        yield progress
