"""Training across disturbance presets and scenarios at once: ``MixtureVecEnv`` puts several
residual (or scratch) environments side by side as one SB3 ``VecEnv``.

Each part is a batch of scenes of one (scenario, preset); the rows of the mixture are the parts'
rows one after the other, so one shared policy sees every condition in every rollout (domain
randomisation over the graded presets, per scene). Seeding ``seed`` gives part k the scenes
``seed + k · 100003 + b``: reproducible, and no two parts share a scene seed.

    >>> from escort_env.fronts.mixture import MixtureVecEnv, parse_mixture
    >>> parse_mixture(["spiral:realistic", "static_obstacles:harsh"])
    (('spiral', 'realistic'), ('static_obstacles', 'harsh'))
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from ..core.sensing.disturbances import DISTURBANCE_PRESETS
from ..scenarios import SCENARIOS

Array = np.ndarray

__all__ = ["MixtureVecEnv", "parse_mixture"]

#: seed offset between parts (a prime well above any batch size used)
PART_SEED_STRIDE = 100_003


def parse_mixture(items: Sequence[str]) -> tuple[tuple[str, str], ...]:
    """``scenario:preset`` strings as pairs, checked against the known names."""
    out = []
    for item in items:
        scenario, sep, preset = str(item).partition(":")
        if not sep or scenario not in SCENARIOS or preset not in DISTURBANCE_PRESETS:
            raise ValueError(
                f"a mixture part is SCENARIO:PRESET with SCENARIO one of {sorted(SCENARIOS)} and PRESET one of "
                f"{sorted(DISTURBANCE_PRESETS)}, got {item!r}"
            )
        out.append((scenario, preset))
    if not out:
        raise ValueError("a mixture needs at least one SCENARIO:PRESET part")
    return tuple(out)


class MixtureVecEnv(VecEnv):
    """The ``parts`` (``VecEnv`` s with the same observation and action spaces) as one."""

    render_mode = None

    def __init__(self, parts: Sequence[VecEnv]) -> None:
        parts = list(parts)
        if not parts:
            raise ValueError("MixtureVecEnv needs at least one part")
        first = parts[0]
        for p in parts[1:]:
            if p.observation_space != first.observation_space or p.action_space != first.action_space:
                raise ValueError(
                    f"every part of a mixture needs the same spaces; got {p.observation_space} beside "
                    f"{first.observation_space}"
                )
        self.parts = parts
        self._bounds = np.cumsum([0] + [p.num_envs for p in parts])
        super().__init__(int(self._bounds[-1]), first.observation_space, first.action_space)

    def _split(self, rows: Array) -> list[Array]:
        return [rows[lo:hi] for lo, hi in zip(self._bounds[:-1], self._bounds[1:])]

    def seed(self, seed: int | None = None) -> list[int | None]:
        if seed is None:
            seed = int(np.random.randint(0, 2**31 - 1))
        seeds: list[int | None] = []
        for k, p in enumerate(self.parts):
            seeds += p.seed(seed + k * PART_SEED_STRIDE)
        return seeds

    def reset(self) -> Array:
        return np.concatenate([p.reset() for p in self.parts])

    def step_async(self, actions: Array) -> None:
        a = np.asarray(actions)
        if a.shape[0] != self.num_envs:
            raise ValueError(f"actions must have {self.num_envs} rows (one per scene × agent), got shape {a.shape}")
        for p, part in zip(self.parts, self._split(a)):
            p.step_async(part)

    def step_wait(self):
        results = [p.step_wait() for p in self.parts]
        obs = np.concatenate([r[0] for r in results])
        rewards = np.concatenate([r[1] for r in results])
        dones = np.concatenate([r[2] for r in results])
        infos: list[dict] = [info for r in results for info in r[3]]
        return obs, rewards, dones, infos

    def close(self) -> None:
        for p in self.parts:
            p.close()

    def _indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)

    def _part_of(self, row: int) -> tuple[VecEnv, int]:
        k = int(np.searchsorted(self._bounds, row, side="right")) - 1
        return self.parts[k], row - int(self._bounds[k])

    def _per_row(self, indices, call) -> list[Any]:
        """``call(part, [local row])`` for each row of ``indices``, the parts' answers joined."""
        out: list[Any] = []
        for row in self._indices(indices):
            part, local = self._part_of(row)
            out += call(part, [local]) or []
        return out

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return self._per_row(indices, lambda part, rows: part.get_attr(attr_name, rows))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        self._per_row(indices, lambda part, rows: part.set_attr(attr_name, value, rows))

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        return self._per_row(
            indices, lambda part, rows: part.env_method(method_name, *method_args, indices=rows, **method_kwargs)
        )

    def env_is_wrapped(self, wrapper_class: type, indices=None) -> list[bool]:
        return self._per_row(indices, lambda part, rows: part.env_is_wrapped(wrapper_class, rows))
