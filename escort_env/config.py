"""Configuration: frozen dataclasses, built from keyword arguments or a YAML/JSON file.

The tree is ``EscortConfig`` → ``vehicle`` (``VehicleParams``), ``sim`` (``SimParams``),
``formation`` (``FormationSpec``), ``initial`` (``InitialSpec``). Every field documents its
unit. An unknown key anywhere is a ``ValueError`` that names the key and the valid ones.

    >>> cfg = make_config(sim={"control_dt": 0.002, "substeps": 2})
    >>> cfg = with_overrides(cfg, ["formation.scale=0.8", "vehicle.mass=12"])
    >>> cfg.sim.control_dt, cfg.vehicle.mass
    (0.002, 12)
    >>> import os, tempfile
    >>> path = os.path.join(tempfile.mkdtemp(), "scene.yaml")
    >>> save_config(cfg, path)               # YAML or JSON, by the suffix
    >>> load_config(path) == cfg             # the same schema, nested mappings
    True

The core parameter classes (``VehicleParams``, ``SimParams``) live in ``escort_env.core`` so
that the core imports nothing else of the project; this module composes them.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

from .core.control.formation import Formation, make_formation
from .core.physics.dynamics import VehicleParams
from .core.physics.state import InitialConditions, SimParams
from .core.validation import coerce_fields, require_at_most
from .data_files import parse_yaml, read_data_file

__all__ = [
    "VehicleParams",
    "SimParams",
    "FormationSpec",
    "InitialSpec",
    "EscortConfig",
    "PAPER_INITIAL_SURGE",
    "make_config",
    "from_dict",
    "to_dict",
    "load_config",
    "save_config",
    "with_overrides",
    "replace_field",
    "parse_override",
]

#: Initial surge speeds of the paper's 9 vehicles (§5.1) [m/s].
PAPER_INITIAL_SURGE = (0.0, 0.15, 0.45, 0.35, 0.35, 0.5, 0.25, 0.35, 0.25)


@dataclass(frozen=True)
class FormationSpec:
    """Which nominal formation the escorts hold.

    Attributes:
        name: ``cube`` (8 escorts, paper §5), ``tetrahedron`` (4 escorts) or ``triangle``
            (leader + 2, the pool experiment), or ``custom`` with ``offsets``.
        scale: uniform factor on the named shape's default size (cube edge 10 m,
            tetrahedron radius 5 m, triangle 6/6/10 m) [-].
        offsets: for ``custom``: nominal hand positions relative to the HOV, (n, 3) [m], the
            HOV last and at the origin.
    """

    name: str = "cube"
    scale: float = 1.0
    offsets: tuple[tuple[float, float, float], ...] | None = None

    def __post_init__(self) -> None:
        coerce_fields(self)
        if self.name != "custom":
            make_formation(self.name)  # validates the name with a clear message
            if self.offsets is not None:
                raise ValueError("FormationSpec.offsets is only used with name='custom'")
        elif self.offsets is None:
            raise ValueError("FormationSpec(name='custom') needs offsets: (n, 3) positions relative to the HOV")
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"FormationSpec.scale must be a finite positive factor, got {self.scale!r}")
        require_at_most(self, "scale", 100.0, "", "a formation kilometres across")

    def build(self) -> Formation:
        """The formation, with its minimally rigid edges."""
        if self.name == "custom":
            return Formation.from_offsets("custom", self.scale * np.asarray(self.offsets, dtype=float))
        shape = make_formation(self.name)
        return Formation.from_offsets(self.name, self.scale * shape.offsets)


@dataclass(frozen=True)
class InitialSpec:
    """Initial state of a scene around the formation's desired positions (paper §5.1).

    Attributes:
        start: the HOV's initial hand position [m]; the escorts start at their formation
            offsets around it.
        position_noise: half-width of the uniform perturbation of every coordinate [m].
        attitude: ``random`` (pitch and yaw in [0, 2π), as the paper) or ``aligned``.
        heading: initial yaw for ``aligned`` [rad].
        attitude_noise: half-width of the attitude perturbation for ``aligned`` [rad].
        initial_surge: surge speeds [m/s], one per vehicle or one for all; ``None`` gives
            the paper's speeds for the 9-vehicle cube and 0 otherwise.
    """

    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    position_noise: float = 0.5
    attitude: str = "random"
    heading: float = 0.0
    attitude_noise: float = 0.0
    initial_surge: tuple[float, ...] | float | None = None

    def conditions(self, formation: Formation) -> InitialConditions:
        n = formation.num_vehicles
        surge = self.initial_surge
        if surge is None:
            surge = PAPER_INITIAL_SURGE if n == len(PAPER_INITIAL_SURGE) else 0.0
        elif not np.isscalar(surge) and len(surge) != n:
            raise ValueError(f"initial.initial_surge needs 1 or {n} values (one per vehicle), got {len(surge)}")
        start = np.asarray(self.start, dtype=float)
        if start.shape != (3,):
            raise ValueError(f"initial.start must be 3 numbers [m], got {self.start!r}")
        return InitialConditions(
            hand_positions=tuple(map(tuple, formation.offsets + start)),
            position_noise=self.position_noise,
            attitude=self.attitude,
            heading=self.heading,
            attitude_noise=self.attitude_noise,
            initial_surge=surge,
        )


@dataclass(frozen=True)
class EscortConfig:
    """Everything that defines a simulated escort scene.

    Attributes:
        vehicle: rigid-body parameters of every vehicle (paper §5.1).
        sim: integration, actuation and safety parameters.
        formation: the nominal formation.
        initial: how scenes start.
    """

    vehicle: VehicleParams = field(default_factory=VehicleParams)
    sim: SimParams = field(default_factory=SimParams)
    formation: FormationSpec = field(default_factory=FormationSpec)
    initial: InitialSpec = field(default_factory=InitialSpec)

    #: RK4's stability bound on |λ| h for a real, decaying mode λ (h: the substep) [-]
    RK4_STABLE = 2.78

    def __post_init__(self) -> None:
        if self.sim.integrator == "rk4":
            # the damping modes of M̄ η̇ = −D̄ η (eq. 3b); RK4 substeps longer than 2.78 of their
            # fastest time constant grow without bound instead of decaying
            rates = np.abs(
                np.linalg.eigvals(np.linalg.solve(np.diag(self.vehicle.inertia_diag), self.vehicle.damping_matrix))
            )
            fastest = float(rates.max())
            h = self.sim.physics_dt
            if h * fastest > self.RK4_STABLE:
                need = int(np.ceil(self.sim.control_dt * fastest / self.RK4_STABLE))
                raise ValueError(
                    f"sim.integrator=rk4 with {h:g} s substeps is unstable for this vehicle: its fastest damping "
                    f"mode has a {1.0 / fastest:.3g} s time constant and RK4 needs substeps under "
                    f"{self.RK4_STABLE / fastest:.3g} s; "
                    f"set sim.substeps >= {need} (at sim.control_dt={self.sim.control_dt:g}) or sim.integrator=exact"
                )

    def build_formation(self) -> Formation:
        return self.formation.build()

    def initial_conditions(self) -> InitialConditions:
        return self.initial.conditions(self.build_formation())

    # Convenience spellings of the module functions.
    @classmethod
    def from_file(cls, path: str | Path) -> "EscortConfig":
        return load_config(path)

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)

    def with_overrides(self, overrides: Mapping[str, Any] | Sequence[str]) -> "EscortConfig":
        return with_overrides(self, overrides)


def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _nested_dataclass(tp: Any) -> type | None:
    """The dataclass type behind an annotation (also inside Optional), else None."""
    if dataclasses.is_dataclass(tp):
        return tp
    for arg in typing.get_args(tp):
        if dataclasses.is_dataclass(arg):
            return arg
    return None


def _freeze(value: Any) -> Any:
    """Lists from YAML/JSON become tuples, so that frozen dataclasses stay hashable."""
    if isinstance(value, (list, tuple)):
        return tuple(_freeze(v) for v in value)
    return value


def from_dict(cls: type, data: Mapping[str, Any], where: str = "") -> Any:
    """Build the dataclass ``cls`` from a nested mapping; unknown keys are a ``ValueError``."""
    if isinstance(data, cls):
        return data
    if not isinstance(data, Mapping):
        raise ValueError(f"config section {where or cls.__name__!r} must be a mapping, got {type(data).__name__}")
    types = _field_types(cls)
    valid = [f.name for f in dataclasses.fields(cls)]
    unknown = [k for k in data if k not in valid]
    if unknown:
        key = f"{where}.{unknown[0]}" if where else str(unknown[0])
        raise ValueError(f"unknown config key {key!r}; valid keys{' of ' + where if where else ''}: {', '.join(valid)}")
    kwargs = {}
    for key, value in data.items():
        sub = _nested_dataclass(types[key])
        path = f"{where}.{key}" if where else key
        if sub is not None and isinstance(value, Mapping):
            kwargs[key] = from_dict(sub, value, path)
        else:
            kwargs[key] = _freeze(value)
    try:
        return cls(**kwargs)
    except TypeError as err:
        raise ValueError(f"bad config section {where or cls.__name__!r}: {err}") from None


def to_dict(cfg: Any) -> dict[str, Any]:
    """Plain nested dict (lists, floats) of a config, ready for YAML or JSON."""

    def plain(value: Any) -> Any:
        if isinstance(value, tuple):
            return [plain(v) for v in value]
        return value

    out = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        out[f.name] = to_dict(value) if dataclasses.is_dataclass(value) else plain(value)
    return out


def make_config(config: EscortConfig | Mapping[str, Any] | None = None, **kwargs: Any) -> EscortConfig:
    """An ``EscortConfig`` from an existing one or a mapping, then keyword overrides.

    Keywords are sections (``sim={"control_dt": 0.002}``), whole dataclasses
    (``vehicle=VehicleParams(mass=12)``) or dotted keys passed as a mapping
    (``**{"sim.control_dt": 0.002}``).
    """
    if config is None:
        cfg = EscortConfig()
    elif isinstance(config, EscortConfig):
        cfg = config
    else:
        cfg = from_dict(EscortConfig, config)
    dotted = {k: v for k, v in kwargs.items() if "." in k}
    sections = {k: v for k, v in kwargs.items() if "." not in k}
    if sections:
        merged = to_dict(cfg)
        for key, value in sections.items():
            if key not in merged:
                raise ValueError(f"unknown config key {key!r}; valid keys: {', '.join(merged)}")
            if isinstance(value, Mapping):
                merged[key] = {**merged[key], **value}
            else:
                merged[key] = to_dict(value) if dataclasses.is_dataclass(value) else value
        cfg = from_dict(EscortConfig, merged)
    return with_overrides(cfg, dotted) if dotted else cfg


def replace_field(obj: Any, field: str, value: Any, key: str, section: str) -> Any:
    """A copy of the frozen dataclass ``obj`` (a scenario's ``section``) with ``field`` set to
    ``value`` (a list as a tuple): one override ``key`` of a section. An unknown field is an
    error that names the section's fields."""
    names = [f.name for f in dataclasses.fields(obj)]
    if field not in names:
        raise ValueError(f"unknown scenario key {key!r}; valid keys of {section}: {', '.join(names)}")
    return dataclasses.replace(obj, **{field: tuple(value) if isinstance(value, list) else value})


def parse_override(item: str) -> tuple[str, Any]:
    """``"a.b=value"`` → ``("a.b", value)`` with the value parsed as a YAML scalar or list."""
    if "=" not in item:
        raise ValueError(f"override {item!r} must look like key=value (e.g. sim.control_dt=0.002)")
    key, raw = item.split("=", 1)
    try:
        value = parse_yaml(raw)
    except (yaml.YAMLError, RecursionError) as err:
        problem = getattr(err, "problem", None) or str(err).split(",")[0] or type(err).__name__
        raise ValueError(f"override {item!r}: its value is not a YAML value ({problem})") from None
    return key.strip(), value


def with_overrides(cfg: EscortConfig, overrides: Mapping[str, Any] | Sequence[str]) -> EscortConfig:
    """Apply dotted-key overrides: ``{"sim.control_dt": 0.002}`` or ``["sim.control_dt=0.002"]``.

    String values of the list form are parsed as YAML scalars (numbers, booleans, lists).
    """
    items = dict(parse_override(s) for s in overrides) if not isinstance(overrides, Mapping) else dict(overrides)
    data = to_dict(cfg)
    for key, value in items.items():
        parts = key.split(".")
        node = data
        for depth, part in enumerate(parts):
            if not isinstance(node, dict) or part not in node:
                where = ".".join(parts[:depth]) or "the config"
                valid = ", ".join(node) if isinstance(node, dict) else "(none: not a section)"
                raise ValueError(f"unknown config key {key!r}: no {part!r} in {where}; valid keys: {valid}")
            if depth == len(parts) - 1:
                if isinstance(node[part], dict) and not isinstance(value, Mapping):
                    raise ValueError(
                        f"config key {key!r} is a section ({', '.join(node[part])}); set one of its keys, "
                        f"e.g. {key}.{next(iter(node[part]))}=VALUE"
                    )
                node[part] = value
            else:
                node = node[part]
    return from_dict(EscortConfig, data)


def load_config(path: str | Path) -> EscortConfig:
    """Read an ``EscortConfig`` from a ``.yaml``/``.yml`` or ``.json`` file."""
    path = Path(path)
    if path.suffix.lower() not in (".yaml", ".yml", ".json"):
        raise ValueError(f"config file {str(path)!r}: expected a .yaml, .yml or .json file")
    data = read_data_file(path, "config file") or {}
    if not isinstance(data, Mapping):
        raise ValueError(f"config file {str(path)!r} must hold a mapping")
    return from_dict(EscortConfig, data)


def save_config(cfg: EscortConfig, path: str | Path) -> None:
    """Write a config as YAML or JSON, by the file's suffix."""
    path = Path(path)
    data = to_dict(cfg)
    if path.suffix.lower() == ".json":
        path.write_text(json.dumps(data, indent=2))
    else:
        path.write_text(yaml.safe_dump(data, sort_keys=False))
