"""``EnvOptions``, what a training environment is, and ``make_venv``, the one function that builds it.

Every trainer describes its environment with these fields: ``TrainConfig`` (stable-baselines3)
and ``training.rllib.RLlibConfig`` extend ``EnvOptions``, RLlib's ``env_config`` is its JSON
object, and the residual environment's own options are the ``ResidualOptions`` it inherits.
So each default is written once, and an SB3 run and an RLlib run given the same options step
the same environment (``tests/test_training_env.py``).

A run's evaluation environment is its training environment with ``evaluation=True``: fixed-length
episodes, the default reward weights, no training-only price.

    >>> options = EnvOptions(mode="residual", overrides=("disturbances=mild",), episode_seconds=1.0)
    >>> venv = make_venv(options, num_scenes=2)
    >>> venv.num_envs, venv.task.spec.max_cycles
    (16, 100)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping

from escort_env.core.renamed import ENV_OPTIONS, renamed_attributes, renamed_keywords, renamed_kwargs
from escort_env.core.rules.reward import RewardWeights
from escort_env.core.validation import coerce_fields
from escort_env.fronts.residual import ResidualConfig, ResidualOptions, ResidualVecEnv
from escort_env.fronts.vector import BatchVecEnv, EscortVecEnv
from escort_env.task.spec import ACTION_MODES, EscortSpec

__all__ = ["MODES", "EnvOptions", "frozen_escorts", "make_venv"]

MODES = ("residual", "scratch")


@renamed_attributes(ENV_OPTIONS)
@renamed_keywords(ENV_OPTIONS)
@dataclass(frozen=True)
class EnvOptions(ResidualOptions):
    """A training environment: ``ResidualOptions`` (how a residual acts; residual mode) and the task.

    Attributes:
        mode: ``residual`` (``escort_env.fronts.residual.ResidualVecEnv``: the expert inside the environment,
            the policy's action its held, scaled residual) or ``scratch`` (``EscortVecEnv``: the
            policy's τ̄ alone, one decision per control tick).
        scenario: a named scenario.
        overrides: ``key=value`` scenario overrides, as ``escort-env run --set``.
        episode_seconds: simulated seconds per training episode.
        max_cycles: control ticks per training episode, instead of ``episode_seconds`` (None: from it).
        reward: training reward weights (``RewardWeights`` fields; the rest keep their defaults).
            Per-tick rewards are mostly negative, so without a bonus for going on an agent
            learns to end its episodes (a contact costs 10 once); the escort bonus (HOV inside
            the hull) is that bonus.
        max_edge_error: a training episode ends when an edge error exceeds it [m] (``inf``: never).
        terminate_on_contact: a training episode ends at a contact (else the contact is penalised
            and the episode goes on).
        action_mode: what a scratch policy's action means (``EscortSpec.action_mode``): ``force``
            (τ̄, one decision per control tick) or ``velocity`` (a hand velocity held for
            ``decision_period`` ticks and tracked by each vehicle's own loop); a residual acts
            on τ̄ and needs ``force``.
    """

    mode: str = "residual"
    scenario: str = "spiral"
    overrides: tuple[str, ...] = ("disturbances=realistic",)
    episode_seconds: float = 30.0
    max_cycles: int | None = None
    reward: dict = field(default_factory=lambda: {"escort": 2.0})
    max_edge_error: float = 5.0
    terminate_on_contact: bool = True
    action_mode: str = "force"

    #: the old names of fields (``escort_env.core.renamed``), which a saved config may still use
    RENAMED: ClassVar[dict[str, str]] = ENV_OPTIONS

    def __post_init__(self) -> None:
        coerce_fields(self)
        super().__post_init__()
        where = type(self).__name__
        if self.mode not in MODES:
            raise ValueError(f"{where}.mode must be one of {MODES}, got {self.mode!r}")
        object.__setattr__(self, "overrides", tuple(self.overrides))
        if not (math.isfinite(self.episode_seconds) and self.episode_seconds > 0):
            raise ValueError(f"{where}.episode_seconds must be a finite number > 0 s, got {self.episode_seconds!r}")
        v = self.max_cycles
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
            raise ValueError(f"{where}.max_cycles must be None or an integer >= 1, got {v!r}")
        known = {f.name for f in dataclasses.fields(RewardWeights)}
        if not isinstance(self.reward, dict) or set(self.reward) - known:
            raise ValueError(
                f"{where}.reward must map RewardWeights fields {sorted(known)} to weights, got {self.reward!r}"
            )
        RewardWeights(**self.reward)  # validates the values
        if not self.max_edge_error > 0:
            raise ValueError(f"{where}.max_edge_error must be > 0 m, got {self.max_edge_error!r}")
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"{where}.action_mode must be one of {ACTION_MODES}, got {self.action_mode!r}")
        if self.mode == "residual" and self.action_mode != "force":
            raise ValueError(f"{where}.action_mode={self.action_mode!r} needs mode='scratch' (a residual acts on τ̄)")
        if self.mode != "residual":
            for name in ("residual_gate", "residual_penalty", "safety_margin"):
                if getattr(self, name) > 0:
                    raise ValueError(f"{where}.{name} must be 0 outside mode='residual' (it acts on a residual)")
            if self.escort_policy is not None:
                raise ValueError(f"{where}.escort_policy needs mode='residual' (its escorts are residual policies)")

    def autopilot_overrides(self) -> tuple[str, ...]:
        """This run's ``autopilot=`` overrides (its HOV's gains): an evaluation under other
        disturbances keeps them, so that a residual on a tuned expert flies the tuned HOV."""
        return tuple(o for o in self.overrides if str(o).startswith("autopilot="))

    # ------------------------------------------------------------------ what it builds
    def spec(self, evaluation: bool = False) -> EscortSpec:
        """The task: the training one, or with ``evaluation`` fixed-length episodes (a contact is
        counted and the episode goes on, the formation is never declared lost) scored with the
        default ``RewardWeights``."""
        if evaluation:
            task: dict[str, Any] = {"max_edge_error": math.inf, "terminate_on_contact": False}
        else:
            task = {
                "max_edge_error": float(self.max_edge_error),
                "reward_weights": RewardWeights(**self.reward),
                "terminate_on_contact": bool(self.terminate_on_contact),
            }
        probe = EscortSpec.make(self.scenario, list(self.overrides), 1)
        cycles = self.max_cycles or max(1, round(self.episode_seconds / probe.control_dt))
        if self.action_mode == "velocity":
            task |= {"action_mode": "velocity", "decision_period": int(self.decision_period)}
        return probe.replace(max_cycles=int(cycles), hov_is_agent=bool(self.hov_is_agent), **task)

    def replace(self, **changes: Any) -> EnvOptions:
        return dataclasses.replace(self, **renamed_kwargs(f"{type(self).__name__}.replace", changes, ENV_OPTIONS))

    def env_options(self) -> EnvOptions:
        """These options alone (a ``TrainConfig`` or ``RLlibConfig`` without its trainer's fields)."""
        return EnvOptions(**{f.name: getattr(self, f.name) for f in dataclasses.fields(EnvOptions)})

    def env_config(self) -> dict[str, Any]:
        """These options as a JSON object (RLlib's ``env_config``; ``from_config`` reads it back)."""
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(EnvOptions)}

    @staticmethod
    def from_config(data: Mapping[str, Any], strict: bool = True) -> EnvOptions:
        """The options of a JSON object (an RLlib ``env_config``, a run's ``config.json``). ``strict``:
        a key that is no field is an error; otherwise other keys (a trainer's) are left out. A run
        written before a field existed gets that field's default."""
        data = renamed_kwargs("EnvOptions", data, ENV_OPTIONS)
        names = {f.name for f in dataclasses.fields(EnvOptions)}
        unknown = sorted(set(data) - names)
        if strict and unknown:
            raise ValueError(f"unknown EnvOptions keys {unknown}; expected some of {sorted(names)}")
        return EnvOptions(**{k: v for k, v in data.items() if k in names})


def _plain(value: Any) -> Any:
    """A field's value as JSON has it (tuples as lists, a dict copied)."""
    if isinstance(value, tuple):
        return list(value)
    if isinstance(value, dict):
        return dict(value)
    return value


def frozen_escorts(folder: str | None):
    """The saved escort policy a residual environment's ``escort_policy`` names, loaded (None: none)."""
    if folder is None:
        return None
    from .frozen import FrozenPolicy

    return FrozenPolicy(folder)


def make_venv(
    options: EnvOptions,
    num_scenes: int,
    evaluation: bool = False,
    record_metrics: bool | None = None,
) -> BatchVecEnv:
    """The ``VecEnv`` of ``num_scenes`` scenes that ``options`` describes: the training one, or with
    ``evaluation`` its evaluation twin (``EnvOptions.spec``; a residual's training-only price left
    out). ``record_metrics``: episode metrics in the infos (default: with ``evaluation``)."""
    if not isinstance(options, EnvOptions):
        raise ValueError(
            f"make_venv builds from EnvOptions (or a TrainConfig / RLlibConfig), got {type(options).__name__}"
        )
    spec = options.spec(evaluation)
    metrics = evaluation if record_metrics is None else bool(record_metrics)
    if options.mode == "residual":
        residual = options.residual_options()
        if evaluation:  # evaluation rewards are the default weights: no training-only price
            residual["residual_penalty"] = 0.0
        config = ResidualConfig(num_scenes=num_scenes, record_metrics=metrics, **residual)
        return ResidualVecEnv(config, spec=spec, escorts=frozen_escorts(options.escort_policy))
    return EscortVecEnv(num_scenes, record_metrics=metrics, spec=spec)
