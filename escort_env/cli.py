"""The ``escort-env`` command.

    escort-env demo [--seed S] [--duration T]     short simulation of the default scene, summary table
    escort-env scenarios                          the named scenarios, one line each
    escort-env run --scenario NAME|--scenario-file F --policy rg-sapf|rg-apf [--seed S] [--episodes N]
                   [--set key=value ...] [--json OUT]
    escort-env bench [--scenes 1 64 1024] [--json OUT]   simulator throughput

Policies are loaded by name when asked (``escort_env`` itself never imports ``baselines``).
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


POLICIES = {"rg-sapf": ("baselines.rg_sapf", "RGSAPFExpert"), "rg-apf": ("baselines.apf", "RGAPFExpert")}


def load_policy_class(name: str) -> type:
    """The policy class registered under ``name``."""
    import importlib

    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; expected one of {', '.join(POLICIES)}")
    module, attr = POLICIES[name]
    return getattr(importlib.import_module(module), attr)


def _scenario_from_args(args: argparse.Namespace):
    from .config import with_overrides
    from .scenarios import Scenario, make_scenario

    if bool(args.scenario) == bool(args.scenario_file):
        raise ValueError("give exactly one of --scenario NAME or --scenario-file FILE")
    scenario = Scenario.from_file(args.scenario_file) if args.scenario_file else make_scenario(args.scenario)
    if args.set:
        scenario_keys = [s for s in args.set if s.split("=", 1)[0] in ("duration",)]
        config_keys = [s for s in args.set if s not in scenario_keys]
        for item in scenario_keys:
            scenario = scenario.replace(duration=float(item.split("=", 1)[1]))
        if config_keys:
            scenario = scenario.replace(config=with_overrides(scenario.config, config_keys))
    return scenario


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from .scenarios import list_scenarios

    for name, description in list_scenarios():
        print(f"{name:<18} {description}")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    import json

    from .rollout import run_scenario

    scenario = _scenario_from_args(args)
    policy_cls = load_policy_class(args.policy)
    seeds = [args.seed + k for k in range(args.episodes)]

    def make(formation, num_scenes, control_dt, limits):
        return policy_cls(formation, num_scenes, control_dt, args.gains, actuator_limits=limits)

    metrics, _ = run_scenario(scenario, make, seeds, progress=not args.quiet)
    keys = ("formation_rmse_m", "convergence_time_s", "tracking_rmse_m", "escort_ratio", "min_obstacle_clearance_m",
            "collisions", "goal_reached", "time_to_goal_s")
    print(f"{scenario.name} with {args.policy} ({args.gains} gains), seeds {seeds[0]}..{seeds[-1]}")
    print(" ".join(f"{k:>24}" for k in ("seed",) + keys))
    for seed, m in zip(seeds, metrics):
        cells = [f"{seed:>24}"] + [f"{(round(m[k], 3) if isinstance(m[k], float) else m[k])!s:>24}" for k in keys]
        print(" ".join(cells))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"scenario": scenario.name, "policy": args.policy, "seeds": seeds, "episodes": metrics}, fh, indent=2)
        print(f"wrote {args.json}")
    return 0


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
    sub.add_parser("scenarios", help="list the named scenarios").set_defaults(func=_cmd_scenarios)
    run = sub.add_parser("run", help="run a scenario with a policy and report the episode metrics")
    run.add_argument("--scenario", default=None, help="a named scenario (see `escort-env scenarios`)")
    run.add_argument("--scenario-file", default=None, help="a scenario as YAML/JSON")
    run.add_argument("--policy", default="rg-sapf", help=f"one of {', '.join(POLICIES)}")
    run.add_argument("--gains", default="default", help="gain preset: default (10 ms) or paper (1-5 ms control)")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--episodes", type=int, default=1, help="episodes (seeds seed..seed+N-1), run as one batch")
    run.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config overrides, e.g. sim.control_dt=0.002; duration=60")
    run.add_argument("--json", default=None, help="write the metrics as JSON here")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=_cmd_run)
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
