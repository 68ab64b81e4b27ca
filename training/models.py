"""The SB3 model of a run: built from its ``TrainConfig``, with the residual's zero-mean start,
the actor's parameters (what the critic burn-in freezes) and the exploration report."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from .config import TrainConfig
from .extractors import AgentTypeSplit
from .runs import algo_class

__all__ = ["AgentTypeSplit", "actor_parameters", "exploration_report", "new_model", "zero_mean_residual"]


def new_model(cfg: TrainConfig, venv):
    policy_kwargs: dict[str, Any] = {"net_arch": list(cfg.net_arch)}
    if cfg.hov_policy != "shared":
        from escort_env.fronts.residual import agent_type_column

        column = agent_type_column(venv)
        if column is None:
            raise ValueError(f"hov_policy={cfg.hov_policy!r} needs a residual environment with the HOV as an agent")
        policy_kwargs["features_extractor_class"] = AgentTypeSplit
        policy_kwargs["features_extractor_kwargs"] = {
            "agent_type_column": column,
            "hov_features": "all" if cfg.hov_policy == "own" else "constant",
        }
    common = {
        "learning_rate": cfg.learning_rate,
        "gamma": cfg.gamma,
        "batch_size": cfg.batch_size,
        "seed": cfg.seed,
        "use_sde": cfg.use_sde,
        "sde_sample_freq": cfg.sde_sample_freq,
        "device": "cpu",
        "verbose": 0,
    }
    if cfg.algo == "ppo":
        policy_kwargs["log_std_init"] = cfg.log_std_init
        specific = {
            "n_steps": cfg.n_steps,
            "n_epochs": cfg.n_epochs,
            "gae_lambda": cfg.gae_lambda,
            "clip_range": cfg.clip_range,
        }
    else:
        specific = {
            "buffer_size": cfg.buffer_size,
            "learning_starts": cfg.learning_starts,
            "train_freq": cfg.train_freq,
            "gradient_steps": cfg.gradient_steps,
        }
    if cfg.algo == "td3":  # deterministic actor: Gaussian noise on its actions, no gSDE
        from stable_baselines3.common.noise import NormalActionNoise

        del common["use_sde"], common["sde_sample_freq"]
        dim = int(np.prod(venv.action_space.shape))
        specific["action_noise"] = NormalActionNoise(np.zeros(dim), np.full(dim, cfg.action_noise))
    model = algo_class(cfg.algo)("MlpPolicy", venv, policy_kwargs=policy_kwargs, **specific, **common)
    if cfg.mode == "residual" and cfg.zero_init:
        zero_mean_residual(model)
    return model


def _actor_layers(model) -> list:
    """The layers whose output is the action's mean (PPO), pre-squash mean (SAC) or pre-tanh
    action (TD3: its actor and its target actor, which start equal)."""
    if hasattr(model, "actor_target"):
        return [model.actor.mu, model.actor_target.mu]
    if hasattr(model, "actor"):
        return [model.actor.mu]
    return [model.policy.action_net]


def zero_mean_residual(model) -> None:
    """Zero the last layer of ``model``'s actor: its mean action (the residual) is exactly 0 for
    every observation, so the combined policy is the expert until the first update. The
    hidden layers keep their random initialisation, so gradients still reach them."""

    with torch.no_grad():
        for layer in _actor_layers(model):
            if isinstance(layer, torch.nn.Sequential):  # SAC with gSDE: Linear, clip; TD3: MLP, tanh
                layer = [m for m in layer if isinstance(m, torch.nn.Linear)][-1]
            layer.weight.zero_()
            layer.bias.zero_()


def actor_parameters(model) -> list:
    """The actor's parameters (what the critic burn-in freezes)."""
    if hasattr(model, "actor"):
        return list(model.actor.parameters())
    policy = model.policy
    params = list(policy.action_net.parameters()) + list(policy.mlp_extractor.policy_net.parameters())
    if hasattr(policy, "log_std"):  # PPO's state-independent exploration std
        params.append(policy.log_std)
    return params


def exploration_report(cfg: TrainConfig) -> str:
    """The residual's bound and the initial exploration noise, as fractions of the actuator limits."""
    if cfg.mode != "residual":
        return (
            f"from scratch: actions are fractions of the actuator limits (initial std {np.exp(cfg.log_std_init):.2f})"
        )
    gain = cfg.residual_form == "gain"
    unit = "of the expert's gain" if gain else "of the limits"
    if cfg.algo == "ppo":
        std = f"initial exploration std {np.exp(cfg.log_std_init) * cfg.residual_bound:.3f} {unit}"
    elif cfg.algo == "td3":
        std = f"exploration noise std {cfg.action_noise * cfg.residual_bound:.3f} {unit}"
    else:
        std = "exploration: SAC's learned entropy (squashed to the bound)"
    if gain:
        return f"gain residual: the expert's τ̄ scaled by 1 ± {cfg.residual_bound:.3f} per channel; {std}"
    return f"residual bound {cfg.residual_bound:.3f} of the actuator limits; {std}"
