"""Field checks shared by the parameter dataclasses: one message format everywhere."""

from __future__ import annotations

from typing import Any, Iterable

import numpy as np

__all__ = ["require_positive", "require_nonnegative"]


def require_positive(obj: Any, names: Iterable[str]) -> None:
    """Raise ``ValueError`` unless every named field of ``obj`` is a finite number > 0."""
    for name in names:
        value = getattr(obj, name)
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{type(obj).__name__}.{name} must be a finite positive number, got {value!r}")


def require_nonnegative(obj: Any, names: Iterable[str]) -> None:
    """Raise ``ValueError`` unless every named field of ``obj`` is a finite number >= 0."""
    for name in names:
        value = getattr(obj, name)
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"{type(obj).__name__}.{name} must be finite and >= 0, got {value!r}")
