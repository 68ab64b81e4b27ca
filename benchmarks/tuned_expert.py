"""The tuned gain presets against the default expert, paired by seed, on seeds no tuning run used.

For each preset and scenario: the default expert and ``tuned-<preset>`` (its escorts' gains and
its HOV autopilot's, ``escort_env.tuned``) on the same seeds; mean formation RMSE, HOV tracking
RMSE, collision onsets, and the paired difference of the formation RMSE with its 95 % bootstrap
interval. ``escort-env tune`` used seeds 7000-7007; these start at 98000.

    python benchmarks/tuned_expert.py                                 # the docs' table
    python benchmarks/tuned_expert.py --presets harsh --tuned tuned-harsh --seeds 8
"""

from __future__ import annotations

import argparse
import functools
import json
from pathlib import Path

import numpy as np

from escort_env.core.rules.metrics import paired_difference
from escort_env.policy import make_expert
from escort_env.scenarios import make_scenario
from escort_env.tools.episode import run_scenario
from escort_env.tuned import resolve_autopilot


def compare(scenario: str, preset: str, tuned: str, seeds: list[int], seconds: float) -> dict:
    base = make_scenario(scenario).with_overrides([f"disturbances={preset}", f"duration={seconds}"])
    runs = {
        "default": run_scenario(base, make_expert, seeds, progress=False)[0],
        tuned: run_scenario(
            base.replace(autopilot=resolve_autopilot(tuned)),
            functools.partial(make_expert, gains=tuned),
            seeds,
            progress=False,
        )[0],
    }
    out = {"scenario": scenario, "disturbances": preset, "tuned": tuned, "seeds": seeds, "seconds": seconds}
    for name, metrics in runs.items():
        out[name] = {
            "formation_rmse_m": float(np.mean([m["formation_rmse_m"] for m in metrics])),
            "tracking_rmse_m": float(np.mean([m["tracking_rmse_m"] for m in metrics])),
            "collisions": int(sum(m["collisions"] for m in metrics)),
        }
    new, old = ([m["formation_rmse_m"] for m in runs[k]] for k in (tuned, "default"))
    out["difference"] = list(paired_difference(new, old))
    out["relative"] = out["difference"][0] / out["default"]["formation_rmse_m"]
    return out


def row(r: dict) -> str:
    d, t, diff = r["default"], r[r["tuned"]], r["difference"]
    return (
        f"| {r['scenario']} | `{r['disturbances']}` | `{r['tuned']}` | {d['formation_rmse_m']:.4f} → "
        f"{t['formation_rmse_m']:.4f} ({100 * r['relative']:+.0f} %) | "
        f"{diff[0]:+.4f} [{diff[1]:+.4f}, {diff[2]:+.4f}] | "
        f"{d['tracking_rmse_m']:.3f} → {t['tracking_rmse_m']:.3f} | {d['collisions']} → {t['collisions']} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--presets", nargs="+", default=["realistic", "harsh"])
    parser.add_argument(
        "--tuned", nargs="+", default=None, help="one tuned preset per preset (default: tuned-<preset>)"
    )
    parser.add_argument("--scenarios", nargs="+", default=["spiral", "static_obstacles"])
    parser.add_argument("--seeds", type=int, default=32)
    parser.add_argument("--first-seed", type=int, default=98000)
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    tuned = args.tuned or [f"tuned-{p}" for p in args.presets]
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    print(
        "| scenario | disturbances | tuned | formation RMSE [m], default → tuned | paired Δ, 95 % CI [m] | "
        "tracking RMSE [m] | collisions |"
    )
    print("|---|---|---|---|---|---|---|")
    rows = []
    for preset, name in zip(args.presets, tuned):
        for scenario in args.scenarios:
            rows.append(compare(scenario, preset, name, seeds, args.seconds))
            print(row(rows[-1]), flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
