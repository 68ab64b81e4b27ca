"""``escort-env tune``: the strongest expert a controls engineer gets without learning.

A CMA-ES search (the ``cma`` package) over multipliers of the expert's gains — k_a, k_v, k_t,
κ (``cross_weight``), Γ (``gamma``) and an overall factor on its τ̄ (``output_scale``) — and of
the HOV autopilot's k_t and k_a, on tuning seeds of one preset or several. Each candidate runs
the expert's whole loop (``tools.episode.run_scenario``) on every (scenario, preset) and scores

    J = mean over the conditions of  RMSE / RMSE_default
                                     + tracking_weight × max(0, tracking / tracking_default − 1)
                                     + collision_weight × collisions per episode

so that 1 is the default expert and each condition weighs alike whatever its scale; the HOV's
tracking RMSE is priced only where it gets worse (without it the search buys formation with
tracking: +37 % of it for −23 % of formation error under ``realistic``). The
default is the search's first candidate, so what is kept is never worse on the tuning seeds.
The result is a tuned gain preset (``escort_env.tuned``), written as JSON with how it was found.

    escort-env tune --presets realistic --name tuned-realistic           # ~10 min on 2 cores
    escort-env tune --presets harsh --out escort_env/gains --name tuned-harsh
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Sequence

import numpy as np

from ..core.control.adaptive import GAIN_PRESETS, Gains
from ..policy import make_expert
from ..scenarios import make_scenario
from ..tuned import gains_fields
from .episode import run_scenario

__all__ = ["PARAMETERS", "candidate", "score", "tune", "add_arguments", "run_from_args"]

#: (which gains, field) each search coordinate multiplies, as log2 of the factor
PARAMETERS: tuple[tuple[str, str], ...] = (
    ("escorts", "k_a"),
    ("escorts", "k_v"),
    ("escorts", "k_t"),
    ("escorts", "cross_weight"),
    ("escorts", "gamma"),
    ("escorts", "output_scale"),
    ("hov", "k_t"),
    ("hov", "k_a"),
)
#: the search box: factors from 1/4 to 4 of the default
LOG2_BOUND = 2.0


def candidate(x: Sequence[float], escorts: Gains | None = None, hov: Gains | None = None) -> tuple[Gains, Gains]:
    """The (escorts', HOV's) gains with each ``PARAMETERS`` entry multiplied by 2**x; the output
    factor stays within what ``Gains`` accepts."""
    base = {"escorts": escorts or GAIN_PRESETS["default"], "hov": hov or GAIN_PRESETS["default"]}
    changes: dict[str, dict[str, float]] = {"escorts": {}, "hov": {}}
    for (which, name), xi in zip(PARAMETERS, x):
        value = float(getattr(base[which], name)) * 2.0 ** float(np.clip(xi, -LOG2_BOUND, LOG2_BOUND))
        changes[which][name] = min(value, 10.0) if name == "output_scale" else value
    return dataclasses.replace(base["escorts"], **changes["escorts"]), dataclasses.replace(
        base["hov"], **changes["hov"]
    )


def _condition_metrics(escorts: Gains, hov: Gains, scenario: str, preset: str, seeds, seconds) -> dict:
    world = make_scenario(scenario).with_overrides([f"disturbances={preset}", f"duration={seconds}"])
    world = world.replace(autopilot=hov)
    metrics, _ = run_scenario(world, functools.partial(make_expert, gains=escorts), list(seeds), progress=False)
    rmse = [m["formation_rmse_m"] for m in metrics]
    if any(r is None for r in rmse):
        raise ValueError(f"{seconds:g} s episodes are too short for a formation RMSE (it starts after settling)")
    return {
        "formation_rmse_m": float(np.mean(rmse)),
        "tracking_rmse_m": float(np.mean([m["tracking_rmse_m"] for m in metrics])),
        "collisions": float(np.mean([m["collisions"] for m in metrics])),
    }


def score(
    x: Sequence[float],
    conditions: Sequence[tuple[str, str]],
    seeds: Sequence[int],
    seconds: float,
    reference: dict | None = None,
    collision_weight: float = 0.5,
    tracking_weight: float = 1.0,
) -> tuple[float, dict]:
    """J of the module docstring for the candidate ``x`` (``reference``: the default's metrics per
    condition; None: J is the raw mean RMSE) and each condition's metrics."""
    escorts, hov = candidate(x)
    per = {f"{s}:{p}": _condition_metrics(escorts, hov, s, p, seeds, seconds) for s, p in conditions}
    return _objective(per, reference, collision_weight, tracking_weight), per


def _objective(per: dict, reference: dict | None, collision_weight: float, tracking_weight: float = 1.0) -> float:
    """J of the module docstring from each condition's metrics."""
    terms = []
    for key, m in per.items():
        rmse = m["formation_rmse_m"] / (reference[key]["formation_rmse_m"] if reference else 1.0)
        worse = max(0.0, m["tracking_rmse_m"] / reference[key]["tracking_rmse_m"] - 1.0) if reference else 0.0
        terms.append(rmse + tracking_weight * worse + collision_weight * m["collisions"])
    return float(np.mean(terms))


def tune(
    conditions: Sequence[tuple[str, str]],
    seeds: Sequence[int],
    seconds: float = 30.0,
    budget: int = 48,
    popsize: int = 8,
    seed: int = 0,
    workers: int = 1,
    collision_weight: float = 0.5,
    progress: bool | None = None,
    tracking_weight: float = 1.0,
) -> dict:
    """Run the search; a JSON-ready dict: the best gains (as fields differing from ``default``),
    their multipliers, J and each condition's metrics for the best and the default."""
    from tqdm import tqdm

    from ..extras import require

    cma = require("cma", "tune", "escort-env tune")

    if budget < 1 or popsize < 2:
        raise ValueError(f"tune needs a budget >= 1 and a popsize >= 2, got {budget} and {popsize}")
    for name, weight in (("collision_weight", collision_weight), ("tracking_weight", tracking_weight)):
        if isinstance(weight, bool) or not (np.isfinite(weight) and weight >= 0):
            raise ValueError(f"tune's {name} must be a finite number >= 0, got {weight!r}")
    start = time.perf_counter()
    bar = tqdm(total=budget + 1, desc="tune", unit="candidate", disable=None if progress is None else not progress)
    zero = np.zeros(len(PARAMETERS))
    _, reference = score(zero, conditions, seeds, seconds)
    bar.update()
    evaluate = functools.partial(
        score,
        conditions=conditions,
        seeds=seeds,
        seconds=seconds,
        reference=reference,
        collision_weight=collision_weight,
        tracking_weight=tracking_weight,
    )
    # the default, run once
    best = (_objective(reference, reference, collision_weight, tracking_weight), zero, reference)
    default_j = best[0]
    options = {"bounds": [-LOG2_BOUND, LOG2_BOUND], "popsize": popsize, "seed": seed + 1, "verbose": -9}
    es = cma.CMAEvolutionStrategy(zero.tolist(), 0.5, options)
    done = 0
    pool = ProcessPoolExecutor(workers) if workers > 1 else None
    try:
        while done < budget and not es.stop():
            xs = es.ask()[: budget - done] if budget - done < popsize else es.ask()
            runs = list(pool.map(evaluate, xs)) if pool else [evaluate(x) for x in xs]
            values = [j for j, _ in runs]
            if len(xs) == popsize:
                es.tell(xs, values)
            for x, (j, per) in zip(xs, runs):
                if j < best[0]:
                    best = (j, np.asarray(x), per)
            done += len(xs)
            bar.update(len(xs))
            bar.set_postfix(best=f"{best[0]:.3f}")
    finally:
        bar.close()
        if pool:
            pool.shutdown()
    escorts, hov = candidate(best[1])
    return {
        "escorts": gains_fields(escorts),
        "hov": gains_fields(hov),
        "found": {
            "conditions": [f"{s}:{p}" for s, p in conditions],
            "seeds": [int(s) for s in seeds],
            "seconds": seconds,
            "evaluations": done + 1,
            "collision_weight": collision_weight,
            "tracking_weight": tracking_weight,
            "objective": best[0],
            "objective_default": default_j,
            "multipliers": {
                f"{w}.{n}": float(2.0 ** np.clip(xi, -LOG2_BOUND, LOG2_BOUND))
                for (w, n), xi in zip(PARAMETERS, best[1])
            },
            "tuned": best[2],
            "default": reference,
            "wall_s": time.perf_counter() - start,
        },
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--presets", nargs="+", default=["realistic"], help="disturbance presets tuned on (together)")
    parser.add_argument("--scenarios", nargs="+", default=["spiral", "static_obstacles"])
    parser.add_argument("--seeds", type=int, default=8, help="tuning seeds per condition")
    parser.add_argument(
        "--first-seed", type=int, default=7000, help="first tuning seed (no test or evaluation uses 7000-7099)"
    )
    parser.add_argument("--seconds", type=float, default=30.0, help="simulated seconds per episode")
    parser.add_argument("--budget", type=int, default=48, help="candidates evaluated after the default")
    parser.add_argument("--popsize", type=int, default=8, help="CMA-ES population")
    parser.add_argument("--seed", type=int, default=0, help="the search's own seed")
    parser.add_argument("--workers", type=int, default=2, help="processes evaluating candidates side by side")
    parser.add_argument("--collision-weight", type=float, default=0.5, help="J's price of one collision per episode")
    parser.add_argument(
        "--tracking-weight", type=float, default=1.0, help="J's price of the HOV's tracking RMSE's relative rise"
    )
    parser.add_argument("--name", default=None, help="the preset's name (default: tuned-<presets>)")
    parser.add_argument("--out", type=Path, default=Path("out/tune"), help="folder the preset's JSON goes to")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run_from_args(args: argparse.Namespace) -> int:
    name = args.name or "tuned-" + "-".join(args.presets)
    if not name.startswith("tuned-") or not all(c.isalnum() or c in "-_" for c in name):
        raise ValueError(f"--name must start with 'tuned-' and hold letters, digits, '-' and '_' only, got {name!r}")
    conditions = [(s, p) for p in args.presets for s in args.scenarios]
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    result = tune(
        conditions,
        seeds,
        args.seconds,
        args.budget,
        args.popsize,
        args.seed,
        args.workers,
        args.collision_weight,
        progress=False if args.quiet else None,
        tracking_weight=args.tracking_weight,
    )
    result["found"]["command"] = "escort-env tune " + " ".join(sys.argv[2:] if len(sys.argv) > 2 else [])
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"{name}.json"
    path.write_text(json.dumps(result, indent=1) + "\n")
    found = result["found"]
    print(f"{name}: J = {found['objective']:.3f} (default 1 by construction: {found['objective_default']:.3f})")
    for key in found["tuned"]:
        t, d = found["tuned"][key], found["default"][key]
        print(
            f"  {key}: formation RMSE {d['formation_rmse_m']:.4f} -> {t['formation_rmse_m']:.4f} m, "
            f"tracking {d['tracking_rmse_m']:.3f} -> {t['tracking_rmse_m']:.3f} m, "
            f"collisions/episode {d['collisions']:.2f} -> {t['collisions']:.2f}"
        )
    print(f"  multipliers: {', '.join(f'{k} ×{v:.2f}' for k, v in found['multipliers'].items())}")
    print(f"written: {path}")
    return 0
