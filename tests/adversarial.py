"""Adversarial fuzz of the PettingZoo environment: random and extreme configurations within the
validated ranges, scenario files drawn up to the bounds (moving obstacles at the fastest accepted
speeds and frequencies), reward weights up to their bound, random and extreme actions; every
observation, reward and ``state()`` must be finite and inside its space, whatever the
configuration does to the physics (a blow-up ends the episode as ``diverged``).

    python -m tests.adversarial --steps 1000000      # ``make fuzz`` (one process per core; ~35 min on 2)

``tests/test_bad_input.py`` runs a short version in the suite.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import escort_env

SCENARIOS = ("spiral", "static_obstacles", "dynamic_obstacles", "random", "seamount")

#: each override's extreme values, all inside what the configuration accepts
CHOICES: dict[str, tuple] = {
    "sim.control_dt": (0.001, 0.01, 0.05, 0.2, 1.0),
    "sim.integrator": ("exact", "rk4", "semi_implicit"),
    "sim.substeps": (1, 2, 10, 100),
    "sim.actuator_limits": ("[1,0.1,0.01]", "[200,20,5]", "[1e6,1e6,1e6]"),
    "formation.scale": (0.3, 1.0, 10.0, 100.0),
    "initial.position_noise": (0.0, 0.5, 10.0, 1000.0),
    "initial.attitude": ("random", "aligned"),
    "disturbances": ("none", "mild", "realistic", "harsh"),
    "disturbances.noise.position_std": (0.0, 1.0, 100.0),
    "disturbances.current.uniform": ("[0,0,0]", "[10,-10,10]", "[-3,2,0]"),
    "disturbances.actuator_lag": (0.0, 0.5, 5.0),
    "disturbances.onboard.attitude_std": (0.0, 0.017, 0.5),
    "disturbances.onboard.dvl_std": (0.0, 0.03, 10.0),
    "disturbances.onboard.dvl_dropout": (0.0, 0.2, 0.99),
    "disturbances.onboard.fix_period": (0.0, 0.1, 2.0, 1000.0),
    "navigation.method": ("dead_reckoning", "constant_velocity"),
    "navigation.current_drift": ("true", "false"),
}


def random_overrides(rng: np.random.Generator) -> list[str]:
    """A preset first (the finer keys then change it), then a few keys at extreme values."""
    keys = [k for k in CHOICES if k != "disturbances"]
    chosen = ["disturbances"] + list(rng.choice(keys, size=int(rng.integers(1, 6)), replace=False))
    return [f"{k}={CHOICES[k][int(rng.integers(len(CHOICES[k])))]}" for k in chosen]


def random_scenario(rng: np.random.Generator, path: Path):
    """A scenario file drawn up to the bounds, written to ``path`` and read back as a user's would
    be: a named scenario's route with up to five obstacles near its start, each as fast as
    accepted (drift plus oscillation at ``MAX_OBSTACLE_SPEED``, frequencies up to
    ``MAX_ANGULAR_FREQUENCY``)."""
    from escort_env.core.physics.obstacles import MAX_ANGULAR_FREQUENCY, MAX_OBSTACLE_SPEED
    from escort_env.scenarios import Scenario, make_scenario

    base = make_scenario(SCENARIOS[int(rng.integers(len(SCENARIOS)))])
    obstacles = []
    for _ in range(int(rng.integers(1, 6))):
        speed = MAX_OBSTACLE_SPEED * float(rng.choice([0.1, 0.5, 0.999]))
        drift = speed * float(rng.uniform())
        omega = float(rng.choice([0.0, 1.0, MAX_ANGULAR_FREQUENCY]))
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        amplitude = (speed - drift) / omega / np.sqrt(3.0) if omega else 0.0
        obstacles.append(
            {
                "center": (np.asarray(base.start) + rng.uniform(-30, 30, 3)).tolist(),
                "radius": float(rng.uniform(0.5, 5.0)),
                "velocity": (drift * direction).tolist(),
                "amplitude": [amplitude] * 3,
                "angular_frequency": omega,
                "phase": rng.uniform(0, 2 * np.pi, 3).tolist(),
            }
        )
    data = {"name": "drawn", "route": dataclasses.asdict(base.route), "start": list(base.start), "obstacles": obstacles}
    path.write_text(json.dumps(data))
    return Scenario.from_file(path)


def random_weights(rng: np.random.Generator) -> dict[str, float]:
    """Reward weights, each zero, its default or the largest accepted."""
    from escort_env.core.rules.reward import RewardWeights

    top = RewardWeights.MAX_WEIGHT
    return {
        f.name: float(rng.choice([0.0, getattr(RewardWeights(), f.name), top]))
        for f in dataclasses.fields(RewardWeights)
    }


def _action(rng: np.random.Generator) -> np.ndarray:
    kind = int(rng.integers(4))
    if kind == 0:
        return rng.uniform(-1, 1, 3)
    if kind == 1:
        return rng.choice([-1.0, 1.0], 3)
    if kind == 2:
        return rng.choice([-1.0, 1.0], 3) * 10.0 ** rng.uniform(0, 300, 3)  # far outside: clipped
    return np.zeros(3)


def fuzz(steps: int, seed: int = 0, episode_cap: int = 400, progress: bool = False) -> dict:
    """Run ``steps`` steps over fresh random configurations (one episode each, at most
    ``episode_cap`` steps); raise ``AssertionError`` naming the configuration at the first
    non-finite or out-of-space value. Returns counts (steps, episodes, termination reasons)."""
    rng = np.random.default_rng(seed)
    done, episodes, reasons = 0, 0, {}
    start = time.monotonic()
    folder = Path(tempfile.mkdtemp(prefix="escort-fuzz-"))
    while done < steps:
        scenario = SCENARIOS[int(rng.integers(len(SCENARIOS)))]
        overrides = random_overrides(rng)
        weights = random_weights(rng)
        drawn = rng.random() < 1 / 3
        where = f"scenario={'a drawn file' if drawn else scenario} overrides={overrides} reward_weights={weights}"
        try:
            if drawn:
                scenario = random_scenario(rng, folder / "drawn.json")
                where += f" obstacles={[o.__dict__ for o in scenario.obstacles]}"
            env = escort_env.parallel_env(
                scenario=scenario, overrides=overrides, max_cycles=episode_cap, reward_weights=weights
            )
        except ValueError as err:  # a combination the configuration refuses, with its reason
            assert str(err), f"an empty error under {where}"
            reasons["refused"] = reasons.get("refused", 0) + 1
            continue
        obs, _ = env.reset(seed=int(rng.integers(2**31)))
        episodes += 1
        reason = "truncated"
        for _ in range(episode_cap):
            _check(env, obs, None, where)
            obs, rewards, term, trunc, infos = env.step({a: _action(rng) for a in env.agents})
            _check(env, obs, rewards, where)
            done += 1
            if not env.agents:
                reason = next(iter(infos.values())).get("termination_reason") or "truncated"
                break
        reasons[reason] = reasons.get(reason, 0) + 1
        if progress and episodes % 50 == 0:
            print(f"{done:,} steps, {episodes} episodes, {time.monotonic() - start:.0f} s: {reasons}", flush=True)
    return {"steps": done, "episodes": episodes, "reasons": reasons}


def _check(env, obs: dict, rewards: dict | None, where: str) -> None:
    state = env.state()
    assert np.all(np.isfinite(state)), f"non-finite state() under {where}"
    assert env.state_space.contains(state.astype(env.state_space.dtype)), f"state() outside its space under {where}"
    for agent, o in obs.items():
        assert np.all(np.isfinite(o)), f"non-finite observation of {agent} under {where}"
        assert env.observation_space(agent).contains(o), f"observation of {agent} outside its space under {where}"
    for agent, r in (rewards or {}).items():
        assert np.isfinite(r), f"non-finite reward of {agent} under {where}"


def _default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--workers", type=int, default=_default_workers(), help="processes, each its share of the steps (seed + k)"
    )
    args = parser.parse_args(argv)
    start = time.monotonic()
    workers = max(1, min(args.workers, args.steps))
    shares = [args.steps // workers + (k < args.steps % workers) for k in range(workers)]
    if workers == 1:
        parts = [fuzz(args.steps, args.seed, progress=True)]
    else:  # one environment steps one scene: separate processes are what uses the cores
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(workers) as pool:
            runs = [pool.submit(fuzz, n, args.seed + k, 400, k == 0) for k, n in enumerate(shares)]
            parts = [r.result() for r in runs]
    reasons: dict = {}
    for part in parts:
        for k, v in part["reasons"].items():
            reasons[k] = reasons.get(k, 0) + v
    print(
        f"no non-finite or out-of-space value in {sum(p['steps'] for p in parts):,} steps, "
        f"{sum(p['episodes'] for p in parts)} configurations, {workers} processes, "
        f"{time.monotonic() - start:.0f} s; episode ends: {reasons}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
