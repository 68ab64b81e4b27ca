"""The named scenarios of the paper (§5-6) and a seeded random obstacle field, as data.

A ``Scenario`` is a configuration, a route, obstacles, a duration and planner settings.
Where the paper gives no number the choice is written in the scenario's docstring. Any
scenario can be written as a YAML/JSON file with the same schema (``Scenario.from_file``):

    name: my_scene
    duration: 120.0
    config: {formation: {name: cube}, sim: {control_dt: 0.01}}
    route: {kind: goal, goal: [60, 60, 30]}
    start: [5, 5, 30]
    obstacles:
      - {kind: sphere, center: [30, 30, 30], radius: 6}
      - {kind: cylinder, center: [45, 20, 25], radius: 3, height: 60, velocity: [0, 0.2, 0]}
    planner: {method: sapf, max_speed: 1.0}
    reconfig: {enabled: true}
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .config import EscortConfig, from_dict, make_config, parse_override, replace_field, with_overrides
from .core.control.adaptive import Gains
from .core.guidance.guidance import ReconfigParams, Route
from .core.guidance.planner import PlannerParams
from .core.physics.obstacles import Obstacle
from .core.sensing.disturbances import (
    ONBOARD,
    DisturbanceConfig,
    make_disturbances,
)
from .core.sensing.estimation import NavigationParams
from .core.validation import MAX_COORDINATE, MAX_LENGTH, coerce_fields, require_at_most
from .data_files import MAX_BYTES, read_data_file
from .tuned import resolve_autopilot

__all__ = ["Scenario", "RandomField", "SCENARIOS", "make_scenario", "list_scenarios"]


def _numbers(obj: Any, name: str, size: int) -> np.ndarray:
    """The field ``name`` of ``obj`` as ``size`` floats (stored back as a tuple of them), or a
    ``ValueError`` that names it."""
    value = getattr(obj, name)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (size,):
        raise ValueError(f"{type(obj).__name__}.{name} must be {size} numbers [m], got {value!r}")
    object.__setattr__(obj, name, tuple(float(x) for x in arr))
    return arr


@dataclass(frozen=True)
class RandomField:
    """A seeded random obstacle field between start and goal.

    Attributes:
        count: number of spherical obstacles.
        radius_range: (min, max) radius [m].
        box_min, box_max: corners of the region the centres are drawn in [m].
        keep_clear: no obstacle surface within this distance of the start or the goal [m].
    """

    count: int = 8
    radius_range: tuple[float, float] = (2.0, 5.0)
    box_min: tuple[float, float, float] = (15.0, 15.0, 15.0)
    box_max: tuple[float, float, float] = (50.0, 50.0, 45.0)
    keep_clear: float = 12.0

    #: more obstacles than this cannot be meant (and would make every step crawl)
    MAX_COUNT = 1000

    def __post_init__(self) -> None:
        coerce_fields(self)
        if not 0 <= self.count <= self.MAX_COUNT:
            raise ValueError(f"RandomField.count must lie in [0, {self.MAX_COUNT}] obstacles, got {self.count!r}")
        r = _numbers(self, "radius_range", 2)
        if not (np.all(np.isfinite(r)) and 0 < r[0] <= r[1]):
            raise ValueError(
                f"RandomField.radius_range must be (min, max) radii with 0 < min <= max [m], got {self.radius_range!r}"
            )
        box_min, box_max = _numbers(self, "box_min", 3), _numbers(self, "box_max", 3)
        if not np.all(np.isfinite(box_min + box_max)):
            raise ValueError("RandomField.box_min and box_max must be 3 finite numbers each [m]")
        if np.any(box_min > box_max):
            raise ValueError(f"RandomField.box_min must lie below box_max, got {self.box_min!r} and {self.box_max!r}")
        if not (np.isfinite(self.keep_clear) and self.keep_clear >= 0):
            raise ValueError(f"RandomField.keep_clear must be a finite distance >= 0 m, got {self.keep_clear!r}")
        for name in ("box_min", "box_max"):
            require_at_most(self, name, MAX_COORDINATE, "m", "obstacles 100 km from the scene")
        for name in ("radius_range", "keep_clear"):
            require_at_most(self, name, MAX_LENGTH, "m", "wider than the ocean is deep")

    def draw(self, rng: np.random.Generator, start: np.ndarray, goal: np.ndarray) -> tuple[Obstacle, ...]:
        out: list[Obstacle] = []
        lo, hi = np.array(self.box_min), np.array(self.box_max)
        for _ in range(100 * max(self.count, 1)):
            if len(out) == self.count:
                break
            c = rng.uniform(lo, hi)
            r = rng.uniform(*self.radius_range)
            if min(np.linalg.norm(c - start), np.linalg.norm(c - goal)) - r < self.keep_clear:
                continue
            out.append(Obstacle(center=tuple(c), radius=float(r)))
        return tuple(out)


#: what a scenario's name may be: it names files (``escort-env run --out DIR`` writes
#: ``DIR/<name>_*.png``), so no separator, no leading dot, nothing that leaves ``DIR``
SCENARIO_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")


@dataclass(frozen=True)
class Scenario:
    """A scene to run.

    Attributes:
        name, description: for listings.
        config: vehicles, simulator, formation, initial state (``initial.start`` is set from
            ``start``).
        route: goal or spiral.
        start: the HOV's initial hand position [m] (for a spiral: its start point).
        obstacles: fixed obstacles.
        random_field: if set, extra obstacles drawn per seed.
        duration: episode length [s].
        planner, reconfig: waypoint planner and formation scaling.
        autopilot: the HOV's own autopilot gains (``Gains``, or a preset name: ``default``,
            ``paper``); part of the world, so the HOV moves the same whatever drives the escorts.
        disturbances: currents, sensor noise, model mismatch, actuator lag (``DisturbanceConfig``;
            a preset name is accepted: ``none``, ``mild``, ``pool``, ``realistic``, ``harsh``).
        navigation: each vehicle's navigation filter on its noisy sensors
            (``core.estimation.NavigationParams``; it acts only where there is sensor noise).
        disturbance_magnitude: (low, high): at every reset each scene draws a factor m
            uniformly in [low, high] from its own generator, and its episode runs with the
            disturbances scaled by m: the current (all of its field), the sensor noise's σ, the
            model-mismatch spreads (at most 0.95) and the acoustic link's delay and dropout (at
            most 0.95); the thruster lag and what the controllers and navigation filters assume
            stay the preset's. (1, 1), the default: the disturbances as they are. Domain
            randomisation: ``disturbances=harsh`` with ``disturbance_magnitude=[0, 1]`` spans
            calm water to harsh, ``mild`` and ``realistic`` on the way.
    """

    name: str
    description: str = ""
    config: EscortConfig = field(default_factory=EscortConfig)
    route: Route = field(default_factory=Route)
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    obstacles: tuple[Obstacle, ...] = ()
    random_field: RandomField | None = None
    duration: float = 100.0
    planner: PlannerParams = field(default_factory=PlannerParams)
    reconfig: ReconfigParams = field(default_factory=ReconfigParams)
    autopilot: Gains = field(default_factory=Gains)
    disturbances: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    navigation: NavigationParams = field(default_factory=NavigationParams)
    disturbance_magnitude: tuple[float, float] = (1.0, 1.0)

    #: the largest factor ``disturbance_magnitude`` may draw (five times ``harsh`` is already
    #: messages 2.5 s late and a 2 m/s current)
    MAX_MAGNITUDE = 5.0

    def __post_init__(self) -> None:
        coerce_fields(self)
        if not (isinstance(self.name, str) and SCENARIO_NAME.fullmatch(self.name)):
            raise ValueError(
                "Scenario.name must be a plain name (it names the output files): letters, digits, '_', '-' "
                f"and '.', at most 64, not starting with '.' or '-', got {self.name!r}"
            )
        try:
            magnitude = np.asarray(self.disturbance_magnitude, dtype=float)
        except (TypeError, ValueError):
            magnitude = None
        if (
            magnitude is None
            or magnitude.shape != (2,)
            or not np.all(np.isfinite(magnitude))
            or not 0.0 <= magnitude[0] <= magnitude[1] <= self.MAX_MAGNITUDE
        ):
            raise ValueError(
                "Scenario.disturbance_magnitude must be (low, high) factors with "
                f"0 <= low <= high <= {self.MAX_MAGNITUDE:g}, got {self.disturbance_magnitude!r}"
            )
        object.__setattr__(self, "disturbance_magnitude", (float(magnitude[0]), float(magnitude[1])))
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"Scenario.duration must be positive seconds, got {self.duration!r}")
        require_at_most(self, "duration", 1.0e7, "s", "an episode of four months")
        try:
            start = np.asarray(self.start, dtype=float)
        except (TypeError, ValueError):
            start = None
        if start is None or start.shape != (3,) or not np.all(np.abs(start) <= 1.0e5):
            raise ValueError(f"Scenario.start must be 3 finite coordinates within ±1e5 m, got {self.start!r}")
        object.__setattr__(self, "start", tuple(float(x) for x in start))
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        object.__setattr__(self, "disturbances", make_disturbances(self.disturbances))
        object.__setattr__(self, "autopilot", _gains(self.autopilot))

    @property
    def randomises_disturbances(self) -> bool:
        """Whether each episode draws its own disturbance magnitude (``disturbance_magnitude``)."""
        return self.disturbance_magnitude != (1.0, 1.0)

    def with_config(self) -> EscortConfig:
        """The configuration with the HOV's start filled in."""
        return make_config(self.config, initial={"start": tuple(self.start)})

    def obstacles_for(self, seeds: list[int]) -> list[list[Obstacle]]:
        """Per-scene obstacle lists (the random field is drawn from each scene's seed)."""
        if self.random_field is None:
            return [list(self.obstacles)] * len(seeds)
        goal = np.array(self.route.goal)
        start = np.array(self.start)
        return [
            list(self.obstacles) + list(self.random_field.draw(np.random.default_rng([s, 7]), start, goal))
            for s in seeds
        ]

    def replace(self, **changes: Any) -> "Scenario":
        return dataclasses.replace(self, **changes)

    def with_overrides(self, items: Sequence[str] | Mapping[str, Any]) -> "Scenario":
        """Apply ``key=value`` overrides: ``duration=60``, ``planner.max_speed=0.5``,
        ``random_field.count=12``, ``start=[0, 0, 10]``, or configuration keys such as
        ``sim.control_dt=0.005``. Values are parsed as YAML; unknown keys are errors."""
        pairs = dict(items) if isinstance(items, Mapping) else dict(parse_override(i) for i in items)
        scenario, config_items = self, {}
        sections = ("route", "planner", "reconfig", "random_field", "autopilot", "navigation")
        for key, value in pairs.items():
            head, _, rest = key.partition(".")
            if head == "disturbances":
                scenario = scenario.replace(disturbances=_override_disturbances(scenario.disturbances, rest, value))
            elif head == "autopilot" and not rest:
                scenario = scenario.replace(autopilot=value)
            elif head in ("duration", "start", "description", "disturbance_magnitude") and not rest:
                scenario = scenario.replace(**{head: value})
            elif head in sections and rest:
                current = getattr(scenario, head)
                if current is None:
                    current = RandomField() if head == "random_field" else None
                scenario = scenario.replace(**{head: replace_field(current, rest, value, key, head)})
            elif head in {f.name for f in dataclasses.fields(EscortConfig)}:
                config_items[key] = value
            else:
                raise ValueError(
                    f"unknown override {key!r}; expected duration, start, disturbance_magnitude, "
                    f"{', '.join(s + '.*' for s in sections)} "
                    f"or a configuration key (vehicle.*, sim.*, formation.*, initial.*)"
                )
        if config_items:
            scenario = scenario.replace(config=with_overrides(scenario.config, config_items))
        return scenario

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Scenario":
        data = dict(data)
        valid = [f.name for f in dataclasses.fields(cls)]
        unknown = [k for k in data if k not in valid]
        if unknown:
            raise ValueError(f"unknown scenario key {unknown[0]!r}; valid keys: {', '.join(valid)}")
        if "name" not in data:
            raise ValueError("a scenario needs a 'name'")
        if not isinstance(data["name"], str) or not data["name"].strip():
            raise ValueError(f"a scenario's name must be a non-empty string, got {data['name']!r}")
        kwargs: dict[str, Any] = {"name": data["name"]}
        for key, kind in (
            ("config", EscortConfig),
            ("route", Route),
            ("planner", PlannerParams),
            ("reconfig", ReconfigParams),
            ("random_field", RandomField),
            ("navigation", NavigationParams),
        ):
            if data.get(key) is not None:
                kwargs[key] = from_dict(kind, data[key], key)
        kwargs["obstacles"] = tuple(from_dict(Obstacle, o, "obstacles[]") for o in data.get("obstacles", ()))
        if data.get("disturbances") is not None:
            d = data["disturbances"]
            kwargs["disturbances"] = (
                make_disturbances(d) if isinstance(d, str) else from_dict(DisturbanceConfig, d, "disturbances")
            )
        if data.get("autopilot") is not None:
            a = data["autopilot"]
            kwargs["autopilot"] = a if isinstance(a, str) else from_dict(Gains, a, "autopilot")
        for key in ("description", "duration", "start", "disturbance_magnitude"):
            if key in data:
                kwargs[key] = data[key]
        return cls(**kwargs)

    @classmethod
    def from_file(cls, path: str | Path) -> "Scenario":
        """A scenario from a YAML or JSON file (read by ``data_files.read_data_file``: at most
        1 MiB of UTF-8, no YAML aliases, no key twice, nested at most 32 deep)."""
        data = read_data_file(path, "scenario file")
        if not isinstance(data, Mapping):
            raise ValueError(f"scenario file {str(path)!r} must hold a mapping")
        return cls.from_dict(data)


#: the largest scenario file read [bytes]
MAX_SCENARIO_BYTES = MAX_BYTES


def _gains(value: Gains | str) -> Gains:
    """A ``Gains`` or a preset name (``GAIN_PRESETS``, or a tuned preset's HOV gains) as ``Gains``."""
    return resolve_autopilot(value)


def _override_disturbances(d: DisturbanceConfig, path: str, value: Any) -> DisturbanceConfig:
    """``disturbances=realistic`` (a preset) or ``disturbances.noise.position_std=0.2``."""
    if not path:
        return make_disturbances(value)
    head, _, rest = path.partition(".")
    if head in ("actuator_lag", "assumed_lag") and not rest:  # assumed_lag=null: the true lag
        return dataclasses.replace(d, **{head: value})  # DisturbanceConfig checks and converts it
    if head == "onboard" and not rest:  # a graded set of instruments by name
        if value not in ONBOARD:
            raise ValueError(f"unknown onboard sensors {value!r}; expected one of {sorted(ONBOARD)} or onboard.* keys")
        return dataclasses.replace(d, onboard=ONBOARD[value])
    if head in ("current", "noise", "mismatch", "acoustic", "onboard", "fault") and rest:
        return dataclasses.replace(
            d, **{head: replace_field(getattr(d, head), rest, value, f"disturbances.{path}", head)}
        )
    raise ValueError(
        f"unknown scenario key 'disturbances.{path}'; expected a preset name, actuator_lag, "
        "assumed_lag, current.*, noise.*, mismatch.*, acoustic.*, onboard.* or fault.*"
    )


def spiral() -> Scenario:
    """The paper's §5.2: 8 AUVs in a 10 m cube around the HOV on a descending helix, 200 s.

    The paper gives no numbers for the helix; ours: axis (32.5, 32.5) (the middle of the
    65 × 65 m space), radius 15 m, one turn per 100 s, from z = 45 m down at 0.165 m/s (to
    12 m), speed ≈ 0.96 m/s, ramped up over the first 4 s. No obstacles.
    """
    route = Route(
        kind="spiral", center=(32.5, 32.5, 45.0), radius=15.0, angular_rate=2 * np.pi / 100, climb_rate=-0.165
    )
    start = tuple(route.reference(np.zeros(1))[0][0])
    return Scenario(
        "spiral",
        "paper §5.2: cube escort on a descending helix, no obstacles",
        route=route,
        start=start,
        duration=200.0,
    )


def seamount() -> Scenario:
    """The paper's §5.3 single obstacle: a seamount (a sphere of radius 18 m centred on the
    floor at (32.5, 32.5, 0), top at 18 m) across the straight path from (5, 5, 25) to
    (60, 60, 15). Our numbers."""
    return Scenario(
        "seamount",
        "paper §5.3: one large obstacle (seamount) across the path",
        route=Route(kind="goal", goal=(60.0, 60.0, 15.0)),
        start=(5.0, 5.0, 25.0),
        obstacles=(Obstacle(center=(32.5, 32.5, 0.0), radius=18.0),),
        duration=150.0,
    )


def _static_field() -> tuple[Obstacle, ...]:
    return (
        Obstacle(center=(22.0, 18.0, 30.0), radius=5.0),
        Obstacle(center=(20.0, 34.0, 28.0), radius=4.0),
        Obstacle("cylinder", center=(38.0, 30.0, 30.0), radius=3.0, height=60.0),
        Obstacle(center=(45.0, 48.0, 32.0), radius=5.0),
        Obstacle(center=(55.0, 40.0, 26.0), radius=3.5),
    )


def static_obstacles() -> Scenario:
    """The paper's §5.4: several static obstacles (4 spheres and a pillar) between (5, 5, 30)
    and (62, 62, 30), with formation scaling. Our numbers."""
    return Scenario(
        "static_obstacles",
        "paper §5.4: several static obstacles, formation scaling",
        route=Route(kind="goal", goal=(62.0, 62.0, 30.0)),
        start=(5.0, 5.0, 30.0),
        obstacles=_static_field(),
        duration=160.0,
    )


def dynamic_obstacles() -> Scenario:
    """The paper's §5.5: ``static_obstacles`` plus two moving obstacles, obstacle 1 from
    (40, 10, 35) at (0.1, 0.2, 0.2) m/s and obstacle 2 from (55, 40, 40) at
    (cos t, sin t, 0) m/s. The paper gives no radii; ours, 5 m and 7 m, make both reach into the
    formation's path (with 3 m they never come within the planner's influence radius), and the
    goal is (62, 26, 36), so that the route passes between the two."""
    moving = (
        Obstacle(center=(40.0, 10.0, 35.0), radius=5.0, velocity=(0.1, 0.2, 0.2)),
        Obstacle.circling(center=(55.0, 40.0, 40.0), radius=7.0),
    )
    base = static_obstacles()
    return base.replace(
        name="dynamic_obstacles",
        description="paper §5.5: static obstacles plus two moving ones",
        obstacles=base.obstacles + moving,
        route=Route(kind="goal", goal=(62.0, 26.0, 36.0)),
    )


def apf_vs_sapf() -> Scenario:
    """The paper's §5.6 comparison: five static spheres between (5, 5, 20) and (70, 70, 35);
    run it with ``rg-sapf`` and ``rg-apf``. Our numbers (straight-line distance 93 m)."""
    obstacles = (
        Obstacle(center=(18.0, 20.0, 22.0), radius=4.0),
        Obstacle(center=(32.0, 30.0, 26.0), radius=5.0),
        Obstacle(center=(30.0, 48.0, 30.0), radius=4.0),
        Obstacle(center=(50.0, 45.0, 30.0), radius=5.0),
        Obstacle(center=(60.0, 62.0, 34.0), radius=3.0),
    )
    return Scenario(
        "apf_vs_sapf",
        "paper §5.6: five static obstacles, APF against SAPF",
        route=Route(kind="goal", goal=(70.0, 70.0, 35.0)),
        start=(5.0, 5.0, 20.0),
        obstacles=obstacles,
        duration=160.0,
    )


def pool_triangle() -> Scenario:
    """The paper's §6 pool experiment: a leader (the target) and 2 followers in a triangle,
    d12 = d13 = 6 m, d23 = 10 m, from (0, 0, 2) to (25, 0, 2); near-level starts (±0.3 rad), and
    sensor noise at the pool's visual level (the ``pool`` disturbance preset: 0.15 m, 0.1 m/s)."""
    cfg = make_config(formation={"name": "triangle"}, initial={"attitude": "aligned", "attitude_noise": 0.3})
    return Scenario(
        "pool_triangle",
        "paper §6: leader + 2 followers, 6/6/10 m triangle, goal (25, 0, 0), visual noise",
        config=cfg,
        route=Route(kind="goal", goal=(25.0, 0.0, 2.0)),
        start=(0.0, 0.0, 2.0),
        duration=60.0,
        disturbances="pool",
    )


def random_field() -> Scenario:
    """Seeded random fields: 8 spheres of radius 2-5 m in the box (15..50, 15..50, 15..45)
    between (5, 5, 30) and (60, 60, 30), none within 12 m of start or goal. Change the
    density with ``--set random_field.count=N``."""
    return Scenario(
        "random",
        "seeded random obstacle fields (8 spheres by default)",
        route=Route(kind="goal", goal=(60.0, 60.0, 30.0)),
        start=(5.0, 5.0, 30.0),
        random_field=RandomField(),
        duration=150.0,
    )


SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "spiral": spiral,
    "seamount": seamount,
    "static_obstacles": static_obstacles,
    "dynamic_obstacles": dynamic_obstacles,
    "apf_vs_sapf": apf_vs_sapf,
    "pool_triangle": pool_triangle,
    "random": random_field,
}


def make_scenario(name: str) -> Scenario:
    """A named scenario; an unknown name is an error listing the known ones."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; expected one of {', '.join(SCENARIOS)}")
    return SCENARIOS[name]()


def list_scenarios() -> list[tuple[str, str]]:
    """(name, one-line description) of every named scenario."""
    return [(name, make().description) for name, make in SCENARIOS.items()]
