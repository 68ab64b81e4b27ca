"""The files of an RLlib run (``training.rllib``): checkpoints and per-iteration progress; no Ray needed here.

>>> checkpoints(Path("no-such-run"))
[]
"""

from __future__ import annotations

import csv
import math
import os
import re
import shutil
from pathlib import Path
from typing import Any

__all__ = [
    "PROGRESS_FIELDS",
    "append_progress",
    "checkpoint_iteration",
    "checkpoints",
    "progress_line",
    "progress_row",
    "rewrite_progress",
    "save_checkpoint",
]

#: the columns of ``progress.csv``
PROGRESS_FIELDS = (
    "iteration",
    "env_steps",
    "agent_steps",
    "episodes",
    "episode_return_mean",
    "episode_len_mean",
    "time_this_iter_s",
    "env_steps_per_s",
)

_CKPT = re.compile(r"iteration_(\d+)$")


def checkpoints(out: Path) -> list[Path]:
    """The complete checkpoints of a run, oldest first (a folder being written has another name)."""
    folder = out / "checkpoints"
    found = [p for p in folder.glob("iteration_*") if _CKPT.search(p.name) and (p / "rllib_checkpoint.json").is_file()]
    return sorted(found, key=lambda p: int(_CKPT.search(p.name).group(1)))


def save_checkpoint(algo, out: Path, keep: int) -> Path:
    """``algo.save_to_path`` into ``out/checkpoints/iteration_N`` (atomically); keep the newest ``keep``."""
    final = out / "checkpoints" / f"iteration_{algo.iteration:06d}"
    tmp = final.with_name(final.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    algo.save_to_path(str(tmp.resolve()))
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)  # atomic: a run killed now leaves only complete checkpoints
    for old in checkpoints(out)[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def progress_row(result: dict, wall: float) -> dict:
    """One ``progress.csv`` row from the result of ``Algorithm.train`` that took ``wall`` seconds.
    ``episode_return_mean``: RLlib's, the episode's rewards summed over its agents (None before
    any episode ended); ``env_steps_per_s``: this iteration's env steps over its wall time."""
    runners = result.get("env_runners", {})

    def number(v: Any) -> float | None:
        return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)

    agent_steps = runners.get("num_agent_steps_sampled_lifetime", {})
    return {
        "iteration": int(result["training_iteration"]),
        "env_steps": int(
            result.get("num_env_steps_sampled_lifetime", runners.get("num_env_steps_sampled_lifetime", 0))
        ),
        "agent_steps": int(sum(agent_steps.values()) if isinstance(agent_steps, dict) else agent_steps or 0),
        "episodes": int(runners.get("num_episodes_lifetime", 0)),
        "episode_return_mean": number(runners.get("episode_return_mean")),
        "episode_len_mean": number(runners.get("episode_len_mean")),
        "time_this_iter_s": round(wall, 4),
        "env_steps_per_s": round(float(runners.get("num_env_steps_sampled", 0)) / wall, 2) if wall > 0 else None,
    }


def rewrite_progress(path: Path, upto: int) -> None:
    """Keep the rows of iterations up to ``upto`` (those a resumed run does not redo)."""
    if not path.is_file():
        return
    with path.open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if int(r["iteration"]) <= upto]
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, PROGRESS_FIELDS)
        w.writeheader()
        w.writerows(rows)


def append_progress(path: Path, row: dict) -> None:
    """Append one row to ``progress.csv`` (with the header when the file is new)."""
    new = not path.is_file()
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, PROGRESS_FIELDS)
        if new:
            w.writeheader()
        w.writerow(row)


def progress_line(row: dict, total: int) -> str:
    """One iteration, for the console."""
    ret = row["episode_return_mean"]
    shown = "-" if ret is None else f"{ret:.2f}"
    return (
        f"iteration {row['iteration']}/{total}: episode return {shown} (summed over agents; {row['episodes']} "
        f"episodes so far), env steps {row['env_steps']:,}, {row['time_this_iter_s']:.1f} s, "
        f"{row['env_steps_per_s'] or 0:,.0f} env steps/s"
    )


def checkpoint_iteration(path: Path) -> int:
    """The training iteration a checkpoint folder was saved at."""
    return int(_CKPT.search(Path(path).name).group(1))
