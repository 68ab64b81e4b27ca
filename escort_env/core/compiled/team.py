"""A team of worker threads that start a kernel's share of rows within a few µs.

Why not ``concurrent.futures.ThreadPoolExecutor``: its workers sleep on a queue, and waking a
sleeping core took 40-100 µs on the virtual machines we measured (an idle vCPU is halted;
waking it is an interrupt through the hypervisor), and as long again for the caller to be
woken when the worker had finished. A step splits five or more kernels, so at B = 1024 those
wakes cost about 0.5 ms of a 5 ms step. Here a worker, after a job, keeps polling for the next
one for a while (``ESCORT_ENV_SPIN_US``, default 1000 µs) in compiled code that holds no GIL,
and only then sleeps on an event; the caller polls for the workers' completion the same way
(``ESCORT_ENV_WAIT_US``). On a busy machine polling backfires (``Team``'s docstring): the team
then rests, and the rows run on the caller alone.

Each worker publishes its completion from code that holds no GIL, so the caller, which polls
without it too, never has to wait for the GIL after a kernel (CPython's GIL does not spin:
a thread that finds it taken sleeps, and is woken slowly for the same reason).
"""

from __future__ import annotations

import os
import platform
import threading
import time
from typing import Callable

import numpy as np

from .jit_options import jit
from .settings import env_number

try:
    from llvmlite import ir
    from numba.core import cgutils, types
    from numba.extending import intrinsic
except ImportError:  # pragma: no cover - numba is a dependency
    intrinsic = None

__all__ = ["Team", "SPIN_US", "WAIT_US", "SETTLE_US", "LOSS_SHARE", "PROBATION", "REST_MAX_S", "REST_S"]

#: How long a worker polls for its next share before it sleeps [µs] (``ESCORT_ENV_SPIN_US``; 0: never poll).
SPIN_US = env_number("ESCORT_ENV_SPIN_US", 1000.0, 0.0, 1.0e6)

#: How long the caller polls for the workers' completion before it sleeps [µs] (``ESCORT_ENV_WAIT_US``).
WAIT_US = env_number("ESCORT_ENV_WAIT_US", SPIN_US, 0.0, 1.0e6)

#: A split is late when it took more than ``LATE`` times what one thread would have (the
#: caller's share times the shares): a worker that wakes from sleep at a step's first kernel
#: makes a small kernel lose a little on a quiet machine, a descheduled one makes it lose ms.
#: Past ``LOSS_SHARE`` of late splits among the recent ones (``LOSS_WEIGHT``: the latest
#: split's weight) the team rests for ``REST_S`` seconds. Sent back to rest within ``PROBATION``
#: splits of waking (the machine is still busy), it rests twice as long as the last time, up to
#: ``REST_MAX_S``: each return costs a few late splits, so on a machine that stays busy (a
#: learner beside the environment for a whole run) the returns must grow rare; a rest that
#: follows a prompt stretch is ``REST_S`` again.
LATE, LOSS_SHARE, LOSS_WEIGHT, REST_S = 2.0, 0.3, 0.1, 1.0
PROBATION, REST_MAX_S = 64, 32.0

#: Whether the team watches its splits and rests (``ESCORT_ENV_TEAM_ADAPT=0``: it polls always, as before).
ADAPTS = os.environ.get("ESCORT_ENV_TEAM_ADAPT", "1") != "0"

#: How long a worker that has seen a job waits before it asks for the GIL [µs]: the caller is
#: still in Python for a few µs after posting, and a worker that asked then would sleep on the
#: GIL. Measured at B = 1024: 4 µs left the workers starting 35-95 µs late, 15 µs 22-36 µs.
SETTLE_US = 12.0

if intrinsic is not None:

    def _first_element(context, builder, array_type, array_value):
        array = context.make_array(array_type)(context, builder, array_value)
        return cgutils.get_item_pointer(context, builder, array_type, array, [context.get_constant(types.intp, 0)])

    @intrinsic
    def _load_acquire(typingctx, counter):
        """``counter[0]`` read with acquire ordering: another thread's store becomes visible and
        the compiler cannot hoist the read out of a polling loop."""

        def codegen(context, builder, signature, args):
            pointer = _first_element(context, builder, signature.args[0], args[0])
            return builder.load_atomic(pointer, ordering="acquire", align=8)

        return types.int64(counter), codegen

    @intrinsic
    def _store_release(typingctx, counter, value):
        """``counter[0] = value`` with release ordering (what was written before is seen first)."""

        def codegen(context, builder, signature, args):
            pointer = _first_element(context, builder, signature.args[0], args[0])
            builder.store_atomic(args[1], pointer, ordering="release", align=8)
            return context.get_dummy_value()

        return types.void(counter, value), codegen

    @intrinsic
    def _cycles(typingctx):
        """The CPU's cycle counter (``llvm.readcyclecounter``; 0 on a CPU without one)."""

        def codegen(context, builder, signature, args):
            fn = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(ir.IntType(64), []), "llvm.readcyclecounter"
            )
            return builder.call(fn, [])

        return types.int64(), codegen

    _X86 = platform.machine().lower() in ("x86_64", "amd64", "i386", "i686")

    @intrinsic
    def _pause(typingctx):
        """The CPU's spin-wait hint (x86 ``pause``; nothing elsewhere): a polling loop then
        leaves the core's shared resources to a sibling hardware thread and draws less power."""

        def codegen(context, builder, signature, args):
            if _X86:
                fn = cgutils.get_or_insert_function(
                    builder.module, ir.FunctionType(ir.VoidType(), []), "llvm.x86.sse2.pause"
                )
                builder.call(fn, [])
            return context.get_dummy_value()

        return types.void(), codegen

    @jit
    def _read_cycles():  # pragma: no cover - compiled
        return _cycles()

    @jit
    def _publish(counter, value):  # pragma: no cover - compiled
        """``counter[0] = value``, released: what this thread wrote before is seen first."""
        _store_release(counter, value)

    @jit
    def _read(counter):  # pragma: no cover - compiled
        """``counter[0]``, acquired: what its writer wrote before it is seen."""
        return _load_acquire(counter)

    @jit
    def _poll(counter, value, until_equal, cycles):  # pragma: no cover - compiled
        """Read ``counter[0]`` until it equals ``value`` (``until_equal``) or differs from it
        (True), or until ``cycles`` cycles have passed (False)."""
        start = _cycles()
        while (_load_acquire(counter) == value) != until_equal:
            _pause()
            if _cycles() - start > cycles:
                return False
        return True

    @jit
    def _finish_and_poll(finished, number, posted, cycles, settle):  # pragma: no cover - compiled
        """A worker's turn between jobs, all without the GIL: publish job ``number`` as done,
        poll for the next (True when one is posted), and having seen it wait ``settle`` cycles."""
        _store_release(finished, number)
        if cycles <= 0 or not _poll(posted, number, False, cycles):
            return False
        start = _cycles()
        while _cycles() - start < settle:
            _pause()
        return True

else:  # pragma: no cover
    _read_cycles = _poll = _finish_and_poll = _publish = _read = None


def cycles_per_us() -> float:
    """The cycle counter's rate [cycles/µs], measured over 2 ms; 0 where there is none."""
    if _read_cycles is None:
        return 0.0
    c0, t0 = _read_cycles(), time.perf_counter()
    time.sleep(0.002)
    c1, t1 = _read_cycles(), time.perf_counter()
    return max(c1 - c0, 0) / ((t1 - t0) * 1e6)


class Team:
    """``workers`` threads that each run one share of a kernel's rows. ``run(kernel, shares,
    args)`` runs ``kernel(lo, hi, *args)`` for each (lo, hi) of ``shares``: the first on the
    calling thread, the others on the workers, and returns when all are done (re-raising a
    worker's exception). One caller at a time: ``try_claim`` says whether the team is free.

    ``spin_us``: how long a worker polls for its next share after one before it sleeps;
    ``wait_us``: how long the caller polls for the workers' completion before it sleeps.
    Polling starts a share within µs on a quiet machine, and costs dearly on a busy one: a
    polling worker is never woken, so the scheduler gives it no precedence over the other work
    on its core, and the caller's polling keeps its own core from taking the worker over. The
    team watches for that: when more than ``LOSS_SHARE`` of its recent splits took ``LATE``
    times longer than the caller's share times the shares (what one thread would have taken), it rests for
    ``rest_s`` seconds (``try_claim`` says False, so callers run their rows alone, as one
    thread does), then splits again; sent back to rest soon after (``PROBATION``), it rests
    twice as long as the last time, up to ``REST_MAX_S``."""

    def __init__(
        self, workers: int, spin_us: float | None = None, wait_us: float | None = None, rest_s: float = REST_S
    ):
        spin_us = SPIN_US if spin_us is None else spin_us
        wait_us = WAIT_US if wait_us is None else wait_us
        rate = cycles_per_us() if _poll is not None and (spin_us > 0 or wait_us > 0) else 0.0
        self.size = workers
        self.polls = rate > 0  # else the threads only sleep and wake, as a thread pool's do
        self._cycles, self._wait = int(spin_us * rate), int(wait_us * rate)
        self._settle = int(SETTLE_US * rate)
        self.rest_s = rest_s
        self.rest_length = rest_s  # the next rest's length [s] (doubles while the machine stays busy)
        self._awake = PROBATION  # splits since the last rest ended (PROBATION: none of late)
        self._losing = 0.0  # a running share of recent splits that came in late
        self._rest_until = 0.0  # perf_counter time until which the team rests (0: not resting)
        self.rests = 0  # how often the team stopped polling (reports, tests)
        self._claim = threading.Lock()
        # one 64-byte line per worker, so that one's polling does not slow another's stores
        self._posted = np.zeros((workers, 8), dtype=np.int64)
        self._finished = np.zeros((workers, 8), dtype=np.int64)
        self._jobs: list = [None] * workers
        self._errors: list = [None] * workers
        self._wake = [threading.Event() for _ in range(workers)]
        self._done = threading.Event()
        self._number = 0
        self._closed = False
        self.splits = 0  # kernels run split, for the reports
        self._threads = [
            threading.Thread(target=self._work, args=(w,), name=f"escort-env-{w}", daemon=True) for w in range(workers)
        ]
        for thread in self._threads:
            thread.start()

    def try_claim(self) -> bool:
        """Take the team (False, without waiting, when another caller has it or it is closed)."""
        if self._closed:
            return False
        if self._rest_until:
            if time.perf_counter() < self._rest_until:
                return False  # resting: the caller runs its rows alone
            self._rest_until = 0.0
            self._awake = 0
            self._losing = LOSS_SHARE - 2 * LOSS_WEIGHT  # a few late splits send it back to rest
        return self._claim.acquire(blocking=False)

    def release(self) -> None:
        self._claim.release()

    def expect(self) -> None:
        """Wake the sleeping workers now, ahead of work that will come shortly: they are then
        polling (for up to ``spin_us``) when it is posted, instead of taking their 40-100 µs
        to wake up then. Nothing to do while the team does not poll or rests."""
        if self.polls and self._cycles > 0 and not self.resting:
            for wake in self._wake:
                wake.set()

    def run(self, kernel: Callable, shares: list[tuple[int, int]], args: tuple) -> None:
        """Run the shares (the caller holds the claim); at most ``size + 1`` of them."""
        self._number += 1
        number = self._number
        self._done.clear()
        helpers = len(shares) - 1
        start = time.perf_counter()
        for w in range(helpers):
            self._jobs[w] = (kernel, shares[w + 1], args)
            _publish(self._posted[w], number)  # released: the job is seen before the number
            self._wake[w].set()
        lo, hi = shares[0]
        try:
            kernel(lo, hi, *args)
        finally:
            own = time.perf_counter() - start
            for w in range(helpers):
                self._wait_finished(w, number)
        whole = time.perf_counter() - start
        self.splits += 1
        if self.polls and ADAPTS:
            self._judge(whole > LATE * own * len(shares), start + whole)
        for w in range(helpers):
            error, self._errors[w] = self._errors[w], None
            if error is not None:
                raise error

    @property
    def resting(self) -> bool:
        """Whether the team rests now (the machine is busy; callers run their rows alone)."""
        return bool(self._rest_until) and time.perf_counter() < self._rest_until

    def _judge(self, late: bool, now: float) -> None:
        self._losing += LOSS_WEIGHT * (late - self._losing)
        self._awake = min(self._awake + 1, PROBATION)
        if self._losing > LOSS_SHARE:
            back_soon = self._awake < PROBATION and self.rests > 0
            self.rest_length = min(2.0 * self.rest_length, REST_MAX_S) if back_soon else self.rest_s
            self._rest_until = now + self.rest_length
            self.rests += 1

    def close(self) -> None:
        """Stop the workers (they finish a share they hold) and wait for them; the team runs
        nothing after this (``try_claim`` says False)."""
        if self._closed:
            return
        with self._claim:
            self._closed = True
            for wake in self._wake:
                wake.set()
        for thread in self._threads:
            thread.join(timeout=5.0)

    def _wait_finished(self, w: int, number: int) -> None:
        view = self._finished[w]
        if self.polls and self._wait > 0 and _poll(view, number, True, self._wait):
            return
        while _read(view) != number:
            # a worker publishes its number, then sets _done: after clearing, look again
            self._done.wait(0.01)
            self._done.clear()

    def _work(self, w: int) -> None:
        seen = 0
        finished, posted, wake = self._finished[w], self._posted[w], self._wake[w]
        while True:
            if not (self.polls and _finish_and_poll(finished, seen, posted, self._cycles, self._settle)):
                wake.wait()
                wake.clear()
                if self._closed:
                    return
                if _read(posted) == seen:  # woken ahead of work (``expect``): poll for it
                    continue
            seen = int(_read(posted))
            kernel, (lo, hi), args = self._jobs[w]
            self._jobs[w] = None
            try:
                kernel(lo, hi, *args)
            except BaseException as error:  # handed to the caller, which re-raises it
                self._errors[w] = error
            _publish(finished, seen)
            self._done.set()
