"""Tuned gain presets: the expert's and the HOV autopilot's gains that ``escort-env tune`` found.

A tuned preset is a JSON file in ``escort_env/gains/`` (shipped with the package) or any folder
named by ``ESCORT_ENV_GAINS``: the escorts' ``Gains`` and the HOV autopilot's, each written as
the fields that differ from the ``default`` preset, and how they were found (the conditions,
the tuning seeds, the command). Its name works wherever a gain preset's does:

    >>> from escort_env.tuned import resolve_gains, tuned_presets
    >>> resolve_gains("default") == resolve_gains(None)
    True
    >>> sorted(tuned_presets())  # doctest: +SKIP
    ['tuned-harsh', 'tuned-realistic']

``make_expert(spec, B, gains="tuned-realistic")`` gives the escorts' gains; a scenario's
``autopilot: tuned-realistic`` (``--set autopilot=tuned-realistic``) the HOV's; ``escort-env run
--gains tuned-realistic`` and ``escort-env evaluate`` set both.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from .core.control.adaptive import GAIN_PRESETS, Gains
from .data_files import read_data_file

__all__ = ["TunedPreset", "GAINS_DIR", "tuned_presets", "resolve_gains", "resolve_autopilot", "gains_fields"]

#: the shipped presets' folder
GAINS_DIR = Path(__file__).resolve().parent / "gains"
PREFIX = "tuned-"


@dataclass(frozen=True)
class TunedPreset:
    """Attributes:
    name: ``tuned-…``, the file's stem.
    escorts: the formation law's gains; hov: the HOV autopilot's.
    found: how they were found (conditions, seeds, objective, command), as the file says.
    """

    name: str
    escorts: Gains
    hov: Gains
    found: Mapping[str, Any]


def gains_fields(gains: Gains) -> dict[str, Any]:
    """The fields of ``gains`` that differ from the ``default`` preset's (what a file holds)."""
    base = GAIN_PRESETS["default"]
    return {
        f.name: getattr(gains, f.name)
        for f in dataclasses.fields(Gains)
        if getattr(gains, f.name) != getattr(base, f.name)
    }


def _build(fields: Any, where: str) -> Gains:
    if not isinstance(fields, Mapping):
        raise ValueError(f"{where} must be a mapping of Gains fields, got {type(fields).__name__}")
    valid = {f.name for f in dataclasses.fields(Gains)}
    unknown = sorted(set(fields) - valid)
    if unknown:
        raise ValueError(f"{where}: unknown Gains field {unknown[0]!r}; expected some of {', '.join(sorted(valid))}")
    return dataclasses.replace(GAIN_PRESETS["default"], **fields)


def read_preset(path: str | Path) -> TunedPreset:
    """One tuned preset file, checked (``ValueError`` naming the file and the field)."""
    path = Path(path)
    data = read_data_file(path, "tuned gain preset")
    if not isinstance(data, Mapping) or "escorts" not in data or "hov" not in data:
        raise ValueError(f"tuned gain preset {str(path)!r} must hold 'escorts' and 'hov' gains")
    return TunedPreset(
        name=path.stem,
        escorts=_build(data["escorts"], f"{path.name}: escorts"),
        hov=_build(data["hov"], f"{path.name}: hov"),
        found=dict(data.get("found", {})),
    )


@functools.lru_cache(maxsize=None)
def _presets_in(folders: tuple[str, ...]) -> dict[str, TunedPreset]:
    out: dict[str, TunedPreset] = {}
    for folder in folders:
        for path in sorted(Path(folder).glob(f"{PREFIX}*.json")):
            out[path.stem] = read_preset(path)
    return out


def tuned_presets() -> dict[str, TunedPreset]:
    """Every tuned preset: the package's, then those of ``ESCORT_ENV_GAINS`` (a folder; its
    files win on a shared name)."""
    folders = [str(GAINS_DIR)]
    extra = os.environ.get("ESCORT_ENV_GAINS")
    if extra:
        folders.append(extra)
    return dict(_presets_in(tuple(folders)))


def _names() -> list[str]:
    return sorted(GAIN_PRESETS) + sorted(tuned_presets())


def resolve_gains(value: Gains | str | None) -> Gains:
    """The escorts' gains of a preset name (``default``, ``paper``, ``plain``, ``tuned-…``), a
    ``Gains`` as it is, None as ``default``."""
    if value is None:
        return GAIN_PRESETS["default"]
    if isinstance(value, Gains):
        return value
    if isinstance(value, str) and value in GAIN_PRESETS:
        return GAIN_PRESETS[value]
    if isinstance(value, str) and value.startswith(PREFIX) and value in tuned_presets():
        return tuned_presets()[value].escorts
    raise ValueError(f"unknown gain preset {value!r}; expected one of {_names()}")


def resolve_autopilot(value: Gains | str) -> Gains:
    """The HOV autopilot's gains of a preset name (a tuned preset's ``hov``) or a ``Gains``."""
    if isinstance(value, str) and value.startswith(PREFIX) and value in tuned_presets():
        return tuned_presets()[value].hov
    if isinstance(value, Gains) or (isinstance(value, str) and value in GAIN_PRESETS):
        return resolve_gains(value)
    raise ValueError(f"autopilot must be Gains or a preset name, one of {_names()}; got {value!r}")
