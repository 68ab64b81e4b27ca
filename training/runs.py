"""A training run's folder: atomic checkpoints and policies, and its evaluation log.

    config.json                 the TrainConfig (what --resume reads back)
    evaluations.csv             the periodic evaluation on fixed seeds (the learning curve)
    checkpoints/step_*/         model.zip, vecnormalize.pkl, replay_buffer.pkl (SAC), state.json
    best/, final/               the best evaluated and the last policy, same files

Everything here is written into a temporary name beside its target and renamed over it (an
atomic ``os.replace``), so a run killed at any instant leaves only complete files and folders.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
from pathlib import Path

import numpy as np

__all__ = [
    "ALGOS",
    "EVAL_FIELDS",
    "algo_class",
    "append_evaluation",
    "checkpoint_step",
    "check_policy_folder",
    "checkpoints",
    "latest_checkpoint",
    "load_policy",
    "read_evaluations",
    "save_policy",
    "truncate_evaluations",
    "write_json_atomic",
]

ALGOS = ("ppo", "sac")


def algo_class(algo: str):
    """The stable-baselines3 class of ``ppo`` or ``sac``."""
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[algo]


def write_json_atomic(path: Path, data: dict) -> None:
    """``data`` as JSON at ``path``, written beside it and renamed over it."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=2, allow_nan=False))  # NaN is not JSON: fail here, not in a reader
    os.replace(tmp, path)


def save_policy(model, folder: Path, state: dict) -> Path:
    """Model, VecNormalize statistics, (SAC) replay buffer and ``state.json`` into ``folder``,
    atomically: written beside it under a temporary name, then renamed over it."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = folder.with_name(f".{folder.name}.tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    model.save(tmp / "model.zip")
    norm = model.get_vec_normalize_env()
    if norm is not None:
        norm.save(str(tmp / "vecnormalize.pkl"))
    if hasattr(model, "replay_buffer") and model.replay_buffer is not None:
        model.save_replay_buffer(tmp / "replay_buffer.pkl")
    (tmp / "state.json").write_text(json.dumps(state, indent=2, allow_nan=False))
    if folder.exists():  # best/ and final/ are replaced; a rename cannot replace a non-empty folder
        old = folder.with_name(f".{folder.name}.old{os.getpid()}")
        os.replace(folder, old)
        os.replace(tmp, folder)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, folder)
    return folder


def checkpoints(out: str | Path) -> list[Path]:
    """A run's complete checkpoints, oldest first (temporary folders are never complete)."""
    done = [
        p
        for p in (Path(out) / "checkpoints").glob("step_*")
        if (p / "state.json").is_file() and (p / "model.zip").is_file()
    ]
    return sorted(done, key=checkpoint_step)


def checkpoint_step(folder: Path) -> int:
    """The timestep count a ``step_N`` checkpoint folder was taken at."""
    return int(Path(folder).name.split("_")[1])


def latest_checkpoint(out: str | Path) -> Path | None:
    """The newest complete checkpoint of a run."""
    done = checkpoints(out)
    return done[-1] if done else None


def check_policy_folder(folder: str | Path) -> Path:
    """``folder`` if it holds a saved policy; else a ``ValueError`` that names what is there
    (a run folder: its ``best/`` and ``final/``; a missing folder)."""
    folder = Path(folder)
    if (folder / "model.zip").is_file() and (folder / "state.json").is_file():
        return folder
    if not folder.exists():
        raise ValueError(f"no policy folder {folder}: it does not exist")
    inside = [str(folder / name) for name in ("best", "final") if (folder / name / "model.zip").is_file()]
    inside += [str(p) for p in checkpoints(folder)[-1:]]
    hint = f"; this looks like a run folder, pass one of {', '.join(inside)}" if inside else ""
    raise ValueError(f"no policy in {folder}: expected {folder / 'model.zip'} and {folder / 'state.json'}{hint}")


def load_policy(folder: str | Path, venv=None):
    """(model, VecNormalize or None) of a saved policy folder; with ``venv``, the statistics wrap it
    frozen (evaluation: no updates, raw rewards)."""
    from stable_baselines3.common.vec_env import VecNormalize

    folder = check_policy_folder(folder)
    state = json.loads((folder / "state.json").read_text())
    cls = algo_class(state["algo"])
    model = cls.load(folder / "model.zip", device="cpu")
    norm = None
    if venv is not None and (folder / "vecnormalize.pkl").is_file():
        norm = VecNormalize.load(str(folder / "vecnormalize.pkl"), venv)
        norm.training = False
        norm.norm_reward = False
    return model, norm


# ---------------------------------------------------------------------------- evaluations.csv
EVAL_FIELDS = (
    "timesteps",
    "wall_s",
    "mean_return",
    "formation_rmse_m",
    "tracking_rmse_m",
    "collisions",
    "escort_ratio",
    "control_energy",
    "formation_held_s",
)


def read_evaluations(out: Path) -> list[dict]:
    path = out / "evaluations.csv"
    if not path.is_file():
        return []
    with path.open() as f:
        return [
            {k: float(v) if v not in ("", None) else float("nan") for k, v in row.items()} for row in csv.DictReader(f)
        ]


def append_evaluation(out: Path, row: dict) -> None:
    path = out / "evaluations.csv"
    new = not path.is_file()
    with path.open("a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=EVAL_FIELDS)
        if new:
            writer.writeheader()
        writer.writerow({k: row.get(k, "") for k in EVAL_FIELDS})


def truncate_evaluations(out: Path, upto: int) -> None:
    """Drop the evaluations a killed run made after its last checkpoint (they are redone)."""
    rows = [r for r in read_evaluations(out) if r["timesteps"] <= upto]
    path = out / "evaluations.csv"
    if path.is_file():
        path.unlink()
    for r in rows:
        # a metric that did not apply was read back as NaN: it is written back as an empty cell
        cells = {k: r.get(k, "") for k in EVAL_FIELDS}
        cells = {k: "" if isinstance(v, float) and not np.isfinite(v) else v for k, v in cells.items()}
        append_evaluation(out, {**cells, "timesteps": int(r["timesteps"])})
