"""The options every kernel is compiled with, in one place: ``switch`` re-exports ``jit`` to the
kernels, and the worker team (``team``), which ``switch`` starts, compiles its polling loops
with it too (importing it from ``switch`` would close an import circle)."""

from __future__ import annotations

try:
    import numba
except ImportError:  # pragma: no cover - numba is a dependency; the reference path still works
    numba = None

__all__ = ["jit", "numba"]


def jit(fn):
    """numba.njit with the project's options (cached on disk, no GIL, numpy's float errors), or
    ``fn`` itself without numba."""
    if numba is None:
        return fn
    return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)
