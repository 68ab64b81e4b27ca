"""The ``escort-env`` command.

    escort-env demo [--seed S] [--duration T]     short simulation of the default scene, summary table
    escort-env bench [--scenes 1 64 1024] [--json OUT]   simulator throughput
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Sequence

import numpy as np


def _cmd_demo(args: argparse.Namespace) -> int:
    from . import make_sim

    sim = make_sim(num_scenes=1)
    sim.reset(seed=args.seed)
    n = sim.num_vehicles
    steps = int(round(args.duration / sim.params.control_dt))
    # Until the expert lands (RG-SAPF issue) the demo drives every vehicle with a constant
    # surge force and no torque: the vehicles coast along their random initial headings
    # towards the terminal speed F / D̄11.
    tau = np.zeros((1, n, 3))
    tau[..., 0] = args.surge_force
    start_hand = sim.hand_position.copy()
    collisions = 0
    wall = time.perf_counter()
    for _ in range(steps):
        state = sim.step(tau)
        collisions += int(state.collision_count[0] > collisions)
    wall = time.perf_counter() - wall
    s = sim.state
    travelled = np.linalg.norm(sim.hand_position - start_hand, axis=-1)[0]
    print(f"escort_env demo: paper cube formation, {n} vehicles, seed {args.seed}, {args.duration:g} s "
          f"({steps} control steps of {sim.params.control_dt * 1e3:g} ms, {sim.params.substeps} substeps each)")
    print(f"{'vehicle':>8} {'surge [m/s]':>12} {'pitch [deg]':>12} {'yaw [deg]':>10} {'moved [m]':>10}")
    for i in range(n):
        name = "hov" if i == n - 1 else f"escort_{i}"
        print(f"{name:>8} {s.body_velocity[0, i, 0]:>12.3f} {np.degrees(s.pitch[0, i]):>12.1f} "
              f"{np.degrees(s.yaw[0, i]):>10.1f} {travelled[i]:>10.2f}")
    finite = all(np.all(np.isfinite(a)) for a in (s.center, s.pitch, s.yaw, s.body_velocity))
    print(f"terminal surge speed F/D11 = {args.surge_force / sim.damping[0, 0, 0, 0]:.3f} m/s; "
          f"contact steps: {int(s.collision_count[0])}; state finite: {finite}; "
          f"wall time {wall:.2f} s ({steps * n / wall:,.0f} vehicle-steps/s)")
    return 0 if finite else 1


def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench import main as bench_main

    bench_main(args.scenes, args.min_time, args.json)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="escort-env", description="Cooperative underwater escort environment (RG-SAPF).")
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="run a short simulation of the default scene and print a summary")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--duration", type=float, default=20.0, help="simulated seconds")
    demo.add_argument("--surge-force", type=float, default=1.0, help="constant surge force on every vehicle [N]")
    demo.set_defaults(func=_cmd_demo)
    bench = sub.add_parser("bench", help="measure simulator throughput")
    bench.add_argument("--scenes", type=int, nargs="+", default=[1, 64, 1024], help="batch sizes B")
    bench.add_argument("--min-time", type=float, default=2.0, help="seconds timed per batch size")
    bench.add_argument("--json", default=None, help="write the report as JSON here")
    bench.set_defaults(func=_cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ValueError as err:
        print(f"escort-env: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
