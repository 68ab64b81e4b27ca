"""Command-line options from a config dataclass: one flag per field, same name, its docstring line as help.

``escort-env train`` (``TrainConfig``) and ``escort-env train --engine rllib`` (``RLlibConfig``)
both build their options here, so the environment's flags (``EnvOptions``' fields) read and
parse the same under either engine. Every flag's default is None ("not given"), so that a
``--config`` file or a resumed run's saved config supplies what the command line leaves out.
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

__all__ = ["add_config_arguments", "field_help", "given_fields", "weight"]


def field_help(cls: type) -> dict[str, str]:
    """Each field's line of the ``Attributes:`` sections of ``cls``'s docstrings and its bases'
    (the class that declares a field documents it)."""
    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        doc = klass.__dict__.get("__doc__") or ""
        if "Attributes:" not in doc:
            continue
        current = None
        for line in doc.split("Attributes:")[-1].splitlines():
            head, sep, text = line.strip().partition(": ")
            names = [n.strip() for n in head.split(",")]
            if sep and all(n.isidentifier() for n in names):
                current = names
                for n in names:
                    out[n] = text
            elif current and line.strip():
                for n in current:
                    out[n] += " " + line.strip()
    return out


def weight(text: str) -> tuple[str, float]:
    """``NAME=WEIGHT`` (a reward weight) as a pair."""
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected NAME=WEIGHT (e.g. escort=2.0), got {text!r}")
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NAME=WEIGHT (e.g. escort=2.0), got {text!r}") from None


def _flag_options(f: dataclasses.Field, default: Any) -> tuple[str, dict[str, Any]]:
    """The flag of field ``f`` and its ``add_argument`` options."""
    flag = "--" + f.name.rstrip("_").replace("_", "-")
    if f.name == "overrides":
        return "--set", {"nargs": "*", "metavar": "KEY=VALUE"}
    if isinstance(default, dict):
        return flag, {"nargs": "*", "metavar": "NAME=WEIGHT", "type": weight}
    if isinstance(default, bool):
        return flag, {"action": argparse.BooleanOptionalAction}
    if f.name == "mixture":
        return flag, {"nargs": "+", "metavar": "SCENARIO:PRESET"}
    if f.name == "net_arch":
        return flag, {"type": int, "nargs": "*", "metavar": "WIDTH"}  # none: a linear policy
    if f.name == "disturbance_magnitude":
        return flag, {"type": float, "nargs": 2, "metavar": ("LOW", "HIGH")}
    if isinstance(default, tuple):
        return flag, {"type": int, "nargs": "+"}
    if default is not None:
        return flag, {"type": type(default)}
    # a None default (torch_threads, hov_gain_bound, escort_policy, address): the type its annotation names
    return flag, {"type": next((t for t in (float, str, int) if t.__name__ in str(f.type)), int)}


def add_config_arguments(parser: argparse.ArgumentParser, cls: type, choices: dict[str, tuple] | None = None) -> None:
    """One flag per field of the config dataclass ``cls`` (``choices``: a field's allowed values),
    plus each old name of a renamed field (``cls.RENAMED``) as another spelling of its flag, left
    out of the help."""
    docs, defaults = field_help(cls), cls()
    aliases: dict[str, list[str]] = {}
    for old, new in getattr(cls, "RENAMED", {}).items():
        aliases.setdefault(new, []).append("--" + old.replace("_", "-"))
    for f in dataclasses.fields(cls):
        default = getattr(defaults, f.name)
        flag, extra = _flag_options(f, default)
        if choices and f.name in choices:
            extra["choices"] = choices[f.name]
        shown = " ".join(default) if f.name == "overrides" else default
        text = f"{docs.get(f.name, '')} (default: {shown})".replace("%", "%%")
        parser.add_argument(flag, dest=f.name, default=None, help=text, **extra)
        for old in aliases.get(f.name, ()):
            parser.add_argument(old, dest=f.name, default=None, help=argparse.SUPPRESS, **extra)


def given_fields(args: argparse.Namespace, cls: type) -> dict[str, Any]:
    """The fields of ``cls`` that the command line gave (a reward as a dict)."""
    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(cls) if getattr(args, f.name, None) is not None}
    if "reward" in given:
        given["reward"] = dict(given["reward"])
    return given
