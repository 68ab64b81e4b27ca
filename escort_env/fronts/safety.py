"""A safety layer for learned residuals: near an obstacle or another vehicle, a residual that
would push the vehicle towards it is scaled towards zero, so that learning cannot add contacts
the expert alone would not make.

For vehicle i and each of its two nearest hazards h (the closest obstacle surface, the closest
other vehicle), with n_h the unit direction from the hazard to the vehicle's centre and c_h the
hull-to-hazard clearance [m]:

    a_r   = T(θ, φ) M̄⁻¹ Δτ̄                 the hand point's acceleration the residual Δτ̄ adds
                                           (eq. 3b with eq. 6: ṗ = T η, M̄ η̇ = τ̄ + ...)
    v_h   = max(0, −n_h · ṗ_i)             how fast the vehicle closes on the hazard [m/s]
    c̃_h   = c_h − v_h · t_brake            the clearance left after t_brake at that speed
    s_h   = clip(c̃_h / margin, 0, 1)        1 far away, 0 at (or past) the hazard
    s_v   = clip(2 − ‖ṗ_i‖ / v_cap, 0, 1)    1 up to v_cap, 0 from twice v_cap
    Δτ̄   ← Δτ̄ · min(s_v if ṗ_i · a_r > 0 else 1, min_h (s_h if n_h · a_r < 0 else 1))

A residual that accelerates the vehicle away from (or along) every nearby hazard is left as it
is; one that accelerates it towards a hazard shrinks linearly to zero over the last ``margin``
metres, counted ahead by the closing speed so that momentum gathered further out is caught too;
and a residual may not speed a vehicle up past v_cap, since speed gathered far from every hazard
carries it into one after the residual has faded. The layer only ever scales the residual down,
so its bound still holds. It uses the nominal inertia (what the vehicle knows of itself) and the
true clearances (what its own sonar ranges); ``tests/test_safety.py`` checks it against a
hostile residual in closed loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.physics.dynamics import hand_jacobian
from ..core.validation import require_nonnegative, require_positive

Array = np.ndarray

__all__ = ["SafetyLayer"]


@dataclass(frozen=True)
class SafetyLayer:
    """Attributes: margin [m] over which a hazard-ward residual fades out (> 0); t_brake [s]: how
    far ahead the closing speed is counted; speed_cap [m/s]: above it a residual may not speed the
    vehicle up further; inertia: nominal diag(M̄) (3,) [kg, kg·m², kg·m²]."""

    margin: float
    inertia: tuple[float, float, float]
    t_brake: float = 2.0
    speed_cap: float = 2.0

    def __post_init__(self) -> None:
        require_positive(self, ("margin", "speed_cap"))
        require_nonnegative(self, ("t_brake",))

    def factors(self, sim, tau_residual: Array, vehicles: Array) -> Array:
        """The scale (B, A) in [0, 1] of each agent's residual τ̄ ``tau_residual`` (B, A, 3) [N, N·m]
        for the vehicles ``vehicles`` (A,) of ``sim`` (a ``core.sim.Sim``) in their state now."""
        s = sim.state
        center = s.center[:, vehicles]
        T = hand_jacobian(s.pitch[:, vehicles], s.yaw[:, vehicles], sim.hand_length[:, vehicles])
        accel = np.einsum("baij,baj->bai", T, tau_residual / np.asarray(self.inertia))
        velocity = sim.hand_velocity[:, vehicles]
        # momentum gathered far from every hazard is what a fading margin cannot catch (measured:
        # a full-bound hostile residual drove escorts at 5 m/s, into obstacles after it had faded)
        speed = np.linalg.norm(velocity, axis=-1)
        speeding_up = np.sum(velocity * accel, axis=-1) > 0.0
        factor = np.where(speeding_up, np.clip(2.0 - speed / self.speed_cap, 0.0, 1.0), 1.0)
        for normal, clearance in self._hazards(sim, center, vehicles):
            closing = np.maximum(-np.sum(normal * velocity, axis=-1), 0.0)
            scale = np.clip((clearance - closing * self.t_brake) / self.margin, 0.0, 1.0)
            towards = np.sum(normal * accel, axis=-1) < 0.0
            factor = np.minimum(factor, np.where(towards, scale, 1.0))
        return factor

    def apply(self, sim, tau_residual: Array, vehicles: Array) -> Array:
        """``tau_residual`` (B, A, 3) scaled by ``factors``."""
        return tau_residual * self.factors(sim, tau_residual, vehicles)[..., None]

    @staticmethod
    def _hazards(sim, center: Array, vehicles: Array):
        """(unit normal away from the hazard (B, A, 3), clearance (B, A) [m]) of the nearest
        obstacle (if any) and of the nearest other vehicle."""
        radius = sim.params.collision_radius
        field = sim.obstacles
        if field.num_slots:
            distance, normals = field.signed_distance(center, sim.state.time)
            k = np.argmin(distance, axis=-1)[..., None]
            nearest = np.take_along_axis(distance, k, axis=-1)[..., 0]
            normal = np.take_along_axis(normals, k[..., None], axis=-2)[..., 0, :]
            yield normal, nearest - radius
        everyone = sim.state.center
        if everyone.shape[1] > 1:
            offset = center[:, :, None, :] - everyone[:, None, :, :]  # (B, A, n, 3), from j to i
            dist = np.linalg.norm(offset, axis=-1)
            dist[:, np.arange(len(vehicles)), vehicles] = np.inf  # not oneself
            j = np.argmin(dist, axis=-1)[..., None]
            d = np.take_along_axis(dist, j, axis=-1)[..., 0]
            away = np.take_along_axis(offset, j[..., None], axis=-2)[..., 0, :] / np.maximum(d, 1e-9)[..., None]
            yield away, d - 2.0 * radius
