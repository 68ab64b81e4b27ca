"""``make_expert``: the one way every caller builds a baseline policy for a task.

Behind an acoustic link each controlled vehicle runs its own copy of the (centralised) law on
its own delayed view, so the policy is built for B·R scenes and wrapped in
``escort_env.policy.PerReceiverPolicy``; without one, it is built for B scenes as it is.
"""

from __future__ import annotations

from typing import Any

from escort_env.core.control.adaptive import Gains
from escort_env.policy import FormationPolicy, PerReceiverPolicy

from .rg_sapf import RGSAPFExpert

__all__ = ["make_expert"]


def make_expert(
    spec: Any,
    num_scenes: int,
    gains: Gains | str = "default",
    control_target: bool | None = None,
    policy_class: type = RGSAPFExpert,
    **kwargs: Any,
) -> FormationPolicy:
    """A policy for ``num_scenes`` scenes of ``spec`` (an ``escort_env.task.spec.EscortSpec``).

    Args:
        spec: the task; its formation, control period, actuator limits and acoustic link are used.
        num_scenes: B.
        gains: the expert's gains or a preset name (``default``, ``paper``); the HOV's autopilot
            has its own, from the scenario.
        control_target: the policy drives the HOV too (the paper's full law); default: whether
            the HOV is an agent of the spec.
        policy_class: any class with the experts' constructor (``RGSAPFExpert``, ``RandomPolicy``,
            a subclass).
        kwargs: further constructor keywords of ``policy_class``.
    """
    target = spec.target_is_agent if control_target is None else bool(control_target)
    n = spec.formation.num_vehicles
    receivers = n if target else n - 1

    # what the expert knows of the plant: its nominal vehicle and thruster lag
    d = spec.scenario.disturbances
    nominal = {"vehicle": spec.config.vehicle, "actuator_lag": d.actuator_lag, "link_delay": d.acoustic.delay}

    def build(scenes: int) -> FormationPolicy:
        return policy_class(
            spec.formation,
            scenes,
            spec.control_dt,
            gains,
            control_target=target,
            actuator_limits=spec.actuator_limits,
            **(nominal | kwargs if issubclass(policy_class, RGSAPFExpert) else kwargs),
        )

    if spec.acoustic:
        return PerReceiverPolicy(build(num_scenes * receivers), receivers)
    return build(num_scenes)
