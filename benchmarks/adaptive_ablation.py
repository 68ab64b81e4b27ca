"""Which observations a residual needs to adapt: short runs where each episode draws its own delay.

The learning test's second problem (``tests/test_learning_happens.py``): the spiral behind a
0.5 s acoustic link scaled per episode by a factor in [0, 1] (delay 0-0.5 s), nothing else; a
gain-form linear residual, PPO with gSDE, ``--timesteps`` per run. Each row trains with one
observation switched on or off and reports the formation RMSE on held-out seeds 5000-5015
(mean [95 % bootstrap CI] over the training seeds), beside the constants' levels: the zero
residual, the best single gain and the best gain chosen per episode with its delay known.

    python benchmarks/adaptive_ablation.py                     # 3 training seeds per row (about 30 min on 2 cores)
    python benchmarks/adaptive_ablation.py --seeds 1 --rows full no_ages
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

import test_learning_happens as problem  # noqa: E402

from escort_env.core.rules.metrics import confidence_interval  # noqa: E402

#: each row's changes to the learning test's configuration
ROWS = {
    "full": {"message_ages": True},
    "no_ages": {"message_ages": False},
    "no_expert_action": {"message_ages": True, "include_expert_action": False},
    "history_3": {"message_ages": True, "history": 3},
    "history_3_no_ages": {"message_ages": False, "history": 3},
}
#: the constant gains swept for the constants' levels (gain = 1 + 0.6 a)
CONSTANTS = (0.0, -0.17, -0.33, -0.5, -0.67, -0.9)


def constants_levels() -> dict:
    cfg = problem._config(0, problem.DELAY_DRAWN)
    seeds = problem.ADAPT_HELD_OUT
    runs = {
        a: problem.formation_rmse_per_seed(cfg, lambda o, a=a: np.full((o.shape[0], 3), a), seeds) for a in CONSTANTS
    }
    table = np.array(list(runs.values()))
    best = min(runs, key=lambda a: runs[a].mean())
    return {
        "zero residual": float(runs[0.0].mean()),
        f"best single gain ({1 + 0.6 * best:.2f})": float(runs[best].mean()),
        "best gain per episode (delay known)": float(table.min(axis=0).mean()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="training seeds per row (1, 2, ...)")
    parser.add_argument("--rows", nargs="+", default=list(ROWS), choices=list(ROWS))
    parser.add_argument("--timesteps", type=int, default=problem.ADAPT_TIMESTEPS)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "adaptive_ablation.json")
    args = parser.parse_args()
    levels = constants_levels()
    print("| policy | formation RMSE [m], held-out 5000-5015 | training wall [s] |")
    print("|---|---|---|")
    for name, value in levels.items():
        print(f"| {name} | {value:.4f} | |", flush=True)
    out = {"levels": levels, "rows": {}, "timesteps": args.timesteps}
    for row in args.rows:
        learned, walls = [], []
        for seed in range(1, args.seeds + 1):
            cfg = dataclasses.replace(problem._config(seed, problem.DELAY_DRAWN), **ROWS[row])
            start = time.perf_counter()
            _, rmse = problem.train_briefly(seed, args.timesteps, cfg, problem.ADAPT_HELD_OUT)
            walls.append(time.perf_counter() - start)
            learned.append(rmse)
        mean, low, high = confidence_interval(learned)
        out["rows"][row] = {"changes": ROWS[row], "learned": learned, "wall_s": walls}
        print(
            f"| {row} ({', '.join(f'{k}={v}' for k, v in ROWS[row].items())}) | {mean:.4f} [{low:.4f}, {high:.4f}]"
            f" ({', '.join(f'{x:.4f}' for x in learned)}) | {np.mean(walls):.0f} |",
            flush=True,
        )
    args.out.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
