"""escort_env: cooperative underwater escort by AUV formations (RG-SAPF, Sensors 2025).

The layers (README "Architecture"): a ``Scenario`` (``scenarios``) defines a ``World``
(``world``: the plant of B scenes over the batched core ``escort_env.core``); an ``EscortSpec``
(``spec``) defines the task that ``EscortTask`` (``task``) computes over a world; the PettingZoo
and vectorised environments are thin fronts over the task. ``make_sim`` builds the bare core
from a configuration.
"""

from __future__ import annotations

from typing import Any, Sequence

from . import _moved
from .config import EscortConfig, load_config, make_config, with_overrides
from .core import Obstacle, Sim, SimParams, VehicleParams
from .scenarios import Scenario, make_scenario
from .task.spec import EscortSpec

_moved.install()  # the flat layout's module names, for one release (``_moved``)

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "parallel_env",
    "env",
    "vector_env",
    "EscortConfig",
    "EscortSpec",
    "Scenario",
    "make_scenario",
    "Obstacle",
    "Sim",
    "SimParams",
    "VehicleParams",
    "load_config",
    "make_config",
    "make_sim",
    "with_overrides",
]


def parallel_env(**kwargs: Any):
    """The PettingZoo parallel environment (``escort_v0.parallel_env``)."""
    from .escort_v0 import parallel_env as make

    return make(**kwargs)


def env(**kwargs: Any):
    """The PettingZoo AEC environment (``escort_v0.env``)."""
    from .escort_v0 import env as make

    return make(**kwargs)


def vector_env(num_scenes: int = 16, scenario: str = "spiral", **config: Any):
    """The stable-baselines3 ``VecEnv`` over ``num_scenes`` scenes, one row per (scene, escort)
    (``vector.EscortVecEnv``; keywords as ``EscortParallelEnv``: ``max_cycles``,
    ``hov_is_agent``, ``overrides``, ...). Needs stable-baselines3 (the ``train`` extra)."""
    from .fronts.vector import EscortVecEnv

    return EscortVecEnv(num_scenes=num_scenes, scenario=scenario, **config)


def make_sim(
    config: EscortConfig | None = None,
    num_scenes: int = 1,
    obstacles: Sequence[Obstacle] | Sequence[Sequence[Obstacle]] = (),
    **overrides: Any,
) -> Sim:
    """A ``Sim`` of ``num_scenes`` scenes from a configuration (default: the paper's cube).

    ``overrides`` are passed to ``make_config`` (sections or dotted keys).
    """
    cfg = make_config(config, **overrides)
    return Sim(
        num_scenes=num_scenes,
        initial=cfg.initial_conditions(),
        params=cfg.sim,
        vehicle=cfg.vehicle,
        obstacles=obstacles,
    )
