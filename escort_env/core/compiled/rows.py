"""Splitting a kernel's rows over threads: how many, from how many rows, and by whom.

A kernel here is ``fn(lo, hi, *args)`` over the rows [lo, hi) of its arrays (scenes or
vehicles, independent of each other), so a split changes no result. Two ways to split
(``ESCORT_ENV_THREADING``):

* ``team`` (default): our worker team (``team.Team``), which starts a share within µs on a
  quiet machine, and rests (the rows run on the caller alone) while other work on the machine
  makes its splits late;
* ``numba``: numba's own ``parallel=True`` over the same shares, on the threading layer that
  ``NUMBA_THREADING_LAYER`` picks (tbb, omp, workqueue). Its layers were slower here
  (``benchmarks/contention.py``; the table is in docs/design.md), and GNU OpenMP aborts a
  process that forks after using it; it is kept for that comparison and for machines where it
  wins.

``ESCORT_ENV_THREADS`` sets the number of threads (default: the usable cores, at most 8; 1
never splits).
"""

from __future__ import annotations

import atexit
import os
import threading

from .jit_options import jit, numba
from .settings import env_number

__all__ = [
    "THREADS",
    "THREADING",
    "PARALLEL_ROWS",
    "LIGHT_PARALLEL_ROWS",
    "rows_kernel",
    "expect_rows",
    "close_team",
    "describe",
]

#: Below this many rows a kernel runs on the calling thread alone: a worker starts its share
#: 15-35 µs after it is posted (``team.Team``), more than a small batch's whole kernel.
PARALLEL_ROWS = 256

#: A light kernel (a few dozen flops per row: gaps, clearances, the adaptive tick) splits only
#: from this many rows (often vehicles, 9 per scene). On 2 cores, B = 1024: with a thread
#: pool's wake-ups splitting one made it 2-3x slower; with the team, splitting from 2048 rows
#: took another 3-4 % off the whole step.
LIGHT_PARALLEL_ROWS = 8 * PARALLEL_ROWS


#: the most threads ``ESCORT_ENV_THREADS`` may ask for (each is an OS thread; more than the
#: machine's cores only wait on each other)
MAX_THREADS = 256


def _default_threads() -> int:
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count() or 1
    return int(env_number("ESCORT_ENV_THREADS", max(1, min(cores, 8)), 1, MAX_THREADS, whole=True))


#: Threads a large batch is split over (``ESCORT_ENV_THREADS``; default: the usable cores, at most 8).
THREADS = _default_threads()

#: Who splits: ``"team"`` or ``"numba"`` (``ESCORT_ENV_THREADING``; the module docstring).
THREADING = os.environ.get("ESCORT_ENV_THREADING", "team")
if THREADING not in ("team", "numba"):
    raise ValueError(f"ESCORT_ENV_THREADING must be 'team' or 'numba', got {THREADING!r}")

_lock = threading.Lock()
_team = None


def _workers():
    """The process's team, made on first use (under a lock: two threads' first kernels would
    otherwise make two teams and leak one's threads)."""
    global _team
    team = _team
    if team is not None and team.size >= THREADS - 1:
        return team
    with _lock:
        if _team is None or _team.size < THREADS - 1:
            from .team import Team

            if _team is not None:
                _team.close()
            _team = Team(THREADS - 1)
        return _team


def close_team() -> None:
    """Stop the team's threads (at exit, and in tests); the next split makes a new team."""
    global _team
    with _lock:
        team, _team = _team, None
    if team is not None:
        team.close()


def _forget_team_in_child() -> None:
    # a forked child inherits the team object but not its threads: it makes its own
    global _team, _lock
    _team, _lock = None, threading.Lock()


atexit.register(close_team)
if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_team_in_child)


def expect_rows(rows: int) -> None:
    """Say that kernels over ``rows`` rows follow shortly (a step is about to run): when they
    will be split, the team's sleeping workers are woken now, while the caller's Python
    prepares the first kernel, rather than when it is posted."""
    if rows >= PARALLEL_ROWS and THREADS > 1 and _team is not None:
        _team.expect()


def describe() -> str:
    """Who splits the kernels in this process, in words (the benchmark's and the bench's report)."""
    if THREADS == 1 or numba is None:
        return "one thread"
    if THREADING == "numba":
        layer = numba.threading_layer() if _numba_used else numba.config.THREADING_LAYER
        return f"numba {layer}, {THREADS} threads"
    team = _team
    if team is None or not team.polls:
        return f"team of {THREADS} threads, sleeping between shares"
    return f"team of {THREADS} threads, polling; rested {team.rests} times (a busy machine)"


_numba_used = False


def _numba_driver(serial):
    """numba's ``parallel=True`` loop over the shares of ``serial``'s rows."""

    @numba.njit(parallel=True, nogil=True)
    def drive(rows, chunks, *args):  # pragma: no cover - compiled
        for c in numba.prange(chunks):
            serial(rows * c // chunks, rows * (c + 1) // chunks, *args)

    return drive


def rows_kernel(fn=None, *, light: bool = False):
    """Compile ``fn(lo, hi, *args)``, a kernel over the rows [lo, hi) of its arrays, and return
    ``run(rows, *args)``: all rows in one call when they are few (``PARALLEL_ROWS``, or
    ``LIGHT_PARALLEL_ROWS`` for a ``light`` kernel), else split evenly over ``THREADS``
    threads (the kernels release the GIL). Use as ``@rows_kernel`` or
    ``@rows_kernel(light=True)``. A second Python thread that runs a kernel while another has
    the team runs its rows alone."""
    if fn is None:
        return lambda f: rows_kernel(f, light=light)
    serial = fn if hasattr(fn, "py_func") else jit(fn)  # a numba dispatcher already, or to compile
    driver = []

    def run(rows: int, *args) -> None:
        if rows < (LIGHT_PARALLEL_ROWS if light else PARALLEL_ROWS) or THREADS == 1:
            serial(0, rows, *args)
            return
        if THREADING == "numba":
            global _numba_used
            if not driver:
                driver.append(_numba_driver(serial))
                numba.set_num_threads(min(THREADS, numba.config.NUMBA_NUM_THREADS))
                _numba_used = True
            driver[0](rows, THREADS, *args)
            return
        team = _workers()
        if not team.try_claim():  # the team rests (a busy machine) or another thread has it: alone
            serial(0, rows, *args)
            return
        try:
            team.run(serial, [(rows * c // THREADS, rows * (c + 1) // THREADS) for c in range(THREADS)], args)
        finally:
            team.release()

    return run
