"""What a formation policy is to the project, and how one runs behind an acoustic link.

A policy maps what it sees to τ̄; it configures nothing of the world (the scenario defines the
plant, the HOV's autopilot and the planner). ``baselines.make_expert`` builds the analytic
experts with the wrapping below when the scenario has an acoustic link.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from .core.guidance.guidance import ExpertInput
from .core.sensing.messages import ReceiverViews

Array = np.ndarray

__all__ = ["FormationPolicy", "PerReceiverPolicy"]


class FormationPolicy(Protocol):
    """``act(ExpertInput) -> τ̄`` (B, m, 3) [N, N·m, N·m] for the m controlled vehicles (the
    escorts, or all n when ``control_target``); ``reset(mask)`` forgets the state (adaptive
    estimates) of the scenes of the boolean mask (B,), all by default."""

    control_target: bool

    def reset(self, mask: Array | None = None) -> None: ...

    def act(self, obs: ExpertInput) -> Array: ...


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
        self.control_target = policy.control_target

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
