"""The ``escort-env`` command.

    escort-env demo [--seed S] [--duration T] [--out DIR]   spiral + expert: metrics, figures, GIF
    escort-env scenarios                          the named scenarios, one line each
    escort-env run --scenario NAME|--scenario-file F --policy rg-sapf|rg-apf [--seed S] [--episodes N]
                   [--full-law] [--set key=value ...] [--json OUT] [--out DIR]
    escort-env compare [--scenario apf_vs_sapf]   RG-APF against RG-SAPF, beside the paper's §5.6 table
    escort-env bench [--scenes 1 64 1024] [--json OUT]   simulator throughput
    escort-env train [--algo ppo|sac|td3] [--mode residual|scratch] [--out DIR] [--resume] ...   SB3 training
    escort-env train --engine rllib [--num-env-runners N] [--address auto] [--out DIR] [--resume] ...   RLlib PPO
    escort-env evaluate [--residual DIR] [--scratch DIR] [--episodes N] ...   learned policies against the expert
    escort-env tune [--presets realistic] [--name tuned-realistic] [--out DIR] ...   CMA-ES over the expert's gains

Policies are loaded by name when asked: the CLI is the one module of ``escort_env`` that loads
``baselines`` (and ``training``), so the package itself never depends on them.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..extras import MissingExtraError


def _print_metrics(title: str, seeds: Sequence[int], metrics: list[dict]) -> None:
    keys = (
        "formation_rmse_m",
        "convergence_time_s",
        "tracking_rmse_m",
        "escort_ratio",
        "min_obstacle_clearance_m",
        "collisions",
        "goal_reached",
        "time_to_goal_s",
    )
    short = ("form. RMSE m", "converged s", "track RMSE m", "escort", "clearance m", "collisions", "goal", "to goal s")
    print(title)
    print(f"{'seed':>6} " + " ".join(f"{k:>12}" for k in short))
    for seed, m in zip(seeds, metrics):
        cells = []
        for k in keys:
            v = m[k]
            cells.append(f"{'-' if v is None else (f'{v:.3f}' if isinstance(v, float) else str(v)):>12}")
        print(f"{seed:>6} " + " ".join(cells))


def _cmd_demo(args: argparse.Namespace) -> int:
    from ..scenarios import make_scenario
    from .episode import run_scenario

    scenario = make_scenario("spiral").replace(duration=args.duration)
    make, _ = policy_factory("rg-sapf", hov_is_agent=True)
    metrics, arrays = run_scenario(scenario, make, [args.seed], progress=True)
    _print_metrics(
        f"escort-env demo: spiral, RG-SAPF full law (default gains, 10 ms), seed {args.seed}", [args.seed], metrics
    )
    out = Path(args.out)
    try:
        from ..fronts import render
    except ImportError:
        print("figures skipped: pip install 'escort-env[render]'")
        return 0
    formation = scenario.with_config().build_formation()
    written = [
        render.plot_trajectories(arrays, out / "trajectories.png", title="spiral: RG-SAPF escort"),
        render.plot_performance(
            arrays, formation.edges, out / "performance.png", title="spiral: RG-SAPF (paper Fig. 6)"
        ),
    ]
    if not args.no_gif:
        written.append(render.animate(arrays, formation.edges, out / "escort.gif"))
    (out / "metrics.json").write_text(json.dumps(metrics[0], indent=2))
    print("wrote " + ", ".join(str(p) for p in written) + f", {out / 'metrics.json'}")
    return 0


@dataclass(frozen=True)
class PolicyEntry:
    """A policy the CLI can run by name: a class of ``baselines`` and the scenario overrides that
    name implies (the planner is the world's: RG-APF is the RG-SAPF law under the APF planner)."""

    module: str
    attr: str
    overrides: tuple[str, ...] = ()


POLICIES = {
    "rg-sapf": PolicyEntry("escort_env.core.control.expert", "RGSAPFExpert"),
    "rg-apf": PolicyEntry("escort_env.core.control.expert", "RGSAPFExpert", ("planner.method=apf",)),
    "random": PolicyEntry("baselines.random_policy", "RandomPolicy"),
}


def load_policy_class(name: str) -> type:
    """The policy class registered under ``name``."""
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; expected one of {', '.join(POLICIES)}")
    entry = POLICIES[name]
    return getattr(importlib.import_module(entry.module), entry.attr)


def policy_factory(name: str, gains: str = "default", hov_is_agent: bool = False) -> tuple[Callable, tuple[str, ...]]:
    """(``(spec, num_scenes) -> policy``, the scenario overrides the name implies) for a registered
    policy. The CLI is the one place of ``escort_env`` that loads ``baselines`` (the random floor), by name."""
    from ..policy import make_expert

    cls = load_policy_class(name)
    factory = functools.partial(make_expert, gains=gains, hov_is_agent=hov_is_agent, policy_class=cls)
    return factory, POLICIES[name].overrides


def _scenario_from_args(args: argparse.Namespace, implied: tuple[str, ...] = ()):
    from ..scenarios import Scenario, make_scenario

    if args.scenario_file:
        args.scenario = None
    if bool(args.scenario) == bool(args.scenario_file):
        raise ValueError("give exactly one of --scenario NAME or --scenario-file FILE")
    scenario = Scenario.from_file(args.scenario_file) if args.scenario_file else make_scenario(args.scenario)
    if args.set or implied:
        scenario = scenario.with_overrides([*args.set, *implied])
    return scenario


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from ..scenarios import list_scenarios

    for name, description in list_scenarios():
        print(f"{name:<18} {description}")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from .episode import run_scenario

    make, implied = policy_factory(args.policy, args.gains, hov_is_agent=args.full_law)
    if args.gains.startswith("tuned-"):  # a tuned preset holds the HOV autopilot's gains too
        implied = (*implied, f"autopilot={args.gains}")
    scenario = _scenario_from_args(args, implied)
    seeds = [args.seed + k for k in range(args.episodes)]
    metrics, arrays = run_scenario(scenario, make, seeds, progress=not args.quiet)
    _print_metrics(
        f"{scenario.name} with {args.policy} ({args.gains} gains{', full law' if args.full_law else ''}), "
        f"seeds {seeds[0]}..{seeds[-1]}",
        seeds,
        metrics,
    )
    if len(seeds) > 1:
        ok = [m["collisions"] == 0 and m["goal_reached"] is not False for m in metrics]
        what = "no collision, goal reached" if scenario.route.has_goal else "no collision"
        print(f"success ({what}): {sum(ok)}/{len(ok)} = {100 * sum(ok) / len(ok):.1f} %")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(
            json.dumps(
                {"scenario": scenario.name, "policy": args.policy, "seeds": seeds, "episodes": metrics}, indent=2
            )
        )
        print(f"wrote {args.json}")
    if args.out:
        from ..core.physics.obstacles import ObstacleField
        from ..fronts import render

        formation = scenario.with_config().build_formation()
        field = ObstacleField.build(scenario.obstacles_for(seeds[:1]), 1)
        out = Path(args.out)
        render.plot_trajectories(
            arrays, out / f"{scenario.name}_trajectories.png", obstacles=field, title=scenario.name
        )
        render.plot_performance(arrays, formation.edges, out / f"{scenario.name}_performance.png", title=scenario.name)
        print(f"wrote figures of seed {seeds[0]} to {out}")
    return 0


#: The paper's §5.6 figures (MATLAB R2024a): RG-APF / RG-SAPF.
PAPER_APF_VS_SAPF = {
    "planned_path_length_m": (99.75, 99.04),
    "target_path_length_m": (105.55, 103.62),
    "escort_path_length_m": (846.31, 823.93),
    "wall_time_s": (8.47, 8.16),
}


def _cell(value: object) -> str:
    return "-" if value is None else (f"{value:.2f}" if isinstance(value, float) else str(value))


def _cmd_compare(args: argparse.Namespace) -> int:
    """RG-APF against RG-SAPF on one scenario, beside the paper's §5.6 table."""
    from .episode import run_scenario

    rows = {}
    for name in ("rg-apf", "rg-sapf"):
        make, implied = policy_factory(name, args.gains)
        scenario = _scenario_from_args(args, implied)
        metrics, _ = run_scenario(scenario, make, [args.seed], progress=not args.quiet, stop_at_goal=True)
        rows[name] = metrics[0]
    print(f"{scenario.name}, seed {args.seed}: RG-APF against RG-SAPF (paper §5.6 beside)")
    print(f"{'metric':<24} {'RG-APF':>10} {'RG-SAPF':>10} {'paper APF':>10} {'paper SAPF':>10}")
    for key, (p_apf, p_sapf) in PAPER_APF_VS_SAPF.items():
        print(f"{key:<24} {rows['rg-apf'][key]:>10.2f} {rows['rg-sapf'][key]:>10.2f} {p_apf:>10.2f} {p_sapf:>10.2f}")
    for key in ("goal_reached", "time_to_goal_s", "collisions", "min_obstacle_clearance_m", "formation_rmse_m"):
        a, b = rows["rg-apf"][key], rows["rg-sapf"][key]
        print(f"{key:<24} {_cell(a):>10} {_cell(b):>10} {'':>10} {'':>10}")
    print(
        "episodes end when the HOV reaches the goal; wall_time_s is this machine's (numpy and numba kernels,\n"
        "10 ms control, exact integrator, 9 vehicles), the paper's is MATLAB's: compare the ratio APF/SAPF"
    )
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                {"scenario": scenario.name, "seed": args.seed, "results": rows, "paper": PAPER_APF_VS_SAPF}, indent=2
            )
        )
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench import main as bench_main

    engines = None
    if not args.no_engines:
        try:
            engines = importlib.import_module("training.rllib").rllib_throughput
        except ImportError:  # the rllib extra missing: its line says so
            engines = False
    bench_main(
        args.scenes,
        args.min_time,
        args.json,
        peers=not args.no_peers,
        memory=not args.no_memory,
        rllib_throughput=engines,
    )
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from training.train import run_from_args  # training stands on the package, never the reverse

    return run_from_args(args)


def _cmd_train_engine(words: list[str]) -> int:
    """``train`` with ``--engine``: picked before parsing (RLlib's trainer parses its own options)."""
    try:
        from training.train import main as train_main
        from training.train import split_engine
    except ImportError as err:  # the train extra is missing
        raise ValueError(f"{err}; install the training extra: pip install 'escort-env[train]'") from err
    engine, rest = split_engine(words)
    if engine == "rllib":
        from training.rllib import main as rllib_main  # Ray is imported here only (MissingExtraError if absent)

        return rllib_main(rest)
    return train_main(rest)


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from training.evaluate import run_from_args

    return run_from_args(args)


def _training_arguments(module: str):
    try:
        return importlib.import_module(module).add_arguments
    except ImportError as err:  # the train extra is missing

        def missing(parser: argparse.ArgumentParser, err=err) -> None:
            parser.set_defaults(
                func=lambda args: (_ for _ in ()).throw(
                    ValueError(f"{err}; install the training extra: pip install 'escort-env[train]'")
                )
            )

        return missing


def _scenario_arguments(parser: argparse.ArgumentParser, default: str | None) -> None:
    """The options that say which world to run: shared by ``run`` and ``compare``."""
    parser.add_argument("--scenario", default=default, help="a named scenario (see `escort-env scenarios`)")
    parser.add_argument("--scenario-file", default=None, help="a scenario as YAML/JSON (instead of --scenario)")
    parser.add_argument(
        "--gains",
        default="default",
        help="the expert's gain preset: default (10 ms control), paper (1-5 ms), plain, or a tuned one "
        "(tuned-realistic, tuned-harsh: the HOV autopilot's gains too; escort-env tune writes them)",
    )
    parser.add_argument("--seed", type=int, default=0, help="the (first) episode's seed")
    parser.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="scenario overrides, e.g. duration=60 sim.control_dt=0.005 disturbances=realistic autopilot=paper",
    )
    parser.add_argument("--json", default=None, help="write the metrics as JSON here")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _cmd_tune(args: argparse.Namespace) -> int:
    from . import tune

    return tune.run_from_args(args)


def _cmd_robustness(args: argparse.Namespace) -> int:
    """One disturbance at a time: the printed law against the default expert."""
    from ..scenarios import make_scenario
    from . import robustness

    if args.seeds < 1 or args.seconds <= 0:
        raise ValueError(f"--seeds must be >= 1 and --seconds > 0, got {args.seeds} and {args.seconds}")
    scenario = make_scenario(args.scenario).with_overrides([f"duration={args.seconds}", *args.set])
    policies = {name: policy_factory("rg-sapf", name)[0] for name in args.gains}
    seeds = range(args.seed, args.seed + args.seeds)
    tuned = {name: [f"autopilot={name}"] for name in args.gains if name.startswith("tuned-")}  # and its HOV
    result = robustness.sweep(scenario, policies, seeds, args.axes, progress=not args.quiet, policy_overrides=tuned)
    result["seconds"], result["overrides"] = float(args.seconds), list(args.set)
    if args.residual:
        # training is not part of the package (it needs the train extra): loaded by name
        importlib.import_module("training.robustness").add_residual_curves(
            result, args.residual, progress=not args.quiet
        )
    out = Path(args.out)
    robustness.write_json(result, out / "robustness.json")
    robustness.plot(result, out / "robustness.png")
    for data in result["axes"].values():
        print(f"{data['label']}: " + ", ".join(f"{v:g}" for v in data["values"]))
        for name, points in data["policies"].items():
            cells = [("-" if p["formation_rmse_m"] is None else f"{p['formation_rmse_m']:.3g}") for p in points]
            hits = sum(p["collisions"] for p in points)
            print(f"  {name:>8}: formation RMSE [m] {' '.join(cells)}  (collisions {hits})")
    print(f"wrote {out / 'robustness.json'} and {out / 'robustness.png'}")
    return 0


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; ``train``'s and ``evaluate``'s options (which import torch and SB3, seconds of
    start-up) are added only when ``command`` is one of them or None (the full parser)."""
    parser = argparse.ArgumentParser(
        prog="escort-env", description="Cooperative underwater escort environment (RG-SAPF)."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    explained = {"formatter_class": argparse.ArgumentDefaultsHelpFormatter}  # every option shows its default
    demo = sub.add_parser(
        "demo", help="spiral + RG-SAPF expert: metrics, 3D figure, the paper's plots, a GIF", **explained
    )
    demo.add_argument("--seed", type=int, default=0, help="the episode's seed")
    demo.add_argument("--duration", type=float, default=200.0, help="simulated seconds")
    demo.add_argument("--out", default="out/demo", help="folder for the figures")
    demo.add_argument("--no-gif", action="store_true", help="skip the animation")
    demo.set_defaults(func=_cmd_demo)
    sub.add_parser("scenarios", help="list the named scenarios").set_defaults(func=_cmd_scenarios)
    run = sub.add_parser("run", help="run a scenario with a policy and report the episode metrics", **explained)
    _scenario_arguments(run, None)
    run.add_argument("--policy", default="rg-sapf", help=f"one of {', '.join(POLICIES)}")
    run.add_argument("--episodes", type=int, default=1, help="episodes (seeds seed..seed+N-1), run as one batch")
    run.add_argument(
        "--full-law", action="store_true", help="the expert drives the HOV too (the paper's law over all n)"
    )
    run.add_argument("--out", default=None, help="write figures of the first seed here")
    run.set_defaults(func=_cmd_run)
    compare = sub.add_parser(
        "compare", help="RG-APF against RG-SAPF on one scenario, beside the paper's §5.6 table", **explained
    )
    _scenario_arguments(compare, "apf_vs_sapf")
    compare.set_defaults(func=_cmd_compare)
    bench = sub.add_parser(
        "bench", help="measure throughput: core, expert, VecEnv, and MPE2/VMAS when installed", **explained
    )
    bench.add_argument("--scenes", type=int, nargs="+", default=[1, 16, 256, 1024, 4096], help="batch sizes B")
    bench.add_argument("--min-time", type=float, default=1.0, help="seconds timed per measurement")
    bench.add_argument("--no-peers", action="store_true", help="skip MPE2 and VMAS")
    bench.add_argument("--no-memory", action="store_true", help="skip the peak-RSS subprocesses")
    bench.add_argument(
        "--no-engines", action="store_true", help="skip the engines' table (SB3 VecEnv, TorchRL, RLlib: local Ray)"
    )
    bench.add_argument("--json", default=None, help="write the report as JSON here")
    bench.set_defaults(func=_cmd_bench)
    robust = sub.add_parser(
        "robustness", help="sweep one disturbance at a time: the printed law against the default expert", **explained
    )
    robust.add_argument("--scenario", default="spiral", help="a named scenario")
    robust.add_argument(
        "--gains", nargs="+", default=["plain", "default"], help="gain presets compared (tuned-…: its HOV's gains too)"
    )
    robust.add_argument("--axes", nargs="+", default=None, help="lag delay loss noise mismatch current (all)")
    robust.add_argument("--seeds", type=int, default=16, help="episodes per point (seeds seed..seed+N-1)")
    robust.add_argument("--seed", type=int, default=20000, help="the first seed (no test uses 20000..)")
    robust.add_argument("--seconds", type=float, default=30.0, help="simulated seconds per episode")
    robust.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="further scenario overrides")
    robust.add_argument("--out", default="out/robustness", help="folder for robustness.json and .png")
    robust.add_argument(
        "--residual", default=None, help="a residual policy folder: its curves beside the expert's (train extra)"
    )
    robust.add_argument("--quiet", action="store_true", help="no progress bars")
    robust.set_defaults(func=_cmd_robustness)
    tune = sub.add_parser(
        "tune", help="CMA-ES over the expert's and the HOV autopilot's gains: a tuned gain preset", **explained
    )
    tune.set_defaults(func=_cmd_tune)
    if command in (None, "tune"):
        from . import tune as tune_module

        tune_module.add_arguments(tune)
    # train's options carry their defaults in their help already (from TrainConfig's docstring)
    train = sub.add_parser("train", help="train a residual (or from-scratch) policy with SB3 PPO/SAC")
    train.set_defaults(func=_cmd_train)
    if command in (None, "train"):
        _training_arguments("training.train")(train)
    evaluate = sub.add_parser(
        "evaluate", help="expert vs residual vs from-scratch on held-out seeds: table + plots", **explained
    )
    evaluate.set_defaults(func=_cmd_evaluate)
    if command in (None, "evaluate"):
        _training_arguments("training.evaluate")(evaluate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    words = list(sys.argv[1:] if argv is None else argv)
    command = next((w for w in words if not w.startswith("-")), "")  # "" for a bare --help
    if command == "train" and any(w == "--engine" or w.startswith("--engine=") for w in words):
        # the RLlib trainer has options of its own (env runners, a Ray address): its parser owns them
        func = functools.partial(_cmd_train_engine, words[words.index("train") + 1 :])
    else:
        args = build_parser(command).parse_args(words)
        func = functools.partial(args.func, args)
    try:
        return int(func())
    except (ValueError, TypeError, OSError, MissingExtraError) as err:
        # a user's mistake (a bad value, a wrong type, a path that cannot be read or written, a
        # front whose extra is not installed):
        # one line and exit code 2, as argparse does; anything else is a bug and keeps its traceback
        print(f"escort-env: error: {_one_line(err)}", file=sys.stderr)
        return 2


def _one_line(err: BaseException) -> str:
    if isinstance(err, OSError) and err.filename is not None:
        return f"{err.strerror or type(err).__name__}: {err.filename}"
    return " ".join(str(err).split()) or type(err).__name__


if __name__ == "__main__":
    sys.exit(main())
