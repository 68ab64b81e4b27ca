"""How far the whole environment step is from VMAS's, and what bounds it: the physics and the
observations measured inside our own step, beside the peers' whole steps, in one process.

    python benchmarks/step_floor.py [--scenes 1024 4096] [--repeats 3] [--min-time 2]

For each B (alternating B and repeat, so that a slow stretch of a shared machine hits every
column alike) it times ``EscortVecEnv.step`` on ``static_obstacles`` with zero actions (what
``escort-env bench`` times), the share of that step spent in ``Sim.step`` and in the task's
``observe`` (wall clock around those two calls, no profiler), and VMAS ``simple_spread`` and
``navigation`` on the CPU at the same B. It prints the ratios of agent-steps per second and two
bounds that do not depend on the rest of our code:

* ``ceiling``: our ratio to ``simple_spread`` if the whole step cost only its physics;
* ``left``: what the 2x-``simple_spread`` target leaves for everything but the physics
  (observations, guidance, the HOV's autopilot, the hull test, rewards, the fronts), against
  what that part costs now.

Needs the ``bench`` extra (vmas). A benchmark, not a test: quote ratios from one run.
"""

from __future__ import annotations

import argparse

import numpy as np

from escort_env.fronts.vector import EscortVecEnv
from escort_env.tools.bench import bench_vmas, clocked, time_per_call


def time_parts(num_scenes: int, min_time: float) -> dict[str, float]:
    """Seconds per whole step, the parts of it spent in Sim.step and in observe, and the agents per scene."""
    venv = EscortVecEnv(num_scenes=num_scenes, scenario="static_obstacles", record_metrics=False)
    venv.seed(0)
    venv.reset()
    task, sim = venv.task, venv.task.world.sim
    spent = {"physics": 0.0, "observations": 0.0}
    sim.step, task.observe = clocked(spent, "physics", sim.step), clocked(spent, "observations", task.observe)
    actions = np.zeros((venv.num_envs, 3))
    for _ in range(5):
        venv.step(actions)
    spent.update(physics=0.0, observations=0.0)
    whole, steps = time_per_call(lambda: venv.step(actions), min_time)
    calls = steps + 1  # time_per_call makes one more (warm-up) call
    per_step = {name: seconds / calls for name, seconds in spent.items()}
    return {"whole": whole, **per_step, "agents": venv.agents_per_scene}


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", type=int, nargs="+", default=[1024, 4096])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--min-time", type=float, default=2.0, help="seconds timed per measurement")
    args = parser.parse_args(argv)
    rows = []
    print(
        f"{'B':>5} {'step ms':>8} {'physics':>8} {'observe':>8} {'spread ms':>9} {'nav ms':>7} "
        f"{'÷spread':>8} {'÷nav':>6} {'ceiling':>8} {'left ms':>8} {'now ms':>7}"
    )
    for _ in range(args.repeats):
        for B in args.scenes:
            ours = time_parts(B, args.min_time)
            spread, nav = bench_vmas("simple_spread", B, args.min_time), bench_vmas("navigation", B, args.min_time)
            if "unavailable" in spread or "unavailable" in nav:
                raise SystemExit(spread.get("unavailable") or nav.get("unavailable"))
            agents = ours.pop("agents")
            rate = agents * B / ours["whole"]
            spread_rate = spread["agents"] * B / spread["seconds_per_step"]
            nav_rate = nav["agents"] * B / nav["seconds_per_step"]
            budget = agents * B / (2 * spread_rate)  # the whole step's time at exactly 2x simple_spread
            row = {
                "num_scenes": B,
                **{f"{k}_s": v for k, v in ours.items()},
                "simple_spread_s": spread["seconds_per_step"],
                "navigation_s": nav["seconds_per_step"],
                "over_spread": rate / spread_rate,
                "over_navigation": rate / nav_rate,
                "ceiling_over_spread": 2 * budget / ours["physics"],
                "left_for_the_rest_s": budget - ours["physics"],
                "rest_now_s": ours["whole"] - ours["physics"],
            }
            rows.append(row)
            print(
                f"{B:>5} {1e3 * ours['whole']:>8.2f} {1e3 * ours['physics']:>8.2f} {1e3 * ours['observations']:>8.2f} "
                f"{1e3 * row['simple_spread_s']:>9.2f} {1e3 * row['navigation_s']:>7.2f} {row['over_spread']:>8.2f} "
                f"{row['over_navigation']:>6.2f} {row['ceiling_over_spread']:>8.2f} "
                f"{1e3 * row['left_for_the_rest_s']:>8.2f} {1e3 * row['rest_now_s']:>7.2f}",
                flush=True,
            )
    print(
        "ceiling: our ratio to simple_spread if the step cost only its physics; left: the time the 2x target\n"
        "leaves for everything but the physics; now: what that part costs (observations included)"
    )
    return rows


if __name__ == "__main__":
    main()
