"""Closed-loop episodes: a policy drives the escorts of a ``World`` for a scenario's duration.

``run_scenario`` is what ``escort-env run``, the expert's tests and the benchmarks run: one
episode per seed, every seed a scene of one batch. The policy is built by the caller's factory
(``baselines.make_expert`` for the analytic experts), so this module never imports ``baselines``.
"""

from __future__ import annotations

import time as _time
from typing import Callable, Sequence

import numpy as np

from ..core.rules.metrics import MetricParams
from ..core.rules.predicates import goal_reached
from ..policy import FormationPolicy, drives_hov
from ..scenarios import Scenario
from ..task.history import History
from ..task.spec import EscortSpec
from ..world import World

Array = np.ndarray

__all__ = ["PolicyFactory", "step_policy", "run_policy", "run_scenario"]

#: ``(spec, num_scenes) -> policy``: ``baselines.make_expert`` and its ``functools.partial``\ s.
PolicyFactory = Callable[[EscortSpec, int], FormationPolicy]


def step_policy(world: World, policy: FormationPolicy) -> None:
    """One control period of ``world`` under ``policy`` (and the HOV's autopilot unless the
    policy drives the HOV too)."""
    drives = drives_hov(policy)
    tau = policy.act(world.expert_input(drives))
    if not np.all(np.isfinite(tau)):
        b, i = (int(x) for x in np.argwhere(~np.isfinite(tau))[0][:2])
        state = "finite" if np.all(np.isfinite(world.sim.state.body_velocity[b])) else "not finite"
        raise ValueError(
            f"{type(policy).__name__} computed a non-finite τ̄ for vehicle {i} of scene {b} "
            f"(the scene's state is {state}{', held still: diverged' if world.sim.diverged[b] else ''}); "
            "the controller's own state has left its range, not the simulator's input"
        )
    world.advance(tau, drives)


def run_policy(world: World, policy: FormationPolicy, steps: int, history: History | None = None) -> History:
    """Run ``steps`` control periods, recording into ``history`` (a new one by default)."""
    history = history if history is not None else History()
    for _ in range(steps):
        step_policy(world, policy)
        history.record(world, policy)
    return history


def run_scenario(
    scenario: Scenario,
    make_policy: PolicyFactory,
    seeds: Sequence[int],
    metric_params: MetricParams | None = None,
    progress: bool | None = None,
    stop_at_goal: bool = False,
) -> tuple[list[dict], dict[str, Array]]:
    """Run one episode of ``scenario`` per seed, all seeds as one batch.

    Args:
        scenario: what to run (the world: plant, HOV autopilot, planner, disturbances).
        make_policy: ``(spec, num_scenes) -> policy``, e.g. ``baselines.make_expert``.
        seeds: one per scene.
        progress: show a tqdm progress bar; ``None`` (default): when stderr is a terminal.
        stop_at_goal: end the batch early once every scene's HOV has reached the goal (goal
            routes only; checked every 100 steps), so that wall time measures the task.

    Returns:
        (metrics per seed with the keys of ``core.metrics.METRIC_KEYS``, the recorded (T, B, ...) arrays).
    """
    seeds = list(seeds)
    spec = EscortSpec.make(scenario)
    world = World(scenario, len(seeds))
    policy = make_policy(spec, len(seeds))
    world.reset(seed=seeds)
    policy.reset()
    steps = spec.max_cycles
    history = History()
    chunks: Sequence[int] = range(0, steps, 100)
    if progress is not False:
        from tqdm import tqdm

        # disable=None: tqdm's own rule, off where stderr is not a terminal (logs, CI)
        chunks = tqdm(chunks, desc=scenario.name, unit="x100 steps", disable=None if progress is None else False)
    wall = _time.perf_counter()
    for start in chunks:
        run_policy(world, policy, min(100, steps - start), history)
        if stop_at_goal and scenario.route.has_goal:
            if np.all(goal_reached(world.sim.hand_position[:, world.hov], world.goal, scenario.route.goal_tolerance)):
                break
    wall = _time.perf_counter() - wall
    arrays = history.arrays()
    return history.metrics(world, wall, metric_params, arrays=arrays), arrays
