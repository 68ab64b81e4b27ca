"""``EscortSpec``: what an escort task is, resolved once from (scenario, overrides, duration,
reward, termination) and shared by every front (PettingZoo, VecEnv, residual, single-agent).

    >>> spec = EscortSpec.make("spiral", overrides=["disturbances=realistic"], max_cycles=3000)
    >>> spec.num_agents, spec.agents[:2], spec.control_dt
    (8, ('escort_0', 'escort_1'), 0.01)
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from ..config import EscortConfig
from ..core.control.formation import Formation
from ..core.renamed import renamed_attributes, renamed_keywords, renamed_kwargs
from ..core.rules.reward import RewardWeights
from ..core.validation import (
    coerce_fields,
    require_at_least,
    require_at_most,
    require_positive,
    require_work_budget,
)
from ..scenarios import Scenario, make_scenario

__all__ = ["ACTION_MODES", "EscortSpec"]


#: observation slots for obstacles beyond this would make every observation huge for no sensor's sake
MAX_OBSTACLE_SLOTS = 256


#: what an action can mean (``EscortSpec.action_mode``)
ACTION_MODES = ("force", "velocity")
#: old keyword names (``core.renamed``)
RENAMED = {"target_is_agent": "hov_is_agent"}


@renamed_attributes(RENAMED)
@renamed_keywords(RENAMED)
@dataclass(frozen=True)
class EscortSpec:
    """One escort task.

    Attributes:
        scenario: the world (its overrides already applied).
        max_cycles: control periods per episode (truncation).
        hov_is_agent: the HOV is an agent too (named ``hov``) instead of following its autopilot.
        reward_weights: ``core.reward.RewardWeights``.
        num_obstacles: obstacle slots in an observation (the nearest ones).
        sensor_range: obstacles farther than this are not observed [m].
        max_edge_error: an episode ends when an edge error exceeds this [m] (``inf``: never).
        terminate_on_contact: an episode ends at any contact (off: the contact is penalised and
            the episode goes on — fixed-length evaluation episodes).
        action_mode: what an action means: ``force`` (the default: τ̄ as a fraction of the
            actuator limits, one control tick per step) or ``velocity`` (the hand point's velocity
            as a fraction of ``max_speed``, held for ``decision_period`` ticks and tracked by
            each vehicle's own loop, ``core.control.velocity_loop``).
        decision_period: control ticks per step in velocity mode.
        max_speed: the hand speed an action of ±1 commands on each axis in velocity mode [m/s].
        velocity_gain: the velocity loop's gain k_a [kg/s] (bandwidth k_a / m: 1.5 /s on the
            nominal 10 kg vehicle; on the spiral the velocity expert's formation RMSE is 2 m at
            8 kg/s, 5 mm at 15, and at 30 some held commands end in a limit cycle of the vehicle's
            attitude, 0.34 m/s off).
    """

    scenario: Scenario
    max_cycles: int
    hov_is_agent: bool = False
    reward_weights: RewardWeights = field(default_factory=RewardWeights)
    num_obstacles: int = 4
    sensor_range: float = 30.0
    max_edge_error: float = 20.0
    terminate_on_contact: bool = True
    action_mode: str = "force"
    decision_period: int = 10
    max_speed: float = 1.5
    velocity_gain: float = 15.0

    def __post_init__(self) -> None:
        coerce_fields(self)
        if not isinstance(self.scenario, Scenario):
            raise ValueError(f"EscortSpec.scenario must be a Scenario, got {type(self.scenario).__name__}")
        if not isinstance(self.reward_weights, RewardWeights):
            raise ValueError(f"reward_weights must be RewardWeights, got {type(self.reward_weights).__name__}")
        for name, least in (("max_cycles", 1), ("num_obstacles", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
                raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")
            object.__setattr__(self, name, int(value))
        require_work_budget(steps=self.max_cycles)
        if self.num_obstacles > MAX_OBSTACLE_SLOTS:
            raise ValueError(
                f"num_obstacles must be at most {MAX_OBSTACLE_SLOTS} observed obstacles (8 values each per agent), "
                f"got {self.num_obstacles}"
            )
        for name in ("sensor_range", "max_edge_error"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float, np.floating)) and value > 0):
                raise ValueError(f"{name} must be a number > 0 [m], got {value!r}")
            object.__setattr__(self, name, float(value))
        for name in ("hov_is_agent", "terminate_on_contact"):
            object.__setattr__(self, name, bool(getattr(self, name)))
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {self.action_mode!r}")
        # coerce_fields has checked their types: only the ranges are left
        require_at_least(self, "decision_period", 1, "control ticks", "a decision of no control tick")
        require_at_most(self, "decision_period", 1000, "control ticks", "one velocity held for 10 s at 10 ms")
        require_positive(self, ("max_speed", "velocity_gain"))
        require_at_most(self, "max_speed", 50.0, "m/s", "a hand point faster than any vehicle")
        require_at_most(self, "velocity_gain", 1e5, "kg/s", "a loop far beyond any thruster's bandwidth")

    @classmethod
    def make(
        cls,
        scenario: str | Scenario = "spiral",
        overrides: Sequence[str] | Mapping[str, Any] = (),
        max_cycles: int | None = None,
        **options: Any,
    ) -> "EscortSpec":
        """A spec from a scenario name (or ``Scenario``) and ``key=value`` overrides (as
        ``escort-env run --set``); ``max_cycles`` defaults to the scenario's duration;
        ``options``: the other fields (``reward_weights`` may be a mapping of weights)."""
        sc = make_scenario(scenario) if isinstance(scenario, str) else scenario
        if not isinstance(sc, Scenario):
            raise ValueError(f"scenario must be a name or a Scenario, got {type(scenario).__name__}")
        sc = sc.with_overrides(overrides) if overrides else sc
        options = renamed_kwargs("EscortSpec.make", options, RENAMED)
        unknown = sorted(set(options) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            valid = [f.name for f in dataclasses.fields(cls) if f.name not in ("scenario", "max_cycles")]
            raise ValueError(f"unknown task option {unknown[0]!r}; expected one of {', '.join(valid)}")
        weights = options.get("reward_weights")
        if weights is None:
            options.pop("reward_weights", None)
        elif isinstance(weights, Mapping):
            options["reward_weights"] = RewardWeights(**weights)
        if max_cycles is None:
            max_cycles = int(round(sc.duration / sc.with_config().sim.control_dt))
        return cls(scenario=sc, max_cycles=max_cycles, **options)

    @classmethod
    def resolve(
        cls,
        spec: "EscortSpec | None",
        scenario: str | Scenario = "spiral",
        overrides: Sequence[str] | Mapping[str, Any] = (),
        max_cycles: int | None = None,
        **options: Any,
    ) -> "EscortSpec":
        """What a front is given: a ready ``spec``, or the pieces ``make`` builds one from."""
        if spec is None:
            return cls.make(scenario, overrides, max_cycles, **options)
        if not isinstance(spec, cls):
            raise ValueError(f"spec must be an EscortSpec, got {type(spec).__name__}")
        if overrides or max_cycles is not None or options:
            raise ValueError("give either a spec or the task's keywords (overrides, max_cycles, ...), not both")
        return spec

    def replace(self, **changes: Any) -> "EscortSpec":
        return dataclasses.replace(self, **renamed_kwargs("EscortSpec.replace", changes, RENAMED))

    # ------------------------------------------------------------------ derived from the fields
    @functools.cached_property
    def config(self) -> EscortConfig:
        return self.scenario.with_config()

    @functools.cached_property
    def formation(self) -> Formation:
        return self.config.build_formation()

    @property
    def control_dt(self) -> float:
        """The control period [s]: one environment step in force mode."""
        return self.config.sim.control_dt

    @property
    def ticks_per_step(self) -> int:
        """Control ticks per environment step: 1 in force mode, ``decision_period`` in velocity mode."""
        return self.decision_period if self.action_mode == "velocity" else 1

    @property
    def max_steps(self) -> int:
        """Environment steps per episode: ``max_cycles`` control ticks in steps of ``ticks_per_step``."""
        return -(-self.max_cycles // self.ticks_per_step)

    @property
    def step_dt(self) -> float:
        """Simulated seconds per environment step [s]."""
        return self.ticks_per_step * self.control_dt

    @property
    def actuator_limits(self) -> tuple[float, float, float]:
        """|surge| [N], |pitch torque| [N·m], |yaw torque| [N·m]: what an action of ±1 means."""
        return tuple(self.config.sim.actuator_limits)

    @property
    def vehicles(self) -> np.ndarray:
        """The vehicle index of every agent (A,): the escorts, then the HOV when it is an agent."""
        n = self.formation.num_vehicles
        return np.arange(n) if self.hov_is_agent else np.arange(n - 1)

    @property
    def agents(self) -> tuple[str, ...]:
        n = self.formation.num_vehicles
        return tuple(f"escort_{i}" for i in range(n - 1)) + (("hov",) if self.hov_is_agent else ())

    @property
    def num_agents(self) -> int:
        return len(self.vehicles)

    @property
    def acoustic(self) -> bool:
        """Whether messages travel over a delayed, lossy acoustic link (``disturbances.acoustic``)."""
        return self.scenario.disturbances.acoustic.active
