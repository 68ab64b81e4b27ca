"""What the kernel tests share: the two paths run side by side, each with its proof (a trace
of the kernels that ran)."""

from __future__ import annotations

import contextlib

import numpy as np

from escort_env.core import compiled


@contextlib.contextmanager
def kernels_on(*accelerated):
    """The kernels on inside the block, and proof afterwards that each of ``accelerated`` ran."""
    compiled.set_enabled(True)
    try:
        with compiled.trace() as on:
            yield on
    finally:
        compiled.set_enabled(compiled.available())
    for fn in accelerated:
        assert on.ran(fn), f"{fn.kernel_name}'s kernel did not run (ran: {dict(on)})"


@contextlib.contextmanager
def kernels_off():
    """The numpy references inside the block, and proof afterwards that no kernel ran."""
    with compiled.disabled(), compiled.trace() as off:
        yield
    assert not off, f"the reference path ran kernels: {dict(off)}"


def both(fn, *args, ran=None, **kwargs):
    """(reference, compiled) results of one call of ``fn``, with the proof that each path is
    what it says: the reference call runs no kernel; the compiled call runs the kernel of every
    accelerated function in ``ran`` (default: ``fn`` itself, which must then be accelerated;
    ``()``: none, for inputs the kernels step aside for)."""
    with kernels_off():
        ref = fn(*args, **kwargs)
    with kernels_on(*((fn,) if ran is None else ran)) as on:
        fast = fn(*args, **kwargs)
    if ran == ():
        assert not on, f"kernels ran for inputs they should step aside for: {dict(on)}"
    return ref, fast


def assert_close(ref, fast, rtol=1e-12, atol=1e-12):
    for r, f in zip(ref, fast):
        assert r.shape == f.shape and r.dtype == f.dtype
        np.testing.assert_allclose(f, r, rtol=rtol, atol=atol)
