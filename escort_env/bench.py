"""Throughput of the simulation core (``escort-env bench``, ``make bench``).

Measures control steps per second and vehicle-steps per second (one vehicle advanced by one
control period, all physics substeps included) of ``Sim.step`` at several batch sizes, on
the default scene (the paper's 9-vehicle cube) with random inputs. A benchmark, not a test:
numbers depend on the machine and its load; compare ratios measured in one run.
"""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from .config import EscortConfig, make_config
from .core.sim import Sim


def _blas_info() -> str:
    """The BLAS library numpy uses, with its thread count when threadpoolctl is installed."""
    try:
        from threadpoolctl import threadpool_info

        libs = [f"{i['internal_api']} {i.get('version') or ''} ({i['num_threads']} threads)" for i in threadpool_info() if i.get("user_api") == "blas"]
        if libs:
            return ", ".join(libs)
    except ImportError:
        pass
    try:
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
        return f"{blas.get('name')} {blas.get('version', '')}".strip()
    except (TypeError, KeyError):
        return "unknown"


def bench_sim(num_scenes: int, config: EscortConfig | None = None, min_time: float = 1.0, max_steps: int = 2000, seed: int = 0) -> dict:
    """Time ``Sim.step`` at one batch size; returns rates and the settings used."""
    cfg = config or make_config()
    sim = Sim(num_scenes, cfg.initial_conditions(), cfg.sim, cfg.vehicle)
    sim.reset(seed=seed)
    rng = np.random.default_rng(seed)
    limits = np.array(cfg.sim.actuator_limits)
    tau = rng.uniform(-1, 1, size=(num_scenes, sim.num_vehicles, 3)) * limits * 0.1
    sim.step(tau)  # warm-up
    steps = 0
    start = time.perf_counter()
    while True:
        sim.step(tau)
        steps += 1
        elapsed = time.perf_counter() - start
        if elapsed >= min_time or steps >= max_steps:
            break
    control_rate = steps * num_scenes / elapsed
    return {
        "num_scenes": num_scenes,
        "num_vehicles": sim.num_vehicles,
        "substeps": cfg.sim.substeps,
        "integrator": cfg.sim.integrator,
        "steps_timed": steps,
        "seconds": elapsed,
        "step_latency_ms": 1e3 * elapsed / steps,
        "scene_steps_per_s": control_rate,
        "vehicle_steps_per_s": control_rate * sim.num_vehicles,
    }


def run_bench(batch_sizes: Sequence[int] = (1, 64, 1024), min_time: float = 1.0, config: EscortConfig | None = None) -> dict:
    """Benchmark every batch size; returns a JSON-ready report."""
    results = [bench_sim(b, config, min_time=min_time) for b in batch_sizes]
    return {
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "cpus": os.cpu_count(),
            "blas": _blas_info(),
        },
        "results": results,
    }


def format_report(report: dict) -> str:
    lines = [
        f"escort_env core benchmark — {report['machine']['platform']}, numpy {report['machine']['numpy']}, "
        f"{report['machine']['cpus']} CPUs, BLAS {report['machine']['blas']}",
        f"{'B':>6} {'n':>3} {'substeps':>8} {'step [ms]':>10} {'scene-steps/s':>14} {'vehicle-steps/s':>16}",
    ]
    for r in report["results"]:
        lines.append(
            f"{r['num_scenes']:>6} {r['num_vehicles']:>3} {r['substeps']:>8} {r['step_latency_ms']:>10.3f} "
            f"{r['scene_steps_per_s']:>14,.0f} {r['vehicle_steps_per_s']:>16,.0f}"
        )
    return "\n".join(lines)


def main(batch_sizes: Sequence[int], min_time: float, json_path: str | None) -> dict:
    report = run_bench(batch_sizes, min_time)
    print(format_report(report))
    if json_path:
        path = Path(json_path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(report, indent=2))
        print(f"wrote {json_path}")
    return report
