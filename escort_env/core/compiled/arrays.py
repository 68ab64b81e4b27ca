"""Array helpers of the kernels' wrappers: inputs laid out as a kernel takes them, read-only
constants, and what a wrapper derives once from a configuration that lives as long as its
environment."""

from __future__ import annotations

import functools

import numpy as np

__all__ = ["as_rows", "contiguous", "constant", "kept_per"]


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


@functools.lru_cache(maxsize=256)
def _constant(shape: tuple[int, ...], value, dtype: np.dtype) -> np.ndarray:
    out = np.full(shape, value, dtype=dtype)
    out.setflags(write=False)
    return out


def constant(shape: tuple[int, ...], value=0.0, dtype=np.float64) -> np.ndarray:
    """A read-only array filled with ``value``, kept per (shape, value, dtype): the stand-in
    for an absent input, an all-True mask, a static field's zero velocities. Rebuilt, these
    cost a few µs a call, several times per control period at B = 1."""
    return _constant(tuple(shape), value, np.dtype(dtype))


def kept_per(store: dict, obj, build, *key):
    """``build()``, computed once per object ``obj`` (and ``key``) and kept in ``store``: what a
    kernel's wrapper lays out from a configuration that lives as long as its environment and
    is never changed (parameter sets, coefficient sets, a task's incidence). The entry holds
    ``obj`` itself, so its id cannot be reused while the entry stands.

    Not ``functools.lru_cache``: the objects are numpy arrays and mutable dataclasses, which
    do not hash; keyed by identity, an entry has to keep its object alive, so the store is
    bounded (cleared past 64 entries: an environment holds a handful)."""
    full = (id(obj),) + key
    seen = store.get(full)
    if seen is not None and seen[0] is obj:
        return seen[1]
    value = build()
    if len(store) > 64:
        store.clear()
    store[full] = (obj, value)
    return value
