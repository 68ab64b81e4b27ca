"""The options every kernel is compiled with, in one place (the kernels, the row splitter and
the worker team's polling loops all compile with ``jit``)."""

from __future__ import annotations

try:
    import numba
except ImportError:  # pragma: no cover - numba is a dependency; the reference path still works
    numba = None

__all__ = ["jit", "numba"]


def jit(fn=None, *, inline: bool = False):
    """numba.njit with the project's options (cached on disk, no GIL, numpy's float errors), or
    ``fn`` itself without numba. ``inline``: a helper that numba pastes into each caller (a
    per-row helper called with scratch arrays, which the compiler then keeps in registers).
    Use as ``@jit`` or ``@jit(inline=True)``."""
    if fn is None:
        return lambda f: jit(f, inline=inline)
    if numba is None:
        return fn
    return numba.njit(cache=True, nogil=True, error_model="numpy", inline="always" if inline else "never")(fn)
