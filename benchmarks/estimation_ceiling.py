"""How much of the expert's formation error under ``realistic`` is its state estimate: the
ceiling that any policy acting on the same observations works under.

Per scenario, three runs of the expert's closed loop, everything else ``realistic`` (current,
mismatch, thruster lag, acoustic delay and loss) and the same seeds:

* **filter**: each vehicle's navigation filter on its noisy readings, as shipped (what the expert
  and a residual policy see);
* **filter + true acceleration**: the same filter told each vehicle's true acceleration (the
  simulator's, over the last period) as its model input, with a process noise of 0.1 m/s². No
  on-board estimator does as well: a vehicle knows its own thrust, not the ±20 % mass error or
  the current that turn it into an acceleration;
* **true state**: no estimation error at all (the readings replaced by the true state after the
  noise is drawn, so every other random draw stays as it was).

Each row gives the formation RMSE (mean over seeds [95 % bootstrap CI]) and its paired difference
to the shipped filter's run [95 % paired bootstrap CI]. The filter is patched in this script
only: the package has no oracle mode.

A second table splits the shipped loop's error. Each edge's error e = ‖p_i − p_j‖ − d (true
positions) is e_est − δ, where e_est = ‖p̂_i − p̂_j‖ − d is the error in the filter's estimates
(what a controller acting on them sees and can drive down) and δ = ‖p̂_i − p̂_j‖ − ‖p_i − p_j‖
is the estimate's own error along the edge (what no controller acting on them can see). Where
the two are uncorrelated, RMS(e)² = RMS(e_est)² + RMS(δ)²; the last column is the RMS(e_est) a
policy on these estimates would need for a formation RMSE ``--target`` (default 30 %) below the
expert's. ``--gains`` runs a gain preset (``auto``: ``tuned-<preset>`` where one is shipped) with
its own HOV autopilot.

The last column is an information floor that holds for any estimator and any controller on these
sensors: each vehicle learns where it is only from its position fixes (σ_p every ``fix_period``),
so even a filter that knew its velocity over ground exactly would after N fixes hold each
coordinate to σ_p/√N, and an edge, the difference of two independent such errors projected on
its direction, to σ_p √(2/N); averaged over the scored window it bounds RMS(δ) from below, and
with it the formation RMSE of every policy that acts on the fixes (module docs: docs/training_notes.md).

    python benchmarks/estimation_ceiling.py                        # 32 held-out seeds, 30 s (about 2 min)
    python benchmarks/estimation_ceiling.py --episodes 8 --seed 2000
    python benchmarks/estimation_ceiling.py --split-only           # the second table alone (40 s)
    python benchmarks/estimation_ceiling.py --split-only --presets harsh varying --gains auto --target 0.2 --seed 41000
"""

from __future__ import annotations

import argparse
import contextlib
import time
from typing import Iterator

import numpy as np

import escort_env.world as world_module
from baselines import make_expert
from escort_env.core.rules.metrics import MetricParams, confidence_interval, paired_difference
from escort_env.core.rules.predicates import edge_deviation
from escort_env.core.sensing.estimation import steady_state_gain
from escort_env.scenarios import Scenario, make_scenario
from escort_env.task.spec import EscortSpec
from escort_env.tools.episode import run_scenario, step_policy
from escort_env.tuned import resolve_autopilot, tuned_presets
from escort_env.world import World

#: σ_a of the filter that is told the true acceleration [m/s²]: what is left to it is how the
#: acceleration changes within a period, far below the shipped 5 m/s², which covers every thrust.
INFORMED_ACCEL_STD = 0.1


def _informed_update(nav, world):
    """``NavigationFilter.update`` with the true acceleration a of the last period as model input:
    the filter's own update, from a state moved so that its constant-velocity prediction lands
    where the input's would (p − aΔt²/2 and v + aΔt predict p + vΔt + aΔt²/2 and v + aΔt)."""
    nav.gain = steady_state_gain(
        nav.dt, world.disturbances.noise.position_std, world.disturbances.noise.velocity_std, INFORMED_ACCEL_STD
    )
    shipped = nav.update
    previous: dict[str, np.ndarray] = {}

    def update(position, velocity):
        v_true = world.sim.hand_velocity
        before = previous.get("v")
        accel = np.zeros_like(v_true) if before is None else (v_true - before) / nav.dt
        previous["v"] = v_true.copy()
        nav.position = nav.position - 0.5 * nav.dt**2 * accel
        nav.velocity = nav.velocity + nav.dt * accel
        return shipped(position, velocity)

    return update


def _true_state_update(nav, world):
    def update(*readings, **kwargs):
        nav.position, nav.velocity = world.sim.hand_position.copy(), world.sim.hand_velocity.copy()
        return nav.position, nav.velocity

    return update


@contextlib.contextmanager
def estimator(kind: str) -> Iterator[None]:
    """Inside the block every world's navigation filter is ``kind``: ``filter`` (as shipped),
    ``informed`` or ``true``."""
    if kind == "filter":
        yield
        return
    make = {"informed": _informed_update, "true": _true_state_update}[kind]
    original = world_module.World._sense

    def sense(self, restart=None):
        nav = self.navigation
        if nav is not None and not getattr(nav, "_ceiling", False):
            nav._ceiling = True
            nav.update = make(nav, self)
        return original(self, restart)

    world_module.World._sense = sense
    try:
        yield
    finally:
        world_module.World._sense = original


def fixes_floor(scenario: Scenario) -> float:
    """The information floor of RMS(δ) [m] (module docstring): σ_p √(2/N(t)) per edge, N(t) the
    fixes a vehicle has had by time t (one at the start), its mean square over the scored window."""
    d = scenario.disturbances
    sigma = d.noise.position_std
    dt = scenario.config.sim.control_dt
    ticks = int(round(scenario.duration / dt))
    time = np.arange(1, ticks + 1) * dt
    scored = time[time >= MetricParams().settle_time]
    every = d.onboard.fix_ticks(dt) * dt
    fixes = np.floor(scored / every + 1e-9) + 1
    return float(sigma * np.sqrt(np.mean(2.0 / fixes)))


def error_split(scenario: Scenario, seeds: list[int], gains: str = "default") -> dict[str, np.ndarray]:
    """The loop's edge errors after the settling window, per seed (S,): ``true`` RMS(e),
    ``estimated`` RMS(e_est), ``estimate`` RMS(δ) [m], and ``correlation`` of e_est and δ (module
    docstring), under the expert with ``gains`` (a tuned preset brings its HOV autopilot)."""
    if gains != "default":
        scenario = scenario.replace(autopilot=resolve_autopilot(gains))
    spec = EscortSpec.make(scenario)
    world, policy = World(scenario, len(seeds)), make_expert(spec, len(seeds), gains=gains)
    world.reset(seed=seeds)
    policy.reset()
    edges, settle = world.formation.edges, MetricParams().settle_time
    e_true, e_est = [], []
    for _ in range(spec.max_cycles):
        step_policy(world, policy)
        if world.sim.state.time[0] >= settle:
            e_true.append(edge_deviation(world.sim.hand_position, world.guide.distance, edges))
            e_est.append(edge_deviation(world.measured[0], world.guide.distance, edges))
    e, seen = np.array(e_true), np.array(e_est)  # (T, S, l)
    delta = seen - e

    def rms(x: np.ndarray) -> np.ndarray:
        return np.sqrt(np.mean(x**2, axis=(0, 2)))

    centred = [x - x.mean(axis=(0, 2), keepdims=True) for x in (seen, delta)]
    correlation = np.mean(centred[0] * centred[1], axis=(0, 2)) / (rms(centred[0]) * rms(centred[1]))
    return {"true": rms(e), "estimated": rms(seen), "estimate": rms(delta), "correlation": correlation}


def print_error_split(
    scenarios: dict[str, Scenario], seeds: list[int], gains: dict[str, str] | None = None, target: float = 0.3
) -> None:
    """The split table; ``gains``: the gain preset of each scenario's row (default: ``default``)."""
    gains = gains or {}
    print(
        "\n| scenario | expert | formation RMSE, true positions [m] | RMS(e_est), the estimates' [m] | RMS(δ), the"
        f" estimate's own [m] | corr(e_est, δ) | RMS(e_est) needed for −{100 * target:.0f} % [m] |"
        " information floor of RMS(δ) [m] |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, world in scenarios.items():
        preset = gains.get(name, "default")
        split = error_split(world, seeds, preset)
        cells = []
        for key in ("true", "estimated", "estimate"):
            mean, low, high = confidence_interval(split[key])
            cells.append(f"{mean:.4f} [{low:.4f}, {high:.4f}]")
        goal, floor = (1.0 - target) * float(np.mean(split["true"])), float(np.mean(split["estimate"]))
        needed = f"{np.sqrt(goal**2 - floor**2):.4f}" if goal > floor else "none reaches it"
        print(
            f"| {name} | `{preset}` | {' | '.join(cells)} | {float(np.mean(split['correlation'])):+.2f} | {needed} |"
            f" {fixes_floor(world):.4f} |",
            flush=True,
        )


KINDS = {"filter": "filter (shipped)", "informed": "filter + true acceleration", "true": "true state"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=["spiral", "static_obstacles"])
    parser.add_argument("--episodes", type=int, default=32)
    parser.add_argument("--seed", type=int, default=1000, help="first seed (default: the held-out 1000..)")
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--presets", "--preset", nargs="+", default=["realistic"], help="disturbance presets")
    parser.add_argument(
        "--gains", default="default", help="the expert's gain preset in the split (auto: tuned-<preset> where shipped)"
    )
    parser.add_argument("--target", type=float, default=0.3, help="the fraction below the expert (split table)")
    parser.add_argument("--split-only", action="store_true", help="only the second table (the error's split)")
    args = parser.parse_args()
    seeds = list(range(args.seed, args.seed + args.episodes))
    print(f"seeds {seeds[0]}..{seeds[-1]}, {args.seconds:g} s, disturbances={' '.join(args.presets)}")
    scenarios, gains = {}, {}
    for preset in args.presets:
        for name in args.scenarios:
            label = name if len(args.presets) == 1 else f"{name} · `{preset}`"
            scenarios[label] = make_scenario(name).with_overrides(
                [f"disturbances={preset}", f"duration={args.seconds}"]
            )
            tuned = f"tuned-{preset}"
            gains[label] = (tuned if tuned in tuned_presets() else "default") if args.gains == "auto" else args.gains
    if args.split_only:
        print_error_split(scenarios, seeds, gains, args.target)
        return
    print("| scenario | state estimate | formation RMSE [m] | against the shipped filter |")
    print("|---|---|---|---|")
    for name, world in scenarios.items():
        rmse: dict[str, list[float]] = {}
        for kind, label in KINDS.items():
            start = time.perf_counter()
            if kind == "informed" and world.navigation.method != "constant_velocity":
                continue  # the informed filter is the constant-velocity one's
            with estimator(kind):
                metrics, _ = run_scenario(world, make_expert, seeds, progress=False)
            rmse[kind] = [m["formation_rmse_m"] for m in metrics]
            mean, low, high = confidence_interval(rmse[kind])
            versus = ""
            if kind != "filter":
                d, dl, dh = paired_difference(rmse[kind], rmse["filter"])
                base = float(np.mean(rmse["filter"]))
                versus = f"{d:+.4f} [{dl:+.4f}, {dh:+.4f}] ({100 * d / base:+.0f} %)"
            print(
                f"| {name} | {label} | {mean:.4f} [{low:.4f}, {high:.4f}] | {versus} |"
                f" <!-- {time.perf_counter() - start:.0f} s -->",
                flush=True,
            )
    print_error_split(scenarios, seeds, gains, args.target)


if __name__ == "__main__":
    main()
