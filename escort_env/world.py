"""``World``: the plant of B scenes of one scenario, defined by the scenario alone.

A world is the simulator (``core.Sim``), the guidance (route, planner, formation scaling), the
HOV's own autopilot, the sensors and the acoustic link, all configured from the ``Scenario``.
It holds no policy: whoever drives the escorts reads ``expert_input`` (or the task's
observations) and hands τ̄ to ``advance``. One sensor reading and one acoustic exchange happen
per control tick, shared by every consumer, so that a policy and the observations see the same
noisy numbers.

Seeding: ``reset(seed=s)`` seeds scene b with s + b (or one seed per scene from a sequence): its
vehicles, its disturbances and, in a scenario with a random obstacle field, its obstacles;
``reset()`` without a seed draws every next episode from each scene's own generator.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

from .core.control.target import TargetAutopilot, desired_velocity
from .core.guidance.guidance import ExpertInput, Guidance, GuidanceOutput
from .core.physics.dynamics import VehicleParams, attitude_trig, hand_velocity, parameter_vector
from .core.physics.faults import FaultDraw
from .core.physics.obstacles import Obstacle
from .core.physics.sim import Sim, scene_seeds
from .core.renamed import AUTOPILOT_RESIDUAL, HOV_IS_AGENT, renamed_keywords
from .core.sensing.disturbances import AcousticChannel
from .core.sensing.estimation import NavigationFilter
from .core.sensing.messages import Received, ReceiverViews, compose_messages, receiver_views
from .core.sensing.navigation import DeadReckoningFilter

if TYPE_CHECKING:
    from .scenarios import Scenario

Array = np.ndarray

__all__ = ["World"]


class World:
    """B scenes of ``scenario`` (module docstring). The HOV is the last vehicle of each scene."""

    def __init__(self, scenario: "Scenario", num_scenes: int) -> None:
        if isinstance(num_scenes, bool) or not isinstance(num_scenes, (int, np.integer)) or num_scenes < 1:
            raise ValueError(f"num_scenes must be an integer >= 1, got {num_scenes!r}")
        self.scenario = scenario
        self.config = cfg = scenario.with_config()
        self.formation = cfg.build_formation()
        self.num_scenes = B = int(num_scenes)
        self.hov = self.formation.target_index
        self._obstacles: list[list[Obstacle]] = [list(o) for o in scenario.obstacles_for(list(range(B)))]
        self.sim = sim = Sim(B, cfg.initial_conditions(), cfg.sim, cfg.vehicle, self._obstacles)
        dt = cfg.sim.control_dt
        self.guidance = Guidance(
            self.formation, scenario.route, scenario.planner, scenario.reconfig, B, dt, cfg.sim.collision_radius
        )
        self._limits = np.asarray(cfg.sim.actuator_limits, dtype=float)  # [N, N·m, N·m]
        self.autopilot = TargetAutopilot(
            scenario.autopilot,
            B,
            dt,
            parameter_vector(cfg.vehicle),
            self._limits,
            scenario.disturbances.nominal_lag,  # what the autopilot believes; the plant's is set below
        )
        #: the autopilot's last τ̄ (B, 3) (zero before its first tick of an episode)
        self.autopilot_tau = np.zeros((B, 3))
        self._tau = np.zeros((B, sim.num_vehicles, 3))  # advance()'s whole τ̄, written every period
        #: (B,) factor on the autopilot's waypoint gain k_t, set by a residual agent on the HOV
        #: (``escort_env.fronts.residual``); None: the scenario's k_t. Back to 1 where a scene resets.
        self._waypoint_gain: Array | None = None  # the last period's factor on the HOV's k_t (advance)
        self.disturbances = d = scenario.disturbances
        #: each scene's disturbance magnitude this episode (B,) (``Scenario.disturbance_magnitude``)
        self.magnitude = np.ones(B)
        self.channel = AcousticChannel(d.acoustic, dt) if d.acoustic.active else None
        self.navigation = None
        nav, onboard = scenario.navigation, d.onboard
        if (d.noise.active or onboard.active) and nav.enabled:
            if nav.method == "dead_reckoning":
                # σ of u = T(θ, φ) η from the sensors' σ at 1 m/s and the hand length's lever
                lever = cfg.vehicle.hand_length
                spread = np.hypot(np.hypot(onboard.dvl_std, onboard.attitude_std), lever * onboard.rate_std)
                self.navigation = DeadReckoningFilter(
                    dt, nav.current_std, nav.accel_std, float(spread), drift=nav.current_drift
                )
            else:
                self.navigation = NavigationFilter(dt, d.noise.position_std, d.noise.velocity_std, nav)
        #: whether ``expert_input`` extrapolates held messages to now (p + age · ṗ)
        self.extrapolate = True
        sim.set_current_field(d.current)
        sim.set_actuator_lag(d.actuator_lag)
        #: each scene's drawn thruster fault (``core.physics.faults``; None: the scenario has none)
        self.fault = FaultDraw(B, sim.num_vehicles) if d.fault.active else None
        self._nominal_vehicles = [self._vehicle_params(i) for i in range(sim.num_vehicles)]
        #: the sensors' reading of (hand position, hand velocity) this control tick, each (B, n, 3)
        self.measured: tuple[Array, Array] | None = None
        #: each vehicle's own (pitch, yaw, body velocity, attitude_trig) as its AHRS, gyros and
        #: DVL give them this tick (the truth where ``disturbances.onboard`` is exact)
        self.motion: tuple[Array, Array, Array, Array] | None = None
        self._fix_hold: Array | None = None  # the last fix of each vehicle (B, n, 3), without a filter
        #: what every receiver holds after the acoustic channel this tick (None without a link)
        self.received: Received | None = None
        self.guide: GuidanceOutput | None = None
        self._hov_velocity: Array | None = None
        self._hov_accel: Array | None = None

    @property
    def control_dt(self) -> float:
        return self.sim.params.control_dt

    def _vehicle_params(self, i: int) -> VehicleParams:
        sim = self.sim
        return VehicleParams(
            mass=sim.inertia_diag[0, i, 0],
            inertia_pitch=sim.inertia_diag[0, i, 1],
            inertia_yaw=sim.inertia_diag[0, i, 2],
            damping=sim.damping[0, i],
            hand_length=sim.hand_length[0, i],
        )

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | Sequence[int | None] | None = None, mask: Array | None = None) -> None:
        """Start new episodes in the scenes of the boolean ``mask`` (B,) (all by default), seeded
        as the module docstring says; draw each scene's model mismatch and random obstacle field."""
        B = self.num_scenes
        rows = np.ones(B, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        seeds = scene_seeds(seed, np.flatnonzero(rows), B)
        if self.scenario.random_field is not None:
            for b, s in seeds.items():
                field_seed = s if s is not None else int(self.sim.rng(b).integers(2**31))
                self._obstacles[b] = list(self.scenario.obstacles_for([field_seed])[0])
            self.sim.set_obstacles(self._obstacles)
        # a partly seeded batch is reset unseeded, as a wholly unseeded one
        given = seed if all(s is not None for s in seeds.values()) else None
        self.sim.reset(seed=given, mask=None if mask is None else rows)
        randomised = self.scenario.randomises_disturbances
        if randomised:
            low, high = self.scenario.disturbance_magnitude
            for b in np.flatnonzero(rows):  # each scene's own generator: reproducible per seed
                self.magnitude[b] = low + (high - low) * self.sim.rng(b).random()
        mismatch = self.disturbances.mismatch
        if mismatch.active:
            for b in np.flatnonzero(rows):
                one = np.zeros(B, dtype=bool)
                one[b] = True
                spread = mismatch.scaled(self.magnitude[b]) if randomised else mismatch
                drawn = [spread.draw(v, 1, self.sim.rng(b))[0] for v in self._nominal_vehicles]
                self.sim.set_vehicle_params(drawn, one)
        if self.fault is not None:
            for b in np.flatnonzero(rows):
                self.fault.set(b, self.disturbances.fault.draw(self.sim.rng(b), self.sim.num_vehicles - 1))
        self.guide = self.guidance.reset(self.sim.hand_position[:, self.hov], self.sim.state.time, rows)
        self.autopilot.reset(None if mask is None else rows)
        self.autopilot_tau[rows] = 0.0
        if self._waypoint_gain is not None:
            self._waypoint_gain[rows] = 1.0
        # NaN: not measured yet in that scene (the HOV's IMU needs one period)
        if self._hov_velocity is None or mask is None:
            self._hov_velocity = np.full((B, 3), np.nan)
            self._hov_accel = np.full((B, 3), np.nan)
        self._hov_velocity[rows] = np.nan
        self._hov_accel[rows] = np.nan
        if randomised:
            self.sim.set_current_magnitude(self.magnitude)
        if self.channel is not None:
            self.channel.reset(None if mask is None else rows)
            if randomised:
                self.channel.set_magnitude(self.magnitude, rows)
        self._sense(restart=rows)

    # ------------------------------------------------------------------ sensing
    def _sense(self, restart: Array | None = None) -> None:
        """Read the sensors (and run each vehicle's navigation filter on them; ``restart``: the
        scenes whose filters start afresh), then exchange this tick's messages."""
        sim = self.sim
        scale = self.magnitude if self.scenario.randomises_disturbances else None
        reading = self.disturbances.noise.apply(sim.hand_position, sim.hand_velocity, sim.rngs, scale)
        fix, dvl = self._read_motion(scale, restart)
        if isinstance(self.navigation, DeadReckoningFilter):
            reading = self._dead_reckon(reading, restart, fix, dvl)
        elif self.navigation is not None:
            if restart is not None:
                self.navigation.reset(*reading, mask=restart)
                reading = (self.navigation.position.copy(), self.navigation.velocity.copy())
            else:
                reading = tuple(a.copy() for a in self.navigation.update(*reading, fix=fix))
        elif fix is not None:  # no filter: each vehicle holds its last fix (an episode starts at one)
            held = reading[0] if self._fix_hold is None else self._fix_hold
            self._fix_hold = np.where(fix[..., None], reading[0], held)
            reading = (self._fix_hold.copy(), reading[1])
        self.measured = reading
        self.received = None
        if self.channel is not None:
            position, velocity = self.measured
            e_t, v_d = self.broadcast()
            g = self.guide
            scale = np.stack([g.scale, g.scale_rate, g.scale_accel], axis=-1)
            message = compose_messages(position, velocity, self.hov, e_t, v_d, self._hov_accel, scale)
            self.received = self.channel.transmit(message, sim.rngs, sim.hand_position)

    def _read_motion(self, scale: Array | None, restart: Array | None) -> tuple[Array | None, Array | None]:
        """Read every vehicle's AHRS, gyros and DVL into ``motion`` (a lost DVL reading: the
        last one held); which vehicles get a position fix this tick and which a DVL reading."""
        s, sim, onboard = self.sim.state, self.sim, self.disturbances.onboard
        if not onboard.active:
            self.motion = (s.pitch, s.yaw, s.body_velocity, sim.attitude_trig)
            return None, None
        got = onboard.read(s.pitch, s.yaw, s.body_velocity, sim.rngs, scale)
        eta = got.body_velocity
        if got.dvl is not None and self.motion is not None and restart is None:
            eta = eta.copy()
            eta[..., 0] = np.where(got.dvl, eta[..., 0], self.motion[2][..., 0])
        self.motion = (got.pitch, got.yaw, eta, attitude_trig(got.pitch, got.yaw))
        tick = np.rint(s.time / self.control_dt).astype(np.int64)
        fix = onboard.fixes(tick, sim.num_vehicles, self.control_dt)
        if fix is not None and restart is not None:
            fix = fix | np.asarray(restart, dtype=bool)[:, None]  # an episode starts at a fix
        return fix, got.dvl

    def _dead_reckon(self, reading, restart: Array | None, fix, dvl) -> tuple[Array, Array]:
        """The dead-reckoning filter's (position, velocity) from this tick's readings and each
        vehicle's measured attitude and velocity through the water (``motion``)."""
        noise = self.disturbances.noise
        pitch, yaw, eta, _ = self.motion
        relative = hand_velocity(pitch, yaw, eta, self.sim.hand_length)
        # the preset's σ, whatever this episode's magnitude: a deployed filter is tuned once
        sigmas = (noise.position_std, noise.velocity_std)
        if restart is not None:
            out = self.navigation.reset(*reading, relative, *sigmas, mask=restart)
        else:
            out = self.navigation.update(*reading, relative, *sigmas, fix=fix, dvl=dvl)
        return tuple(a.copy() for a in out)

    @property
    def waypoint_gain(self) -> Array | None:
        """The factor (B,) on the HOV autopilot's k_t that the last period used (``advance``;
        None: the gains' k_t), read-only."""
        if self._waypoint_gain is None:
            return None
        view = self._waypoint_gain.view()
        view.setflags(write=False)
        return view

    def broadcast(self) -> tuple[Array, Array]:
        """The HOV's broadcast from its own navigation solution: tracking error e_t = p_t − p_n and
        desired velocity v_d (eq. 46c), (B, 3) each."""
        g, hov = self.guide, self.hov
        p, p_dot = self.measured[0][:, hov], self.measured[1][:, hov]
        k_t = self.autopilot.gains.k_t
        if self._waypoint_gain is not None:
            k_t = k_t * self._waypoint_gain[:, None]
        v_d, _ = desired_velocity(g.waypoint, g.waypoint_velocity, g.waypoint_accel, p, p_dot, k_t)
        return g.waypoint - p, v_d

    def measured_input(self) -> ExpertInput:
        """This tick's measurements of every vehicle, as if they were all in one place: what a
        centralised law would see without the acoustic link (a privileged teacher's input)."""
        g = self.guide
        position, velocity = self.measured
        pitch, yaw, eta, trig = self.motion
        return ExpertInput(
            pitch=pitch,
            yaw=yaw,
            body_velocity=eta,
            hand_position=position,
            hand_velocity=velocity,
            hand_length=self.sim.hand_length,
            waypoint=g.waypoint,
            waypoint_velocity=g.waypoint_velocity,
            waypoint_accel=g.waypoint_accel,
            distance=g.distance,
            distance_rate=g.distance_rate,
            dv_rate=g.dv_rate,
            target_accel=None if np.isnan(self._hov_accel).all() else self._hov_accel,
            attitude_trig=trig,
        )

    @renamed_keywords(HOV_IS_AGENT)
    def receivers(self, hov_is_agent: bool) -> int:
        """How many vehicles run a controller: the escorts, or all n with the HOV."""
        n = self.sim.num_vehicles
        return n if hov_is_agent else n - 1

    @renamed_keywords(HOV_IS_AGENT)
    def expert_input(self, hov_is_agent: bool = False) -> ExpertInput | ReceiverViews:
        """What a formation controller sees this tick: ``measured_input``, or behind an acoustic
        link every controlled vehicle's own delayed view (``core.messages.ReceiverViews``; run the
        controller through ``policy.PerReceiverPolicy``)."""
        fresh = self.measured_input()
        if self.received is None:
            return fresh
        return receiver_views(
            fresh,
            self.received,
            self.receivers(hov_is_agent),
            self.hov,
            self.control_dt,
            self.extrapolate,
            self.guidance.nominal_distances,
        )

    # ------------------------------------------------------------------ step
    @renamed_keywords(HOV_IS_AGENT | AUTOPILOT_RESIDUAL)
    def advance(
        self,
        tau_controlled: Array,
        hov_is_agent: bool = False,
        autopilot_residual: bool = False,
        waypoint_gain: Array | None = None,
    ) -> None:
        """One control period with τ̄ (B, m, 3) for the escorts (m = n − 1) or, with
        ``hov_is_agent``, all n vehicles; otherwise the HOV follows its autopilot. With both
        ``hov_is_agent`` and ``autopilot_residual`` the HOV's entry is added to its autopilot's τ̄
        (a residual on top of it; the sum clipped to the limits). ``waypoint_gain`` (B,): a
        factor on the autopilot's k_t for this period, which its broadcast then uses too (None:
        the gains' k_t). Then the guidance advances, the HOV's acceleration is measured and the
        next reading is taken."""
        sim, hov = self.sim, self.hov
        self._waypoint_gain = None if waypoint_gain is None else np.array(waypoint_gain, dtype=float).reshape(-1)
        sim.expect_step()
        # every entry is written below, and Sim.step reads the buffer without keeping it (its
        # saturation makes the copy it holds): one buffer, not 0.2 MB zeroed per period at B = 1024
        tau = self._tau
        if hov_is_agent:
            tau[:] = tau_controlled
        else:
            tau[:, :hov] = tau_controlled
        if autopilot_residual or not hov_is_agent:
            g = self.guide
            pitch, yaw, eta, trig = self.motion
            # the HOV steers on its own navigation solution, as the escorts do on theirs
            self.autopilot_tau = self.autopilot.act(
                pitch[:, hov],
                yaw[:, hov],
                eta[:, hov],
                self.measured[0][:, hov],
                self.measured[1][:, hov],
                sim.hand_length[:, hov],
                g.waypoint,
                g.waypoint_velocity,
                g.waypoint_accel,
                self._waypoint_gain,
                trig[:, hov],
            )
            if hov_is_agent:
                tau[:, hov] += self.autopilot_tau  # Sim.step saturates the sum
            else:
                tau[:, hov] = self.autopilot_tau
        time = sim.state.time
        if self.fault is not None:  # a failed channel delivers a fraction of the saturated command
            tau = np.minimum(np.maximum(tau, -self._limits), self._limits) * self.fault.effectiveness(time)
        sim.step(tau)
        self.guide = self.guidance.step(time, sim.obstacles)
        # The HOV's acceleration over the last period, as its IMU would report it.
        velocity = sim.hand_velocity[:, hov].copy()
        self._hov_accel = (velocity - self._hov_velocity) / sim.params.control_dt
        self._hov_velocity = velocity
        self._sense()

    # ------------------------------------------------------------------ task views
    @property
    def goal(self) -> Array | None:
        """The route's goal (3,) [m], or None for a route without one."""
        route = self.scenario.route
        return np.array(route.goal) if route.has_goal else None
