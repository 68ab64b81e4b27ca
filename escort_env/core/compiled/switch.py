"""The switch between the compiled kernels and their numpy references, and the JIT options
(the package docstring says how to turn the kernels off)."""

from __future__ import annotations

import contextlib
import os
from typing import Iterator

try:
    import numba
except ImportError:  # pragma: no cover - numba is a dependency; the reference path still works
    numba = None

__all__ = ["available", "enabled", "set_enabled", "disabled", "jit"]

_ENABLED = numba is not None and os.environ.get("ESCORT_ENV_COMPILED", "1") != "0"


def available() -> bool:
    """Whether numba is installed (the kernels can run at all)."""
    return numba is not None


def enabled() -> bool:
    """Whether callers use the kernels now."""
    return _ENABLED


def set_enabled(flag: bool) -> None:
    """Use the kernels (True, needs numba) or the numpy references (False) from now on."""
    global _ENABLED
    if flag and numba is None:
        raise ValueError("compiled kernels need numba: pip install numba")
    _ENABLED = bool(flag)


@contextlib.contextmanager
def disabled() -> Iterator[None]:
    """Run the numpy references inside the ``with`` block (tests compare the two)."""
    before = _ENABLED
    set_enabled(False)
    try:
        yield
    finally:
        set_enabled(before)


def jit(fn):
    """numba.njit with the project's options (cached on disk), or ``fn`` itself without numba."""
    if numba is None:
        return fn
    return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)
