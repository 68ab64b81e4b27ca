"""What a formation policy is to the project, and how one runs behind an acoustic link.

A policy maps what it sees to τ̄; it configures nothing of the world (the scenario defines the
plant, the HOV's autopilot and the planner). ``make_expert`` builds the analytic
experts with the wrapping below when the scenario has an acoustic link.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from .core.control.adaptive import Gains
from .core.control.expert import RGSAPFExpert
from .core.guidance.guidance import ExpertInput
from .core.renamed import renamed_keywords, warn_renamed
from .core.sensing.messages import ReceiverViews
from .tuned import resolve_gains

Array = np.ndarray

__all__ = ["FormationPolicy", "PerReceiverPolicy", "drives_hov", "make_expert", "make_velocity_expert"]


class FormationPolicy(Protocol):
    """``act(ExpertInput) -> τ̄`` (B, m, 3) [N, N·m, N·m] for the m controlled vehicles (the
    escorts, or all n when ``hov_is_agent``); ``reset(mask)`` forgets the state (adaptive
    estimates) of the scenes of the boolean mask (B,), all by default."""

    hov_is_agent: bool

    def reset(self, mask: Array | None = None) -> None: ...

    def act(self, obs: ExpertInput) -> Array: ...


def drives_hov(policy: FormationPolicy) -> bool:
    """Whether ``policy`` acts for the HOV too (its ``hov_is_agent``; a policy written before the
    rename may still say ``control_target``, read with a ``DeprecationWarning``)."""
    if hasattr(policy, "hov_is_agent"):
        return bool(policy.hov_is_agent)
    if hasattr(policy, "control_target"):
        warn_renamed(type(policy).__name__, "control_target", "hov_is_agent", stacklevel=3)
        return bool(policy.control_target)
    raise ValueError(f"{type(policy).__name__} must say whether it drives the HOV (a bool attribute hov_is_agent)")


class PerReceiverPolicy:
    """A centralised formation law run on board every controlled vehicle, on that vehicle's view.

    The RG-SAPF law couples all vehicles (R⁺ solves for the whole framework), so under delayed,
    lossy communication each vehicle runs its own copy on what it has received and applies its
    own row (``core.messages.ReceiverViews``). ``policy`` must be built for B·R scenes; ``act``
    returns (B, R, 3). A receiver whose view is not yet complete gets τ̄ = 0.
    """

    def __init__(self, policy: FormationPolicy, receivers: int) -> None:
        self.policy = policy
        self.receivers = int(receivers)
        self.hov_is_agent = drives_hov(policy)

    def reset(self, mask: Array | None = None) -> None:
        self.policy.reset(None if mask is None else np.repeat(np.asarray(mask), self.receivers))

    def act(self, views: ReceiverViews) -> Array:
        if not isinstance(views, ReceiverViews):
            raise ValueError(
                "PerReceiverPolicy acts on ReceiverViews (World.expert_input behind an acoustic link), "
                f"got {type(views).__name__}"
            )
        R = self.receivers
        tau = np.asarray(self.policy.act(views.input))
        own = tau.reshape(-1, R, R, 3)[:, np.arange(R), np.arange(R)]  # (B, R, 3)
        return np.where(views.complete[..., None], own, 0.0)

    @property
    def phi_hat(self) -> Array:
        """Each receiver's own ϕ̂ row (B, R, 12) (its copy's estimate of itself)."""
        phi = np.asarray(self.policy.phi_hat)
        R = self.receivers
        return phi.reshape(-1, R, R, phi.shape[-1])[:, np.arange(R), np.arange(R)]


@renamed_keywords({"control_target": "hov_is_agent"})
def make_expert(
    spec: Any,
    num_scenes: int,
    gains: Gains | str = "default",
    hov_is_agent: bool | None = None,
    policy_class: type = RGSAPFExpert,
    **kwargs: Any,
) -> FormationPolicy:
    """A policy for ``num_scenes`` scenes of ``spec`` (an ``escort_env.task.spec.EscortSpec``).

    Args:
        spec: the task; its formation, control period, actuator limits and acoustic link are used.
        num_scenes: B.
        gains: the expert's gains or a preset name (``default``, ``paper``, ``plain``, a tuned one
            such as ``tuned-realistic``: ``escort_env.tuned``); the HOV's autopilot has its own,
            from the scenario (``autopilot: tuned-realistic`` for a tuned preset's).
        hov_is_agent: the policy drives the HOV too (the paper's full law); default: whether
            the HOV is an agent of the spec.
        policy_class: any class with the experts' constructor (``RGSAPFExpert``, ``RandomPolicy``,
            a subclass).
        kwargs: further constructor keywords of ``policy_class``.
    """
    target = spec.hov_is_agent if hov_is_agent is None else bool(hov_is_agent)
    if policy_class is RGSAPFExpert or issubclass(policy_class, RGSAPFExpert):
        gains = resolve_gains(gains)  # a tuned preset's name too (escort_env.tuned)
    n = spec.formation.num_vehicles
    receivers = n if target else n - 1

    # what the expert knows of the plant: its nominal vehicle and thruster lag
    d = spec.scenario.disturbances
    nominal = {"vehicle": spec.config.vehicle, "actuator_lag": d.nominal_lag, "link_delay": d.acoustic.delay}

    def build(scenes: int) -> FormationPolicy:
        return policy_class(
            spec.formation,
            scenes,
            spec.control_dt,
            gains,
            hov_is_agent=target,
            actuator_limits=spec.actuator_limits,
            **(nominal | kwargs if issubclass(policy_class, RGSAPFExpert) else kwargs),
        )

    if spec.acoustic:
        return PerReceiverPolicy(build(num_scenes * receivers), receivers)
    return build(num_scenes)


def make_velocity_expert(spec: Any, num_scenes: int, gains: Gains | str = "default") -> FormationPolicy:
    """The expert for ``action_mode="velocity"``: its reference velocity as the action
    (``core.control.velocity_loop.VelocityExpert``), per receiver behind an acoustic link."""
    from .core.control.velocity_loop import VelocityExpert

    return make_expert(spec, num_scenes, gains, policy_class=VelocityExpert, max_speed=spec.max_speed)
