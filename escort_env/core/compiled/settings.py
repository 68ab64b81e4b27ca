"""The environment variables that tune the kernels' threads, each read once and checked.

A value that is not a number in its range is not fatal at import (where it would stop every
program that imports the package): it is ignored with one warning that names the variable, what
it got, what it expects and the default used instead.
"""

from __future__ import annotations

import math
import os
import warnings

__all__ = ["env_number"]


def env_number(name: str, default: float, low: float, high: float, whole: bool = False) -> float:
    """The number in environment variable ``name`` (``default`` where unset), within
    [``low``, ``high``] (a value above ``high`` is capped to it); ``whole``: an integer."""
    raw = os.environ.get(name)
    if raw is None:
        return default
    kind = "a whole number" if whole else "a number"
    try:
        value = float(raw)
        if whole and value != int(value):
            raise ValueError
    except (ValueError, OverflowError):
        value = math.nan
    if not (math.isfinite(value) and value >= low):
        warnings.warn(
            f"ignoring {name}={raw!r}: expected {kind} from {low:g} to {high:g}; using {default:g}",
            RuntimeWarning,
            stacklevel=2,
        )
        return default
    if value > high:
        warnings.warn(f"{name}={raw!r} is more than {high:g}; using {high:g}", RuntimeWarning, stacklevel=2)
        value = high
    return int(value) if whole else value
