"""The kernels' threads on a busy machine: the whole ``EscortVecEnv.step`` at B = 1024 under
each way of splitting a kernel's rows, on a quiet machine and beside a learner.

    python benchmarks/contention.py [--scenes 1024] [--repeats 3] [--steps 150]

Each threading choice runs in its own process (the choice is made at import):

* ``team``: the package's worker team (``compiled/team.py``), as shipped: it polls for up to
  1 ms on both sides, and rests for a second (the rows run on the caller alone) when its
  splits come in late;
* ``team, never rests``: the team as it was before this table (``ESCORT_ENV_TEAM_ADAPT=0``);
* ``team, never polls``: its threads sleep between shares (``ESCORT_ENV_SPIN_US=0``);
* ``one thread``: ``ESCORT_ENV_THREADS=1``;
* ``numba tbb / omp / workqueue``: numba's ``parallel=True`` over the same shares, on each
  threading layer that loads here (``ESCORT_ENV_THREADING=numba``, ``NUMBA_THREADING_LAYER``).

Three conditions, one after the other for each choice, so that a slow stretch of a shared
machine hits every row alike:

* ``quiet``: nothing else runs;
* ``busy core``: a second process keeps one core busy with torch matrix products
  (``torch.set_num_threads(1)``), as a learner beside the environment does;
* ``PPO-like``: in the same process, 50 ms of torch work after every step on torch's default
  threads (one per core, as SB3 leaves them), as an on-policy learner interleaves its updates
  with the rollout; only the time in ``step`` counts.

Reported: milliseconds per step (median of the repeats, and their range). A benchmark, not a
test: quote ratios from one run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

CHOICES = {
    "team": {},
    "team, never rests": {"ESCORT_ENV_TEAM_ADAPT": "0"},
    "team, never polls": {"ESCORT_ENV_SPIN_US": "0", "ESCORT_ENV_WAIT_US": "0"},
    "one thread": {"ESCORT_ENV_THREADS": "1"},
    "numba tbb": {"ESCORT_ENV_THREADING": "numba", "NUMBA_THREADING_LAYER": "tbb"},
    "numba omp": {"ESCORT_ENV_THREADING": "numba", "NUMBA_THREADING_LAYER": "omp"},
    "numba workqueue": {"ESCORT_ENV_THREADING": "numba", "NUMBA_THREADING_LAYER": "workqueue"},
}
CONDITIONS = ("quiet", "busy core", "PPO-like")


def _torch_work(seconds: float, threads: int | None = None) -> None:
    import torch

    if threads is not None:
        torch.set_num_threads(threads)
    a = torch.randn(256, 256)
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        a = torch.tanh(a @ a * 1e-2)


def _burn() -> None:  # the second process of "busy core": one thread, until it is killed
    _torch_work(1e9, threads=1)


def _measure(scenes: int, steps: int, condition: str) -> dict:
    """In the child: build the environment, warm up, time ``steps`` steps."""
    import numpy as np

    from escort_env.fronts.vector import EscortVecEnv

    venv = EscortVecEnv(num_scenes=scenes, scenario="static_obstacles", record_metrics=False)
    venv.seed(0)
    venv.reset()
    actions = np.zeros((venv.num_envs, 3))
    for _ in range(20):  # compile, fault the pages in
        venv.step(actions)
    if condition == "PPO-like":
        _torch_work(0.2)
        steps = max(10, steps // 4)
    spent = 0.0
    for _ in range(steps):
        t0 = time.perf_counter()
        venv.step(actions)
        spent += time.perf_counter() - t0
        if condition == "PPO-like":
            _torch_work(0.05)
    from escort_env.core.acceleration import acceleration

    return {"ms_per_step": 1e3 * spent / steps, "threading": acceleration()["kernel_threading"]}


def _child(choice: str, scenes: int, steps: int, condition: str) -> dict:
    env = {**os.environ, **CHOICES[choice]}
    env.pop("OMP_NUM_THREADS", None)  # torch on its default threads in "PPO-like", as a user's run has them
    if CHOICES[choice].get("NUMBA_THREADING_LAYER") == "tbb":  # pip's tbb lays its library in the venv's lib/
        env["LD_LIBRARY_PATH"] = os.pathsep.join(
            filter(None, [str(Path(sys.prefix) / "lib"), env.get("LD_LIBRARY_PATH")])
        )
    code = (
        "import json, sys; sys.path.insert(0, %r); import contention as c; "
        "print(json.dumps(c._measure(%d, %d, %r)))" % (str(Path(__file__).parent), scenes, steps, condition)
    )
    burner = None
    if condition == "busy core":
        burner = subprocess.Popen(
            [
                sys.executable,
                "-c",
                "import sys; sys.path.insert(0, %r); import contention; contention._burn()"
                % str(Path(__file__).parent),
            ],
            env={**os.environ, "OMP_NUM_THREADS": "1"},
        )
        time.sleep(1.0)  # torch imported, the core busy
    try:
        done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=900)
    finally:
        if burner is not None:
            burner.kill()
            burner.wait()
    if done.returncode != 0:
        return {"error": done.stderr.strip().splitlines()[-1] if done.stderr.strip() else f"exit {done.returncode}"}
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", type=int, default=1024)
    parser.add_argument("--steps", type=int, default=150)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--choices", nargs="+", default=list(CHOICES), choices=list(CHOICES))
    parser.add_argument("--conditions", nargs="+", default=list(CONDITIONS), choices=list(CONDITIONS))
    parser.add_argument("--json", help="write the measurements here")
    args = parser.parse_args(argv)
    results: dict[str, dict[str, list[float]]] = {c: {k: [] for k in args.conditions} for c in args.choices}
    notes: dict[str, dict[str, str]] = {c: {} for c in args.choices}
    for _ in range(args.repeats):
        for condition in args.conditions:
            for choice in args.choices:
                got = _child(choice, args.scenes, args.steps, condition)
                if "error" in got:
                    notes[choice]["error"] = got["error"]
                    continue
                results[choice][condition].append(got["ms_per_step"])
                notes[choice][condition] = got["threading"]
    print(f"B = {args.scenes}, {os.cpu_count()} cores; ms per EscortVecEnv.step, median [range] of {args.repeats}")
    print(f"{'threading':<18}" + "".join(f"{c:>24}" for c in args.conditions))
    for choice, by in results.items():
        cells = []
        for condition in args.conditions:
            v = sorted(by[condition])
            cells.append(f"{v[len(v) // 2]:7.2f} [{v[0]:.2f}-{v[-1]:.2f}]" if v else "—")
        print(f"{choice:<18}" + "".join(f"{c:>24}" for c in cells))
    print("who split the kernels (the last repeat of each condition):")
    for choice, by in notes.items():
        print(f"  {choice}: " + "; ".join(f"{k}: {v}" for k, v in by.items()))
    if args.json:
        Path(args.json).write_text(json.dumps({"scenes": args.scenes, "results": results, "notes": notes}, indent=1))
    return results


if __name__ == "__main__":
    main()
