"""``escort-env evaluate``: the expert, a residual policy and a from-scratch policy on held-out seeds.

Every policy plays the same fixed-length episodes (a contact is counted and the episode goes
on; the formation is never declared lost) of each scenario under each disturbance preset, on
the seeds ``seed .. seed + episodes − 1`` — none of them a training or training-evaluation
seed. The expert is the residual environment with a zero residual (a test holds that equal to
the expert on the core to 1e-9), so all three run through the same code.

Reported per (scenario, preset, policy), as the mean over seeds with a 95 % bootstrap
confidence interval: formation RMSE, HOV tracking RMSE, collisions (contact onsets), escort
ratio, control energy (Σ‖τ̄‖²·dt), and how long the formation held (until an edge error first
exceeds 5 m; the whole episode if never) — under ``realistic`` the expert's formation can be
lost within seconds, and the RMSE of a lost formation measures how far the vehicles drifted
apart rather than how well they escorted. Written: ``results.md`` (the table), ``results.json`` (every
episode), ``learning_curves.png`` and ``error_vs_time_<scenario>_<preset>.png``.

    escort-env evaluate                                   # the shipped policies
    escort-env evaluate --residual runs/residual/final --scratch runs/scratch/final --episodes 16
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from escort_env.core.rules.metrics import confidence_interval, paired_difference
from escort_env.core.rules.predicates import edge_errors

from .envs import EnvOptions, make_venv
from .runs import frozen_normalization, load_policy, policy_config, read_evaluations

__all__ = ["SHIPPED", "confidence_interval", "evaluate", "evaluate_model", "main", "run_episodes"]

Array = np.ndarray

#: The policies shipped with the package (trained by the README's commands).
POLICY_ROOT = Path(__file__).resolve().parent / "policies"
#: the shipped policies: the residual is the HOV's learned waypoint gain on top of the frozen
#: escort policy ``escorts_ppo`` (its ``config.json``'s ``escort_policy``)
SHIPPED = {"residual": POLICY_ROOT / "residual_ppo", "scratch": POLICY_ROOT / "scratch_ppo"}
ESCORTS = POLICY_ROOT / "escorts_ppo"

METRICS = ("formation_rmse_m", "tracking_rmse_m", "collisions", "escort_ratio", "control_energy", "formation_held_s")
HEADERS = (
    "formation RMSE [m]",
    "tracking RMSE [m]",
    "collisions",
    "escort ratio",
    "control energy",
    "formation held [s]",
)
#: an edge error above this counts as the formation lost (``formation_held_s``; training's default cut) [m]
LOST_M = 5.0


def run_episodes(venv, act: Callable[[Array], Array] | None) -> dict:
    """One fixed-length episode in every scene of an evaluation ``venv`` (seeded by the caller).

    ``act`` maps observations (rows, size) to actions (rows, 3); None plays zero actions (the
    expert, in a residual environment). Returns per-scene ``metrics`` (dicts), per-scene mean
    ``returns`` of its rows, and the formation's RMS edge error against ``time`` (T,) as
    ``error`` (T, B) [m].
    """
    task = venv.unwrapped.task if hasattr(venv, "unwrapped") else venv.task
    B, A = task.num_scenes, task.num_agents
    obs = venv.reset()
    returns = np.zeros(venv.num_envs)
    finished = np.zeros(venv.num_envs, dtype=bool)
    metrics: list[dict | None] = [None] * B
    while not finished.all():
        actions = np.zeros((venv.num_envs, 3)) if act is None else act(obs)
        obs, rewards, dones, infos = venv.step(actions)
        returns += np.where(finished, 0.0, rewards)
        for i in np.flatnonzero(dones & ~finished):
            if i % A == 0:
                metrics[i // A] = infos[i]["episode_metrics"]
        finished |= dones
    steps = int(metrics[0]["steps"])
    h = task.history
    hand = np.stack(h.hand_position[:steps])
    error = edge_errors(hand, np.stack(h.distance[:steps]), task.world.formation.edges)
    time = np.stack(h.time[:steps])[:, 0]  # simulated time at the end of each tick (episodes start at 0)
    # how long the formation held: until an edge error first exceeds LOST_M (the whole episode if never)
    lost = error.max(axis=-1) > LOST_M
    held = np.where(lost.any(axis=0), time[np.argmax(lost, axis=0)], time[-1])
    for m, t in zip(metrics, held):
        m["formation_held_s"] = float(t)
    return {
        "metrics": metrics,
        "returns": returns.reshape(B, A).mean(axis=1),
        "time": time,
        "error": np.sqrt(np.mean(error**2, axis=-1)),
    }


def _policy_act(model, norm) -> Callable[[Array], Array]:
    def act(obs: Array) -> Array:
        x = norm.normalize_obs(obs) if norm is not None else obs
        return model.predict(x, deterministic=True)[0]

    return act


def evaluate_model(model, cfg, seeds: Sequence[int], seconds: float) -> dict:
    """Mean return and mean metrics of a model being trained (``TrainConfig`` ``cfg``) on ``seeds``
    (consecutive), with the model's current VecNormalize statistics."""
    return _evaluate_on(cfg, seeds, seconds, model)


def expert_baseline(cfg, seeds: Sequence[int], seconds: float) -> dict:
    """What ``evaluate_model`` reports, for the expert alone (zero residual) on the same episodes:
    the reference line of the learning curves. The expert is the residual's own: its gain preset
    (``cfg.gains``; a residual on a tuned expert is measured against that tuned expert)."""
    return _evaluate_on(cfg, seeds, seconds, None)


def _evaluate_on(cfg, seeds: Sequence[int], seconds: float, model) -> dict:
    seeds = list(seeds)
    if model is None:  # the expert: a zero residual
        expert = EnvOptions(
            mode="residual",
            scenario=cfg.scenario,
            overrides=cfg.overrides,
            episode_seconds=seconds,
            gains=getattr(cfg, "gains", "default"),
        )
        venv, act = make_venv(expert, len(seeds), evaluation=True), None
    else:
        venv = make_venv(cfg.env_options().replace(episode_seconds=seconds), len(seeds), evaluation=True)
        act = _policy_act(model, model.get_vec_normalize_env())
    venv.seed(seeds[0])
    return _summary(run_episodes(venv, act))


def _mean(values: Sequence[float | None]) -> float | None:
    """The mean of the values that apply; None where none does (e.g. a formation RMSE of an
    episode shorter than the settling window), never NaN."""
    known = [v for v in values if v is not None]
    return float(np.mean(known)) if known else None


def _summary(out: dict) -> dict:
    """Mean return and the mean of each metric over the scenes of ``run_episodes``' result
    (None for a metric that applies to none of them)."""
    summary: dict = {"mean_return": float(np.mean(out["returns"]))}
    for k in METRICS:
        summary[k] = _mean([x[k] for x in out["metrics"]])
    return summary


def evaluate(
    residual: str | Path | None,
    scratch: str | Path | None,
    scenarios: Sequence[str],
    presets: Sequence[str],
    seed: int,
    episodes: int,
    seconds: float,
    progress: bool = True,
    trust_unverified: bool = False,
) -> dict:
    """Every (scenario, preset, policy) on seeds ``seed .. seed + episodes − 1``; a nested dict
    results[scenario][preset][policy] = {"episodes": [...], "error": (T,) mean curve, "time": (T,)}.
    The policies: the default expert; ``expert-tuned`` where a tuned gain preset ``tuned-<preset>``
    exists (``escort-env tune``: its escorts' and HOV autopilot's gains); the learned ones. Each
    policy folder is loaded once, before any episode runs (checked against its manifest: a
    folder without one needs ``trust_unverified``)."""
    from tqdm.auto import tqdm

    from escort_env.tuned import tuned_presets

    tuned = tuned_presets()
    policies: list[tuple[str, Path | None, dict, object]] = [("expert", None, {}, None)]
    policies.append(("expert-tuned", None, {}, None))
    for name, folder in (("residual", residual), ("scratch", scratch)):
        if folder is not None:
            model, _ = load_policy(folder, trust_unverified=trust_unverified)
            folder = Path(folder)
            policies.append((name, folder, policy_config(folder), model))
    jobs = [
        (s, p, pol)
        for s in scenarios
        for p in presets
        for pol in policies
        if pol[0] != "expert-tuned" or f"tuned-{p}" in tuned
    ]
    results: dict = {}
    bar = tqdm(jobs, desc="evaluate", disable=not progress)
    for scenario, preset, (name, folder, cfg, model) in bar:
        bar.set_postfix_str(f"{scenario} / {preset} / {name}")
        overrides = [f"disturbances={preset}"]
        if name in ("expert", "expert-tuned"):
            gains = "default" if name == "expert" else f"tuned-{preset}"
            if name == "expert-tuned":
                overrides = [*overrides, f"autopilot={gains}"]  # the tuned HOV autopilot too
            expert = EnvOptions(
                mode="residual", scenario=scenario, overrides=overrides, episode_seconds=seconds, gains=gains
            )
            venv, act = make_venv(expert, episodes, evaluation=True), None
        else:
            options = EnvOptions.from_config(cfg, strict=False)
            overrides = [*overrides, *options.autopilot_overrides()]  # the run's own HOV
            options = options.replace(scenario=scenario, overrides=overrides, episode_seconds=seconds)
            venv = make_venv(options, episodes, evaluation=True)
            norm = frozen_normalization(folder, venv, trust_unverified)
            if norm is not None:
                venv = norm
            act = _policy_act(model, None)  # the frozen VecNormalize wrapper normalises
        venv.seed(seed)
        out = run_episodes(venv, act)
        results.setdefault(scenario, {}).setdefault(preset, {})[name] = {
            "episodes": out["metrics"],
            "returns": out["returns"].tolist(),
            "time": out["time"],
            "error": out["error"],
        }
    return results


def _fmt(mean: float, low: float, high: float) -> str:
    if not np.isfinite(mean):
        return "-"
    digits = 3 if abs(mean) < 10 else 1
    return f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def markdown_table(results: dict, seed: int, episodes: int, seconds: float) -> str:
    """The comparison as a markdown table: mean [95 % CI] over the seeds."""
    lines = [
        f"Held-out seeds {seed}..{seed + episodes - 1}, {seconds:g} s episodes; mean [95 % bootstrap CI]; "
        "-: does not apply (a formation RMSE needs episodes longer than the 5 s settling window).",
        "",
        "| scenario | disturbances | policy | " + " | ".join(HEADERS) + " |",
        "|---|---|---|" + "---:|" * len(HEADERS),
    ]
    for scenario, by_preset in results.items():
        for preset, by_policy in by_preset.items():
            for name, r in by_policy.items():
                cells = [_fmt(*confidence_interval([e[k] for e in r["episodes"]])) for k in METRICS]
                lines.append(f"| {scenario} | {preset} | {name} | " + " | ".join(cells) + " |")
    for reference in ("expert", "expert-tuned"):
        lines += _paired_table(results, reference)
    return "\n".join(lines) + "\n"


def _paired_table(results: dict, reference: str) -> list[str]:
    """The paired comparison of every other policy against ``reference`` (where it ran)."""
    rows = []
    for scenario, by_preset in results.items():
        for preset, by_policy in by_preset.items():
            if reference not in by_policy:
                continue
            ref = by_policy[reference]["episodes"]
            for name, r in by_policy.items():
                if name == reference or (reference == "expert-tuned" and name == "expert"):
                    continue
                cells = []
                for k in METRICS:
                    mean, low, high = paired_difference([e.get(k) for e in r["episodes"]], [e.get(k) for e in ref])
                    star = "*" if np.isfinite(mean) and (low > 0 or high < 0) else ""
                    cells.append(_fmt(mean, low, high) + star)
                for k in ("formation_rmse_m", "tracking_rmse_m"):
                    a, b = _mean([e[k] for e in r["episodes"]]), _mean([e[k] for e in ref])
                    cells.append(f"{100 * (a - b) / b:+.1f} %" if a is not None and b is not None and b > 0 else "-")
                rows.append(f"| {scenario} | {preset} | {name} | " + " | ".join(cells) + " |")
    if not rows:
        return []
    return [
        "",
        f"Against the {reference}, paired by seed: the mean difference policy − {reference} [95 % paired bootstrap "
        f"CI] (negative: lower than the {reference}'s); * where the interval excludes zero; and the change of the "
        "mean RMSEs in per cent:",
        "",
        "| scenario | disturbances | policy | "
        + " | ".join(f"Δ {h}" for h in HEADERS)
        + " | formation RMSE | tracking RMSE |",
        "|---|---|---|" + "---:|" * (len(HEADERS) + 2),
        *rows,
    ]


def plot_error_vs_time(by_policy: dict, path: Path, title: str) -> Path:
    """The formation's RMS edge error against time, median and inter-quartile band per policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for name, r in by_policy.items():
        t, e = np.asarray(r["time"]), np.asarray(r["error"])
        q1, med, q3 = np.quantile(e, [0.25, 0.5, 0.75], axis=1)
        ax.plot(t, med, label=name)
        ax.fill_between(t, q1, q3, alpha=0.2)
    if all(np.all(np.asarray(r["error"]) > 0) for r in by_policy.values()):
        ax.set_yscale("log")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("formation RMS edge error [m]")
    ax.set_title(title + " (median, inter-quartile band)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_learning_curves(folders: dict[str, Path | None], path: Path) -> Path | None:
    """Evaluation return and formation RMSE against training steps, from each run's evaluations.csv."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves, baseline = {}, None
    for name, folder in folders.items():
        if folder is None:
            continue
        for root in (Path(folder), Path(folder).parent):
            if (root / "evaluations.csv").is_file():
                curves[name] = read_evaluations(root)
                if baseline is None and (root / "expert_baseline.json").is_file():
                    baseline = json.loads((root / "expert_baseline.json").read_text())
                break
    if not curves:
        return None
    # episodes inside the settling window have no formation RMSE: then how long the formation held
    rmse = [r["formation_rmse_m"] for rows in curves.values() for r in rows]
    second = "formation_rmse_m" if any(np.isfinite(v) for v in rmse) else "formation_held_s"
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for name, rows in curves.items():
        steps = [r["timesteps"] for r in rows]
        axes[0].plot(steps, [r["mean_return"] for r in rows], marker="o", label=name)
        axes[1].plot(steps, [r[second] for r in rows], marker="o", label=name)
    if baseline is not None:  # the expert on the same evaluation episodes
        for ax, key in ((axes[0], "mean_return"), (axes[1], second)):
            if baseline.get(key) is not None:
                ax.axhline(baseline[key], color="k", ls="--", label="expert")
    axes[0].set_yscale("symlog")  # returns span decades once a formation is lost
    axes[0].set_ylabel("evaluation return (per escort)")
    axes[1].set_ylabel("evaluation formation RMSE [m]" if second == "formation_rmse_m" else "formation held [s]")
    if second == "formation_rmse_m" and all(np.isfinite(v) and v > 0 for v in rmse):
        axes[1].set_yscale("log")  # errors span decades between a stable and a lost formation
    for ax in axes:
        ax.set_xlabel("training timesteps")
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.suptitle("learning curves (fixed evaluation seeds)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _jsonable(results: dict) -> dict:
    return {
        s: {p: {n: {"episodes": r["episodes"], "returns": r["returns"]} for n, r in bp.items()} for p, bp in bs.items()}
        for s, bs in results.items()
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--residual", default=str(SHIPPED["residual"]), help="a residual policy folder ('none': skip)")
    parser.add_argument(
        "--scratch", default=str(SHIPPED["scratch"]), help="a from-scratch policy folder ('none': skip)"
    )
    parser.add_argument("--scenarios", nargs="+", default=["spiral", "static_obstacles"])
    parser.add_argument("--presets", nargs="+", default=["none", "realistic"], help="disturbance presets")
    parser.add_argument("--seed", type=int, default=1000, help="first held-out seed")
    parser.add_argument("--episodes", type=int, default=8, help="seeds per (scenario, preset)")
    parser.add_argument("--seconds", type=float, default=30.0, help="simulated seconds per episode")
    parser.add_argument("--out", default="out/evaluate", help="folder for the table, JSON and plots")
    parser.add_argument("--no-plots", action="store_true")
    parser.add_argument(
        "--trust-unverified",
        action="store_true",
        help="load policy folders without a manifest.json (unchecked: only from a source you trust)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run_from_args(args: argparse.Namespace) -> int:
    if args.episodes < 1 or not args.seconds > 0:
        raise ValueError(f"--episodes must be >= 1 and --seconds > 0, got {args.episodes} and {args.seconds}")
    residual = None if args.residual == "none" else args.residual
    scratch = None if args.scratch == "none" else args.scratch
    results = evaluate(
        residual,
        scratch,
        args.scenarios,
        args.presets,
        args.seed,
        args.episodes,
        args.seconds,
        progress=not args.quiet,
        trust_unverified=args.trust_unverified,
    )
    table = markdown_table(results, args.seed, args.episodes, args.seconds)
    print(table)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.md").write_text(table)
    (out / "results.json").write_text(
        json.dumps(
            {"seed": args.seed, "episodes": args.episodes, "seconds": args.seconds, "results": _jsonable(results)},
            indent=2,
            allow_nan=False,
        )
    )
    written = [out / "results.md", out / "results.json"]
    if not args.no_plots:
        for scenario, by_preset in results.items():
            for preset, by_policy in by_preset.items():
                written.append(
                    plot_error_vs_time(
                        by_policy, out / f"error_vs_time_{scenario}_{preset}.png", f"{scenario}, disturbances={preset}"
                    )
                )
        curve = plot_learning_curves(
            {"residual": residual and Path(residual), "scratch": scratch and Path(scratch)}, out / "learning_curves.png"
        )
        if curve is not None:
            written.append(curve)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="escort-env evaluate", description=__doc__.split("\n")[0])
    add_arguments(parser)
    return run_from_args(parser.parse_args(argv))


if __name__ == "__main__":
    import sys

    sys.exit(main())
