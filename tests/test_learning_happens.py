"""Learning happens: on a small problem where the expert is known to be wrong, a short run of the
project's training pieces (``TrainConfig``, ``make_venv``, ``new_model`` with the zero start,
VecNormalize) lowers the formation error far below the zero residual's, on held-out seeds.

The problem: the spiral with a 0.5 s acoustic delay and nothing else. The expert's gains are
too high for that delay (docs/training_notes.md: scaling its τ̄ by about 0.6 cuts the error
by 90 %), so a gain-form residual (``residual_form="gain"``) that learns to turn the gain down
fixes it. gSDE holds each exploratory gain for 20 decisions (1 s), long enough for its effect
on the formation to show in the return (a 50 ms perturbation is low-passed by the vehicles).

Measured (``train_briefly`` over training seeds 0-7, 200 k timesteps, about 20 s each on one
core): the held-out formation RMSE fell from 0.356 m to 0.29-0.48 of that; at the 300 k timesteps
the test trains, 0.25-0.32 of it on the seeds checked (0, 2, 5, 7).

That delay is the same in every episode, so a constant (the gain 0.6) fixes it. The second
problem is one that no constant handles: each episode draws its own delay, 0 to 0.5 s
(``disturbance_magnitude=[0, 1]`` on the 0.5 s link), so the gain an episode wants depends on the
link it meets. The policy sees the link through the ages of its held messages
(``message_ages``). On the held-out seeds a zero residual scores 0.029 m, the best single gain
(0.8) 0.019 m and the best gain chosen per episode, knowing its delay, 0.0145 m
(docs/training_notes.md, "A residual that adapts").
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import VecNormalize  # noqa: E402

from training.envs import make_venv  # noqa: E402
from training.models import new_model  # noqa: E402
from training.train import TrainConfig  # noqa: E402

DELAY_ONLY = ("disturbances.acoustic.delay=0.5",)
HELD_OUT = list(range(5000, 5008))  # no training or tuning run used these
ADAPT_TIMESTEPS = 600_000


#: each episode its own delay, 0-0.5 s (the 0.5 s link scaled per episode)
DELAY_DRAWN = (*DELAY_ONLY, "disturbance_magnitude=[0, 1]")


def _config(seed: int, overrides: tuple[str, ...] = DELAY_ONLY, **changes) -> TrainConfig:
    return TrainConfig(
        mode="residual",
        scenario="spiral",
        overrides=overrides,
        num_scenes=16,
        episode_seconds=10.0,
        decision_period=5,
        residual_bound=0.6,
        residual_form="gain",
        net_arch=(),
        use_sde=True,
        sde_sample_freq=20,
        log_std_init=-1.5,
        learning_rate=3e-3,
        gamma=0.98,
        n_steps=32,
        batch_size=1024,
        n_epochs=4,
        reward={},
        max_edge_error=20.0,
        terminate_on_contact=False,
        seed=seed,
        **changes,
    )


def _venv(cfg: TrainConfig, num_scenes: int, evaluation: bool):
    return make_venv(cfg, num_scenes, evaluation=evaluation)


def formation_rmse_per_seed(cfg: TrainConfig, act, seeds: list[int] = HELD_OUT) -> np.ndarray:
    """Formation RMSE [m] of one 10 s episode on each held-out seed (S,), ``act(obs) -> actions``."""
    env = _venv(cfg, len(seeds), evaluation=True)
    env.seed(seeds[0])
    obs = env.reset()
    while True:
        obs, _, dones, infos = env.step(act(obs))
        if dones.any():
            A = env.agents_per_scene
            return np.array([infos[b * A]["episode_metrics"]["formation_rmse_m"] for b in range(env.num_scenes)])


def _formation_rmse(cfg: TrainConfig, act, seeds: list[int] = HELD_OUT) -> float:
    """Mean formation RMSE [m] over the held-out seeds (``formation_rmse_per_seed``)."""
    return float(np.mean(formation_rmse_per_seed(cfg, act, seeds)))


def train_briefly(
    seed: int, timesteps: int = 300_000, cfg: TrainConfig | None = None, seeds: list[int] = HELD_OUT
) -> tuple[float, float]:
    """(zero residual's, learned policy's) formation RMSE on the held-out ``seeds`` after ``timesteps``."""
    cfg = cfg or _config(seed)
    raw = _venv(cfg, cfg.num_scenes, evaluation=False)
    raw.seed(seed)
    venv = VecNormalize(raw, norm_obs=True, norm_reward=True, clip_obs=10.0, gamma=cfg.gamma)
    model = new_model(cfg, venv)
    zero = _formation_rmse(cfg, lambda obs: np.zeros((obs.shape[0], 3)), seeds)
    model.learn(timesteps)
    venv.training = False
    learned = _formation_rmse(cfg, lambda obs: model.predict(venv.normalize_obs(obs), deterministic=True)[0], seeds)
    return zero, learned


def test_a_short_run_learns_to_turn_the_expert_s_gain_down_under_delay():
    zero, learned = train_briefly(seed=0)
    assert zero > 0.2  # the problem is real: the expert alone loses the formation's precision
    assert learned < 0.5 * zero, f"formation RMSE {learned:.3f} m after training, {zero:.3f} m with a zero residual"


ADAPT_HELD_OUT = list(range(5000, 5016))


def test_a_short_run_learns_to_read_the_link_where_each_episode_draws_its_own_delay():
    cfg = _config(1, DELAY_DRAWN, message_ages=True)
    zero, learned = train_briefly(1, ADAPT_TIMESTEPS, cfg, ADAPT_HELD_OUT)
    assert zero > 0.025  # the expert alone: high gain where the delay is long
    assert learned < 0.8 * zero, f"formation RMSE {learned:.4f} m after training, {zero:.4f} m with a zero residual"


def test_the_gain_form_with_a_zero_action_is_the_expert_and_scales_its_command():
    cfg = _config(0)
    env = _venv(cfg, 2, evaluation=True)
    expert_tau = np.array([[[0.5, -0.2, 0.1]]])
    command = env._command(expert_tau, np.zeros((1, 1, 3)))
    np.testing.assert_array_equal(command, expert_tau)
    half = env._command(expert_tau, np.full((1, 1, 3), -0.5))  # gain 1 − 0.5 (the scale is applied before)
    np.testing.assert_allclose(half, 0.5 * expert_tau)
    with pytest.raises(ValueError, match="residual_form"):
        TrainConfig(residual_form="multiplicative")
