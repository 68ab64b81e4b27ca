"""The RG-SAPF expert: the rigidity-graph formation law of eq. 46 with adaptive ϕ̂, batched.

For the controlled vehicles c (the escorts, or all n when the HOV is controlled too):

    β   = ‖p̃‖² − d²,   d_v = d ḋ,   g = −k_v β + d_v
    λ   = (R_c R_cᵀ + λ_d² I)⁻¹ g                       regularised R_c⁺ (docs/equations.md §6.3)
    v_f = R_cᵀ λ + 1 ⊗ w                                (46b)
    τ   = −k_a (ṗ − v_f) + Y(ṗ, v_f, v̇_f) ϕ̂ − R_cᵀ β     (46a),  ϕ̂̇ = −Γ Yᵀ ṽ  (46d)

* all n controlled (the paper's full law): ``R_c = R`` and ``w = v_d = v_t + k_t e_t`` (46c);
* escorts only, the HOV on its own autopilot: ``R_c`` is R without the HOV's columns and
  ``w = ṗ_n``, the HOV's measured velocity. Because ``R (1 ⊗ ṗ_n) = 0``,
  ``R_c v_f,c + R_n ṗ_n = g`` holds exactly, so ``β̇ = −2 k_v β`` as in the full law; with
  the HOV pinned, R_c still has full row rank 3n − 6 for a rigid framework.

``v̇_f`` is taken in closed form from measured quantities (docs/equations.md §3.4):
``Ġ = S ⊙ (Ṗ P̃ᵀ + P̃ Ṗᵀ)``, ``λ̇ = G⁻¹ (ġ − Ġ λ)``, ``ġ = −k_v β̇ + d/dt(d ḋ)``,
``β̇ = 2 (R ṗ − d_v)``, ``v̇_f = R_cᵀ λ̇ + Ṙ_cᵀ λ + 1 ⊗ ẇ`` with
``ẇ = v̇_t + k_t (v_t − ṗ_n)`` for the full law and, for escorts only, the HOV's measured
acceleration when it broadcasts one (``ExpertInput.target_accel``, an IMU in the pool
hardware), else the same ``v̇_d``.

Everything is batched over scenes; there is no Python loop over scenes, vehicles or edges.
The paper's RG-APF is this law in a world whose planner is APF (``planner.method=apf``).
"""

from __future__ import annotations

import numpy as np

from ..guidance.guidance import ExpertInput
from ..physics.dynamics import VehicleParams, parameter_vector
from ..renamed import renamed_attributes, renamed_keywords
from .adaptive import GAIN_PRESETS, Gains
from .formation import Formation
from .formation_law import controlled_incidence, formation_reference
from .target import desired_velocity
from .tracker import AdaptiveTracker

Array = np.ndarray

__all__ = ["ExpertInput", "RGSAPFExpert", "formation_reference"]


@renamed_attributes({"control_target": "hov_is_agent"})
@renamed_keywords({"control_target": "hov_is_agent"})
class RGSAPFExpert(AdaptiveTracker):
    """Batched RG-SAPF formation controller (eq. 46).

    Args:
        formation: the nominal formation (its edges and the HOV index n − 1).
        num_scenes: B.
        control_dt: control period [s] (ϕ̂ is integrated over it).
        gains: a ``Gains`` or a preset name (``"default"``: stable at 10 ms; ``"paper"``: the
            paper's gains, stable at 1-2 ms only).
        hov_is_agent: also drive the HOV (the paper's full law over all n); otherwise the
            escorts only, around an HOV that follows its own autopilot.
        actuator_limits: τ̄ is clipped to these (surge N, pitch N·m, yaw N·m).
        vehicle: the nominal vehicle, whose ϕ₀ starts and bounds ϕ̂ (``Gains.adapt_*``); default:
            the paper's.
        actuator_lag: the thrusters' nominal time constant [s], compensated as
            ``Gains.lag_response`` asks (``core.actuation``); 0: none.
        link_delay: the acoustic link's nominal delay [s], on which κ is scheduled
            (``Gains.cross_delay``); 0: no link.
    """

    def __init__(
        self,
        formation: Formation,
        num_scenes: int,
        control_dt: float,
        gains: Gains | str = "default",
        hov_is_agent: bool = False,
        actuator_limits: tuple[float, float, float] | None = None,
        vehicle: VehicleParams | None = None,
        actuator_lag: float = 0.0,
        link_delay: float = 0.0,
    ) -> None:
        if isinstance(gains, str):
            if gains not in GAIN_PRESETS:
                raise ValueError(f"unknown gain preset {gains!r}; expected one of {sorted(GAIN_PRESETS)}")
            gains = GAIN_PRESETS[gains]
        self.formation = formation
        self.num_scenes = num_scenes
        self.hov_is_agent = hov_is_agent
        n = formation.num_vehicles
        self.controlled = np.arange(n) if hov_is_agent else np.arange(n - 1)
        # the controlled vehicles are the first m: a slice selects their rows without a copy
        self._rows = slice(0, len(self.controlled))
        self._incidence = controlled_incidence(np.asarray(formation.edges), self.controlled, n)
        nominal = parameter_vector(vehicle if vehicle is not None else VehicleParams())
        super().__init__((num_scenes, len(self.controlled)), nominal, gains, control_dt, actuator_limits, actuator_lag)
        self.last_beta = np.zeros((num_scenes, len(formation.edges)))
        self.cross_factor = gains.delay_weight(link_delay)

    def _delay_factor(self, obs: ExpertInput) -> float | Array:
        """κ's delay factor (``Gains.delay_weight``): on the link's nominal delay, or per view on
        the mean age of the messages it holds from the other vehicles (B, 1, 1)."""
        age = obs.message_age
        if self.gains.cross_schedule != "measured" or age is None or age.shape[-1] < 2:
            return self.cross_factor
        mean_age = np.add.reduce(age, axis=-1) / (age.shape[-1] - 1)  # its own entry is 0
        return self.gains.delay_weight(mean_age)[:, None, None]

    def reference(self, obs: ExpertInput) -> tuple[Array, Array, Array, Array]:
        """The formation law's reference (eq. 46b): v_f, v̇_f (B, m, 3) of the controlled vehicles,
        the spring term Rᵀβ and β (``formation_reference``)."""
        g = self.gains
        hov = self.formation.target_index
        p, p_dot = obs.hand_position, obs.hand_velocity
        v_d, v_d_dot = desired_velocity(
            obs.waypoint, obs.waypoint_velocity, obs.waypoint_accel, p[:, hov], p_dot[:, hov], g.k_t
        )
        if self.hov_is_agent:
            w, w_dot = v_d, v_d_dot
        else:
            # escorts translate with the HOV as it actually moves (its IMU's acceleration when
            # broadcast, else the acceleration it is told to achieve)
            w = p_dot[:, hov]
            w_dot = (
                v_d_dot if obs.target_accel is None else np.where(np.isnan(obs.target_accel), v_d_dot, obs.target_accel)
            )
        return formation_reference(
            p,
            p_dot,
            self.formation.edges,
            self.controlled,
            obs.distance,
            obs.distance_rate,
            obs.dv_rate,
            w,
            w_dot,
            g.k_v,
            g.pinv_damping,
            self._incidence,
        )

    def act(self, obs: ExpertInput) -> Array:
        """τ̄ (B, m, 3) for the controlled vehicles (escorts first, then the HOV if controlled)."""
        g = self.gains
        p_dot = obs.hand_velocity
        v_f, v_f_dot, rt_beta, beta = self.reference(obs)
        self.last_beta = beta
        c = self._rows
        kappa = self._delay_factor(obs) * g.cross_scale(obs.distance)[:, None, None]
        tau_bar = self.estimator.tick(
            obs.pitch[:, c],
            obs.yaw[:, c],
            obs.body_velocity[:, c],
            p_dot[:, c],
            obs.hand_length[:, c],
            v_f,
            v_f_dot,
            self.control_dt,
            extra=-kappa * rt_beta,
            limits=self.limits,
            message_age=obs.message_age,
            trig=None if obs.attitude_trig is None else obs.attitude_trig[:, c],
            saturate=True,  # to the limits (when set): what the law sends
        )
        if g.output_scale != 1.0:
            tau_bar = g.output_scale * tau_bar  # a tuned preset's overall gain (Gains.output_scale)
        return self.compensator.command(tau_bar)
