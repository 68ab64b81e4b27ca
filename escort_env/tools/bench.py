"""Throughput of the escort core and of its peers (``escort-env bench``, ``make bench``).

For each batch size B it times one control step (10 ms, all physics inside it) of

* ``physics``: ``Sim.step`` of the paper's 9-vehicle cube, timed inside the expert's closed loop
  (the τ̄ a controller sends), and alone under held random torques (a worst case: the
  vehicles pitch to their envelope, where the exact integrator goes substep by substep);
* ``expert``: the closed loop the expert baseline runs — ``Sim.step`` plus guidance (SAPF
  planner, formation scaling), the HOV's autopilot and the RG-SAPF law for every escort
  (``episode.step_policy``), in the ``spiral`` scenario (``escort_env.policy.make_expert``);
* ``vec_env``: the whole ``EscortVecEnv.step`` (physics, guidance, the HOV's autopilot,
  observations, rewards, autoreset) on ``static_obstacles`` with zero actions — what a
  learner waits for, and what the peers' ratios compare;
* ``residual_env``: the whole step of the residual environment (``escort_env.fronts.residual``:
  the expert inside, one control tick per decision) on ``static_obstacles``;

and, at B = 1, one ``EscortParallelEnv.step``. In the same run, when installed (the ``bench``
extra), the peers a user would otherwise pick: PettingZoo MPE2 ``simple_spread`` (one
environment, continuous actions) and VMAS ``navigation`` and ``simple_spread`` on the CPU at the
same B, each a whole environment step. A peer that cannot run is reported as such, with why.
``profile_step`` splits our environment step, and the residual environment's, into their parts
(cProfile, cumulative time; the rest is the fronts' bookkeeping). Rates are control steps per
second (scene-steps/s) and vehicle- or agent-steps/s. Memory comes from a fresh subprocess per B
(its peak RSS); per scene it is the marginal cost, the slope (RSS(B) − RSS(B')) / (B − B') from
the previous batch size B' (at small B the JIT's own memory swamps it). The report names
whether the compiled kernels ran and on how many threads (``escort_env.core.acceleration``). A
benchmark, not a test: the machines are shared and noisy, so compare the ratios measured in
one run.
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

from ..core.acceleration import acceleration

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


def time_per_call(step: Callable[[], object], min_time: float, max_steps: int = 5000) -> tuple[float, int]:
    """Seconds per call of ``step`` (after one warm-up call), and the calls timed."""
    step()
    steps, start = 0, time.perf_counter()
    while True:
        step()
        steps += 1
        elapsed = time.perf_counter() - start
        if elapsed >= min_time or steps >= max_steps:
            return elapsed / steps, steps


def clocked(spent: dict[str, float], name: str, fn: Callable) -> Callable:
    """``fn``, adding the seconds each call takes to ``spent[name]``: a part's share of a step."""

    def call(*args, **kwargs):
        start = time.perf_counter()
        out = fn(*args, **kwargs)
        spent[name] += time.perf_counter() - start
        return out

    return call


def bench_physics(num_scenes: int, min_time: float = 1.0, seed: int = 0) -> dict:
    from ..config import make_config
    from ..core.physics.sim import Sim

    cfg = make_config()
    sim = Sim(num_scenes, cfg.initial_conditions(), cfg.sim, cfg.vehicle)
    sim.reset(seed=seed)
    rng = np.random.default_rng(seed)
    tau = rng.uniform(-1, 1, size=(num_scenes, sim.num_vehicles, 3)) * np.array(cfg.sim.actuator_limits) * 0.1
    seconds, steps = time_per_call(lambda: sim.step(tau), min_time)
    return {
        "seconds_per_step": seconds,
        "steps_timed": steps,
        "vehicles": sim.num_vehicles,
        "integrator": cfg.sim.integrator,
    }


def bench_expert(num_scenes: int, min_time: float = 1.0, seed: int = 0, make_expert: Callable | None = None) -> dict:
    """The expert's closed loop on the ``spiral``; ``make_expert(spec, num_scenes)`` builds the
    policy (default: ``escort_env.policy.make_expert``, the RG-SAPF expert)."""
    from ..policy import make_expert as default_expert
    from ..task.spec import EscortSpec
    from ..world import World
    from .episode import step_policy

    spec = EscortSpec.make("spiral")
    world = World(spec.scenario, num_scenes)
    policy = (make_expert or default_expert)(spec, num_scenes)
    world.reset(seed=seed)
    policy.reset()
    sim = world.sim
    spent = {"physics": 0.0, "act": 0.0}
    # the physics' share of the closed loop (under the expert's own τ̄), and the control law's own
    sim.step, policy.act = clocked(spent, "physics", sim.step), clocked(spent, "act", policy.act)
    step_policy(world, policy)  # warm-up
    spent.update(physics=0.0, act=0.0)
    seconds, steps = time_per_call(lambda: step_policy(world, policy), min_time)
    calls = steps + 1  # time_per_call makes one more (warm-up) call
    return {
        "seconds_per_step": seconds,
        "steps_timed": steps,
        "vehicles": sim.num_vehicles,
        "physics_seconds_per_step": spent["physics"] / calls,
        "act_seconds_per_step": spent["act"] / calls,
    }


def bench_vec_env(num_scenes: int, min_time: float = 1.0, seed: int = 0, scenario: str = "static_obstacles") -> dict:
    from ..fronts.vector import EscortVecEnv

    venv = EscortVecEnv(num_scenes=num_scenes, scenario=scenario, record_metrics=False)
    venv.seed(seed)
    venv.reset()
    # zero actions, as a user's first trial: held random torques would pitch every vehicle to
    # its envelope, where the integrator goes substep by substep (the physics-alone worst case)
    actions = np.zeros((venv.num_envs, 3))
    seconds, steps = time_per_call(lambda: venv.step(actions), min_time)
    return {"seconds_per_step": seconds, "steps_timed": steps, "agents": venv.agents_per_scene, "scenario": scenario}


def residual_env(num_scenes: int):
    """The residual environment at one control tick per decision, on ``static_obstacles``."""
    from ..fronts.residual import ResidualConfig, ResidualVecEnv

    config = ResidualConfig(num_scenes=num_scenes, scenario="static_obstacles", decision_period=1, record_metrics=False)
    return ResidualVecEnv(config)


def bench_residual_env(num_scenes: int, min_time: float = 1.0, seed: int = 0) -> dict:
    """The residual environment's whole step (``residual_env``: B × agents rows)."""
    venv = residual_env(num_scenes)
    venv.seed(seed)
    venv.reset()
    actions = np.zeros((venv.num_envs,) + venv.action_space.shape, dtype=np.float32)
    seconds, steps = time_per_call(lambda: venv.step(actions), min_time)
    return {"seconds_per_step": seconds, "steps_timed": steps, "agents": venv.num_envs // num_scenes}


def profile_step(
    num_scenes: int, steps: int = 20, scenario: str = "static_obstacles", make_env: Callable | None = None
) -> dict[str, float]:
    """Where one ``EscortVecEnv.step`` (or, with ``make_env(num_scenes)``, that environment's
    step, e.g. the residual one with the expert inside) spends its time: seconds per step of
    each part (cumulative cProfile time of the functions that do it), the rest (bookkeeping:
    the fronts, resets, infos) and the whole step. Profiling slows Python calls a little; read
    the shares, not the absolute values."""
    import cProfile
    import pstats

    from ..fronts.vector import EscortVecEnv

    if make_env is None:
        venv = EscortVecEnv(num_scenes=num_scenes, scenario=scenario, record_metrics=False)
    else:
        venv = make_env(num_scenes)
    venv.seed(0)
    venv.reset()
    actions = np.zeros((venv.num_envs,) + venv.action_space.shape, dtype=np.float32)
    venv.step(actions)
    profiler = cProfile.Profile()
    profiler.enable()
    for _ in range(steps):
        venv.step(actions)
    profiler.disable()
    stats = pstats.Stats(profiler).stats
    parts = {
        "physics (Sim.step)": ("core/physics/sim.py", "step"),
        "  of which contacts": ("core/physics/contacts.py", "during_step"),
        "guidance and planner": ("core/guidance/guidance.py", "step"),
        "HOV autopilot": ("core/control/target.py", "act"),
        "sensing and acoustic link": ("world.py", "_sense"),
        "observations": ("task/escort_task.py", "observe"),
        "HOV-in-hull test": ("core/rules/predicates.py", "hov_escorted"),
        "rewards": ("core/rules/reward.py", "agent_rewards"),
        "expert (RG-SAPF act)": ("escort_env/core/control/expert.py", "act"),
        "whole step": ("", "step_wait"),
    }
    out = {}
    for label, (file, name) in parts.items():
        total = sum(v[3] for (f, _, fn), v in stats.items() if f.endswith(file) and fn == name)
        out[label] = total / steps
    if not out["expert (RG-SAPF act)"]:
        del out["expert (RG-SAPF act)"]
    top = [v for k, v in out.items() if not k.startswith(" ") and k != "whole step"]
    out["the rest (fronts, resets, infos)"] = max(out["whole step"] - sum(top), 0.0)
    out["whole step"] = out.pop("whole step")
    return out


def bench_parallel_env(min_time: float = 1.0, seed: int = 0) -> dict:
    from ..core.validation import MAX_EPISODE_STEPS
    from ..fronts.parallel import EscortParallelEnv

    env = EscortParallelEnv(scenario="spiral", max_cycles=MAX_EPISODE_STEPS)  # never truncated while timed
    env.reset(seed=seed)
    actions = {a: np.zeros(3, dtype=np.float32) for a in env.possible_agents}

    def step() -> None:
        if not env.agents:  # an episode ended (the formation broke up): a user's loop resets
            env.reset()
        env.step(actions)

    seconds, steps = time_per_call(step, min_time)
    return {"seconds_per_step": seconds, "steps_timed": steps, "agents": len(env.possible_agents)}


def bench_mpe2(min_time: float = 1.0, seed: int = 0) -> dict:
    """MPE2's simple_spread (``simple_spread_v4``, or ``_v3`` in mpe2 < 1.2), or why it cannot run."""
    module = None
    for name in ("simple_spread_v4", "simple_spread_v3"):
        try:
            module = __import__(f"mpe2.{name}", fromlist=[name])
            break
        except ImportError:
            continue
    if module is None:
        return {"unavailable": "mpe2 is not installed (pip install -e '.[bench]')"}
    env = module.parallel_env(continuous_actions=True, max_cycles=10**9)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = {a: rng.uniform(0, 1, env.action_space(a).shape).astype(np.float32) for a in env.possible_agents}
    seconds, steps = time_per_call(lambda: env.step(actions), min_time)
    return {"seconds_per_step": seconds, "steps_timed": steps, "agents": len(env.possible_agents), "env": name}


def bench_vmas(scenario: str, num_scenes: int, min_time: float = 1.0, seed: int = 0) -> dict:
    try:
        import torch
        import vmas
    except ImportError:
        return {"unavailable": "vmas is not installed (pip install -e '.[bench]')"}
    env = vmas.make_env(scenario=scenario, num_envs=num_scenes, device="cpu", continuous_actions=True, seed=seed)
    env.reset()
    actions = env.get_random_actions()
    with torch.no_grad():
        seconds, steps = time_per_call(lambda: env.step(actions), min_time)
    return {
        "seconds_per_step": seconds,
        "steps_timed": steps,
        "agents": env.n_agents,
        "torch_threads": torch.get_num_threads(),
    }


def peak_memory_mb(num_scenes: int) -> float | None:
    """Peak RSS [MiB] of a fresh process that builds B scenes and steps the expert's closed loop
    (as ``bench_expert``)."""
    code = (
        "import resource, sys\n"
        "from escort_env.tools import bench\n"
        f"r = bench.bench_expert({num_scenes}, min_time=0.0)\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
    )
    try:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, check=True)
        return int(out.stdout.strip().splitlines()[-1]) / 1024.0  # Linux reports KiB
    except (subprocess.SubprocessError, ValueError, IndexError, OSError):
        return None


def _rate(result: dict, num_scenes: int) -> dict:
    """Adds agent-steps/s to a whole-environment result (unless it could not run)."""
    if "unavailable" not in result:
        result["agent_steps_per_s"] = num_scenes * result["agents"] / result["seconds_per_step"]
    return result


def run_bench(
    batch_sizes: Sequence[int] = DEFAULT_SCENES,
    min_time: float = 1.0,
    peers: bool = True,
    memory: bool = True,
    progress: bool = False,
    residual: bool = True,
    profile_scenes: int | None = 1024,
) -> dict:
    """Benchmark every batch size; returns a JSON-ready report (see the module docstring).
    ``residual``: the residual environment's step too."""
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
        expert = bench_expert(B, min_time)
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
            "act_over_physics": expert["act_seconds_per_step"] / ps,
        }
        row["vec_env"] = _rate(bench_vec_env(B, min_time), B)
        if residual:
            row["residual_env"] = _rate(bench_residual_env(B, min_time), B)
        if peers:
            for name in ("navigation", "simple_spread"):
                row[f"vmas_{name}"] = _rate(bench_vmas(name, B, min_time), B)
        if memory:
            mb = peak_memory_mb(B)
            row["peak_rss_mib"] = mb
            # what one more scene costs: the slope from the previous batch size (the process's
            # own footprint — interpreter, numpy, torch, the compiled kernels — cancels out)
            prev = rows[-1] if rows else None
            base = None if prev is None else prev.get("peak_rss_mib")
            marginal = None if mb is None or base is None else 1024.0 * (mb - base) / (B - prev["num_scenes"])
            row["rss_per_scene_kib"] = marginal
        rows.append(row)
        if bar is not None:
            bar.update(1)
    single = {"parallel_env": _rate(bench_parallel_env(min_time), 1)}
    single["mpe2_simple_spread"] = _rate(bench_mpe2(min_time), 1) if peers else {"unavailable": "--no-peers"}
    if bar is not None:
        bar.update(1)
        bar.close()
    profile = residual_profile = None
    if profile_scenes:
        B = min(profile_scenes, max(sizes))
        profile = {"num_scenes": B, "seconds_per_step": profile_step(B)}
        if residual:
            residual_profile = {"num_scenes": B, "seconds_per_step": profile_step(B, make_env=residual_env)}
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
            **acceleration(),
        },
        "results": rows,
        "single_env": single,
        "profile": profile,
        "residual_profile": residual_profile,
    }


def format_report(report: dict) -> str:
    m = report["machine"]
    torch_info = m.get("torch") or {}
    nan = float("nan")

    def rate(r: dict | None) -> float:
        return nan if not r or "unavailable" in r else r["agent_steps_per_s"]

    lines = [
        f"escort_env benchmark — {m['platform']}, numpy {m['numpy']}, {m['cpus']} CPUs, BLAS {m['blas']}"
        + (f", torch {torch_info.get('version')} ({torch_info.get('threads')} threads)" if torch_info else "")
        + (f", compiled kernels {'on' if m.get('compiled_kernels') else 'off'} ({m.get('kernel_threads')} threads)"),
        "one control step (10 ms); rates per second. physics: Sim.step in the expert's closed loop (spiral);",
        "loop/phys: the rest of that loop (the expert, guidance, the HOV's autopilot, sensing) over the physics;",
        "act/phys: the expert's own act() over the physics;",
        "env: the whole EscortVecEnv.step (static_obstacles: observations, rewards, resets); residual: the",
        "residual environment's whole step (expert inside); ratios: our whole env step's agent-steps/s over the peer's",
        f"{'B':>5} {'physics ms':>10} {'veh-steps/s':>12} {'loop/phys':>9} {'act/phys':>8} {'env ms':>8} "
        f"{'env ag-st/s':>12} "
        f"{'resid. ms':>9} {'VMAS nav':>10} {'VMAS spread':>11} {'env÷nav':>7} {'env÷spr':>7} {'resid÷nav':>9} "
        f"{'RSS/scene':>10}",
    ]
    for r in report["results"]:
        e, v = r["expert"], r["vec_env"]
        res = r.get("residual_env")
        nav, spread = rate(r.get("vmas_navigation")), rate(r.get("vmas_simple_spread"))
        ours, resid = rate(v), rate(res)
        lines.append(
            f"{r['num_scenes']:>5} {1e3 * e['physics_seconds_per_step']:>10.3f} "
            f"{e['physics_vehicle_steps_per_s']:>12,.0f} {e['cost_over_physics']:>9.2f} "
            f"{e.get('act_over_physics', nan):>8.2f} "
            f"{1e3 * v['seconds_per_step']:>8.2f} {ours:>12,.0f} "
            f"{1e3 * res['seconds_per_step'] if res else nan:>9.2f} {nav:>10,.0f} {spread:>11,.0f} "
            f"{ours / nav:>7.2f} {ours / spread:>7.2f} {resid / nav:>9.2f} "
            f"{(r.get('rss_per_scene_kib') or nan):>6.1f} KiB"
        )
    first = report["results"][0] if report["results"] else {}
    for key in ("vmas_navigation", "vmas_simple_spread", "residual_env"):
        if key in first and "unavailable" in first[key]:
            lines.append(f"{key}: not measured: {first[key]['unavailable']}")
    s = report["single_env"]
    pe = s["parallel_env"]
    lines.append(
        f"EscortParallelEnv.step (B = 1, {pe['agents']} agents, spiral): {1e6 * pe['seconds_per_step']:.0f} µs, "
        f"{pe['agent_steps_per_s']:,.0f} agent-steps/s"
    )
    mpe = s.get("mpe2_simple_spread") or {"unavailable": "not run"}
    if "unavailable" in mpe:
        lines.append(f"MPE2 simple_spread: not measured: {mpe['unavailable']}")
    else:
        lines.append(
            f"MPE2 {mpe['env']}.step ({mpe['agents']} agents): {1e6 * mpe['seconds_per_step']:.0f} µs, "
            f"{mpe['agent_steps_per_s']:,.0f} agent-steps/s; ours per agent-step: "
            f"{pe['agent_steps_per_s'] / mpe['agent_steps_per_s']:.2f}× MPE2's"
        )
    for key, what in (("profile", "EscortVecEnv.step"), ("residual_profile", "the residual environment's step")):
        prof = report.get(key)
        if prof:
            whole = prof["seconds_per_step"]["whole step"]
            lines.append(f"where {what}'s time goes (B = {prof['num_scenes']}, cProfile, ms per step):")
            for label, sec in prof["seconds_per_step"].items():
                lines.append(f"  {label:<34} {1e3 * sec:8.2f} ms  {100 * sec / whole:5.1f} %")
    return "\n".join(lines)


def main(
    batch_sizes: Sequence[int],
    min_time: float,
    json_path: str | None,
    peers: bool = True,
    memory: bool = True,
    *,
    residual: bool = True,
    rllib_throughput: Callable | None | bool = None,
) -> dict:
    """Run, print and (``json_path``) save the report. ``rllib_throughput``: RLlib's sampling
    rate (``training.rllib``, passed by the CLI), False where its extra is missing, None: no
    engines' table (``bench_engines``)."""
    report = run_bench(batch_sizes, min_time, peers=peers, memory=memory, progress=True, residual=residual)
    print(format_report(report))
    if rllib_throughput is not None:
        from .bench_engines import bench_engines, format_engines

        report["engines"] = bench_engines(rllib_throughput=rllib_throughput or None)
        print(format_engines(report["engines"]))
    if json_path:
        path = Path(json_path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(report, indent=2, allow_nan=False))
        print(f"wrote {json_path}")
    return report
