"""The one place that chooses between a compiled kernel and its numpy reference.

A numpy function of the core that has a kernel is declared with ``@accelerated(kernel,
eligible=...)``: the decorated function is the reference (the spec, what runs with the kernels
off), ``kernel`` takes the same arguments and returns the same values, and ``eligible`` says for
which arguments the kernel applies (shapes, dtypes; None: always). The switch
(``ESCORT_ENV_COMPILED=0`` before import, ``set_enabled``, ``disabled()``; a missing numba) turns
every kernel off at once. ``trace()`` counts, per accelerated function, the calls that ran its
kernel, so that a test can show that the kernel, not the reference, gave its numbers.
"""

from __future__ import annotations

import collections
import contextlib
import functools
import os
from typing import Callable, Iterator

from .jit_options import numba

__all__ = ["available", "enabled", "set_enabled", "disabled", "accelerated", "trace", "Trace", "REGISTRY"]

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


#: Every accelerated function, by its qualified name (module and name).
REGISTRY: dict[str, Callable] = {}


class Trace(collections.Counter):
    """Kernel runs per accelerated function's qualified name, counted inside ``trace()``."""

    def ran(self, fn: Callable) -> int:
        """How many calls of the accelerated function (or method) ``fn`` ran its kernel."""
        return self[fn.kernel_name]


_trace: Trace | None = None


@contextlib.contextmanager
def trace() -> Iterator[Trace]:
    """Count the kernel runs inside the ``with`` block (tests; nesting keeps the outer count)."""
    global _trace
    outer, _trace = _trace, Trace()
    try:
        yield _trace
    finally:
        if outer is not None:
            outer.update(_trace)
        _trace = outer


def accelerated(kernel: Callable, *, eligible: Callable[..., bool] | None = None) -> Callable:
    """Declare the decorated numpy function (or method) as the reference of ``kernel``, which
    takes the same arguments; ``eligible(*args, **kwargs)`` says when the kernel applies. The
    result calls the kernel when the kernels are on and the arguments are eligible, else the
    reference; ``.reference``, ``.kernel`` and ``.eligible`` are kept on it."""

    def wrap(reference: Callable) -> Callable:
        name = f"{reference.__module__}.{reference.__qualname__}"

        @functools.wraps(reference)
        def call(*args, **kwargs):
            if _ENABLED and (eligible is None or eligible(*args, **kwargs)):
                if _trace is not None:
                    _trace[name] += 1
                return kernel(*args, **kwargs)
            return reference(*args, **kwargs)

        call.reference, call.kernel, call.eligible, call.kernel_name = reference, kernel, eligible, name
        REGISTRY[name] = call
        return call

    return wrap
