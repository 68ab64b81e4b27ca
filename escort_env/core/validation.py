"""Field checks shared by the parameter dataclasses: one message format everywhere."""

from __future__ import annotations

import dataclasses
import numbers
from typing import Any, Iterable

import numpy as np

from .compiled import elementwise as elementwise_kernels
from .compiled.dispatch import accelerated

__all__ = ["coerce_fields", "require_at_most", "require_positive", "require_nonnegative", "unit_actions"]

_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))
_UNIT = np.ones(3)  # the actions' bounds, ±1 per channel


def coerce_fields(obj: Any) -> None:
    """Check the types of a frozen dataclass's ``float`` and ``int`` fields before any range check:
    a number passes (an int where a float is declared too); a string that spells a number
    (``"5e-3"``: YAML 1.1 reads scientific notation without a dot as a string) becomes that
    number; anything else — a bool, an unparsable string, a list, None — is a ``ValueError``
    that names the field and what it got."""
    for f in dataclasses.fields(obj):
        kind = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
        if kind not in ("float", "int"):
            continue
        value = getattr(obj, f.name)
        where = f"{type(obj).__name__}.{f.name}"
        if isinstance(value, bool) or not isinstance(value, (numbers.Real, str)):
            raise ValueError(f"{where} must be a number, got {value!r} ({type(value).__name__})")
        if isinstance(value, str):
            try:
                number = float(value)
            except ValueError:
                raise ValueError(f"{where} must be a number, got {value!r}") from None
            if kind == "int":
                if not (np.isfinite(number) and number == int(number)):
                    raise ValueError(f"{where} must be a whole number, got {value!r}")
                number = int(number)
            object.__setattr__(obj, f.name, number)
        elif kind == "int" and not isinstance(value, numbers.Integral):
            if not (np.isfinite(value) and value == int(value)):
                raise ValueError(f"{where} must be a whole number, got {value!r}")
            object.__setattr__(obj, f.name, int(value))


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


def require_at_most(obj: Any, name: str, bound: float, unit: str, why: str) -> None:
    """Raise ``ValueError`` if any entry of the field ``name`` exceeds ``bound`` in magnitude: a
    value that large cannot be meant (``why`` says what it would be) and would overflow the
    simulation's arithmetic."""
    value = np.abs(np.asarray(getattr(obj, name), dtype=float))
    if np.any(value > bound):
        raise ValueError(
            f"{type(obj).__name__}.{name} must be at most {bound:g}{' ' + unit if unit else ''} in magnitude ({why}), "
            f"got {getattr(obj, name)!r}"
        )


def _unit_actions_kernel(actions, rows: int) -> np.ndarray:
    # the check and np.clip's values in one pass (a NaN: the reference says what is wrong)
    clipped, bad = elementwise_kernels.saturate_finite(actions, _UNIT)
    return clipped if bad < 0 else unit_actions.reference(actions, rows)


@accelerated(
    _unit_actions_kernel,
    eligible=lambda actions, rows: (
        type(actions) is np.ndarray
        and actions.shape == (rows, 3)
        and actions.dtype in _FLOATS
        and actions.flags.c_contiguous
    ),
)
def unit_actions(actions, rows: int) -> np.ndarray:
    """A front's normalised actions (rows, 3), checked (shape, finite) and clipped to [-1, 1],
    as float64; a clear ``ValueError`` for a wrong shape or a non-finite value."""
    a = np.asarray(actions, dtype=float)
    if a.shape != (rows, 3):
        raise ValueError(
            f"actions must have shape ({rows}, 3) (one row per scene × agent: surge, pitch, "
            f"yaw in [-1, 1]), got {a.shape}"
        )
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0].tolist()
        raise ValueError(f"actions must be finite; found {a[tuple(bad)]} at row {bad[0]}")
    return np.clip(a, -1.0, 1.0)
