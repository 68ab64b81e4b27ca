"""``EscortRLlibEnv``: the escort task as an RLlib ``MultiAgentEnv`` (new API stack), for ``training.rllib``.

Two modes, both views of environments the project already has (no second simulator, no copy of
the residual logic):

* ``scratch``: ``escort_env.fronts.vector.EscortVecEnv`` with one scene, its rows the agents: the
  policy's τ̄ alone, one decision per control tick (the observations and rewards of
  ``EscortParallelEnv``).
* ``residual``: ``escort_env.fronts.residual.ResidualVecEnv`` with one scene: the RG-SAPF expert runs
  inside the environment at every tick and the policy's action is its held, scaled residual.

With ``hov_is_agent`` the HOV is an agent too (``hov``; in residual mode a residual on its
autopilot). Every agent maps to one shared RLModule. ``env_config`` is ``training.envs.EnvOptions``
as JSON: the environment of an SB3 run with the same options, stepped alike.

What RLlib's own PettingZoo wrapper gets wrong, and what this adapter does instead:

* spaces come from ``possible_agents`` (not from ``agents``, which is empty between episodes);
* episodes are seeded: a seeded ``reset`` (RLlib passes ``config.seed + worker_index + i`` to
  sub-env i of EnvRunner ``worker_index``, which collide across runners) seeds a generator with
  the pair (seed, worker_index), distinct for every env copy, and every episode, the unseeded
  resets RLlib does after the first one included, starts from a seed drawn from it: a run is
  reproducible under ``config.seed`` and no two copies play the same scenes;
* every step returns fresh dicts and arrays (RLlib writes ``"__all__"`` into them and keeps
  references in its episodes);
* observations are float32 and checked against their space (a dtype or shape mismatch is an
  error here, not deep inside a connector);
* an agent that is done leaves ``agents`` and gets no further observation; ``"__all__"`` is set
  when none is left (here all agents end together, the adapter does not rely on it).

``BatchedEscortEnv`` (with ``BatchedEnvRunner``) is the fast path for several copies per
EnvRunner: the copies are the scenes of one batched simulator, stepped together.

    >>> env = EscortRLlibEnv({"mode": "scratch", "scenario": "spiral", "max_cycles": 5})
    >>> obs, infos = env.reset(seed=0)
    >>> len(obs), obs["escort_0"].dtype
    (8, dtype('float32'))
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np

from escort_env.extras import require
from escort_env.fronts.vector import BatchVecEnv

from . import envs
from .envs import MODES, EnvOptions

require("ray.rllib", "rllib", "escort-env train --engine rllib")
from ray.rllib.env.multi_agent_env import MultiAgentEnv  # noqa: E402 - after the clear error of require
from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner  # noqa: E402
from ray.rllib.env.vector.vector_multi_agent_env import VectorMultiAgentEnv  # noqa: E402

Array = np.ndarray

__all__ = [
    "EXTRA_KEYS",
    "MODES",
    "BatchedEnvRunner",
    "BatchedEscortEnv",
    "EscortRLlibEnv",
    "RowAgents",
    "make_inner",
    "make_venv",
]

#: ``env_config`` keys beyond ``training.envs.EnvOptions``' fields, and their defaults
EXTRA_KEYS: dict[str, Any] = {"record_metrics": False}


def make_inner(config: Mapping[str, Any]) -> RowAgents:
    """The parallel-API view of one scene that ``config`` (``make_venv``) describes."""
    return RowAgents(make_venv(config, 1))


def make_venv(config: Mapping[str, Any], num_scenes: int) -> BatchVecEnv:
    """The VecEnv of ``num_scenes`` scenes that ``config`` describes: ``training.envs.EnvOptions``'
    fields (what ``RLlibConfig.env_config`` writes; the same environment an SB3 run of those options
    trains on: ``training.envs.make_venv``) and ``record_metrics`` (episode metrics in the last
    step's infos). A key that is neither is an error that names them."""
    config = dict(config)
    extra = {k: config.pop(k, default) for k, default in EXTRA_KEYS.items()}
    try:
        options = EnvOptions.from_config(config)
    except ValueError as err:
        raise ValueError(f"env_config: {err} (or {sorted(EXTRA_KEYS)})") from None
    return envs.make_venv(options, num_scenes, record_metrics=bool(extra["record_metrics"]))


class RowAgents:
    """A one-scene ``BatchVecEnv`` (its rows are the agents) seen through PettingZoo's parallel API.

    The VecEnv resets a finished scene itself (SB3's autoreset); this view reports the episode's
    last observation from ``infos[i]["terminal_observation"]`` instead, and the next ``reset``
    starts the next episode afresh from its seed."""

    def __init__(self, venv: BatchVecEnv) -> None:
        if venv.num_scenes != 1:
            raise ValueError(f"RowAgents needs a VecEnv of one scene, got {venv.num_scenes}")
        self.venv = venv
        self.possible_agents = list(venv.task.spec.agents)  # row a is agent a (the HOV, if one, is last)
        if len(self.possible_agents) != venv.num_envs:
            raise ValueError(f"{type(venv).__name__} has {venv.num_envs} rows for agents {self.possible_agents}")
        self.agents: list[str] = []

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.venv.observation_space

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.venv.action_space

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self.venv.seed(seed)
        obs = self.venv.reset()
        self.agents = list(self.possible_agents)
        return {a: obs[k] for k, a in enumerate(self.agents)}, {a: {} for a in self.agents}

    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"no action for agents {missing}; every live agent acts each step: {self.agents}")
        obs, rewards, dones, infos = self.venv.step(
            np.stack([np.asarray(actions[a], dtype=float) for a in self.agents])
        )
        ended = bool(dones[0])
        truncated = ended and bool(infos[0].get("TimeLimit.truncated", False))
        if ended:
            obs = np.stack([info["terminal_observation"] for info in infos])
        names = self.agents
        out = (
            {a: obs[k] for k, a in enumerate(names)},
            {a: float(rewards[k]) for k, a in enumerate(names)},
            {a: ended and not truncated for a in names},
            {a: truncated for a in names},
            {a: {k: v for k, v in infos[i].items() if k != "terminal_observation"} for i, a in enumerate(names)},
        )
        if ended:
            self.agents = []
        return out

    def close(self) -> None:
        self.venv.close()


class EscortRLlibEnv(MultiAgentEnv):
    """The escort task for RLlib (module docstring).

    Args:
        config: ``env_config`` (an RLlib ``EnvContext`` or a dict; ``make_venv``'s keys).
        inner: instead of ``config``, any environment with PettingZoo's parallel API
            (``EscortParallelEnv``, a ``RowAgents``) to adapt.
    """

    metadata = {"render_modes": []}
    render_mode = None

    def __init__(self, config: Mapping[str, Any] | None = None, inner: Any = None) -> None:
        super().__init__()
        self.inner = inner if inner is not None else make_inner(dict(config or {}))
        # EnvContext's indices (0 for a plain dict): what tells env copies apart (module docstring)
        self.worker_index = int(getattr(config, "worker_index", 0) or 0)
        self.vector_index = int(getattr(config, "vector_index", 0) or 0)
        self.possible_agents = list(self.inner.possible_agents)
        self.agents = []
        self.observation_spaces = {a: self.inner.observation_space(a) for a in self.possible_agents}
        self.action_spaces = {a: self.inner.action_space(a) for a in self.possible_agents}
        self._episodes: np.random.Generator | None = None
        self.episode_seed: int | None = None  # the seed of the episode under way

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self._episodes = np.random.default_rng([int(seed), self.worker_index, self.vector_index])
        elif self._episodes is None:  # never seeded: fresh entropy (no run is reproducible without a seed)
            self._episodes = np.random.default_rng()
        self.episode_seed = int(self._episodes.integers(2**31 - 1))
        obs, infos = self.inner.reset(seed=self.episode_seed, options=options)
        self.agents = [a for a in self.possible_agents if a in obs]
        return self._observations(obs), {a: dict(infos.get(a, {})) for a in obs}

    def step(self, action_dict: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise ValueError("step() before reset() or after the episode ended; call reset() first")
        unknown = sorted(set(action_dict) - set(self.agents))
        if unknown:
            raise ValueError(f"actions for agents that are not live: {unknown}; live: {self.agents}")
        live = list(self.agents)
        obs, rewards, terms, truncs, infos = self.inner.step({a: action_dict[a] for a in live if a in action_dict})
        terminateds = {a: bool(terms.get(a, False)) for a in live}
        truncateds = {a: bool(truncs.get(a, False)) and not terminateds[a] for a in live}
        # an agent whose episode is over leaves; the inner env may also drop one without saying why
        left = set(getattr(self.inner, "agents", live))
        self.agents = [a for a in live if a in left and not (terminateds[a] or truncateds[a])]
        for a in live:
            if a not in self.agents and not truncateds[a]:
                terminateds[a] = True
        over = not self.agents
        truncateds["__all__"] = over and all(truncateds[a] for a in live)
        terminateds["__all__"] = over and not truncateds["__all__"]
        return (
            self._observations({a: obs[a] for a in live if a in obs}),
            {a: float(rewards.get(a, 0.0)) for a in live},
            terminateds,
            truncateds,
            {a: dict(infos.get(a, {})) for a in live},
        )

    def _observations(self, obs: Mapping[str, Any]) -> dict[str, Array]:
        """Fresh float32 copies, each checked against its agent's space."""
        out = {}
        for a, o in obs.items():
            x = np.array(o, dtype=np.float32)  # a copy: RLlib keeps it, the inner env may reuse its buffer
            if not self.observation_spaces[a].contains(x):
                space = self.observation_spaces[a]
                raise ValueError(
                    f"observation of {a!r} is outside its space {space}: shape {x.shape}, "
                    f"finite {bool(np.isfinite(x).all())}, dtype of the env's array {np.asarray(o).dtype}"
                )
            out[a] = x
        return out

    def close(self) -> None:
        close = getattr(self.inner, "close", None)
        if close is not None:
            close()


# ---------------------------------------------------------------------------- one simulator for all copies
class BatchedEscortEnv(VectorMultiAgentEnv):
    """An EnvRunner's K env copies as the K scenes of one batched VecEnv (``make_venv(config, K)``):
    one simulator steps them all (a batched step costs far less per scene than K single ones).

    RLlib's vector contract ("next_step" autoreset): the step after a copy's episode ends gets no
    actions for it and returns the first observation of its next episode, the copy not having
    moved. The scenes step together, so that step is wasted for the copy (a zero action, its
    reward and end dropped: ``BatchVecEnv.restart_after_next_step``) and the scene is reset at
    its end: every episode starts from a reset state and runs its full length, as a separate
    env's would, at the price of one discarded step (and one discarded draw of the scene's
    generator) per episode. Seeds: a
    seeded ``reset`` seeds scene b with s + b, s drawn from (seed, worker_index) as
    ``EscortRLlibEnv`` draws its episodes; the scenes' next episodes come from their own generators.
    """

    metadata = {"autoreset_mode": "next_step"}

    def __init__(self, config: Mapping[str, Any], num_envs: int, worker_index: int = 0) -> None:
        self.venv = make_venv(dict(config), int(num_envs))
        self.num_envs = self.venv.num_scenes
        self.worker_index = int(worker_index)
        self.agents = self.possible_agents = list(self.venv.task.spec.agents)  # row a of a scene: agent a
        view = MultiAgentEnv()  # what RLlib's runner asks each copy's spaces of
        view.possible_agents = self.possible_agents
        view.observation_spaces = {a: self.venv.observation_space for a in self.agents}
        view.action_spaces = {a: self.venv.action_space for a in self.agents}
        self.envs = [view] * self.num_envs
        self.single_observation_spaces = view.observation_spaces
        self.single_action_spaces = view.action_spaces
        self.single_observation_space = gymnasium.spaces.Dict(self.single_observation_spaces)
        self.single_action_space = gymnasium.spaces.Dict(self.single_action_spaces)
        self._restart = np.zeros(self.num_envs, dtype=bool)  # copies whose next step returns a first observation
        self._episodes: np.random.Generator | None = None
        self.scene_seeds: list[int] = []  # the seeds of the last reset's scenes, one per copy

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[list[dict], list[dict]]:
        if seed is not None or self._episodes is None:
            self._episodes = np.random.default_rng(None if seed is None else [int(seed), self.worker_index])
        self.scene_seeds = self.venv.seed(int(self._episodes.integers(2**31 - 1 - self.num_envs)))[:: len(self.agents)]
        rows = self.venv.reset()
        self._restart[:] = False
        return [self._obs(rows, i) for i in range(self.num_envs)], [{a: {} for a in self.agents} for _ in self.envs]

    def _obs(self, rows: Array, i: int) -> dict[str, Array]:
        A = len(self.agents)
        return {a: np.array(rows[i * A + k], dtype=np.float32) for k, a in enumerate(self.agents)}

    def step(self, actions: list[dict]) -> tuple[list, list, list, list, list]:
        B, A = self.num_envs, len(self.agents)
        stacked = np.zeros((B, A, 3))
        for i, act in enumerate(actions):
            if not self._restart[i]:
                stacked[i] = [act[a] for a in self.agents]
        self.venv.restart_after_next_step(self._restart)
        rows, rewards, dones, infos = self.venv.step(stacked.reshape(B * A, 3))
        out: tuple[list, list, list, list, list] = ([], [], [], [], [])
        for i in range(B):
            if self._restart[i]:  # the first observation of this copy's next episode (class docstring)
                self._restart[i] = False
                parts = (self._obs(rows, i), {a: 0.0 for a in self.agents}, False, False, {a: {} for a in self.agents})
            elif dones[i * A]:
                self._restart[i] = True
                info = infos[i * A]
                last = np.stack([infos[i * A + k]["terminal_observation"] for k in range(A)])
                truncated = bool(info.get("TimeLimit.truncated", False))
                extra = {k: v for k, v in info.items() if k != "terminal_observation"}
                rew = {a: float(rewards[i * A + k]) for k, a in enumerate(self.agents)}
                parts = (self._obs(last, 0), rew, not truncated, truncated, {a: dict(extra) for a in self.agents})
            else:
                rew = {a: float(rewards[i * A + k]) for k, a in enumerate(self.agents)}
                parts = (self._obs(rows, i), rew, False, False, {a: {} for a in self.agents})
            obs, rew, term, trunc, info = parts
            out[0].append(obs)
            out[1].append(rew)
            out[2].append({**{a: term for a in self.agents}, "__all__": term})
            out[3].append({**{a: trunc for a in self.agents}, "__all__": trunc})
            out[4].append(info)
        return out

    def close_extras(self, **kwargs: Any) -> None:
        self.venv.close()


class BatchedEnvRunner(MultiAgentEnvRunner):
    """RLlib's multi-agent EnvRunner with its env copies in one ``BatchedEscortEnv``."""

    def make_env(self) -> None:
        if self.env is not None:
            self.env.close()
        self.env = BatchedEscortEnv(
            dict(self.config.env_config), self.config.num_envs_per_env_runner, self.worker_index
        )
        self.num_envs = self.env.num_envs
        self._needs_initial_reset = True
