"""Keywords that were renamed: the old name still works for one release, with a ``DeprecationWarning``.

One concept, one name: the HOV taking part as an agent is ``hov_is_agent`` everywhere (it was
``target_is_agent`` in the task, ``hov_residual`` in the residual environment and its training
config, ``control_target`` in the policies), and a residual on the HOV's autopilot is
``autopilot_residual`` (it was ``on_autopilot``). The residual's largest size is its ``bound``
(``residual_bound``, ``hov_gain_bound``: they were ``residual_scale`` and ``hov_gain_scale``, while
"scale" also named the formation's size factor and the disturbances' magnitude).

    >>> import warnings
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     renamed_kwargs("EscortSpec", {"target_is_agent": True}, HOV_IS_AGENT)
    {'hov_is_agent': True}
    >>> caught[0].category.__name__
    'DeprecationWarning'
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Mapping
from typing import Any, Callable, TypeVar

__all__ = [
    "AUTOPILOT_RESIDUAL",
    "ENV_OPTIONS",
    "HOV_IS_AGENT",
    "RESIDUAL_BOUNDS",
    "renamed_attributes",
    "renamed_keywords",
    "renamed_kwargs",
    "warn_renamed",
]

#: the HOV is an agent: its old names
HOV_IS_AGENT = {"target_is_agent": "hov_is_agent", "hov_residual": "hov_is_agent", "control_target": "hov_is_agent"}
#: the HOV's action is added to its autopilot's: its old name
AUTOPILOT_RESIDUAL = {"on_autopilot": "autopilot_residual"}
#: the largest residual (a fraction of the limits, or of a gain): "scale" also named the formation's
#: size factor and the disturbances' magnitude
RESIDUAL_BOUNDS = {"residual_scale": "residual_bound", "hov_gain_scale": "hov_gain_bound"}
#: the old names of a training environment's options (what a run's saved ``config.json`` may hold)
ENV_OPTIONS = {"target_is_agent": "hov_is_agent", "hov_residual": "hov_is_agent", **RESIDUAL_BOUNDS}

T = TypeVar("T")


def warn_renamed(owner: str, old: str, new: str, stacklevel: int = 4) -> None:
    """The ``DeprecationWarning`` that ``owner``'s ``old`` is now ``new``."""
    warnings.warn(
        f"{owner}: {old!r} is now called {new!r}; the old name goes in the next release",
        DeprecationWarning,
        stacklevel=stacklevel,
    )


def renamed_kwargs(owner: str, kwargs: Mapping[str, Any], renames: Mapping[str, str]) -> dict[str, Any]:
    """``kwargs`` with each old name of ``renames`` (old → new) replaced by its new one, warned
    about; an old and a new name of one keyword given together is an error."""
    out = dict(kwargs)
    for old, new in renames.items():
        if old in out:
            if new in out:
                raise TypeError(
                    f"{owner}: {old!r} and {new!r} are one keyword (the old and the new name); give {new!r}"
                )
            warn_renamed(owner, old, new)
            out[new] = out.pop(old)
    return out


def renamed_keywords(renames: Mapping[str, str]) -> Callable[[T], T]:
    """A decorator: the function (or the class's ``__init__``) also takes the old names of ``renames``."""

    def wrap(target: Any) -> Any:
        func = target.__init__ if isinstance(target, type) else target
        owner = target.__qualname__
        old = frozenset(renames)

        @functools.wraps(func)
        def call(*args: Any, **kwargs: Any) -> Any:
            if kwargs and not old.isdisjoint(kwargs):  # the common call pays one set test
                kwargs = renamed_kwargs(owner, kwargs, renames)
            return func(*args, **kwargs)

        if isinstance(target, type):
            target.__init__ = call
            return target
        return call

    return wrap


def renamed_attributes(renames: Mapping[str, str]) -> Callable[[type[T]], type[T]]:
    """A class decorator: each old name of ``renames`` reads the new attribute, warned about."""

    def wrap(cls: type[T]) -> type[T]:
        for old, new in renames.items():

            def read(self: Any, old: str = old, new: str = new) -> Any:
                warn_renamed(type(self).__name__, old, new)
                return getattr(self, new)

            setattr(cls, old, property(read, doc=f"Deprecated: ``{new}``."))
        return cls

    return wrap
