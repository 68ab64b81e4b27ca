"""Can a residual filter the sensor noise out of the expert's command? A mechanism check.

Under ``realistic`` most of the expert's formation error is its sensors' noise. A residual
policy sees the same noisy measurements; what it could do with a window of past observations
is low-pass the expert's command. This runs the expert with a fixed first-order low-pass on
its τ̄ (τ ← α τ_expert + (1 − α) τ, every 10 ms tick), which is the best such a filter can do
without learning, on seeds that no training or tuning used:

    python benchmarks/command_lowpass.py [--seeds 8] [--first-seed 2000]

Prints the formation RMSE (mean and spread over the seeds) per scenario, preset and α.
"""

from __future__ import annotations

import argparse
import functools

import numpy as np

from baselines import make_expert
from escort_env.scenarios import make_scenario
from escort_env.task.spec import EscortSpec
from escort_env.tools.episode import run_scenario

ALPHAS = (1.0, 0.5, 0.3, 0.15)


class LowPassExpert:
    """The expert with a first-order low-pass on its command (α = 1: the expert itself)."""

    def __init__(self, spec: EscortSpec, num_scenes: int, alpha: float) -> None:
        self.inner = make_expert(spec, num_scenes)
        self.alpha = float(alpha)
        self.command: np.ndarray | None = None

    def __getattr__(self, name: str):
        return getattr(self.inner, name)

    def reset(self, mask: np.ndarray | None = None) -> None:
        self.inner.reset(mask)
        self.command = None

    def act(self, obs) -> np.ndarray:
        tau = self.inner.act(obs)
        self.command = tau if self.command is None else self.alpha * tau + (1.0 - self.alpha) * self.command
        return self.command


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--first-seed", type=int, default=2000)
    args = parser.parse_args()
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    for name in ("spiral", "static_obstacles"):
        for preset in ("realistic", "none"):
            scenario = make_scenario(name).with_overrides([f"disturbances={preset}", "duration=30"])
            for alpha in ALPHAS:
                factory = functools.partial(lambda spec, B, a: LowPassExpert(spec, B, a), a=alpha)
                metrics, _ = run_scenario(scenario, factory, seeds, progress=False)
                rmse = np.array([m["formation_rmse_m"] for m in metrics])
                collisions = sum(m["collisions"] for m in metrics)
                print(
                    f"{name:16s} {preset:9s} alpha={alpha:<5} formation RMSE {rmse.mean():.4f} m "
                    f"(sd {rmse.std():.4f}, {len(seeds)} seeds), collisions {collisions}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
