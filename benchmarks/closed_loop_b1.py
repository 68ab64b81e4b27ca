"""One closed-loop control period at B = 1: world, expert and history, as ``escort-env compare``
runs them (the B = 1 Python overhead that ``escort-env bench`` does not isolate).

    python benchmarks/closed_loop_b1.py [SCENARIO]     # default: apf_vs_sapf

Prints the best of seven 1000-period runs in µs per period, after 300 periods of warm-up.
"""

from __future__ import annotations

import sys
import time

from baselines import make_expert
from escort_env.scenarios import make_scenario
from escort_env.task.history import History
from escort_env.task.spec import EscortSpec
from escort_env.tools.episode import run_policy
from escort_env.world import World


def main(name: str = "apf_vs_sapf") -> float:
    scenario = make_scenario(name)
    spec = EscortSpec.make(scenario)
    world, policy = World(scenario, 1), make_expert(spec, 1)
    world.reset(seed=[0])
    policy.reset()
    history = History()
    run_policy(world, policy, 300, history)
    best = float("inf")
    for _ in range(7):
        start = time.perf_counter()
        run_policy(world, policy, 1000, history)
        best = min(best, (time.perf_counter() - start) / 1000)
    print(f"{name}: {1e6 * best:.1f} µs per control period (B = 1, best of 7 × 1000)")
    return best


if __name__ == "__main__":
    main(*sys.argv[1:2])
