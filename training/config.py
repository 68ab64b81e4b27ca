"""``TrainConfig``: what a training run is (``escort-env train``'s options, one per field)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from escort_env.core.validation import coerce_fields

from .envs import MODES
from .residual import RESIDUAL_FORMS
from .runs import ALGOS

__all__ = ["HOV_POLICIES", "JsonConfig", "TrainConfig"]

#: how the HOV's rows are read with ``hov_residual`` (``TrainConfig.hov_policy``)
HOV_POLICIES = ("shared", "own", "constant")


class JsonConfig:
    """A run's config as the JSON object its ``config.json`` holds (a dataclass mixin)."""

    def to_json(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: dict):
        """The config of a JSON object; a key that is no field is an error that names the fields."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown {cls.__name__} keys {unknown}; expected some of {sorted(names)}")
        return cls(**data)


@dataclass(frozen=True)
class TrainConfig(JsonConfig):
    """What a training run is.

    Attributes:
        algo: ``ppo``, ``sac`` or ``td3`` (stable-baselines3).
        mode: ``residual`` (``training.residual.ResidualVecEnv``: expert + held, scaled residual)
            or ``scratch`` (``EscortVecEnv``: the policy's τ̄ alone, one decision per control tick).
        scenario: a named scenario.
        overrides: ``key=value`` scenario overrides, as ``escort-env run --set``.
        num_scenes: B scenes stepped together (B × 8 rows).
        episode_seconds: simulated seconds per training episode.
        decision_period: control ticks per residual decision (residual mode).
        residual_scale: the residual's largest size, a fraction of the actuator limits (in the
            gain form: the largest change of the expert's gain).
        residual_form: ``additive`` (expert + residual) or ``gain`` (the expert's τ̄ scaled per
            channel by 1 + residual_scale · action; ``training.residual``).
        hov_residual: the HOV is a residual agent too, on top of its autopilot (residual mode).
        hov_gain_scale: in the gain form, the largest change of the HOV's waypoint gain k_t
            (``ResidualConfig.hov_gain_scale``; None: ``residual_scale``).
        escort_policy: a saved residual policy folder that drives the escorts, frozen, while the
            HOV learns (``ResidualConfig.escort_policy``; needs ``hov_residual``).
        mixture: ``SCENARIO:PRESET`` parts to train on side by side (``training.mixture``; the
            scenes split evenly between them); empty: ``scenario`` with ``overrides`` alone. The
            periodic evaluation stays on ``scenario`` with ``overrides``.
        part_rewards: with a ``mixture``, each part's rewards are scaled by that part's own
            running return statistics (an SB3 ``VecNormalize`` per part, rewards only) before
            the parts are joined, so that a part whose returns are small (calm water) is not
            drowned by one whose returns are thousands of times larger in PPO's batch-wide
            advantage normalisation. Its statistics are not checkpointed: a resumed run
            estimates them afresh.
        disturbance_magnitude: (low, high): the training scenes draw their disturbance
            magnitude per episode in this range (``Scenario.disturbance_magnitude``: domain
            randomisation over the preset's, or each mixture part's, scale); empty: the presets
            as they are. The periodic evaluation stays on ``scenario`` with ``overrides``.
        safety_margin: the residual's safety layer margin [m] (``training.safety``; 0: off).
        residual_penalty: −weight · ‖a‖² per control tick on each learning agent's own residual
            action (``ResidualConfig.residual_penalty``; 0: off; training only).
        residual_gate: the residual's gate threshold e₀ [m] (``training.gate``,
            ``ResidualConfig.residual_gate``; 0: off): no residual where an agent measures its
            edges within e₀, all of it from 2 e₀.
        hov_policy: with ``hov_residual``, how the HOV's rows are read by the one shared model:
            ``shared`` (the same weights as the escorts', the agent-type flag moving only the
            output's offset), ``own`` (weights of its own over its whole observation,
            ``models.AgentTypeSplit``), or ``constant`` (its action a learned constant, the same
            in every state: a gain tuned by reinforcement learning). With ``own`` or
            ``constant`` the HOV's gradient cannot move the escorts' behaviour.
        message_ages: each observation ends with the ages of the agent's held messages from the
            other vehicles [s] (residual mode; ``ResidualConfig.message_ages``).
        history: observations per row: the last ``history`` decisions' (residual mode; memory
            for lag and delay).
        zero_init: the actor's last layer starts at zero, so the policy's mean residual is
            exactly zero and the combined policy is the expert before any update (residual mode).
        critic_burn_in: timesteps at the start during which only the critic learns (the actor
            frozen: residual policy learning's burn-in, so that the first policy updates follow a
            critic that has seen the expert's returns).
        reward: training reward weights (``RewardWeights`` fields; the rest keep their defaults).
            Per-tick rewards are mostly negative, so without a bonus for going on an agent
            learns to end its episodes (a contact costs 10 once); the escort bonus (HOV inside
            the hull) is that bonus.
        max_edge_error: a training episode ends when an edge error exceeds it [m] (``inf``: never).
        terminate_on_contact: a training episode ends at a contact (else the contact is penalised
            and the episode goes on).
        total_steps: SB3 timesteps (one per row per VecEnv step).
        seed: seeds the policy, the training scenes (seed + b) and nothing else.
        eval_every: timesteps between evaluations (0: none).
        eval_seeds: the fixed evaluation scenes (kept apart from the training seeds).
        eval_seconds: simulated seconds per evaluation episode (no early termination).
        checkpoint_every: timesteps between checkpoints (0: only the final one).
        keep_checkpoints: how many checkpoints to keep (the newest).
        normalize: VecNormalize observations and rewards.
        net_arch: hidden layer sizes of the actor and critic (none: linear in the observation).
        learning_rate, gamma, batch_size: the algorithm's.
        n_steps, n_epochs, gae_lambda, clip_range, log_std_init: PPO's.
        buffer_size, learning_starts, train_freq, gradient_steps: SAC's and TD3's.
        action_noise: TD3's Gaussian exploration noise, the std as a fraction of the action's
            range [−1, 1] (so ``residual_scale`` × it of the limits, or of the expert's gain).
        use_sde, sde_sample_freq: SB3's generalised state-dependent exploration: noise held for
            ``sde_sample_freq`` decisions (-1: a whole rollout) instead of drawn afresh at each; a
            residual's effect builds up through the vehicles' dynamics, so noise that changes every
            50 ms mostly averages out before it can show in the return.
        torch_threads: torch's intra-op threads (None: torch's default).
        progress_bar: SB3's progress bar (tqdm/rich).
        out: the run's folder.
    """

    algo: str = "ppo"
    mode: str = "residual"
    scenario: str = "spiral"
    overrides: tuple[str, ...] = ("disturbances=realistic",)
    num_scenes: int = 16
    episode_seconds: float = 30.0
    decision_period: int = 5
    residual_scale: float = 0.2
    residual_form: str = "additive"
    hov_residual: bool = False
    hov_gain_scale: float | None = None
    escort_policy: str | None = None
    mixture: tuple[str, ...] = ()
    part_rewards: bool = False
    disturbance_magnitude: tuple[float, ...] = ()
    safety_margin: float = 0.0
    residual_penalty: float = 0.0
    residual_gate: float = 0.0
    message_ages: bool = False
    hov_policy: str = "shared"
    history: int = 1
    zero_init: bool = True
    critic_burn_in: int = 0
    reward: dict = field(default_factory=lambda: {"escort": 2.0})
    max_edge_error: float = 5.0
    terminate_on_contact: bool = True
    total_steps: int = 2_000_000
    seed: int = 0
    eval_every: int = 250_000
    eval_seeds: tuple[int, ...] = tuple(range(10_000, 10_008))
    eval_seconds: float = 20.0
    checkpoint_every: int = 250_000
    keep_checkpoints: int = 2
    normalize: bool = True
    net_arch: tuple[int, ...] = (64, 64)
    learning_rate: float = 3e-4
    gamma: float = 0.99
    batch_size: int = 2048
    n_steps: int = 64
    n_epochs: int = 5
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    log_std_init: float = -1.0
    buffer_size: int = 200_000
    learning_starts: int = 5_000
    train_freq: int = 1
    gradient_steps: int = 1
    action_noise: float = 0.1
    use_sde: bool = False
    sde_sample_freq: int = -1
    torch_threads: int | None = None
    progress_bar: bool = True
    out: str = "runs/residual"

    def __post_init__(self) -> None:
        coerce_fields(self)
        self._check_ranges()
        if self.algo not in ALGOS:
            raise ValueError(f"TrainConfig.algo must be one of {ALGOS}, got {self.algo!r}")
        if self.mode not in MODES:
            raise ValueError(f"TrainConfig.mode must be one of {MODES}, got {self.mode!r}")
        for name in ("num_scenes", "total_steps", "batch_size", "n_steps", "n_epochs", "decision_period"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"TrainConfig.{name} must be an integer >= 1, got {v!r}")
        if isinstance(self.history, bool) or not isinstance(self.history, int) or self.history < 1:
            raise ValueError(f"TrainConfig.history must be an integer >= 1, got {self.history!r}")
        for name in ("eval_every", "checkpoint_every", "critic_burn_in"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"TrainConfig.{name} must be an integer >= 0 timesteps, got {v!r}")
        if not self.episode_seconds > 0 or not self.eval_seconds > 0:
            raise ValueError("TrainConfig.episode_seconds and eval_seconds must be > 0 s")
        if self.keep_checkpoints < 1:
            raise ValueError(f"TrainConfig.keep_checkpoints must be >= 1, got {self.keep_checkpoints!r}")
        if self.mixture:
            from .mixture import parse_mixture

            parse_mixture(self.mixture)  # validates the names
            if self.num_scenes < len(self.mixture):
                raise ValueError(
                    f"TrainConfig.num_scenes ({self.num_scenes}) must be at least the mixture's parts "
                    f"({len(self.mixture)})"
                )
        if self.part_rewards and not self.mixture:
            raise ValueError("TrainConfig.part_rewards scales each mixture part's rewards: it needs a mixture")
        for name in ("overrides", "eval_seeds", "net_arch", "mixture"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        if self.disturbance_magnitude:
            from escort_env.scenarios import make_scenario

            magnitude = tuple(float(x) for x in self.disturbance_magnitude)
            make_scenario(self.scenario).replace(disturbance_magnitude=magnitude)  # the scenario's own check
            object.__setattr__(self, "disturbance_magnitude", magnitude)
        from escort_env.core.rules.reward import RewardWeights

        known = {f.name for f in dataclasses.fields(RewardWeights)}
        if not isinstance(self.reward, dict) or set(self.reward) - known:
            raise ValueError(
                f"TrainConfig.reward must map RewardWeights fields {sorted(known)} to weights, got {self.reward!r}"
            )
        RewardWeights(**self.reward)  # validates the values
        if not self.max_edge_error > 0:
            raise ValueError(f"TrainConfig.max_edge_error must be > 0 m, got {self.max_edge_error!r}")

    def _check_ranges(self) -> None:
        """Every number inside the range where it can mean something (a clear error otherwise)."""

        def bad(name: str, expected: str) -> ValueError:
            return ValueError(f"TrainConfig.{name} must be {expected}, got {getattr(self, name)!r}")

        for name in ("episode_seconds", "eval_seconds", "learning_rate", "clip_range"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise bad(name, "a finite number > 0")
        if not (0 < self.gamma <= 1):
            raise bad("gamma", "in (0, 1]")
        if not (0 <= self.gae_lambda <= 1):
            raise bad("gae_lambda", "in [0, 1]")
        if not (0 <= self.residual_scale <= 1):
            raise bad("residual_scale", "in [0, 1] (a fraction of the actuator limits)")
        if self.residual_form not in RESIDUAL_FORMS:
            raise bad("residual_form", f"one of {RESIDUAL_FORMS}")
        if self.hov_policy not in HOV_POLICIES:
            raise bad("hov_policy", f"one of {HOV_POLICIES}")
        if self.hov_policy != "shared" and not (self.mode == "residual" and self.hov_residual):
            raise ValueError(
                f"TrainConfig.hov_policy={self.hov_policy!r} needs the HOV as a residual agent (mode='residual', "
                f"hov_residual=True), got mode={self.mode!r}, hov_residual={self.hov_residual!r}"
            )
        if not np.isfinite(self.log_std_init):
            raise bad("log_std_init", "finite")
        if not (np.isfinite(self.safety_margin) and self.safety_margin >= 0):
            raise bad("safety_margin", "a finite number of metres >= 0 (0: off)")
        if not (np.isfinite(self.residual_gate) and self.residual_gate >= 0):
            raise bad("residual_gate", "a finite number of metres >= 0 (0: off)")
        if self.residual_gate > 0 and self.mode != "residual":
            raise bad("residual_gate", "0 outside mode='residual' (it gates a residual)")
        if not (np.isfinite(self.residual_penalty) and self.residual_penalty >= 0):
            raise bad("residual_penalty", "a finite weight >= 0 per tick (0: off)")
        if self.residual_penalty > 0 and self.mode != "residual":
            raise bad("residual_penalty", "0 outside mode='residual' (it prices a residual)")
        for name in ("buffer_size", "train_freq", "gradient_steps"):
            if getattr(self, name) < 1:
                raise bad(name, "an integer >= 1")
        if self.learning_starts < 0:
            raise bad("learning_starts", "an integer >= 0")
        if self.sde_sample_freq < -1:
            raise bad("sde_sample_freq", "an integer >= -1 (-1: once per rollout)")
        if not (np.isfinite(self.action_noise) and 0 <= self.action_noise <= 1):
            raise bad("action_noise", "in [0, 1] (TD3's noise std, a fraction of the action's range)")
        if self.algo == "td3" and self.use_sde:
            raise ValueError("TrainConfig.use_sde: TD3 has no state-dependent exploration (use action_noise)")
        if self.torch_threads is not None and (
            isinstance(self.torch_threads, bool) or not isinstance(self.torch_threads, int) or self.torch_threads < 1
        ):
            raise bad("torch_threads", "None or an integer >= 1")
        arch = tuple(self.net_arch)
        if not all(isinstance(w, int) and not isinstance(w, bool) and 1 <= w <= 4096 for w in arch):
            raise bad("net_arch", "hidden layer widths, integers in [1, 4096] (none: a linear policy)")
