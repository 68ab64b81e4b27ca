"""What speeds the core up in this process, for reports (the bench): whether the compiled
kernels run, and on how many threads by whom. Nothing outside the core needs more than this."""

from __future__ import annotations

from .compiled import dispatch, rows

__all__ = ["acceleration"]


def acceleration() -> dict:
    """``compiled_kernels`` (bool), ``kernel_threads`` (int) and ``kernel_threading`` (words)."""
    return {
        "compiled_kernels": dispatch.enabled(),
        "kernel_threads": rows.THREADS,
        "kernel_threading": rows.describe(),
    }
