"""Figures of the robust expert's mechanisms (written to docs/figures/ by default).

* ``phi_hat_realistic.png``: ϕ̂ against time under ``realistic`` (spiral), the law as printed
  (``plain`` gains: unbounded, from 0) against the default (projected, from ϕ₀) — the paper's
  Fig. 6d panel, in the conditions where it matters;
* ``kappa_lag.png``: the worst edge error after settling against the weight κ of −Rᵀβ and the
  thruster lag, everything else ``realistic``, 4 seeds per cell (7000.., not a test's);
* ``view_disagreement.png``: the largest disagreement between the escorts' on-board copies of one
  vehicle's position over time, 30 % loss and 0.2 s delay with σ = 0.15 m, with and without the
  navigation filter.

    python benchmarks/robust_figures.py [--out docs/figures] [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from baselines import make_expert  # noqa: E402
from escort_env.core.control.adaptive import GAIN_PRESETS  # noqa: E402
from escort_env.scenarios import make_scenario  # noqa: E402
from escort_env.task.spec import EscortSpec  # noqa: E402
from escort_env.tools.episode import run_policy, run_scenario  # noqa: E402
from escort_env.world import World  # noqa: E402


def phi_hat_figure(out: Path, seconds: float) -> None:
    scenario = make_scenario("spiral").replace(duration=seconds, disturbances="realistic")
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for ax, gains in zip(axes, ("plain", "default")):
        _, arrays = run_scenario(scenario, functools.partial(make_expert, gains=gains), [7000], progress=False)
        t, phi = arrays["time"][:, 0], arrays["phi_hat"][:, 0]  # (T, m, 12)
        for k, name in ((0, "m̂ [kg]"), (3, "D̄₁₁ estimate"), (11, "D̄₃₃/L² estimate")):
            ax.plot(t, phi[:, :, k].max(axis=-1), label=f"{name}, largest escort")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("ϕ̂ entries")
        ax.set_title(
            f"{gains} gains: " + ("eq. 46d as printed, ϕ̂(0) = 0" if gains == "plain" else "projected, ϕ̂(0) = ϕ₀")
        )
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("spiral under realistic (seed 7000): the adaptive estimates")
    fig.tight_layout()
    fig.savefig(out / "phi_hat_realistic.png", dpi=120)
    plt.close(fig)


def kappa_lag_figure(out: Path, seconds: float, seeds: int) -> None:
    kappas, lags = (0.05, 0.1, 0.2, 0.5, 1.0), (0.0, 0.1, 0.2, 0.3)
    worst = np.zeros((len(lags), len(kappas)))
    base = make_scenario("spiral").replace(duration=seconds, disturbances="realistic")
    for i, lag in enumerate(lags):
        scenario = base.with_overrides([f"disturbances.actuator_lag={lag}"])
        for j, kappa in enumerate(kappas):
            # κ given as the effective weight: scheduling on the link delay is off here
            gains = dataclasses.replace(GAIN_PRESETS["default"], cross_weight=kappa, cross_delay=None)
            metrics, _ = run_scenario(
                scenario, functools.partial(make_expert, gains=gains), range(7000, 7000 + seeds), progress=False
            )
            worst[i, j] = max(m["formation_max_error_m"] for m in metrics)
            print(f"lag {lag:.2f} s, κ {kappa:.2f}: worst edge error {worst[i, j]:.3g} m", flush=True)
    fig, ax = plt.subplots(figsize=(6, 3.8))
    im = ax.imshow(np.log10(worst), origin="lower", cmap="viridis", aspect="auto")
    for i in range(len(lags)):
        for j in range(len(kappas)):
            ax.text(j, i, f"{worst[i, j]:.2g}", ha="center", va="center", color="w", fontsize=8)
    ax.set_xticks(range(len(kappas)), [f"{k:g}" for k in kappas])
    ax.set_yticks(range(len(lags)), [f"{x:g}" for x in lags])
    ax.set_xlabel("κ (weight of −Rᵀβ at 10 m edges)")
    ax.set_ylabel("thruster lag [s]")
    fig.colorbar(im, label="log₁₀ worst edge error after 5 s [m]")
    ax.set_title(f"spiral, realistic otherwise, {seeds} seeds × {seconds:g} s")
    fig.tight_layout()
    fig.savefig(out / "kappa_lag.png", dpi=120)
    plt.close(fig)


def disagreement_figure(out: Path, seconds: float) -> None:
    fig, ax = plt.subplots(figsize=(7, 3.4))
    for enabled in (False, True):
        scenario = make_scenario("spiral").with_overrides(
            [
                f"duration={seconds}",
                "disturbances=pool",
                "disturbances.acoustic.delay=0.2",
                "disturbances.acoustic.dropout=0.3",
                f"navigation.enabled={str(enabled).lower()}",
            ]
        )
        world = World(scenario, 1)
        expert = make_expert(EscortSpec.make(scenario), 1)
        world.reset(seed=7000)
        expert.reset()
        R = world.receivers(False)
        steps = int(round(seconds / world.control_dt))
        t, spread = [], []
        for _ in range(steps):
            views = world.expert_input()
            if np.all(views.complete):
                seen = views.input.hand_position.reshape(1, R, -1, 3)
                t.append(float(world.sim.state.time[0]))
                spread.append(float(np.max(np.linalg.norm(seen - seen.mean(axis=1, keepdims=True), axis=-1))))
            run_policy(world, expert, 1)
        ax.plot(t, spread, lw=0.8, label="navigation filter" if enabled else "raw sensors")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("largest copy − mean of copies [m]")
    ax.set_title("escorts' on-board copies of one vehicle: 0.2 s delay, 30 % loss, σ = 0.15 m")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "view_disagreement.png", dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="docs/figures")
    parser.add_argument("--quick", action="store_true", help="short episodes, one seed (a smoke run)")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    seconds = 6.0 if args.quick else 30.0
    phi_hat_figure(out, seconds)
    disagreement_figure(out, seconds)
    kappa_lag_figure(out, seconds if args.quick else 20.0, 1 if args.quick else 4)
    print(f"wrote {out}/phi_hat_realistic.png, view_disagreement.png, kappa_lag.png")


if __name__ == "__main__":
    main()
