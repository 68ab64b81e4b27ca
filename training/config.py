"""``TrainConfig``: what a training run is (``escort-env train``'s options, one per field)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from escort_env.core.renamed import renamed_keywords, renamed_kwargs

from .envs import EnvOptions
from .runs import ALGOS

__all__ = ["HOV_POLICIES", "JsonConfig", "TrainConfig"]

#: how the HOV's rows are read with ``hov_is_agent`` (``TrainConfig.hov_policy``)
HOV_POLICIES = ("shared", "own", "constant")


class JsonConfig:
    """A run's config as the JSON object its ``config.json`` holds (a dataclass mixin)."""

    def to_json(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: dict):
        """The config of a JSON object; a key that is no field is an error that names the fields."""
        data = renamed_kwargs(cls.__name__, data, getattr(cls, "RENAMED", {}))
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown {cls.__name__} keys {unknown}; expected some of {sorted(names)}")
        return cls(**data)


@renamed_keywords(EnvOptions.RENAMED)
@dataclass(frozen=True)
class TrainConfig(EnvOptions, JsonConfig):
    """What a training run is: its environment (``EnvOptions``, ``ResidualOptions``: their fields
    are this config's too) and how it learns.

    Attributes:
        algo: ``ppo``, ``sac`` or ``td3`` (stable-baselines3).
        num_scenes: B scenes stepped together (B × 8 rows).
        mixture: ``SCENARIO:PRESET`` parts to train on side by side (``escort_env.fronts.mixture``; the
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
        hov_policy: with ``hov_is_agent`` (residual mode), how the HOV's rows are read by the one shared model:
            ``shared`` (the same weights as the escorts', the agent-type flag moving only the
            output's offset), ``own`` (weights of its own over its whole observation,
            ``models.AgentTypeSplit``), or ``constant`` (its action a learned constant, the same
            in every state: a gain tuned by reinforcement learning). With ``own`` or
            ``constant`` the HOV's gradient cannot move the escorts' behaviour.
        zero_init: the actor's last layer starts at zero, so the policy's mean residual is
            exactly zero and the combined policy is the expert before any update (residual mode).
        critic_burn_in: timesteps at the start during which only the critic learns (the actor
            frozen: residual policy learning's burn-in, so that the first policy updates follow a
            critic that has seen the expert's returns).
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
            range [−1, 1] (so ``residual_bound`` × it of the limits, or of the expert's gain).
        use_sde, sde_sample_freq: SB3's generalised state-dependent exploration: noise held for
            ``sde_sample_freq`` decisions (-1: a whole rollout) instead of drawn afresh at each; a
            residual's effect builds up through the vehicles' dynamics, so noise that changes every
            50 ms mostly averages out before it can show in the return.
        torch_threads: torch's intra-op threads (None: torch's default).
        progress_bar: SB3's progress bar (tqdm/rich).
        out: the run's folder.
    """

    algo: str = "ppo"
    num_scenes: int = 16
    mixture: tuple[str, ...] = ()
    part_rewards: bool = False
    disturbance_magnitude: tuple[float, ...] = ()
    hov_policy: str = "shared"
    zero_init: bool = True
    critic_burn_in: int = 0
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
        super().__post_init__()  # the environment's fields (EnvOptions)
        self._check_ranges()
        if self.algo not in ALGOS:
            raise ValueError(f"TrainConfig.algo must be one of {ALGOS}, got {self.algo!r}")
        for name in ("num_scenes", "total_steps", "batch_size", "n_steps", "n_epochs"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"TrainConfig.{name} must be an integer >= 1, got {v!r}")
        for name in ("eval_every", "checkpoint_every", "critic_burn_in"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"TrainConfig.{name} must be an integer >= 0 timesteps, got {v!r}")
        if self.keep_checkpoints < 1:
            raise ValueError(f"TrainConfig.keep_checkpoints must be >= 1, got {self.keep_checkpoints!r}")
        if self.mixture:
            from escort_env.fronts.mixture import parse_mixture

            parse_mixture(self.mixture)  # validates the names
            if self.num_scenes < len(self.mixture):
                raise ValueError(
                    f"TrainConfig.num_scenes ({self.num_scenes}) must be at least the mixture's parts "
                    f"({len(self.mixture)})"
                )
        if self.part_rewards and not self.mixture:
            raise ValueError("TrainConfig.part_rewards scales each mixture part's rewards: it needs a mixture")
        for name in ("eval_seeds", "net_arch", "mixture"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        if self.disturbance_magnitude:
            from escort_env.scenarios import make_scenario

            magnitude = tuple(float(x) for x in self.disturbance_magnitude)
            make_scenario(self.scenario).replace(disturbance_magnitude=magnitude)  # the scenario's own check
            object.__setattr__(self, "disturbance_magnitude", magnitude)

    def _check_ranges(self) -> None:
        """Every number inside the range where it can mean something (a clear error otherwise)."""

        def bad(name: str, expected: str) -> ValueError:
            return ValueError(f"TrainConfig.{name} must be {expected}, got {getattr(self, name)!r}")

        for name in ("eval_seconds", "learning_rate", "clip_range"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise bad(name, "a finite number > 0")
        if not (0 < self.gamma <= 1):
            raise bad("gamma", "in (0, 1]")
        if not (0 <= self.gae_lambda <= 1):
            raise bad("gae_lambda", "in [0, 1]")
        if self.hov_policy not in HOV_POLICIES:
            raise bad("hov_policy", f"one of {HOV_POLICIES}")
        if self.hov_policy != "shared" and not (self.mode == "residual" and self.hov_is_agent):
            raise ValueError(
                f"TrainConfig.hov_policy={self.hov_policy!r} needs the HOV as a residual agent (mode='residual', "
                f"hov_is_agent=True), got mode={self.mode!r}, hov_is_agent={self.hov_is_agent!r}"
            )
        if not np.isfinite(self.log_std_init):
            raise bad("log_std_init", "finite")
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
