"""The versioned environment module, as PettingZoo's own environments are laid out.

from escort_env import escort_v0
env = escort_v0.parallel_env(scenario="spiral")     # parallel API
env = escort_v0.env(scenario="spiral")              # AEC API (parallel_to_aec + order enforcing)
"""

from __future__ import annotations

from pettingzoo.utils import parallel_to_aec, wrappers

from .fronts.parallel import EscortParallelEnv

__all__ = ["parallel_env", "env", "raw_env"]


def parallel_env(**kwargs) -> EscortParallelEnv:
    """The parallel environment; keywords as ``EscortParallelEnv``."""
    return EscortParallelEnv(**kwargs)


def raw_env(**kwargs):
    """The AEC environment without wrappers."""
    return parallel_to_aec(EscortParallelEnv(**kwargs))


def env(**kwargs):
    """The AEC environment with PettingZoo's order-enforcing wrapper."""
    return wrappers.OrderEnforcingWrapper(raw_env(**kwargs))
