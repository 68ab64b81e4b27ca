"""``History``: what a run records of a ``World`` at every control step, and its episode metrics.

The records are what the metrics (``core.metrics``) and the figures (``render``) are computed
from; ``run_scenario`` and the environments' episode metrics use this one path.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.rules.metrics import MetricParams, episode_metrics
from ..world import World

Array = np.ndarray

__all__ = ["History"]


@dataclass(eq=False)
class History:
    """Per-step records, each a list over steps of (B, ...) arrays.

    ``phi_hat`` holds the policy's ϕ̂ (B, m, 12) when the recorder was given a policy that has one
    (the experts do).
    """

    time: list = field(default_factory=list)
    hand_position: list = field(default_factory=list)
    center: list = field(default_factory=list)
    waypoint: list = field(default_factory=list)
    distance: list = field(default_factory=list)
    applied_input: list = field(default_factory=list)
    obstacle_clearance: list = field(default_factory=list)
    contact: list = field(default_factory=list)
    scale: list = field(default_factory=list)
    phi_hat: list = field(default_factory=list)

    def record(self, world: World, policy: object | None = None) -> None:
        """Append the world's current state (and the policy's ϕ̂, if it has one)."""
        s = world.sim.state
        self.time.append(s.time.copy())
        self.hand_position.append(world.sim.hand_position)
        self.center.append(s.center)
        self.waypoint.append(world.guide.waypoint)
        self.distance.append(world.guide.distance)
        self.applied_input.append(s.applied_input)
        self.obstacle_clearance.append(s.obstacle_clearance.min(axis=-1))
        self.contact.append((s.obstacle_contact | s.vehicle_contact).any(axis=-1))
        self.scale.append(world.guide.scale)
        if policy is not None and hasattr(policy, "phi_hat"):
            self.phi_hat.append(np.array(policy.phi_hat, copy=True))

    def __len__(self) -> int:
        return len(self.time)

    def arrays(self) -> dict[str, Array]:
        """Stacked (T, B, ...) arrays of every record that holds anything."""
        return {k: _stack(v) for k, v in self.__dict__.items() if v}

    def scene(self, b: int, start: int = 0) -> "History":
        """Scene b's records from step ``start`` on, as a one-scene history."""
        return History(**{k: [step[b : b + 1] for step in v[start:]] for k, v in self.__dict__.items() if v})

    def drop_before(self, first: int) -> None:
        """Forget the first ``first`` steps (what no unfinished episode needs any more)."""
        for values in self.__dict__.values():
            del values[:first]

    def metrics(
        self,
        world: World,
        wall_time: float = 0.0,
        params: MetricParams | None = None,
        num_scenes: int | None = None,
        arrays: dict[str, Array] | None = None,
    ) -> list[dict]:
        """Episode metrics (the keys of ``core.metrics.METRIC_KEYS``, docs/equations.md §7) of every
        scene recorded, from ``world``'s formation, route and obstacles; ``num_scenes``: how many
        scenes the records hold (default: the world's); ``arrays``: ``self.arrays()`` if the
        caller has them already."""
        a = self.arrays() if arrays is None else arrays
        route = world.scenario.route
        count = world.num_scenes if num_scenes is None else int(num_scenes)
        goal = np.broadcast_to(np.array(route.goal), (count, 3)) if route.has_goal else None
        return episode_metrics(
            a["time"],
            a["hand_position"],
            a["center"],
            a["waypoint"],
            a["distance"],
            world.formation.edges,
            a["applied_input"],
            a["obstacle_clearance"],
            a["contact"],
            world.control_dt,
            world.sim.obstacles.num_slots > 0,
            goal,
            route.goal_tolerance,
            wall_time,
            params,
        )


def _stack(steps: list[Array]) -> Array:
    """``np.stack(steps)`` for a list of equal-shaped arrays: one concatenation and a reshape,
    about 3x faster on the 10⁴ steps of a long episode (stack expands every step first)."""
    first = np.asarray(steps[0])
    if first.ndim == 0:
        return np.stack(steps)
    return np.concatenate(steps).reshape((len(steps),) + first.shape)
