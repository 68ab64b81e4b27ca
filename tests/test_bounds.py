"""Every numeric parameter at the edge of what it accepts keeps the finite-state promise.

For each numeric field a scenario or configuration has (the vehicle, the simulation, the route,
the planner, the formation scaling, the HOV's autopilot, the navigation filter, the
disturbances), the test searches the largest and the smallest value the environment accepts
(by constructing it: what is refused is refused with a ``ValueError``), sets the field there
and steps bang-bang actions: observations, rewards, ``state()`` and the numbers in ``infos``
stay finite and inside their spaces (a blow-up may end the episode as ``diverged``). A new
field is covered without being listed, and a bound that is missing shows up as a failure here.
"""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest

import escort_env
from escort_env.config import to_dict
from escort_env.scenarios import RandomField, make_scenario
from tests.adversarial import _check

#: (scenario, overrides every case starts from, the fields it is the case for): obstacles that
#: move with every disturbance on, for all fields; a helix for the route's; a random field's own
BASES = {
    "dynamic_obstacles": ["disturbances=harsh"],
    "spiral": ["disturbances=realistic"],
    "random": [],
}
ONLY = {"spiral": "route.", "random": "random_field."}
SECTIONS = ("config", "route", "planner", "reconfig", "random_field", "autopilot", "navigation", "disturbances")
STEPS = 60
#: magnitudes tried from the top down, then refined between the last refused and first accepted
LARGE = (1e308, 1e100, 1e30, 1e12, 1e7, 1e5, 1e4, 1e3, 100.0, 10.0, 1.0)
SMALL = (0.0, 1e-300, 1e-12, 1e-6, 1e-3, 0.1, 1.0)


def _leaves(data: dict, prefix: str = ""):
    for key, value in data.items():
        if isinstance(value, dict):
            yield from _leaves(value, prefix + key + ".")
        else:
            yield prefix + key, value


def numeric_fields(scenario: str) -> dict[str, np.ndarray]:
    """Every numeric override key of ``scenario`` and its default value."""
    s = make_scenario(scenario)
    out: dict[str, np.ndarray] = {}
    for section in SECTIONS:
        value = getattr(s, section)
        if value is None and section == "random_field":
            value = RandomField()
        if not dataclasses.is_dataclass(value):
            continue
        for key, leaf in _leaves(to_dict(value), "" if section == "config" else section + "."):
            if leaf is None or isinstance(leaf, (str, bool)):
                continue
            try:
                out[key] = np.asarray(leaf, dtype=float)
            except (TypeError, ValueError):
                continue
    for key in ("duration", "start", "disturbance_magnitude"):
        out[key] = np.asarray(getattr(s, key), dtype=float)
    return out


def _text(default: np.ndarray, value: float) -> str:
    """The override text setting a field to ``value``: a list's non-zero entries (all of them if
    none is) take it with their sign, so that a matrix keeps its pattern."""
    if default.ndim == 0:
        return repr(float(value))
    if np.any(default != 0):
        return json.dumps(np.where(default != 0, np.sign(default) * value, 0.0).tolist())
    return json.dumps(np.full(default.shape, value).tolist())


def _accepted(scenario: str, overrides: list[str]) -> bool:
    try:
        escort_env.parallel_env(scenario=scenario, overrides=overrides, max_cycles=STEPS)
    except ValueError as err:
        assert str(err), f"an empty error for {overrides}"
        return False
    return True


def _edge(scenario: str, key: str, default: np.ndarray, grid) -> float | None:
    """The edge of the accepted values along ``grid`` (first accepted), refined geometrically
    towards the last refused one."""
    base = BASES[scenario]
    ok = lambda v: _accepted(scenario, base + [f"{key}={_text(default, v)}"])  # noqa: E731
    previous = None
    for value in grid:
        if ok(value):
            if previous is None or value == 0.0 or previous == 0.0:
                return value
            good, bad = value, previous
            for _ in range(5):  # geometric bisection: within a factor 1.1-2 of the bound
                mid = float(np.sign(good) * np.sqrt(abs(good) * abs(bad)))
                good, bad = (mid, bad) if ok(mid) else (good, mid)
            return good
        previous = value
    return None


def edges(scenario: str, key: str, default: np.ndarray) -> list[float]:
    """The largest positive, the most negative and the smallest non-negative value accepted."""
    out = [
        _edge(scenario, key, default, LARGE),
        _edge(scenario, key, default, [-v for v in LARGE]),
        _edge(scenario, key, default, SMALL),
    ]
    return sorted({v for v in out if v is not None})


CASES = [
    (scenario, key)
    for scenario in BASES
    for key in numeric_fields(scenario)
    if key.startswith(ONLY.get(scenario, ""))
    and not (scenario == "dynamic_obstacles" and key.startswith("random_field."))
]


def _finite_infos(infos: dict) -> str | None:
    for agent, info in infos.items():
        for name, value in info.items():
            if isinstance(value, (bool, str)) or value is None:
                continue
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                continue
            if not np.all(np.isfinite(arr)):
                return f"infos[{agent!r}][{name!r}] = {value!r}"
    return None


@pytest.mark.parametrize("scenario,key", CASES, ids=[f"{s}:{k}" for s, k in CASES])
def test_every_numeric_field_at_its_accepted_edges_keeps_the_state_finite(scenario, key):
    default = numeric_fields(scenario)[key]
    values = edges(scenario, key, default)
    assert values, f"{key} accepts none of the values tried (even its default?)"
    rng = np.random.default_rng(0)
    for value in values:
        overrides = BASES[scenario] + [f"{key}={_text(default, value)}"]
        where = f"scenario={scenario} overrides={overrides}"
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)  # an overflow on the way is a bug too
            env = escort_env.parallel_env(scenario=scenario, overrides=overrides, max_cycles=STEPS)
            obs, infos = env.reset(seed=0)
            _check(env, obs, None, where)
            for _ in range(STEPS):
                obs, rewards, _, _, infos = env.step({a: rng.choice([-1.0, 1.0], 3) for a in env.agents})
                _check(env, obs, rewards, where)
                bad = _finite_infos(infos)
                assert bad is None, f"{bad} under {where}"
                if not env.agents:
                    break
