"""The default expert on held-out seeds under each disturbance preset: the README's table.

Seeds 5000.. are used by no test and no tuning run (tuning used 7000-7007). For each scenario
and preset it runs one batch of episodes and prints a markdown row: mean formation RMSE (and the
largest episode's), the worst edge error after settling over all episodes, collision onsets
(and in how many episodes), the lowest escort ratio.

    python benchmarks/expert_heldout.py                       # the README's rows (about 25 min on 2 cores)
    python benchmarks/expert_heldout.py --seeds 8 --presets realistic --lengths 30
"""

from __future__ import annotations

import argparse
import json
import time

from baselines import make_expert
from escort_env.scenarios import make_scenario
from escort_env.tools.episode import run_scenario
from escort_env.tools.robustness import summarize_episodes


def row(scenario: str, preset: str, seconds: float | None, seeds: list[int], gains: str) -> dict:
    base = make_scenario(scenario)
    length = base.duration if seconds is None else seconds
    world = base.with_overrides([f"disturbances={preset}", f"duration={length}"])
    start = time.perf_counter()
    metrics, _ = run_scenario(world, lambda spec, B: make_expert(spec, B, gains=gains), seeds, progress=False)
    summary = summarize_episodes(metrics)
    return {
        "scenario": scenario,
        "disturbances": preset,
        "seconds": length,
        "seeds": seeds,
        "gains": gains,
        **summary,
        "wall_s": time.perf_counter() - start,
    }


def markdown(r: dict) -> str:
    coll = f"{r['collisions']}" + (f" ({r['episodes_with_collisions']} episodes)" if r["collisions"] else "")
    return (
        f"| {r['scenario']} | {r['disturbances']} | {r['seconds']:g} s | {r['formation_rmse_m']:.3g} "
        f"({r['formation_rmse_max_m']:.3g}) | {r['formation_max_error_m']:.2g} | {coll} | {r['escort_ratio_min']:.2f} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenarios", nargs="+", default=["spiral", "static_obstacles"])
    parser.add_argument("--presets", nargs="+", default=["none", "mild", "realistic", "harsh"])
    parser.add_argument("--lengths", nargs="+", default=["30", "full"], help="seconds, or 'full' (realistic only)")
    parser.add_argument("--seeds", type=int, default=32)
    parser.add_argument("--seed", type=int, default=5000)
    parser.add_argument("--gains", default="default")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    seeds = list(range(args.seed, args.seed + args.seeds))
    rows = []
    print(
        "| scenario | disturbances | length | formation RMSE [m], mean (max) | worst edge error [m] | collisions | "
        "escort ratio, min |"
    )
    print("|---|---|---|---|---:|---:|---:|")
    for scenario in args.scenarios:
        for preset in args.presets:
            for length in args.lengths:
                if length == "full" and preset != "realistic":
                    continue
                r = row(scenario, preset, None if length == "full" else float(length), seeds, args.gains)
                rows.append(r)
                print(markdown(r), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2, allow_nan=False)


if __name__ == "__main__":
    main()
