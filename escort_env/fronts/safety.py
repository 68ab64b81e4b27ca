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
    s_h   = clip(c̃_h / margin − r, 0, 1)    1 far away, 0 from r · margin of clearance
    s_v   = clip(2 − ‖ṗ_i‖ / v_cap, 0, 1)    1 up to v_cap, 0 from twice v_cap
    e_k   = ‖p_i − p_j‖ − d_ij              the error of each formation edge k = (i, j) of vehicle i
    s_k   = clip(1 − (|e_k| + ė_k⁺ t_brake) / e_max, 0, 1)
    Δτ̄   ← Δτ̄ · min(s_v if ṗ_i · a_r > 0 else 1, min_h (s_h if n_h · a_r < 0 else 1),
                    min_k (s_k if a_r grows |e_k| else 1))

A residual that accelerates the vehicle away from (or along) every nearby hazard is left as it
is; one that accelerates it towards a hazard shrinks linearly to zero over ``margin`` metres,
counted ahead by the closing speed so that momentum gathered further out is caught too, and is
gone r · margin (``reserve``) before the hazard: a residual pushing steadily at a fraction of its
bound otherwise slides the vehicle in until the expert's repulsion balances it (measured: 1.42 m
from an obstacle that the expert alone kept 1.91 m away). A residual may not speed a vehicle up
past v_cap, since speed gathered far from every hazard carries it into one after the residual has
faded; and it may not pull a formation edge more than e_max (``edge_slack``) out of shape, since
the expert has no repulsion between vehicles and from a formation pulled metres apart drives
them into one another on its own. The layer only ever scales the residual down,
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
    vehicle up further; reserve: the clearance left to the expert alone, a fraction of ``margin``
    (the fade runs from (1 + reserve) · margin down to reserve · margin); edge_slack [m]: the
    formation edge error at which a residual that grows it has faded out; inertia: nominal
    diag(M̄) (3,) [kg, kg·m², kg·m²]."""

    margin: float
    inertia: tuple[float, float, float]
    t_brake: float = 2.0
    speed_cap: float = 2.0
    reserve: float = 0.5
    edge_slack: float = 1.0

    def __post_init__(self) -> None:
        require_positive(self, ("margin", "speed_cap", "edge_slack"))
        require_nonnegative(self, ("t_brake", "reserve"))

    def factors(self, sim, tau_residual: Array, vehicles: Array, formation: tuple[Array, Array] | None = None) -> Array:
        """The scale (B, A) in [0, 1] of each agent's residual τ̄ ``tau_residual`` (B, A, 3) [N, N·m]
        for the vehicles ``vehicles`` (A,) of ``sim`` (a ``core.sim.Sim``) in their state now;
        ``formation``: (edges (l, 2), desired lengths d_ij (B, l) [m]) for the edge guard (None: off)."""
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
            scale = np.clip((clearance - closing * self.t_brake - self.reserve * self.margin) / self.margin, 0.0, 1.0)
            towards = np.sum(normal * accel, axis=-1) < 0.0
            factor = np.minimum(factor, np.where(towards, scale, 1.0))
        if formation is not None:
            factor = np.minimum(factor, self._edge_factors(sim, accel, vehicles, *formation))
        return factor

    def apply(self, sim, tau_residual: Array, vehicles: Array, formation: tuple[Array, Array] | None = None) -> Array:
        """``tau_residual`` (B, A, 3) scaled by ``factors``."""
        return tau_residual * self.factors(sim, tau_residual, vehicles, formation)[..., None]

    def _edge_factors(self, sim, accel: Array, vehicles: Array, edges: Array, distance: Array) -> Array:
        """The edge guard (B, A): a residual that would grow the error e = ‖p_i − p_j‖ − d_ij of
        one of its vehicle's edges fades to zero as |e|, counted ahead by its growth rate, reaches
        ``edge_slack``. The expert has no repulsion between vehicles (the paper's law relies on the
        rigid formation to keep them apart), and from a formation pulled metres out of shape it
        drives vehicles into one another on its own (measured: a hostile residual switched off at
        t = 40 s left a scene from which the expert alone touched at t = 41 s)."""
        B, A = accel.shape[:2]
        edges = np.asarray(edges)
        agent = np.full(sim.num_vehicles, -1)
        agent[vehicles] = np.arange(A)
        p, v = sim.hand_position, sim.hand_velocity
        offset = p[:, edges[:, 0]] - p[:, edges[:, 1]]  # (B, l, 3), from j to i
        length = np.linalg.norm(offset, axis=-1)
        u = offset / np.maximum(length, 1e-9)[..., None]
        error = length - distance
        sign = np.sign(error)
        growth = np.maximum(sign * np.sum(u * (v[:, edges[:, 0]] - v[:, edges[:, 1]]), axis=-1), 0.0)
        scale = np.clip((self.edge_slack - np.abs(error) - growth * self.t_brake) / self.edge_slack, 0.0, 1.0)
        factor = np.ones((B, A))
        for end, direction in ((0, 1.0), (1, -1.0)):  # an edge's error grows as i moves along +u, j along −u
            k = agent[edges[:, end]]
            mine = k >= 0
            if not mine.any():
                continue
            along = direction * np.sum(u[:, mine] * accel[:, k[mine]], axis=-1)
            worsening = sign[:, mine] * along > 0.0
            bound = np.where(worsening, scale[:, mine], 1.0)  # (B, l_mine)
            np.minimum.at(factor, (slice(None), k[mine]), bound)  # an agent on several edges: their least
        return factor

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
