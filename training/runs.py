"""A training run's folder: atomic checkpoints and policies, and its evaluation log.

    config.json                 the TrainConfig (what --resume reads back)
    evaluations.csv             the periodic evaluation on fixed seeds (the learning curve)
    checkpoints/step_*/         model.zip, vecnormalize.npz, replay_buffer.pkl (SAC), state.json
    best/, final/               the best evaluated and the last policy, same files

Everything here is written into a temporary name beside its target, flushed to disk (fsync)
and renamed over it (an atomic ``os.replace``), so a run killed at any instant leaves only
complete files and folders. A policy folder ends with ``manifest.json`` (every file's size and
SHA-256, written last): ``verify_policy_folder`` checks a folder against it, and ``--resume``
takes the newest checkpoint that passes, saying which it skipped and why. ``RunLock`` keeps a
second process out of a run folder while one is using it.

A saved model can carry code: ``model.zip`` holds cloudpickled entries, SAC's
``replay_buffer.pkl`` (and the ``vecnormalize.pkl`` of folders saved before ``.npz``) are
pickles. ``load_policy`` therefore checks a folder against its manifest first (a folder without
one needs ``trust_unverified``) and reads the model without unpickling (``training.trust``); the
normalisation statistics are plain arrays (``vecnormalize.npz``, read without unpickling), and
an old pickle is read only when trusted. A resumed run's own checkpoints are read whole (their
optimiser state and replay buffer), after the same check.
"""

from __future__ import annotations

import csv
import errno
import hashlib
import json
import os
import pickle
import re
import shutil
import warnings
from pathlib import Path

import numpy as np

from escort_env.core.renamed import ENV_OPTIONS, renamed_kwargs

__all__ = [
    "ALGOS",
    "EVAL_FIELDS",
    "algo_class",
    "append_evaluation",
    "checkpoint_step",
    "check_policy_folder",
    "checkpoints",
    "frozen_normalization",
    "latest_checkpoint",
    "load_normalization",
    "load_policy",
    "policy_config",
    "read_normalization",
    "save_normalization",
    "RunLock",
    "intact_checkpoint",
    "read_evaluations",
    "require_verified",
    "verify_policy_folder",
    "save_policy",
    "truncate_evaluations",
    "write_json_atomic",
]

ALGOS = ("ppo", "sac", "td3")


def algo_class(algo: str):
    """The stable-baselines3 class of ``ppo``, ``sac`` or ``td3``."""
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    from stable_baselines3 import PPO, SAC, TD3

    return {"ppo": PPO, "sac": SAC, "td3": TD3}[algo]


def _fsync(path: Path) -> None:
    """Flush a file or a folder (its entries: a rename into it) to disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_json_atomic(path: Path, data: dict) -> None:
    """``data`` as JSON at ``path``, written beside it, flushed and renamed over it."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=2, allow_nan=False))  # NaN is not JSON: fail here, not in a reader
    _fsync(tmp)
    os.replace(tmp, path)
    _fsync(path.parent)


MANIFEST = "manifest.json"


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _write_manifest(folder: Path) -> None:
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.name != MANIFEST)
    for p in files:
        _fsync(p)
    entries = {p.name: {"bytes": p.stat().st_size, "sha256": _sha256(p)} for p in files}
    (folder / MANIFEST).write_text(json.dumps({"files": entries}, indent=2))
    _fsync(folder / MANIFEST)
    _fsync(folder)


def verify_policy_folder(folder: str | Path) -> str | None:
    """None if ``folder`` is an intact saved policy, else what is wrong with it (a missing or
    damaged file, named, with its size against the manifest's). A folder saved before manifests
    existed is checked for its files and a readable ``state.json`` only."""
    folder = Path(folder)
    for name in ("model.zip", "state.json"):
        if not (folder / name).is_file():
            return f"{name} is missing"
    manifest = folder / MANIFEST
    if manifest.is_file():
        try:
            entries = json.loads(manifest.read_text())["files"]
        except (ValueError, KeyError, TypeError, UnicodeDecodeError):
            return f"{MANIFEST} is unreadable"
        for name, want in entries.items():
            path = folder / name
            if not path.is_file():
                return f"{name} is missing (listed in {MANIFEST})"
            size = path.stat().st_size
            if size != want["bytes"]:
                return f"{name} is {size} bytes, {MANIFEST} says {want['bytes']}"
            if _sha256(path) != want["sha256"]:
                return f"{name} does not match its checksum in {MANIFEST}"
    try:
        state = json.loads((folder / "state.json").read_text())
        int(state["num_timesteps"])
    except (ValueError, KeyError, TypeError, UnicodeDecodeError):
        return "state.json is unreadable"
    return None


def save_policy(model, folder: Path, state: dict) -> Path:
    """Model, VecNormalize statistics, (SAC) replay buffer, ``state.json`` and the manifest into
    ``folder``, atomically: written beside it under a temporary name, flushed, then renamed over it."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = folder.with_name(f".{folder.name}.tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    model.save(tmp / "model.zip")
    norm = model.get_vec_normalize_env()
    if norm is not None:
        save_normalization(norm, tmp / "vecnormalize.npz")
    if hasattr(model, "replay_buffer") and model.replay_buffer is not None:
        model.save_replay_buffer(tmp / "replay_buffer.pkl")
    (tmp / "state.json").write_text(json.dumps(state, indent=2, allow_nan=False))
    _write_manifest(tmp)
    if folder.exists():  # best/ and final/ are replaced; a rename cannot replace a non-empty folder
        old = folder.with_name(f".{folder.name}.old{os.getpid()}")
        os.replace(folder, old)
        os.replace(tmp, folder)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, folder)
    _fsync(folder.parent)
    return folder


def checkpoints(out: str | Path) -> list[Path]:
    """A run's checkpoint folders, oldest first. A folder only gets its ``step_N`` name once
    complete (temporary ones are hidden), so each was whole when written; whether it still is,
    ``verify_policy_folder`` says."""
    done = []
    for p in (Path(out) / "checkpoints").glob("step_*"):
        if p.is_dir() and _STEP.fullmatch(p.name):
            done.append(p)
        elif p.is_dir():
            warnings.warn(f"ignoring {p}: not a checkpoint this project writes (step_<timesteps>)", stacklevel=2)
    return sorted(done, key=checkpoint_step)


_STEP = re.compile(r"step_[0-9]{1,19}")


def recover_policy_folders(out: str | Path, report=print) -> None:
    """Finish what a run killed inside ``save_policy`` left: a policy folder moved aside and not
    yet replaced (``.best.old*`` with no ``best/``) is put back, and the other hidden leftovers
    (older copies, half-written ones) are removed, each said in one line."""
    out = Path(out)
    for hidden in sorted(out.glob(".*.old*")) + sorted(out.glob(".*.tmp*")) + sorted(out.glob("checkpoints/.*.tmp*")):
        if not hidden.is_dir():
            continue
        name = hidden.name[1:].split(".old")[0] if ".old" in hidden.name else None
        target = hidden.parent / name if name else None
        if target is not None and not target.exists() and verify_policy_folder(hidden) is None:
            os.replace(hidden, target)
            report(f"recovered {target} (a run was stopped while replacing it)")
        else:
            shutil.rmtree(hidden, ignore_errors=True)
            report(f"removed {hidden} (left by a run that was stopped while saving)")


#: what a run writes into its folder (``train``): a folder holding nothing else is a run's
RUN_FILES = {".lock", "config.json", "evaluations.csv", "expert_baseline.json", "logs", "checkpoints", "best", "final"}


def holds_progress(out: str | Path) -> bool:
    """Whether a folder holds anything a fresh start in it would lose: a checkpoint, a policy, or
    anything that is not a run's (a folder that is not a run folder at all)."""
    out = Path(out)
    if any(p.name not in RUN_FILES for p in out.iterdir()):
        return True
    return bool(checkpoints(out)) or any((out / name / "model.zip").is_file() for name in ("best", "final"))


def checkpoint_step(folder: Path) -> int:
    """The timestep count a ``step_N`` checkpoint folder was taken at."""
    return int(Path(folder).name.split("_")[1])


def latest_checkpoint(out: str | Path) -> Path | None:
    """The newest complete checkpoint of a run (not verified: ``intact_checkpoint`` is)."""
    done = checkpoints(out)
    return done[-1] if done else None


def intact_checkpoint(out: str | Path, report=print) -> Path | None:
    """The newest checkpoint of a run that passes ``verify_policy_folder``; each newer one it
    skips is reported (``report``: a callable taking one line) with the reason."""
    for folder in reversed(checkpoints(out)):
        problem = verify_policy_folder(folder)
        if problem is None and not (folder / MANIFEST).is_file():  # every checkpoint is written with one
            problem = f"{MANIFEST} is missing, so its files cannot be checked"
        if problem is None:
            return folder
        report(f"skipping damaged checkpoint {folder}: {problem}")
    return None


class RunLock:
    """An advisory lock on a run folder (``.lock`` inside it, holding the owner's pid), held for
    a ``with`` block. The operating system releases it when the process ends, however it ends,
    so a lock left by a killed run never blocks the next one; a second process that asks for a
    held lock gets a ``ValueError`` naming the holder."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self._fd: int | None = None

    def __enter__(self) -> RunLock:
        import fcntl

        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / ".lock"
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            if err.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise ValueError(
                    f"{self.folder} is in use by process {holder} (a training run holds {path}); "
                    "wait for it to finish or pass another --out"
                ) from None
            raise
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None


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


def require_verified(folder: str | Path, trust_unverified: bool = False) -> Path:
    """``folder`` if it is an intact saved policy checked against its manifest; else a
    ``ValueError`` that says what is wrong. A folder without a manifest passes only with
    ``trust_unverified`` (its files cannot be checked, and loading it may run its code)."""
    folder = check_policy_folder(folder)
    problem = verify_policy_folder(folder)
    if problem is not None:
        raise ValueError(f"{folder}: {problem}; refusing to load it")
    if not (folder / MANIFEST).is_file() and not trust_unverified:
        raise ValueError(
            f"{folder} has no {MANIFEST}, so its files cannot be checked and loading them may run code they "
            "carry; load it only if you trust where it came from (--trust-unverified, trust_unverified=True)"
        )
    return folder


def load_policy(folder: str | Path, venv=None, trust_unverified: bool = False):
    """(model, VecNormalize or None) of a saved policy folder; with ``venv``, the statistics wrap it
    frozen (evaluation: no updates, raw rewards). The folder is checked against its manifest
    first (``require_verified``) and its model read without unpickling (``training.trust``)."""
    from .trust import safe_custom_objects, warn_outside_package

    folder = require_verified(folder, trust_unverified)
    warn_outside_package(folder)
    try:
        state = json.loads((folder / "state.json").read_text())
        cls = algo_class(state["algo"])
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{folder / 'state.json'} does not name a known algorithm ({err})") from None
    path = folder / "model.zip"
    try:
        model = cls.load(path, device="cpu", custom_objects=safe_custom_objects(path, cls))
    except ValueError:
        raise
    except Exception as err:  # SB3 and torch say a damaged file many ways (AssertionError, RuntimeError, ...)
        raise ValueError(f"{path} could not be loaded ({type(err).__name__}: {err})") from None
    return model, (frozen_normalization(folder, venv, trust_unverified) if venv is not None else None)


def frozen_normalization(folder: Path, venv, trust_unverified: bool = False):
    """``load_normalization`` for evaluation: statistics never updated, rewards left raw."""
    norm = load_normalization(folder, venv, trust_unverified)
    if norm is not None:
        norm.training = False
        norm.norm_reward = False
    return norm


_NORM_SETTINGS = ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon")


def save_normalization(norm, path: Path) -> None:
    """A ``VecNormalize``'s statistics and settings as plain arrays (``np.savez``: no pickle)."""
    settings = {k: getattr(norm, k) for k in _NORM_SETTINGS}
    np.savez(
        path,
        obs_mean=norm.obs_rms.mean,
        obs_var=norm.obs_rms.var,
        obs_count=np.float64(norm.obs_rms.count),
        ret_mean=norm.ret_rms.mean,
        ret_var=norm.ret_rms.var,
        ret_count=np.float64(norm.ret_rms.count),
        settings=np.array(json.dumps({k: (bool(v) if isinstance(v, bool) else float(v)) for k, v in settings.items()})),
    )


def read_normalization(folder: Path, trust_unverified: bool = False) -> dict | None:
    """A policy folder's VecNormalize statistics as plain values, without an environment: its
    ``settings`` (``_NORM_SETTINGS``) and the ``obs_mean``, ``obs_var``, ``obs_count``,
    ``ret_mean``, ``ret_var``, ``ret_count`` arrays; from ``vecnormalize.npz`` (read with
    ``allow_pickle=False``) or, with ``trust_unverified``, a pre-``.npz`` folder's pickle. None
    if it has neither."""
    folder = Path(folder)
    path = folder / "vecnormalize.npz"
    if path.is_file():
        with np.load(path, allow_pickle=False) as data:
            out = {k: data[k].copy() for k in data.files if k != "settings"}
            out["settings"] = json.loads(str(data["settings"]))
        return out
    old = folder / "vecnormalize.pkl"
    if not old.is_file():
        return None
    _refuse_pickle(old, trust_unverified)
    with old.open("rb") as f:
        norm = pickle.load(f)  # a VecNormalize saved without its environment
    out = {"settings": {k: getattr(norm, k) for k in _NORM_SETTINGS}}
    for prefix, rms in (("obs", norm.obs_rms), ("ret", norm.ret_rms)):
        out |= {f"{prefix}_mean": rms.mean, f"{prefix}_var": rms.var, f"{prefix}_count": np.float64(rms.count)}
    return out


def _refuse_pickle(path: Path, trust_unverified: bool) -> None:
    if not trust_unverified:
        raise ValueError(
            f"{path} is a pickle (saved before vecnormalize.npz), which can run code when read; load it only if "
            "you trust where it came from (--trust-unverified, trust_unverified=True)"
        )


def load_normalization(folder: Path, venv, trust_unverified: bool = False):
    """The ``VecNormalize`` of a policy folder around ``venv`` (None if it has none): from
    ``vecnormalize.npz`` (read with ``allow_pickle=False``), or with ``trust_unverified`` a
    pre-``.npz`` folder's pickle."""
    from stable_baselines3.common.vec_env import VecNormalize

    folder = Path(folder)
    if not (folder / "vecnormalize.npz").is_file():
        old = folder / "vecnormalize.pkl"
        if not old.is_file():
            return None
        _refuse_pickle(old, trust_unverified)
        return VecNormalize.load(str(old), venv)
    data = read_normalization(folder)
    norm = VecNormalize(venv, training=True, **data["settings"])
    if norm.obs_rms.mean.shape != data["obs_mean"].shape:
        raise ValueError(
            f"{folder / 'vecnormalize.npz'}: statistics for observations of shape {data['obs_mean'].shape}, the "
            f"environment's are {norm.obs_rms.mean.shape}"
        )
    norm.obs_rms.mean, norm.obs_rms.var = data["obs_mean"], data["obs_var"]
    norm.obs_rms.count = float(data["obs_count"])
    norm.ret_rms.mean, norm.ret_rms.var = data["ret_mean"], data["ret_var"]
    norm.ret_rms.count = float(data["ret_count"])
    return norm


def policy_config(folder: Path) -> dict:
    """The ``config.json`` of the run a policy folder comes from: in the folder (a shipped
    policy) or in its parent (a run's ``best/``, ``final/``); a field saved under its old name
    (``escort_env.core.renamed``) is read under its new one."""
    folder = Path(folder)
    path = folder / "config.json"
    if not path.is_file():
        path = folder.parent / "config.json"  # runs/<name>/final/ beside runs/<name>/config.json
    if not path.is_file():
        raise ValueError(f"no config.json for the policy in {folder} (looked there and in its parent)")
    config = renamed_kwargs(str(path), json.loads(path.read_text()), ENV_OPTIONS)
    if config.get("escort_policy"):  # relative to this config's folder, never the working directory
        from .trust import resolve_named_policy

        config["escort_policy"] = str(resolve_named_policy(config["escort_policy"], path.parent))
    return config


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
