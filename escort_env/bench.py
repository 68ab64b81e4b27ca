"""Throughput of the escort core and of its peers (``escort-env bench``, ``make bench``).

For each batch size B it times one control step (10 ms, all physics inside it) of

* ``physics``: ``Sim.step`` of the paper's 9-vehicle cube, timed inside the expert's closed loop
  (the τ̄ a controller sends), and alone under held random torques (a worst case: the
  vehicles pitch to their envelope, where the exact integrator goes substep by substep);
* ``expert``: the closed loop the expert baseline runs — ``Sim.step`` plus guidance (SAPF
  planner, formation scaling), the HOV's autopilot and the RG-SAPF law for every escort
  (``episode.step_policy``), in the ``spiral`` scenario; the expert is built by the caller's
  ``make_expert`` (the CLI loads ``baselines.make_expert`` by name);
* ``vec_env``: ``EscortVecEnv.step`` (observations, rewards, autoreset) with random actions;

and, at B = 1, one ``EscortParallelEnv.step``. In the same run, when installed (the ``bench``
extra), the peers a user would otherwise pick: PettingZoo MPE2 ``simple_spread_v3`` (one
environment, continuous actions) and VMAS ``navigation`` and ``simple_spread`` on the CPU at the
same B. Rates are control steps per second (scene-steps/s) and vehicle- or agent-steps/s. Peak
memory per scene comes from a fresh subprocess per B (its peak RSS). A benchmark, not a test:
the machines are shared and noisy, so compare the ratios measured in one run.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

Array = np.ndarray

DEFAULT_SCENES = (1, 16, 256, 1024, 4096)


def _blas_info() -> str:
    """The BLAS library numpy uses, with its thread count when threadpoolctl is installed."""
    try:
        from threadpoolctl import threadpool_info

        libs = [
            f"{i['internal_api']} {i.get('version') or ''} ({i['num_threads']} threads)"
            for i in threadpool_info()
            if i.get("user_api") == "blas"
        ]
        if libs:
            return ", ".join(libs)
    except ImportError:
        pass
    try:
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
        return f"{blas.get('name')} {blas.get('version', '')}".strip()
    except (TypeError, KeyError):
        return "unknown"


def _time(step: Callable[[], object], min_time: float, max_steps: int = 5000) -> tuple[float, int]:
    """Seconds per call of ``step`` (after one warm-up call), and the calls timed."""
    step()
    steps, start = 0, time.perf_counter()
    while True:
        step()
        steps += 1
        elapsed = time.perf_counter() - start
        if elapsed >= min_time or steps >= max_steps:
            return elapsed / steps, steps


def bench_physics(num_scenes: int, min_time: float = 1.0, seed: int = 0) -> dict:
    from .config import make_config
    from .core.sim import Sim

    cfg = make_config()
    sim = Sim(num_scenes, cfg.initial_conditions(), cfg.sim, cfg.vehicle)
    sim.reset(seed=seed)
    rng = np.random.default_rng(seed)
    tau = rng.uniform(-1, 1, size=(num_scenes, sim.num_vehicles, 3)) * np.array(cfg.sim.actuator_limits) * 0.1
    seconds, steps = _time(lambda: sim.step(tau), min_time)
    return {
        "seconds_per_step": seconds,
        "steps_timed": steps,
        "vehicles": sim.num_vehicles,
        "integrator": cfg.sim.integrator,
    }


def bench_expert(num_scenes: int, make_expert: Callable, min_time: float = 1.0, seed: int = 0) -> dict:
    """The expert's closed loop on the ``spiral``; ``make_expert(spec, num_scenes)`` builds the
    expert (``baselines.make_expert``: the CLI passes it, the package never imports baselines)."""
    from .episode import step_policy
    from .spec import EscortSpec
    from .world import World

    spec = EscortSpec.make("spiral")
    world = World(spec.scenario, num_scenes)
    policy = make_expert(spec, num_scenes)
    world.reset(seed=seed)
    policy.reset()
    sim = world.sim
    physics = [0.0]
    step = sim.step

    def timed_step(tau):  # the physics' share of the closed loop, under the expert's own τ̄
        start = time.perf_counter()
        out = step(tau)
        physics[0] += time.perf_counter() - start
        return out

    sim.step = timed_step
    step_policy(world, policy)  # warm-up
    physics[0] = 0.0
    seconds, steps = _time(lambda: step_policy(world, policy), min_time)
    physics_share = physics[0] / (steps + 1)  # _time makes one more (warm-up) call
    return {
        "seconds_per_step": seconds,
        "steps_timed": steps,
        "vehicles": sim.num_vehicles,
        "physics_seconds_per_step": physics_share,
    }


def bench_vec_env(num_scenes: int, min_time: float = 1.0, seed: int = 0) -> dict:
    from .vector import EscortVecEnv

    venv = EscortVecEnv(num_scenes=num_scenes, scenario="spiral", record_metrics=False)
    venv.seed(seed)
    venv.reset()
    actions = np.random.default_rng(seed).uniform(-0.1, 0.1, (venv.num_envs, 3))
    seconds, steps = _time(lambda: venv.step(actions), min_time)
    return {"seconds_per_step": seconds, "steps_timed": steps, "agents": venv.agents_per_scene}


def bench_parallel_env(min_time: float = 1.0, seed: int = 0) -> dict:
    from .parallel import EscortParallelEnv

    env = EscortParallelEnv(scenario="spiral", max_cycles=10**9)
    env.reset(seed=seed)
    actions = {a: np.full(3, 0.05, dtype=np.float32) for a in env.possible_agents}
    seconds, steps = _time(lambda: env.step(actions), min_time)
    return {"seconds_per_step": seconds, "steps_timed": steps, "agents": len(env.possible_agents)}


def bench_mpe2(min_time: float = 1.0, seed: int = 0) -> dict | None:
    try:
        from mpe2 import simple_spread_v3
    except ImportError:
        return None
    env = simple_spread_v3.parallel_env(continuous_actions=True, max_cycles=10**9)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = {a: rng.uniform(0, 1, env.action_space(a).shape).astype(np.float32) for a in env.possible_agents}
    seconds, steps = _time(lambda: env.step(actions), min_time)
    return {"seconds_per_step": seconds, "steps_timed": steps, "agents": len(env.possible_agents)}


def bench_vmas(scenario: str, num_scenes: int, min_time: float = 1.0, seed: int = 0) -> dict | None:
    try:
        import torch
        import vmas
    except ImportError:
        return None
    env = vmas.make_env(scenario=scenario, num_envs=num_scenes, device="cpu", continuous_actions=True, seed=seed)
    env.reset()
    actions = env.get_random_actions()
    with torch.no_grad():
        seconds, steps = _time(lambda: env.step(actions), min_time)
    return {
        "seconds_per_step": seconds,
        "steps_timed": steps,
        "agents": env.n_agents,
        "torch_threads": torch.get_num_threads(),
    }


def peak_memory_mb(num_scenes: int) -> float | None:
    """Peak RSS [MiB] of a fresh process that builds B scenes and steps the expert's closed loop
    (the expert loaded by name through the CLI, as ``escort-env bench`` does)."""
    code = (
        "import resource, sys\n"
        "from escort_env import bench, cli\n"
        f"r = bench.bench_expert({num_scenes}, cli.expert, min_time=0.0)\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
    )
    try:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, check=True)
        return int(out.stdout.strip().splitlines()[-1]) / 1024.0  # Linux reports KiB
    except (subprocess.SubprocessError, ValueError, IndexError, OSError):
        return None


def run_bench(
    make_expert: Callable,
    batch_sizes: Sequence[int] = DEFAULT_SCENES,
    min_time: float = 1.0,
    peers: bool = True,
    memory: bool = True,
    progress: bool = False,
) -> dict:
    """Benchmark every batch size; returns a JSON-ready report (see the module docstring).
    ``make_expert(spec, num_scenes)`` builds the expert of the closed loop."""
    sizes = list(batch_sizes)
    bar = None
    if progress:
        try:
            from tqdm import tqdm

            bar = tqdm(total=len(sizes) + 1, desc="bench", unit="B")
        except ImportError:
            pass
    rows = []
    for B in sizes:
        row: dict = {"num_scenes": B}
        phys = bench_physics(B, min_time)
        expert = bench_expert(B, make_expert, min_time)
        vec = bench_vec_env(B, min_time)
        n = phys["vehicles"]
        row["physics"] = {
            **phys,
            "scene_steps_per_s": B / phys["seconds_per_step"],
            "vehicle_steps_per_s": B * n / phys["seconds_per_step"],
        }
        ps = expert["physics_seconds_per_step"]
        row["expert"] = {
            **expert,
            "scene_steps_per_s": B / expert["seconds_per_step"],
            "vehicle_steps_per_s": B * n / expert["seconds_per_step"],
            "physics_vehicle_steps_per_s": B * n / ps,
            "cost_over_physics": expert["seconds_per_step"] / ps - 1.0,
        }
        row["vec_env"] = {**vec, "agent_steps_per_s": B * vec["agents"] / vec["seconds_per_step"]}
        if peers:
            for name in ("navigation", "simple_spread"):
                v = bench_vmas(name, B, min_time)
                if v is not None:
                    v["agent_steps_per_s"] = B * v["agents"] / v["seconds_per_step"]
                row[f"vmas_{name}"] = v
        if memory:
            mb = peak_memory_mb(B)
            row["peak_rss_mib"] = mb
            row["rss_per_scene_kib"] = None if mb is None else 1024.0 * mb / B
        rows.append(row)
        if bar is not None:
            bar.update(1)
    single = {"parallel_env": bench_parallel_env(min_time)}
    single["parallel_env"]["agent_steps_per_s"] = (
        single["parallel_env"]["agents"] / single["parallel_env"]["seconds_per_step"]
    )
    mpe = bench_mpe2(min_time) if peers else None
    if mpe is not None:
        mpe["agent_steps_per_s"] = mpe["agents"] / mpe["seconds_per_step"]
    single["mpe2_simple_spread"] = mpe
    if bar is not None:
        bar.update(1)
        bar.close()
    try:
        import torch

        torch_info = {"version": torch.__version__, "threads": torch.get_num_threads()}
    except ImportError:
        torch_info = None
    return {
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "cpus": os.cpu_count(),
            "blas": _blas_info(),
            "torch": torch_info,
        },
        "results": rows,
        "single_env": single,
    }


def format_report(report: dict) -> str:
    m = report["machine"]
    torch_info = m.get("torch") or {}
    lines = [
        f"escort_env benchmark — {m['platform']}, numpy {m['numpy']}, {m['cpus']} CPUs, BLAS {m['blas']}"
        + (f", torch {torch_info.get('version')} ({torch_info.get('threads')} threads)" if torch_info else ""),
        "one control step (10 ms) with all its physics; rates per second",
        "physics: Sim.step in the expert's closed loop (spiral); random τ̄: held random torques, pitch at its envelope",
        f"{'B':>5} {'physics ms':>10} {'veh-steps/s':>12} {'random τ̄':>11} {'loop ms':>9} {'(loop-phys)/phys':>16} "
        f"{'vec_env ms':>10} {'VMAS nav':>10} {'VMAS spread':>11} {'÷nav':>5} {'÷spread':>7} {'RSS/scene':>10}",
    ]
    for r in report["results"]:
        p, e, v = r["physics"], r["expert"], r["vec_env"]
        nav, spread = r.get("vmas_navigation"), r.get("vmas_simple_spread")
        nav_rate = nav["agent_steps_per_s"] if nav else None
        ours = e["physics_vehicle_steps_per_s"]
        spread_rate = spread["agent_steps_per_s"] if spread else None
        nan = float("nan")
        lines.append(
            f"{r['num_scenes']:>5} {1e3 * e['physics_seconds_per_step']:>10.3f} {ours:>12,.0f} "
            f"{p['vehicle_steps_per_s']:>11,.0f} "
            f"{1e3 * e['seconds_per_step']:>9.3f} {e['cost_over_physics']:>16.2f} {1e3 * v['seconds_per_step']:>10.3f} "
            f"{nav_rate if nav_rate else nan:>10,.0f} {spread_rate if spread_rate else nan:>11,.0f} "
            f"{ours / nav_rate if nav_rate else nan:>5.1f} {ours / spread_rate if spread_rate else nan:>7.1f} "
            f"{(r.get('rss_per_scene_kib') or nan):>6.0f} KiB"
        )
    s = report["single_env"]
    pe = s["parallel_env"]
    lines.append(
        f"EscortParallelEnv.step (B = 1, {pe['agents']} agents): {1e6 * pe['seconds_per_step']:.0f} µs, "
        f"{pe['agent_steps_per_s']:,.0f} agent-steps/s"
    )
    mpe = s.get("mpe2_simple_spread")
    if mpe:
        best = max(r["expert"]["physics_vehicle_steps_per_s"] for r in report["results"])
        lines.append(
            f"MPE2 simple_spread_v3.step ({mpe['agents']} agents): {1e6 * mpe['seconds_per_step']:.0f} µs, "
            f"{mpe['agent_steps_per_s']:,.0f} agent-steps/s; ours (best B) per vehicle-step: "
            f"{best / mpe['agent_steps_per_s']:.0f}× faster"
        )
    return "\n".join(lines)


def main(
    batch_sizes: Sequence[int],
    min_time: float,
    json_path: str | None,
    peers: bool = True,
    memory: bool = True,
    *,
    make_expert: Callable,
) -> dict:
    report = run_bench(make_expert, batch_sizes, min_time, peers=peers, memory=memory, progress=True)
    print(format_report(report))
    if json_path:
        path = Path(json_path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(report, indent=2))
        print(f"wrote {json_path}")
    return report
