"""A residual policy's robustness curves, beside the expert's (``escort_env.tools.robustness``).

``residual_curves`` runs a saved residual policy on the points of a robustness sweep: for every
axis value, one fixed-length episode per seed in the residual environment the policy was
trained on, with only that disturbance set; each point is summarised as the expert's are
(``escort_env.tools.robustness.summarize_episodes``). ``add_residual`` puts the curve into a sweep's
result under a policy name, so that ``escort_env.tools.robustness.plot`` draws it with the others;
``add_residual_curves`` does both on a sweep's own scenario, seeds, values, episode length and
overrides. ``escort-env robustness --residual DIR`` calls it after its sweep; this module's
command adds a residual to a sweep already written:

    python -m training.robustness --residual training/policies/residual_ppo \\
        --into benchmarks/results/robustness_spiral.json --figure docs/figures/robustness_spiral.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Sequence

from escort_env.tools.robustness import AXES, plot, summarize_episodes, write_json

from .envs import EnvOptions, make_venv
from .evaluate import _policy_act, run_episodes
from .runs import check_policy_folder, frozen_normalization, load_policy, policy_config

__all__ = ["residual_curves", "add_residual", "add_residual_curves", "main"]


def residual_curves(
    folder: str | Path,
    scenario: str,
    seeds: Sequence[int],
    seconds: float,
    axes: dict[str, Sequence[float]],
    overrides: Sequence[str] = (),
    progress: bool = True,
    trust_unverified: bool = False,
) -> dict[str, list[dict]]:
    """{axis: [point, ...]} of the residual policy in ``folder`` on the named ``scenario``, one
    point per value of ``axes`` ({axis: values}), each over ``seeds`` (consecutive) of
    ``seconds``; ``overrides`` are set for every point, before the axis's own."""
    from tqdm.auto import tqdm

    folder = check_policy_folder(folder)
    cfg = policy_config(folder)
    trained = EnvOptions.from_config(cfg, strict=False)
    if trained.mode != "residual":
        raise ValueError(f"{folder} holds a {trained.mode!r} policy; residual_curves needs a residual one")
    seeds = [int(s) for s in seeds]
    if seeds != list(range(seeds[0], seeds[0] + len(seeds))):
        raise ValueError(f"the seeds must be consecutive (one batch seeded by the first), got {seeds}")
    unknown = [a for a in axes if a not in AXES]
    if unknown:
        raise ValueError(f"unknown robustness axis {unknown[0]!r}; expected some of {', '.join(AXES)}")
    jobs = [(axis, float(x)) for axis, values in axes.items() for x in values]
    curves: dict[str, list[dict]] = {axis: [] for axis in axes}
    # once (checked against its manifest first); each point's environment gets the folder's statistics
    model, _ = load_policy(folder, trust_unverified=trust_unverified)
    for axis, x in tqdm(jobs, desc="residual robustness", disable=not progress):
        # the run's own HOV autopilot, then the sweep's overrides and the axis's
        point = (*trained.autopilot_overrides(), *overrides, *AXES[axis][1](x))
        options = trained.replace(scenario=scenario, overrides=point, episode_seconds=seconds)
        venv = make_venv(options, len(seeds), evaluation=True)
        norm = frozen_normalization(folder, venv, trust_unverified)
        venv = norm if norm is not None else venv
        venv.seed(seeds[0])
        out = run_episodes(venv, _policy_act(model, None))  # the frozen VecNormalize normalises
        curves[axis].append({"value": x, **summarize_episodes(out["metrics"])})
    return curves


def add_residual(result: dict, curves: dict[str, list[dict]], name: str = "residual") -> dict:
    """``result`` (a sweep's, ``escort_env.tools.robustness.sweep``) with ``curves`` as policy ``name``
    on each of its axes; the values must be the sweep's."""
    for axis, points in curves.items():
        data = result["axes"][axis]
        if [p["value"] for p in points] != [float(v) for v in data["values"]]:
            raise ValueError(f"axis {axis!r}: the residual's values differ from the sweep's {data['values']}")
        data["policies"][name] = points
    return result


def add_residual_curves(result: dict, folder: str | Path, name: str = "residual", progress: bool = True) -> dict:
    """``result`` (a sweep's) with the residual policy in ``folder`` run on the sweep's own
    scenario, seeds, values, episode length and overrides (a sweep written before it recorded
    the last two: 30 s, none, the command's defaults), as policy ``name``; its curves returned."""
    axes = {axis: data["values"] for axis, data in result["axes"].items()}
    seconds = float(result.get("seconds", 30.0))
    curves = residual_curves(
        folder, result["scenario"], result["seeds"], seconds, axes, result.get("overrides", ()), progress
    )
    add_residual(result, curves, name)
    return curves


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m training.robustness", description="add a residual policy's curves to a robustness sweep"
    )
    parser.add_argument("--residual", required=True, help="a residual policy folder")
    parser.add_argument("--into", required=True, help="a sweep's robustness.json (rewritten with the residual)")
    parser.add_argument("--figure", default=None, help="where to draw the curves (default: beside the JSON)")
    parser.add_argument("--seconds", type=float, default=None, help="seconds per episode (default: the sweep's)")
    parser.add_argument("--name", default="residual", help="the residual's name in the figure")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    path = Path(args.into)
    result = json.loads(path.read_text())
    if args.seconds:
        result["seconds"] = args.seconds
    curves = add_residual_curves(result, args.residual, args.name, progress=not args.quiet)
    write_json(result, path)
    figure = Path(args.figure) if args.figure else path.with_suffix(".png")
    plot(result, figure)
    for axis, points in curves.items():
        cells = " ".join("-" if p["formation_rmse_m"] is None else f"{p['formation_rmse_m']:.3g}" for p in points)
        hits = sum(p["collisions"] for p in points)
        print(f"{AXES[axis][0]}: {args.name} formation RMSE [m] {cells} (collisions {hits})")
    print(f"wrote {path} and {figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
