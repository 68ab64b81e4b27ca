"""The switch between the compiled kernels and their numpy references, and the JIT options
(``jit``, from ``jit_options``; the package docstring says how to turn the kernels off)."""

from __future__ import annotations

import contextlib
import os
from typing import Iterator

import numpy as np

from .jit_options import jit, numba

__all__ = [
    "available",
    "enabled",
    "set_enabled",
    "disabled",
    "jit",
    "rows_kernel",
    "expect_rows",
    "PARALLEL_ROWS",
    "LIGHT_PARALLEL_ROWS",
    "as_rows",
    "contiguous",
    "constant",
    "kept_per",
]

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


#: Below this many rows a kernel runs on the calling thread alone: a worker starts its share
#: 15-35 µs after it is posted (``team.Team``), more than a small batch's whole kernel.
PARALLEL_ROWS = 256

#: A light kernel (a few dozen flops per row: gaps, clearances, the adaptive tick) splits only
#: from this many rows (often vehicles, 9 per scene). On 2 cores, B = 1024: with a thread
#: pool's wake-ups splitting one made it 2-3x slower; with the team, splitting from 2048 rows
#: took another 3-4 % off the whole step.
LIGHT_PARALLEL_ROWS = 8 * PARALLEL_ROWS


def _default_threads() -> int:
    env = os.environ.get("ESCORT_ENV_THREADS")
    if env is not None:
        return max(1, int(env))
    try:
        return max(1, min(len(os.sched_getaffinity(0)), 8))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, min(os.cpu_count() or 1, 8))


#: Threads a large batch is split over (``ESCORT_ENV_THREADS``; default: the usable cores, at most 8).
THREADS = _default_threads()

_team = None
_team_pid: int | None = None


def _workers():
    # one team per process: a forked child (SB3's subprocess environments, process pools)
    # inherits the parent's team object but not its threads, so it makes its own
    global _team, _team_pid
    if _team is None or _team_pid != os.getpid() or _team.size < THREADS - 1:
        from .team import Team

        _team, _team_pid = Team(THREADS - 1), os.getpid()
    return _team


def expect_rows(rows: int) -> None:
    """Say that kernels over ``rows`` rows follow shortly (a step is about to run): when they
    will be split, the team's sleeping workers are woken now, while the caller's Python
    prepares the first kernel, rather than when it is posted."""
    if rows >= PARALLEL_ROWS and THREADS > 1 and _team is not None and _team_pid == os.getpid():
        _team.expect()


def rows_kernel(fn=None, *, light: bool = False):
    """Compile ``fn(lo, hi, *args)``, a kernel over the rows [lo, hi) of its arrays (scenes or
    vehicles, independent of each other), and return ``run(rows, *args)``: all rows in one call
    when they are few (``PARALLEL_ROWS``, or ``LIGHT_PARALLEL_ROWS`` for a ``light`` kernel),
    else split evenly over ``THREADS`` threads (the kernels release the GIL). The rows do not
    interact, so the split changes no result. Use as ``@rows_kernel`` or
    ``@rows_kernel(light=True)``.

    Our own threads (``team.Team``, which start a share within µs) rather than numba's
    ``parallel=True``: its fork-safe threading layer (workqueue) was slower than one thread
    here, and the fast one (GNU OpenMP) aborts a process that forks after using it. A second
    Python thread that runs a kernel while another has the team runs its rows alone."""
    if fn is None:
        return lambda f: rows_kernel(f, light=light)
    serial = fn if hasattr(fn, "py_func") else jit(fn)  # a numba dispatcher already, or to compile

    def run(rows: int, *args) -> None:
        if rows < (LIGHT_PARALLEL_ROWS if light else PARALLEL_ROWS) or THREADS == 1:
            serial(0, rows, *args)
            return
        team = _workers()
        if not team.try_claim():  # another thread's kernel has the team: run on this one alone
            serial(0, rows, *args)
            return
        try:
            team.run(serial, [(rows * c // THREADS, rows * (c + 1) // THREADS) for c in range(THREADS)], args)
        finally:
            team.release()

    return run


def as_rows(x, shape: tuple[int, ...], dtype=np.float64):
    """``x`` as a C-contiguous array of ``shape`` and ``dtype`` for a kernel: itself when it is
    one already (the common case: no copy, no broadcast), else broadcast and copied."""
    if type(x) is np.ndarray and x.dtype == dtype and x.shape == shape and x.flags.c_contiguous:
        return x
    a = np.asarray(x, dtype=dtype)
    if a.shape != shape:
        a = np.broadcast_to(a, shape)
    return np.ascontiguousarray(a)


def contiguous(x, dtype=np.float64):
    """``x`` as a C-contiguous array of ``dtype``, its shape kept: ``as_rows`` with the shape it
    has (no copy when it is one already; ``np.ascontiguousarray`` with a dtype costs more)."""
    if type(x) is np.ndarray and x.dtype == dtype and x.flags.c_contiguous:  # the common case, inline
        return x
    return as_rows(x, np.shape(x), dtype)


_constants: dict[tuple, np.ndarray] = {}


def constant(shape: tuple[int, ...], value=0.0, dtype=np.float64) -> np.ndarray:
    """A read-only array filled with ``value``, kept per (shape, value, dtype): the stand-in
    for an absent input, an all-True mask, a static field's zero velocities. Rebuilt, these
    cost a few µs a call, several times per control period at B = 1."""
    key = (shape, value, np.dtype(dtype))
    out = _constants.get(key)
    if out is None:
        if len(_constants) > 256:
            _constants.clear()
        out = _constants[key] = np.full(shape, value, dtype=dtype)
        out.setflags(write=False)
    return out


def kept_per(store: dict, obj, build, *key):
    """``build()``, computed once per object ``obj`` (and ``key``) and kept in ``store``: what a
    kernel's wrapper lays out from a configuration that lives as long as its environment and
    is never changed (parameter sets, coefficient sets, a task's incidence). The entry holds
    ``obj`` itself, so its id cannot be reused while the entry stands."""
    full = (id(obj),) + key
    seen = store.get(full)
    if seen is not None and seen[0] is obj:
        return seen[1]
    value = build()
    if len(store) > 64:
        store.clear()
    store[full] = (obj, value)
    return value
