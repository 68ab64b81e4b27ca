"""Residual policies on top of the RG-SAPF expert: ``ResidualVecEnv``, an SB3 ``VecEnv``.

docs/equations.md §6.2: torque actions held for 20 ms or more cannot stabilise these vehicles, so a policy
that decides every ``decision_period`` control ticks acts *inside* the expert's loop: at every
tick the expert (``baselines.make_expert``) recomputes τ̄ from what the environment exposes
(``EscortTask.expert_input``, behind an acoustic link every vehicle's own view), and the learned
residual — scaled by ``residual_bound`` (a fraction of the actuator limits) and held across the
ticks of one decision — is added; the sum is clipped to the limits.

Rows are (scene, escort) as in ``EscortVecEnv``, one policy shared by every escort. With
``hov_is_agent`` the HOV is an agent too (the last row of each scene): its expert is its own
autopilot, its residual is added to the autopilot's τ̄, and every observation ends with an
agent-type flag (1 for the HOV, 0 for an escort) so that one shared policy can tell them apart;
the HOV's tracking term of the reward is then the HOV agent's alone (the escorts cannot steer it).
A step's reward is the sum of the per-tick rewards of the agent (``core.reward``). A scene whose
episode ends within a decision stops collecting reward at that tick, reports its terminal
observation, ``TimeLimit.truncated`` and episode metrics in the infos, and is reset at the end
of the decision (SB3 autoreset). With ``include_expert_action`` the observation ends with the
expert's τ̄ of the agent at the decision's start, as a fraction of the limits (3 values; in a
terminal observation, the τ̄ of the episode's last tick; for the HOV, its autopilot's τ̄ of the
last tick).

    >>> from escort_env.fronts.residual import ResidualConfig, ResidualVecEnv
    >>> venv = ResidualVecEnv(ResidualConfig(num_scenes=16, scenario="spiral", decision_period=5))
    >>> seeds = venv.seed(0)
    >>> venv.reset().shape                      # the observation ends with the expert's τ̄ (3)
    (128, 123)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import gymnasium
import numpy as np

from ..core.renamed import RESIDUAL_BOUNDS, renamed_attributes, renamed_keywords
from ..core.sensing.navigation import DeadReckoningFilter
from ..policy import make_expert
from ..task.escort_task import OBSERVATION_BOUND, EscortTask
from ..task.spec import EscortSpec
from .gate import gate_factor, measured_edge_error
from .safety import SafetyLayer
from .vector import BatchVecEnv, empty_infos

Array = np.ndarray

__all__ = ["RESIDUAL_FORMS", "ResidualConfig", "ResidualOptions", "ResidualVecEnv", "agent_type_column"]

#: the old names of ``ResidualOptions`` fields (``escort_env.core.renamed``)
RENAMED = {"hov_residual": "hov_is_agent", **RESIDUAL_BOUNDS}

#: how the policy's action combines with the expert's τ̄ (``ResidualConfig.residual_form``)
RESIDUAL_FORMS = ("additive", "gain")


@renamed_attributes(RENAMED)
@renamed_keywords(RENAMED)
@dataclass(frozen=True)
class ResidualOptions:
    """How the residual acts on the expert and what it observes (the fields ``ResidualConfig`` and
    ``training.envs.EnvOptions`` share; each default is written here only).

    Attributes:
        decision_period: control ticks per policy decision (the residual is held across them).
        residual_bound: the residual's largest size, a fraction of the actuator limits (0..1];
            with ``residual_form="gain"`` the largest change of the expert's gain instead.
        residual_form: ``additive`` (the residual is added to the expert's τ̄) or ``gain`` (the
            action a scales the expert's τ̄ per channel by 1 + ``residual_bound`` · a: a learned
            gain schedule, which a residual can hold by a constant where the expert's gains are
            wrong for the plant, e.g. too high for an acoustic delay; with ``hov_is_agent`` the
            HOV's first channel scales its autopilot's waypoint gain k_t by 1 + ``hov_gain_bound``
            · a₀ instead, its tracking lever, and its other two are unused).
        hov_gain_bound: in the gain form with ``hov_is_agent``, the largest change of the HOV's
            waypoint gain: k_t × (1 + ``hov_gain_bound`` · a₀) (None: ``residual_bound``), so
            that the HOV's lever and the escorts' can have bounds of their own.
        escort_policy: a saved residual policy folder (trained without ``hov_is_agent``) that
            drives the escorts, frozen: with ``hov_is_agent`` the escorts' rows then act by it
            whatever actions they are given, so that the HOV alone learns beside a fixed escort
            (``training.frozen.FrozenPolicy``; its environment options must be these).
        include_expert_action: append the expert's τ̄ (fraction of the limits) to observations.
        hov_is_agent: the HOV is an agent too, the last row of each scene (in the residual
            environment a residual on top of its autopilot: ``fronts.residual``).
        message_ages: append to each observation how old the agent's held message from every
            other vehicle is [s] (n − 1 values, the vehicles in index order; zeros without an
            acoustic link): how late the acoustic link is running, which sets how much gain the
            loop can take (a delay the expert is not tuned for wants less).
        navigation_state: append each agent's own navigation filter's state (4 values, metres):
            its σ of a position coordinate and the innovation of its last position fix (held
            between fixes): how far off its own position may be and how far off the last fix
            found it (zeros without the dead-reckoning filter).
        history: observations per row, the newest last: a window of the last ``history``
            decisions' observations (each as above), so that a memoryless policy can see lag and
            delay act; at an episode's start the window is filled with its first observation.
        residual_penalty: a training reward term, −``residual_penalty`` · ‖a‖² per control tick
            for each agent's own action a ∈ [−1, 1]³ (0: off): the price of moving away from the
            expert, so that where the residual does not pay for itself in the other terms (calm
            water, where the formation term sees millimetres) it learns to stay at zero.
            Evaluation environments leave it out (``envs.make_venv``).
        residual_gate: the gate's threshold e₀ [m] (``fronts.gate``; 0: off): each agent's
            residual is scaled by clip((e − e₀) / e₀, 0, 1), e the largest error of its own
            edges in the observation it acts on, so that where the expert holds the formation
            (calm water) the loop is the expert's.
        safety_margin: the safety layer's margin [m] (``fronts.safety.SafetyLayer``: a residual
            that pushes a vehicle towards an obstacle or another vehicle fades out over the last
            ``safety_margin`` metres of clearance, counted ahead by the closing speed); 0: off.
        gains: the expert's gain preset.
    """

    decision_period: int = 5
    residual_bound: float = 0.2
    residual_form: str = "additive"
    hov_gain_bound: float | None = None
    escort_policy: str | None = None
    include_expert_action: bool = True
    hov_is_agent: bool = False
    message_ages: bool = False
    navigation_state: bool = False
    history: int = 1
    safety_margin: float = 0.0
    residual_penalty: float = 0.0
    residual_gate: float = 0.0
    gains: str = "default"

    def __post_init__(self) -> None:
        where = type(self).__name__
        for name, least, unit in (("decision_period", 1, "control ticks"), ("history", 1, "observations")):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < least:
                raise ValueError(f"{where}.{name} must be an integer >= {least} {unit}, got {v!r}")
        for name, unit in (("safety_margin", "metres"), ("residual_gate", "metres"), ("residual_penalty", "weight")):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (np.isfinite(v) and v >= 0.0):
                raise ValueError(f"{where}.{name} must be a finite {unit} >= 0 (0: off), got {v!r}")
        if isinstance(self.residual_bound, bool) or not (0.0 <= self.residual_bound <= 1.0):
            raise ValueError(
                f"{where}.residual_bound must lie in [0, 1] (a fraction of the actuator limits), "
                f"got {self.residual_bound!r}"
            )
        if self.residual_form not in RESIDUAL_FORMS:
            raise ValueError(f"{where}.residual_form must be one of {RESIDUAL_FORMS}, got {self.residual_form!r}")
        if self.hov_gain_bound is not None and not (0.0 <= self.hov_gain_bound < 1.0 + 1e-12):
            raise ValueError(
                f"{where}.hov_gain_bound must be None or lie in [0, 1] (k_t may at most double, "
                f"and never turn negative), got {self.hov_gain_bound!r}"
            )

    def residual_options(self) -> dict[str, Any]:
        """This object's ``ResidualOptions`` fields, by name."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(ResidualOptions)}


@renamed_keywords(RENAMED)
@dataclass(frozen=True)
class ResidualConfig(ResidualOptions):
    """What the residual environment is made of: ``ResidualOptions`` and the scenes.

    Attributes:
        num_scenes: B scenes stepped together.
        scenario: a named scenario (unless the environment is given a ready ``spec``).
        overrides: ``key=value`` strings, as ``escort-env run --set`` (e.g. ``disturbances=realistic``).
        max_cycles: control ticks per episode (default: the scenario's duration).
        record_metrics: episode metrics in the infos of the last step of each episode.
        extra: further task options of ``EscortSpec`` (``reward_weights``, ``max_edge_error``,
            ``terminate_on_contact``, ``num_obstacles``, ``sensor_range``).
    """

    num_scenes: int = 16
    scenario: str = "spiral"
    overrides: tuple[str, ...] = ()
    max_cycles: int | None = None
    record_metrics: bool = True
    extra: dict = field(default_factory=dict)

    #: the fields that describe the scenes' task, which a ready spec describes instead
    TASK_FIELDS = ("scenario", "overrides", "max_cycles", "extra")

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "overrides", tuple(self.overrides))


_TASK_DEFAULTS = ResidualConfig()


class ResidualVecEnv(BatchVecEnv):
    """The expert plus a held, scaled residual; one row per (scene, escort) (module docstring)."""

    def __init__(
        self,
        config: ResidualConfig | None = None,
        spec: EscortSpec | None = None,
        escorts: Any = None,
        **kwargs: Any,
    ) -> None:
        """``escorts``: with ``config.escort_policy``, that policy loaded (``act(rows) -> actions``
        and its run's ``config`` dict: ``training.frozen.FrozenPolicy``; ``training.envs.make_venv``
        loads it from the folder the config names)."""
        cfg = config or ResidualConfig()
        if kwargs:
            cfg = dataclasses.replace(cfg, **kwargs)
        self.config = cfg
        if spec is None:
            spec = EscortSpec.make(cfg.scenario, cfg.overrides, cfg.max_cycles, **cfg.extra)
        elif not isinstance(spec, EscortSpec):
            raise ValueError(f"spec must be an EscortSpec, got {type(spec).__name__}")
        else:
            given = [k for k in ResidualConfig.TASK_FIELDS if getattr(cfg, k) != getattr(_TASK_DEFAULTS, k)]
            if given:  # the spec describes the task: a second description would be ignored
                raise ValueError(f"give the task either as a spec or as ResidualConfig fields, not both: {given}")
        if cfg.hov_is_agent:
            spec = spec.replace(hov_is_agent=True)
        elif spec.hov_is_agent:
            raise ValueError("a residual spec with hov_is_agent needs ResidualConfig.hov_is_agent=True")
        if spec.action_mode != "force":
            raise ValueError(
                f"the residual is added to the expert's τ̄: it needs action_mode='force', got {spec.action_mode!r}"
            )
        self.task = EscortTask(spec, cfg.num_scenes, cfg.record_metrics)
        B, A = self.task.num_scenes, self.task.num_agents
        self.num_escorts = spec.formation.num_vehicles - 1
        # the escorts' law only: the HOV (an agent or not) keeps its autopilot
        self.expert = make_expert(spec, B, cfg.gains, hov_is_agent=False)
        n = spec.formation.num_vehicles
        size = self.task.layout.size + (3 if cfg.include_expert_action else 0) + (1 if cfg.hov_is_agent else 0)
        # the (agent, sender) pairs of each agent's n − 1 others, in vehicle order
        others = np.array([[j for j in range(n) if j != int(i)] for i in self.task.vehicles], dtype=np.int64)
        self._age_index = (self.task.vehicles[:, None], others)
        size += (n - 1) if cfg.message_ages else 0
        size += 4 if cfg.navigation_state else 0
        #: the agent-type flag's column in an observation row (its newest window entry); None
        #: without ``hov_is_agent``
        self.agent_type_column = None
        self._flag_columns: list[int] = []
        if cfg.hov_is_agent:
            flag = self.task.layout.size + (3 if cfg.include_expert_action else 0)
            self._flag_columns = [k * size + flag for k in range(cfg.history)]  # size: one observation's
            self.agent_type_column = self._flag_columns[-1]
        self._window = np.zeros((B, A, cfg.history, size), dtype=np.float32)  # oldest first
        size *= cfg.history
        self._pending = np.zeros((B, A, 3))
        self._agent_type = np.zeros((B, A, 1), dtype=np.float32)
        if cfg.hov_is_agent:
            self._agent_type[:, -1] = 1.0
        self.safety = None
        if cfg.safety_margin > 0:
            self.safety = SafetyLayer(cfg.safety_margin, tuple(spec.config.vehicle.inertia_diag))
        self._init_rows(gymnasium.spaces.Box(-OBSERVATION_BOUND, OBSERVATION_BOUND, (size,), np.float32))
        self.escorts = None
        self._last_rows: Array | None = None
        #: (B, A) each agent's gate for the coming decision (``fronts.gate``; None: off)
        self._gate: Array | None = None
        if (cfg.escort_policy is None) != (escorts is None):
            raise ValueError(
                "ResidualConfig.escort_policy names the folder of the frozen escort policy, escorts= is that "
                "policy loaded: give both or neither (training.envs.make_venv loads it from the folder)"
            )
        if escorts is not None:
            self.escorts = self._check_escorts(escorts, cfg.escort_policy)

    # ------------------------------------------------------------------ helpers
    def _check_escorts(self, frozen: Any, folder: str) -> Any:
        """The frozen escort policy of ``escort_policy``, checked against this environment."""
        cfg = self.config
        if not cfg.hov_is_agent:
            raise ValueError(
                "ResidualConfig.escort_policy drives the escorts beside a learning HOV: it needs hov_is_agent"
            )
        theirs = frozen.config
        if theirs.get("mode", "residual") != "residual" or theirs.get("hov_is_agent", False):
            raise ValueError(f"{folder}: escort_policy must be a residual policy trained without the HOV as an agent")
        defaults = ResidualConfig()  # for a run's config written before a field existed
        keys = ("residual_form", "residual_bound", "decision_period", "history", "message_ages", "navigation_state")
        for key in keys:
            mine, other = getattr(cfg, key), theirs.get(key, getattr(defaults, key))
            if mine != other:
                raise ValueError(f"{folder} was trained with {key}={other!r}; this environment has {key}={mine!r}")
        return frozen

    def _escort_actions(self) -> Array:
        """The frozen escorts' actions (B, escorts, 3) for the rows last returned: each escort's
        row without the agent-type column, which their policy never saw."""
        B, A = self.num_scenes, self.agents_per_scene
        rows = self._last_rows.reshape(B, A, -1)[:, : self.num_escorts]
        theirs = np.delete(rows, self._flag_columns, axis=-1).reshape(B * self.num_escorts, -1)
        return self.escorts.act(theirs).reshape(B, self.num_escorts, 3)

    def _expert_tau(self) -> Array:
        """The expert's τ̄ now as a fraction of the limits, (B, A, 3); with ``hov_is_agent`` the
        HOV's entry is its autopilot's τ̄ of the last tick (the world adds the autopilot itself)."""
        world = self.task.world
        escorts = self.expert.act(world.expert_input(False)) / self.task.limits
        if not self.config.hov_is_agent:
            return escorts
        return np.concatenate((escorts, (world.autopilot_tau / self.task.limits)[:, None]), axis=1)

    def _single(self, per_agent: Array, expert_tau: Array, out: Array | None = None, observed: bool = False) -> Array:
        """One decision's observation (B, A, size / history), written into ``out`` if given
        (a window slot: no concatenated temporary); ``observed``: ``out``'s first columns hold
        the task's observation ``per_agent`` already."""
        if out is None:
            out = np.empty(per_agent.shape[:2] + (self._window.shape[-1],), dtype=np.float32)
        col = per_agent.shape[-1]
        if not observed:
            out[..., :col] = per_agent
        if self.config.include_expert_action:
            out[..., col : col + 3] = expert_tau
            col += 3
        if self.config.hov_is_agent:
            out[..., col : col + 1] = self._agent_type
            col += 1
        if self.config.message_ages:
            ages = self._message_ages()
            out[..., col : col + ages.shape[-1]] = ages
            col += ages.shape[-1]
        if self.config.navigation_state:
            out[..., col : col + 4] = self._navigation_state()
        return out

    def _navigation_state(self) -> Array:
        """(B, A, 4) float32 [m]: each agent's filter σ of a position coordinate and its last
        fix's innovation (zeros without the dead-reckoning filter)."""
        nav = self.task.world.navigation
        B, A = self.num_scenes, self.agents_per_scene
        out = np.zeros((B, A, 4), dtype=np.float32)
        if isinstance(nav, DeadReckoningFilter):
            vehicles = self.task.vehicles
            out[..., 0] = nav.position_std()[:, vehicles]
            out[..., 1:] = nav.innovation[:, vehicles]
        return np.clip(out, -OBSERVATION_BOUND, OBSERVATION_BOUND)

    def _message_ages(self) -> Array:
        """(B, A, n − 1) float32 [s]: the age of each agent's held message from every other
        vehicle (zeros without an acoustic link)."""
        received = self.task.world.received
        B, A = self.num_scenes, self.agents_per_scene
        if received is None:
            return np.zeros((B, A, self._age_index[1].shape[1]), dtype=np.float32)
        age = received.age[:, self._age_index[0], self._age_index[1]] * self.task.world.control_dt
        return np.minimum(age, OBSERVATION_BOUND).astype(np.float32)

    def _new_window(self) -> Array:
        """The next window (B, A, history, size / history): the current one's newer part moved
        one slot back, the newest slot not yet written."""
        old = self._window
        w = np.empty_like(old)
        w[:, :, :-1] = old[:, :, 1:]
        return w

    def _observe_into_window(self) -> tuple[Array, Array]:
        """(the task's observation written straight into a new window's newest slot, that
        window) with one observation per row; with more, (the observation, None)."""
        if self._window.shape[2] > 1:
            return self.task.observe(), None
        w = self._new_window()
        B, A, _, width = w.shape
        return self.task.observe(out=w.reshape(B, A, width))[..., : self.task.layout.size], w

    def _observation(
        self, per_agent: Array, expert_tau: Array, restart: Array | None = None, window: Array | None = None
    ) -> Array:
        """Push one decision's observation into the window (``restart``: the scenes whose
        window starts afresh, filled with it) and return the rows (num_envs, size). The window
        is a new array each decision, written once and never changed afterwards; with one
        observation per row it is handed out as the rows themselves (nothing reads it back),
        with a longer window a copy is (the next decision reads its older part). ``window``:
        the new window from ``_observe_into_window``, ``per_agent`` already in it."""
        if self.config.residual_gate > 0:  # the gate of the decision this observation is for
            error = measured_edge_error(per_agent, self.task.layout)
            self._gate = gate_factor(error, self.config.residual_gate)
        w = self._new_window() if window is None else window
        single = self._single(per_agent, expert_tau, out=w[:, :, -1], observed=window is not None)
        if restart is not None and w.shape[2] > 1:
            w[restart] = single[restart][:, :, None]
        self._window = w
        rows = w.reshape(self.num_envs, -1)
        return rows if w.shape[2] == 1 else rows.copy()

    def _terminal(self, single: Array) -> Array:
        """What the window would hold after this last observation (B, A, size), not stored."""
        w = self._window
        if w.shape[2] == 1:
            return single
        return np.concatenate((w[:, :, 1:], single[:, :, None]), axis=2).reshape(w.shape[0], w.shape[1], -1)

    def _command(self, expert_tau: Array, residual: Array) -> Array:
        """The normalised command of one tick: expert + residual for the escorts (clipped to the
        limits); for the HOV its residual alone (``World.advance`` adds its autopilot). The
        safety layer, if on, scales the residual first (in the state of this tick). In the gain
        form the residual is the change of the expert's τ̄, ``expert_tau · residual``."""
        if self.config.residual_form == "gain":
            residual = expert_tau * residual
            if self.config.hov_is_agent:
                residual[:, self.num_escorts :] = 0.0  # the HOV acts through its waypoint gain
        if self.safety is not None:
            limits = self.task.limits
            world = self.task.world
            formation = (world.formation.edges, world.guide.distance)
            residual = self.safety.apply(world.sim, residual * limits, self.task.vehicles, formation) / limits
        command = np.clip(expert_tau + residual, -1.0, 1.0)
        if self.config.hov_is_agent:
            command[:, self.num_escorts :] = residual[:, self.num_escorts :]
        return command

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> Array:
        obs = self.task.reset(seed=self._take_seed())
        self.expert.reset()
        # The expert's act integrates its adaptive estimates: it is called exactly once per
        # control tick, and the call for the observation serves the next decision's first tick.
        self._pending = self._expert_tau()
        self._last_rows = self._observation(obs, self._pending, restart=np.ones(self.num_scenes, dtype=bool))
        return self._last_rows

    def step_wait(self):
        actions = self._take_actions()
        if self.escorts is not None:  # the frozen escorts act on what they were shown
            actions = actions.copy()
            actions[:, : self.num_escorts] = self._escort_actions()
        residual = actions * self.config.residual_bound
        gate = self._gate
        if gate is not None:
            residual = residual * gate[..., None]
        waypoint_gain = None
        if self.config.residual_form == "gain" and self.config.hov_is_agent:
            # the HOV's autopilot k_t for this decision's periods (the world's, not the policy's to set)
            scale = self.config.residual_bound if self.config.hov_gain_bound is None else self.config.hov_gain_bound
            lever = actions[:, -1, 0] if gate is None else gate[:, -1] * actions[:, -1, 0]
            waypoint_gain = 1.0 + scale * lever
        B, A = self.num_scenes, self.agents_per_scene
        rewards = np.zeros((B, A))
        price = None  # the residual's own price per tick (none for the frozen escorts: they do not learn here)
        if self.config.residual_penalty > 0:
            price = self.config.residual_penalty * np.add.reduce(actions**2, axis=-1)
            if self.escorts is not None:
                price[:, : self.num_escorts] = 0.0
        forced = self._take_forced()  # restart_after_next_step: no reward, done or terminal infos
        ended = forced.copy()
        infos = empty_infos(self.num_envs)
        last_observed = None  # the last tick's observation, where a scene's end needed it
        for k in range(self.config.decision_period):
            expert_tau = self._pending if k == 0 else self._expert_tau()  # recomputed at every tick
            command = self._command(expert_tau, residual)
            # the policy sees the last tick's observation alone (and an ending scene's): the ticks
            # between are not observed (4 of 5 observations at the default decision period)
            result = self.task.step(
                command, autopilot_residual=self.config.hov_is_agent, observe=False, waypoint_gain=waypoint_gain
            )
            last_observed = None
            live = ~ended
            reward = result.reward
            if self.config.hov_is_agent:
                # the escorts cannot steer the HOV: its tracking term is the HOV agent's alone
                reward = reward.copy()
                reward[:, : self.num_escorts] -= result.reward_terms["tracking"][:, : self.num_escorts]
            if price is not None:
                reward = reward - price
            rewards[live] += reward[live]
            done_now = live & (result.terminated | result.truncated)
            if np.any(done_now):
                last_observed = self.task.observe()
                last = self._terminal(self._single(last_observed, expert_tau))
                self._terminal_infos(infos, result, np.flatnonzero(done_now), last)
                ended |= done_now
        if np.any(ended):
            # a fresh array either way (the terminal rows were copied out of it): written in place
            obs = self.task.observe() if last_observed is None else last_observed
            obs[ended] = self.task.reset(mask=ended)[ended]
            self.expert.reset(ended)
            self._pending = self._expert_tau()
            observation = self._observation(obs, self._pending, restart=ended)
        else:  # the common decision: observed straight into the next window
            obs, window = self._observe_into_window()
            self._pending = self._expert_tau()
            observation = self._observation(obs, self._pending, window=window)
        self._last_rows = observation
        return observation, rewards.reshape(-1).astype(np.float32), np.repeat(ended & ~forced, A), infos


def agent_type_column(venv) -> int | None:
    """The agent-type flag's column in the rows of a residual ``venv`` (a ``ResidualVecEnv``, a
    ``MixtureVecEnv`` of them, or a wrapper of either), or None where the HOV is not an agent."""
    while not isinstance(venv, ResidualVecEnv):
        if hasattr(venv, "parts"):
            venv = venv.parts[0]
        elif hasattr(venv, "venv"):
            venv = venv.venv
        else:
            return None
    return venv.agent_type_column
