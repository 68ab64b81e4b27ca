"""Robustness curves: one disturbance at a time, swept, for several policies, each point batched over seeds.

``sweep`` runs, for every axis of ``AXES`` and every value on it, one episode per seed of the
scenario with only that disturbance set (as ``--set`` overrides), for every named policy factory
(``(spec, B) -> policy``, e.g. ``baselines.make_expert`` with some gains), all seeds of a point as
one batch. Each point reports the formation RMSE (mean and a 95 % bootstrap interval over the
seeds), the worst edge error after settling, the escort ratio and
the collisions. ``plot`` draws the grid of curves. ``escort-env robustness`` is the command.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from ..core.rules.metrics import confidence_interval
from ..scenarios import Scenario
from .episode import run_scenario

__all__ = ["AXES", "sweep", "summarize_episodes", "plot", "write_json"]

#: axis → (label with unit, the overrides for a value, the values swept)
AXES: dict[str, tuple[str, Callable[[float], list[str]], tuple[float, ...]]] = {
    "lag": ("thruster lag [s]", lambda x: [f"disturbances.actuator_lag={x}"], (0.0, 0.1, 0.2, 0.4)),
    "delay": ("acoustic delay [s]", lambda x: [f"disturbances.acoustic.delay={x}"], (0.0, 0.2, 0.5, 1.0)),
    "loss": ("message loss", lambda x: [f"disturbances.acoustic.dropout={x}"], (0.0, 0.1, 0.3, 0.5)),
    "noise": (
        "position noise σ [m]",
        lambda x: [f"disturbances.noise.position_std={x}", f"disturbances.noise.velocity_std={2 * x / 3:.4g}"],
        (0.0, 0.15, 0.3, 0.5),
    ),
    "mismatch": (
        "model mismatch (± fraction)",
        lambda x: [f"disturbances.mismatch.{k}={x}" for k in ("mass", "inertia", "damping")],
        (0.0, 0.2, 0.35, 0.5),
    ),
    "current": ("current [m/s]", lambda x: [f"disturbances.current.uniform=[{x}, 0, 0]"], (0.0, 0.15, 0.3, 0.5)),
}


def summarize_episodes(metrics: Sequence[dict]) -> dict:
    """One batch of episodes in a few numbers: formation RMSE mean, 95 % bootstrap interval
    (``core.metrics.confidence_interval``) and largest episode, the worst edge error after
    settling, collision onsets and the episodes that had any, the escort ratio's mean and least.
    A metric that applies to no episode is None."""
    rmse = [m["formation_rmse_m"] for m in metrics]
    worst = [m["formation_max_error_m"] for m in metrics if m["formation_max_error_m"] is not None]
    escort = [m["escort_ratio"] for m in metrics if m["escort_ratio"] is not None]
    collisions = [m["collisions"] for m in metrics]
    mean, low, high = confidence_interval(rmse)
    known = [r for r in rmse if r is not None]
    return {
        "formation_rmse_m": mean if known else None,
        "formation_rmse_ci": [low, high] if known else None,
        "formation_rmse_max_m": max(known) if known else None,
        "formation_max_error_m": float(max(worst)) if worst else None,
        "escort_ratio": float(np.mean(escort)) if escort else None,
        "escort_ratio_min": float(min(escort)) if escort else None,
        "collisions": int(sum(collisions)),
        "episodes_with_collisions": int(sum(c > 0 for c in collisions)),
    }


def sweep(
    scenario: Scenario,
    policies: Mapping[str, Callable],
    seeds: Sequence[int],
    axes: Sequence[str] | None = None,
    values: Mapping[str, Sequence[float]] | None = None,
    progress: bool | None = None,
    policy_overrides: Mapping[str, Sequence[str]] | None = None,
) -> dict:
    """The curves as a JSON-ready dict: ``{"axes": {axis: {"label", "values", "policies": {name:
    [point, ...]}}}}``, a point holding its ``value`` and ``summarize_episodes`` of its seeds.
    ``policy_overrides``: scenario overrides a policy brings with it (a tuned preset's HOV
    autopilot: ``{"tuned-harsh": ["autopilot=tuned-harsh"]}``)."""
    chosen = list(AXES) if axes is None else list(axes)
    unknown = [a for a in chosen if a not in AXES]
    if unknown:
        raise ValueError(f"unknown robustness axis {unknown[0]!r}; expected some of {', '.join(AXES)}")
    out: dict = {"scenario": scenario.name, "seeds": [int(s) for s in seeds], "axes": {}}
    for axis in chosen:
        label, overrides, default_values = AXES[axis]
        xs = tuple((values or {}).get(axis, default_values))
        curves: dict[str, list[dict]] = {name: [] for name in policies}
        for x in xs:
            world = scenario.with_overrides(overrides(x))
            for name, make in policies.items():
                own = (policy_overrides or {}).get(name)
                metrics, _ = run_scenario(
                    world.with_overrides(list(own)) if own else world, make, seeds, progress=progress
                )
                curves[name].append({"value": float(x), **summarize_episodes(metrics)})
        out["axes"][axis] = {"label": label, "values": list(map(float, xs)), "policies": curves}
    return out


def write_json(result: dict, path: str | Path) -> None:
    """Strict JSON (no NaN)."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(result, indent=2, allow_nan=False))


def plot(result: dict, path: str | Path) -> None:
    """A grid of curves, one panel per axis: formation RMSE (log scale) with its interval per policy."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    axes = result["axes"]
    cols = min(3, len(axes))
    rows = int(np.ceil(len(axes) / cols))
    fig, grid = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
    for ax, data in zip(grid.ravel(), axes.values()):
        positive = False
        for name, points in data["policies"].items():
            x = [p["value"] for p in points]
            y = [np.nan if p["formation_rmse_m"] is None else p["formation_rmse_m"] for p in points]
            lo = [np.nan if p["formation_rmse_ci"] is None else p["formation_rmse_ci"][0] for p in points]
            hi = [np.nan if p["formation_rmse_ci"] is None else p["formation_rmse_ci"][1] for p in points]
            positive |= bool(np.any(np.asarray(y) > 0))
            (line,) = ax.plot(x, y, marker="o", label=name)
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2)
            for xi, p in zip(x, points):
                if p["collisions"]:
                    ax.annotate("×", (xi, p["formation_rmse_m"] or 1.0), color="red", ha="center", va="center")
        if positive:  # RMSEs span orders of magnitude between the laws
            ax.set_yscale("log")
        ax.set_xlabel(data["label"])
        ax.set_ylabel("formation RMSE [m]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    for ax in grid.ravel()[len(axes) :]:
        ax.set_visible(False)
    n = len(result["seeds"])
    fig.suptitle(f"{result['scenario']}: one disturbance at a time, {n} seeds per point (95 % CI; × = collisions)")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
