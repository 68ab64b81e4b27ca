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

    python benchmarks/estimation_ceiling.py                        # 32 held-out seeds, 30 s (about 2 min)
    python benchmarks/estimation_ceiling.py --episodes 8 --seed 2000
"""

from __future__ import annotations

import argparse
import contextlib
import time
from typing import Iterator

import numpy as np

import escort_env.world as world_module
from baselines import make_expert
from escort_env.core.estimation import steady_state_gain
from escort_env.core.metrics import confidence_interval, paired_difference
from escort_env.episode import run_scenario
from escort_env.scenarios import make_scenario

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
    def update(position, velocity):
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


KINDS = {"filter": "filter (shipped)", "informed": "filter + true acceleration", "true": "true state"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=["spiral", "static_obstacles"])
    parser.add_argument("--episodes", type=int, default=32)
    parser.add_argument("--seed", type=int, default=1000, help="first seed (default: the held-out 1000..)")
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--preset", default="realistic")
    args = parser.parse_args()
    seeds = list(range(args.seed, args.seed + args.episodes))
    print(f"seeds {seeds[0]}..{seeds[-1]}, {args.seconds:g} s, disturbances={args.preset}")
    print("| scenario | state estimate | formation RMSE [m] | against the shipped filter |")
    print("|---|---|---|---|")
    for name in args.scenarios:
        world = make_scenario(name).with_overrides([f"disturbances={args.preset}", f"duration={args.seconds}"])
        rmse: dict[str, list[float]] = {}
        for kind, label in KINDS.items():
            start = time.perf_counter()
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


if __name__ == "__main__":
    main()
