"""Field checks shared by the parameter dataclasses: one message format everywhere."""

from __future__ import annotations

import dataclasses
import numbers
from typing import Any, Iterable

import numpy as np

from .compiled import elementwise as elementwise_kernels
from .compiled.dispatch import accelerated
from .compiled.settings import env_number

__all__ = [
    "coerce_fields",
    "require_at_least",
    "require_at_most",
    "require_positive",
    "require_nonnegative",
    "unit_actions",
    "MAX_COORDINATE",
    "MAX_LENGTH",
    "MIN_LENGTH",
    "MAX_SPEED",
    "MAX_ACCEL",
    "MAX_RATE",
    "MAX_TIME",
    "MAX_ANGLE",
    "MAX_GAIN",
]

_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))
_UNIT = np.ones(3)  # the actions' bounds, ±1 per channel


#: The physical scales the parameters' bounds derive from. Within them every quantity the
#: simulation forms (a position, a speed, a squared distance, a gain times an error) stays many
#: orders of magnitude inside float64 and inside the observations' bound; ``tests/test_bounds.py``
#: steps every numeric field at the largest and smallest value accepted.
#: a coordinate [m]: a scene within 100 km of its origin
MAX_COORDINATE = 1.0e5
#: a length, radius or distance [m]: the ocean's depth
MAX_LENGTH = 1.0e4
#: a length something is divided by [m]: one millimetre
MIN_LENGTH = 1.0e-3
#: a speed [m/s]: ~100 knots, faster than any vessel (the obstacles' bound too)
MAX_SPEED = 50.0
#: an acceleration [m/s²]: 10 g
MAX_ACCEL = 100.0
#: a rate, frequency or bandwidth [1/s, rad/s]: beyond any thruster's response
MAX_RATE = 1.0e3
#: a duration or time constant [s]: some four months, longer than any episode
MAX_TIME = 1.0e7
#: an angle [rad]: beyond ±1000 rad an angle only loses digits
MAX_ANGLE = 1.0e3
#: a gain or weight [-]: one that saturates on any error
MAX_GAIN = 1.0e6

#: the largest integer a field takes (beyond it numpy cannot hold it, and no count or size is that large)
_LARGEST_INT = 2**63 - 1


#: The work one simulation may be asked for before it is refused up front, with the numbers: a
#: batch of at most ``MAX_SCENES`` scenes (about 30 kB each: 65536 take some 2 GB) and episodes of
#: at most ``MAX_EPISODE_STEPS`` control periods (a day of 10 ms periods is 8.6e6). Raise them
#: knowingly with ``ESCORT_ENV_MAX_SCENES`` / ``ESCORT_ENV_MAX_STEPS``.
MAX_SCENES = int(env_number("ESCORT_ENV_MAX_SCENES", 65536, 1, 2**40, whole=True))
MAX_EPISODE_STEPS = int(env_number("ESCORT_ENV_MAX_STEPS", 10_000_000, 1, 2**62, whole=True))


def require_work_budget(num_scenes: int | None = None, steps: int | float | None = None) -> None:
    """A ``ValueError`` with the numbers if a batch or an episode exceeds the work budget above."""
    if num_scenes is not None and num_scenes > MAX_SCENES:
        raise ValueError(
            f"{num_scenes} scenes exceed the batch budget of {MAX_SCENES} (about 30 kB each); "
            "set ESCORT_ENV_MAX_SCENES to allow more"
        )
    if steps is not None and steps > MAX_EPISODE_STEPS:
        raise ValueError(
            f"an episode of {steps:.3g} control periods exceeds the budget of {MAX_EPISODE_STEPS:.3g} "
            "(duration / sim.control_dt); set ESCORT_ENV_MAX_STEPS to allow more"
        )


def coerce_fields(obj: Any) -> None:
    """Check the types of a frozen dataclass's ``float``, ``int`` and ``bool`` fields before any
    range check: a number passes (an int where a float is declared too); a string that spells a
    number (``"5e-3"``: YAML 1.1 reads scientific notation without a dot as a string) becomes
    that number; a bool field takes ``True`` or ``False`` only (``"no"`` or ``"false"`` as a
    string would otherwise read as true); anything else — a bool for a number, an unparsable
    string, a list, None, an integer beyond 64 bits — is a ``ValueError`` that names the field
    and what it got. An optional field (``float | None``, ``int | None``) takes None too."""
    for f in dataclasses.fields(obj):
        kind = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
        optional = kind.endswith(" | None")
        kind = kind.removesuffix(" | None")
        if kind not in ("float", "int", "bool"):
            continue
        value = getattr(obj, f.name)
        if optional and value is None:
            continue
        where = f"{type(obj).__name__}.{f.name}"
        if kind == "bool":
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{where} must be true or false, got {value!r} ({type(value).__name__})")
            object.__setattr__(obj, f.name, bool(value))
            continue
        if isinstance(value, numbers.Integral) and not isinstance(value, bool) and abs(int(value)) > _LARGEST_INT:
            raise ValueError(f"{where} must be a number within ±{_LARGEST_INT:.3g}, got {len(str(value))} digits")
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


def require_at_least(obj: Any, name: str, bound: float, unit: str, why: str) -> None:
    """Raise ``ValueError`` if the field ``name`` (a number) is below ``bound``: ``why`` says
    what divides by it."""
    value = getattr(obj, name)
    if value < bound:
        raise ValueError(
            f"{type(obj).__name__}.{name} must be at least {bound:g}{' ' + unit if unit else ''} ({why}), got {value!r}"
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
    as float64; a clear ``ValueError`` for a wrong shape, a value that is not a real number (a
    string, a complex number: numpy would parse the one and drop the other's imaginary part) or a
    non-finite value."""
    raw = np.asarray(actions)
    if raw.dtype.kind not in "biuf":
        raise ValueError(f"actions must be real numbers (surge, pitch, yaw in [-1, 1]), got an array of {raw.dtype}")
    a = np.asarray(raw, dtype=float)
    if a.shape != (rows, 3):
        raise ValueError(
            f"actions must have shape ({rows}, 3) (one row per scene × agent: surge, pitch, "
            f"yaw in [-1, 1]), got {a.shape}"
        )
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0].tolist()
        raise ValueError(f"actions must be finite; found {a[tuple(bad)]} at row {bad[0]}")
    return np.clip(a, -1.0, 1.0)
