"""The training and evaluation ``VecEnv`` of a run: residual on the expert, or from scratch.

Both are built from one ``escort_env.task.spec.EscortSpec`` (scenario, overrides, episode length,
reward, termination), so a training run and its evaluation differ only where they say so.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from escort_env.core.rules.reward import RewardWeights
from escort_env.fronts.vector import EscortVecEnv
from escort_env.task.spec import EscortSpec

from .residual import ResidualConfig, ResidualVecEnv

__all__ = ["MODES", "make_venv", "residual_options"]

MODES = ("residual", "scratch")


def make_venv(
    mode: str,
    scenario: str,
    overrides: Sequence[str],
    num_scenes: int,
    seconds: float,
    decision_period: int = 5,
    residual_scale: float = 0.2,
    evaluation: bool = False,
    record_metrics: bool | None = None,
    reward: dict | None = None,
    max_edge_error: float = 20.0,
    terminate_on_contact: bool = True,
    **residual: Any,
):
    """The training (or evaluation) ``VecEnv``. Evaluation episodes are fixed-length: a contact is
    counted and the episode goes on, the formation is never declared lost, and the rewards are
    the default ``RewardWeights`` (``reward`` and ``max_edge_error`` are the training's).
    ``residual``: further ``ResidualConfig`` fields of a residual environment (``hov_residual``,
    ``history``, ``safety_margin``, ``residual_form``, ``message_ages``, ``hov_gain_scale``,
    ``escort_policy``; ``residual_options``
    takes them from a run's config)."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    options: dict[str, Any]
    if evaluation:
        options = {"max_edge_error": float("inf"), "terminate_on_contact": False}
    else:
        options = {
            "max_edge_error": float(max_edge_error),
            "reward_weights": RewardWeights(**(reward or {})),
            "terminate_on_contact": bool(terminate_on_contact),
        }
    probe = EscortSpec.make(scenario, list(overrides))
    cycles = max(1, round(seconds / probe.control_dt))
    spec = probe.replace(max_cycles=cycles, **options)
    metrics = evaluation if record_metrics is None else record_metrics
    if mode == "residual":
        if evaluation:  # evaluation rewards are the default weights: no training-only price
            residual = {**residual, "residual_penalty": 0.0}
        config = ResidualConfig(
            num_scenes=num_scenes,
            scenario=scenario,
            overrides=tuple(overrides),
            decision_period=decision_period,
            residual_scale=residual_scale,
            max_cycles=cycles,
            record_metrics=metrics,
            extra=options,
            **residual,
        )
        return ResidualVecEnv(config, spec=spec)
    return EscortVecEnv(num_scenes, record_metrics=metrics, spec=spec)


#: the ``ResidualConfig`` fields a training run sets beyond the positional ones of ``make_venv``
RESIDUAL_FIELDS = (
    "hov_residual",
    "history",
    "safety_margin",
    "residual_penalty",
    "residual_gate",
    "residual_form",
    "message_ages",
    "hov_gain_scale",
    "escort_policy",
)


def residual_options(config: Any) -> dict[str, Any]:
    """The residual-environment fields of a run's config (a ``TrainConfig`` or its JSON dict);
    a config written before a field existed gets that field's default."""
    get = config.get if isinstance(config, dict) else lambda k, d=None: getattr(config, k, d)
    defaults = ResidualConfig()
    if get("mode", "residual") != "residual":
        return {}
    return {k: get(k, getattr(defaults, k)) for k in RESIDUAL_FIELDS}
