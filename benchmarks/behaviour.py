"""Behaviour snapshot: episode metrics of the expert on every front, to hold a refactor to "unchanged".

    python benchmarks/behaviour.py --record benchmarks/results/behaviour_before.json
    python benchmarks/behaviour.py --compare benchmarks/results/behaviour_before.json

It records

* ``escort-env run`` on every named scenario, seeds 0 and 1 (one batch), nominal and with
  ``--set disturbances=realistic``; the spiral with ``--full-law``, with ``--gains paper`` and
  ``apf_vs_sapf`` with ``--policy rg-apf``;
* the expert acting through ``EscortParallelEnv`` (seeds 0, 1), ``EscortVecEnv`` and the
  residual ``VecEnv`` with a zero residual (2 scenes, seed 0), on ``spiral`` and
  ``static_obstacles``, nominal and ``realistic``, over 30 s episodes: every episode metric and
  every agent's summed reward.

``--compare`` re-runs everything and reports each number that moved by more than 1e-9
(relative to max(1, |value|)); ``wall_time_s`` is never compared. Exit status 1 if anything
moved.

Some closed loops amplify rounding: the paper's gains at 10 ms (outside their stability
region) and the 200 s spiral behind noise and the acoustic link move when only the order of a
floating-point sum changes. For them "unchanged" can only mean "within the spread that
rounding alone gives":

    python benchmarks/behaviour.py --record-band benchmarks/results/behaviour_band.json
    python benchmarks/behaviour.py --compare benchmarks/results/behaviour_before.json \
        --band benchmarks/results/behaviour_band.json

``--record-band`` re-records the numpy reference (``ESCORT_ENV_COMPILED=0``) in subprocesses
whose arithmetic is rounded differently, as on other machines: OpenBLAS's Haswell and Sandy
Bridge kernels instead of this CPU's, numpy without its AVX-512 loops, and numpy's baseline
loops alone (no AVX2, no FMA). A number
then passes ``--compare --band`` when it is within 1e-9 or within three times the largest
distance of those re-recordings from the snapshot; the report says which.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

SCENARIOS = ("spiral", "seamount", "static_obstacles", "dynamic_obstacles", "apf_vs_sapf", "pool_triangle", "random")
CONDITIONS = {"nominal": (), "realistic": ("disturbances=realistic",)}
FRONT_SCENARIOS = ("spiral", "static_obstacles")
FRONT_CYCLES = 3000
TOLERANCE = 1e-9


# ---------------------------------------------------------------------------- the CLI
def cli_case(name: str, args: list[str]) -> tuple[str, list[dict]]:
    from escort_env.tools.cli import main

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "out.json"
        with contextlib.redirect_stdout(io.StringIO()):
            rc = main(["run", *args, "--episodes", "2", "--quiet", "--json", str(path)])
        if rc != 0:
            raise RuntimeError(f"escort-env run {' '.join(args)} failed with {rc}")
        return name, json.loads(path.read_text())["episodes"]


def cli_cases() -> dict[str, list[str]]:
    cases = {}
    for scenario in SCENARIOS:
        for cond, overrides in CONDITIONS.items():
            extra = ["--set", *overrides] if overrides else []
            cases[f"run/{scenario}/{cond}"] = ["--scenario", scenario, *extra]
    cases["run/spiral/full_law"] = ["--scenario", "spiral", "--full-law"]
    cases["run/spiral/paper_gains"] = ["--scenario", "spiral", "--gains", "paper", "--set", "duration=20"]
    cases["run/apf_vs_sapf/rg_apf"] = ["--scenario", "apf_vs_sapf", "--policy", "rg-apf"]
    return cases


# ---------------------------------------------------------------------------- the fronts
def _expert_for(env_like, num_scenes: int):
    """The expert for a front, wrapped for its acoustic link (``baselines.make_expert``)."""
    from baselines import make_expert

    return make_expert(env_like.task_spec, num_scenes)


def parallel_case(scenario: str, overrides: tuple[str, ...], seed: int) -> dict:
    from escort_env import escort_v0

    env = escort_v0.parallel_env(scenario=scenario, overrides=list(overrides), max_cycles=FRONT_CYCLES)
    expert = _expert_for(env, 1)
    limits = np.array(env.config.sim.actuator_limits)
    env.reset(seed=seed)
    expert.reset()
    returns = {a: 0.0 for a in env.possible_agents}
    infos = {}
    while env.agents:
        tau = np.clip(expert.act(env.expert_input())[0] / limits, -1.0, 1.0)
        _, rewards, _, _, infos = env.step({a: tau[i] for i, a in enumerate(env.agents)})
        for a, r in rewards.items():
            returns[a] += r
    return {"metrics": infos["escort_0"]["episode_metrics"], "returns": list(returns.values())}


def _world_of(venv):
    return venv.task.world


def vec_case(scenario: str, overrides: tuple[str, ...]) -> list[dict]:
    import escort_env

    venv = escort_env.vector_env(num_scenes=2, scenario=scenario, overrides=list(overrides), max_cycles=FRONT_CYCLES)
    expert = _expert_for(venv, 2)
    limits = np.array(venv.task.limits)
    venv.seed(0)
    venv.reset()
    expert.reset()
    A = venv.agents_per_scene
    returns = np.zeros((2, A))
    out: list[dict | None] = [None, None]
    while any(o is None for o in out):
        tau = np.clip(expert.act(_world_of(venv).expert_input(expert.hov_is_agent)) / limits, -1.0, 1.0)
        _, rewards, dones, infos = venv.step(tau.reshape(-1, 3))
        live = np.array([o is None for o in out])
        returns[live] += rewards.reshape(2, A)[live]
        done = dones.reshape(2, A)[:, 0]
        for b in np.flatnonzero(done & live):
            out[b] = {"metrics": infos[b * A]["episode_metrics"], "returns": returns[b].tolist()}
        if np.any(done):
            expert.reset(done)
    return out


def residual_case(scenario: str, overrides: tuple[str, ...]) -> list[dict]:
    from escort_env.fronts.residual import ResidualConfig, ResidualVecEnv

    period = 5
    venv = ResidualVecEnv(
        ResidualConfig(
            num_scenes=2, scenario=scenario, overrides=overrides, decision_period=period, max_cycles=FRONT_CYCLES
        )
    )
    venv.seed(0)
    venv.reset()
    A = venv.agents_per_scene
    returns = np.zeros((2, A))
    out: list[dict | None] = [None, None]
    while any(o is None for o in out):
        _, rewards, dones, infos = venv.step(np.zeros((venv.num_envs, 3)))
        live = np.array([o is None for o in out])
        returns[live] += rewards.reshape(2, A)[live]
        done = dones.reshape(2, A)[:, 0]
        for b in np.flatnonzero(done & live):
            out[b] = {"metrics": infos[b * A]["episode_metrics"], "returns": returns[b].tolist()}
    return out


def front_case(kind: str, scenario: str, cond: str) -> tuple[str, object]:
    overrides = CONDITIONS[cond]
    if kind == "parallel":
        value: object = [parallel_case(scenario, overrides, seed) for seed in (0, 1)]
    elif kind == "vec":
        value = vec_case(scenario, overrides)
    else:
        value = residual_case(scenario, overrides)
    return f"{kind}/{scenario}/{cond}", value


# ---------------------------------------------------------------------------- record / compare
def snapshot(workers: int) -> dict:
    jobs = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for name, args in cli_cases().items():
            jobs.append(pool.submit(cli_case, name, args))
        for kind in ("parallel", "vec", "residual"):
            for scenario in FRONT_SCENARIOS:
                for cond in CONDITIONS:
                    jobs.append(pool.submit(front_case, kind, scenario, cond))
        return dict(sorted(job.result() for job in jobs))


def differences(before: object, after: object, path: str = "") -> list[str]:
    """Every leaf that moved by more than ``TOLERANCE`` (relative to max(1, |value|))."""
    if isinstance(before, dict) and isinstance(after, dict):
        out = [f"{path}/{k}: missing after" for k in before if k not in after]
        for k in before:
            if k in after and k != "wall_time_s":
                out += differences(before[k], after[k], f"{path}/{k}")
        return out
    if isinstance(before, list) and isinstance(after, list):
        if len(before) != len(after):
            return [f"{path}: {len(before)} items before, {len(after)} after"]
        return [d for k, (x, y) in enumerate(zip(before, after)) for d in differences(x, y, f"{path}[{k}]")]
    if isinstance(before, (int, float)) and isinstance(after, (int, float)) and not isinstance(before, bool):
        if math.isclose(before, after, rel_tol=0.0, abs_tol=TOLERANCE * max(1.0, abs(before))):
            return []
        return [f"{path}: {before!r} -> {after!r}"]
    return [] if before == after else [f"{path}: {before!r} -> {after!r}"]


def rounding_variants() -> dict[str, dict[str, str]]:
    """Environments that round the reference's arithmetic differently (module docstring)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    on = [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]
    wide = [f for f in on if f.startswith("AVX512") or f == "X86_V4"]
    variants = {
        "openblas-haswell": {"OPENBLAS_CORETYPE": "Haswell"},
        "openblas-sandybridge": {"OPENBLAS_CORETYPE": "Sandybridge"},
    }
    if wide:
        variants["numpy-without-avx512"] = {"NPY_DISABLE_CPU_FEATURES": " ".join(wide)}
    if "X86_V3" in on:  # numpy's baseline loops only: no AVX2, no FMA
        variants["numpy-baseline"] = {"NPY_DISABLE_CPU_FEATURES": " ".join(wide + ["X86_V3"])}
    return variants


def record_band(path: Path, workers: int) -> None:
    """Re-record the numpy reference under every ``rounding_variants`` environment (those the file
    at ``path`` holds already are kept: delete it to record afresh)."""
    out = json.loads(path.read_text()) if path.exists() else {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, extra in rounding_variants().items():
            if name in out and out[name]["environment"] == extra:
                continue
            target = Path(tmp) / f"{name}.json"
            env = {**os.environ, **extra, "ESCORT_ENV_COMPILED": "0"}
            cmd = [sys.executable, __file__, "--record", str(target), "--workers", str(workers)]
            subprocess.run(cmd, env=env, check=True)
            out[name] = {"environment": extra, "snapshot": json.loads(target.read_text())}
            print(f"recorded the reference with {extra}")
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(out, indent=1))


def _leaf(tree: dict, path: str) -> object:
    """The number at a ``differences`` path, e.g. ``/run/spiral/realistic[0]/control_energy``
    (case names are kind/scenario/condition)."""
    parts = path.strip("/").split("/")
    first, *indices = parts[2].split("[")
    node = tree["/".join(parts[:2] + [first])]
    for part in [f"[{'['.join(indices)}"] * bool(indices) + parts[3:]:
        name, *idx = part.split("[")
        node = node[name] if name else node
        for index in idx:
            node = node[int(index.rstrip("]"))]
    return node


def spread(before: dict, band: dict, leaf: str) -> float:
    """The largest distance of the band's re-recordings from ``before`` at one number."""
    reference = _leaf(before, leaf)
    return max(abs(_leaf(v["snapshot"], leaf) - reference) for v in band.values())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--record", help="write the snapshot here")
    group.add_argument("--compare", help="compare against this snapshot")
    group.add_argument("--record-band", help="write the reference's rounding spread here (module docstring)")
    parser.add_argument("--band", help="with --compare: the rounding spread (--record-band) to allow")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    if args.record_band:
        record_band(Path(args.record_band), args.workers)
        return 0
    now = snapshot(args.workers)
    if args.record:
        Path(args.record).parent.mkdir(parents=True, exist_ok=True)
        Path(args.record).write_text(json.dumps(now, indent=1))
        print(f"wrote {len(now)} cases to {args.record}")
        return 0
    before = json.loads(Path(args.compare).read_text())
    moved = differences(before, now)
    band = json.loads(Path(args.band).read_text()) if args.band else None
    within = []
    if band is not None:
        rest = []
        for m in moved:
            leaf = m.split(":")[0]
            try:
                allowed = 3.0 * spread(before, band, leaf)
                change = abs(_leaf(now, leaf) - _leaf(before, leaf))
            except (KeyError, IndexError, TypeError, ValueError):
                rest.append(m)
                continue
            (within if change <= allowed + TOLERANCE * max(1.0, abs(_leaf(before, leaf))) else rest).append(
                f"{m}  (rounding alone moves it by up to {allowed / 3:.3g})"
            )
        moved = rest

    def cases_of(lines: list[str]) -> str:
        return ", ".join(sorted({"/".join(m.split("/")[1:4]).split("[")[0] for m in lines}))

    for m in within:
        print("within the rounding band:", m)
    for m in moved:
        print("moved:", m)
    print(
        f"{len(now)} cases, {len(moved)} numbers moved by more than {TOLERANCE:g}"
        + (f" in {cases_of(moved)}" if moved else "")
        + (f"; {len(within)} more within the reference's rounding band, in {cases_of(within)}" if within else "")
    )
    return 1 if moved else 0


if __name__ == "__main__":
    sys.exit(main())
