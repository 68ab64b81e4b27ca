"""The navigation filters compared in the expert's loop, paired by seed: the dead-reckoning filter
(the default) against the constant-velocity one, with the vehicles' attitude and body velocity
exact and a fix every tick ("exact": ``disturbances.onboard=exact``) and with the instruments
of the preset's own grade ("graded": the default; AHRS and DVL noise, DVL dropouts, fixes at
1 Hz for ``realistic``).

Seeds 96000.. are used by no test and no tuning run (the filter's settings were chosen on 93000-93007).
Each row: the mean formation RMSE and HOV tracking RMSE of both filters over the seeds, and the
paired difference (dead reckoning − constant velocity) with its 95 % bootstrap interval.

    python benchmarks/navigation.py                          # the docs' table (about 12 min on 2 cores)
    python benchmarks/navigation.py --seeds 8 --scenarios spiral
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from escort_env.core.rules.metrics import paired_difference
from escort_env.policy import make_expert
from escort_env.scenarios import make_scenario
from escort_env.tools.episode import run_scenario

METHODS = ("constant_velocity", "dead_reckoning")


def compare(scenario: str, preset: str, onboard: str, seeds: list[int], seconds: float, extra=()) -> dict:
    """Both filters on the same seeds; the paired summary of formation and tracking RMSE."""
    runs = {}
    for method in METHODS:
        overrides = [f"disturbances={preset}", f"duration={seconds}", f"navigation.method={method}", *extra]
        overrides += [f"disturbances.onboard={preset if onboard == 'graded' else 'exact'}"]
        metrics, _ = run_scenario(make_scenario(scenario).with_overrides(overrides), make_expert, seeds, progress=False)
        runs[method] = metrics
    out = {"scenario": scenario, "disturbances": preset, "onboard": onboard, "seeds": seeds, "seconds": seconds}
    for key in ("formation_rmse_m", "tracking_rmse_m"):
        old, new = ([m[key] for m in runs[k]] for k in METHODS)
        mean, low, high = paired_difference(new, old)
        reference = sum(old) / len(old)
        out[key] = {
            "constant_velocity": reference,
            "dead_reckoning": sum(new) / len(new),
            "difference": [mean, low, high],
            "relative": mean / reference,
        }
    out["collisions"] = {k: int(sum(m["collisions"] for m in runs[k])) for k in METHODS}
    return out


def markdown(rows: list[dict]) -> str:
    lines = [
        "| scenario | disturbances | onboard sensors | formation RMSE [m], CV → DR | paired Δ, 95 % CI [m] | "
        "tracking RMSE [m], CV → DR | collisions |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        f, t = r["formation_rmse_m"], r["tracking_rmse_m"]
        d = f["difference"]
        lines.append(
            f"| {r['scenario']} | `{r['disturbances']}` | {r['onboard']} | "
            f"{f['constant_velocity']:.4f} → {f['dead_reckoning']:.4f} ({100 * f['relative']:+.0f} %) | "
            f"{d[0]:+.4f} [{d[1]:+.4f}, {d[2]:+.4f}] | "
            f"{t['constant_velocity']:.3f} → {t['dead_reckoning']:.3f} ({100 * t['relative']:+.0f} %) | "
            f"{r['collisions']['constant_velocity']} → {r['collisions']['dead_reckoning']} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=32)
    parser.add_argument("--first-seed", type=int, default=96000)
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--scenarios", nargs="+", default=["spiral", "static_obstacles"])
    parser.add_argument("--presets", nargs="+", default=["realistic"])
    parser.add_argument("--set", nargs="*", default=[], help="more overrides (e.g. navigation.current_std=0.001)")
    parser.add_argument("--onboard", nargs="+", default=["exact", "graded"], choices=["exact", "graded"])
    parser.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = parser.parse_args()
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    rows = []
    for preset in args.presets:
        for onboard in args.onboard:
            for scenario in args.scenarios:
                rows.append(compare(scenario, preset, onboard, seeds, args.seconds, args.set))
                print(markdown(rows[-1:]).splitlines()[-1], flush=True)
    print()
    print(markdown(rows))
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
