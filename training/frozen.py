"""A saved policy, frozen, as a plain function of observation rows: what drives the escorts
while another policy (the HOV's) learns beside them (``ResidualConfig.escort_policy``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

Array = np.ndarray

__all__ = ["FrozenPolicy"]

REPOSITORY = Path(__file__).resolve().parent.parent


class FrozenPolicy:
    """The deterministic action (rows, 3) of the policy saved in ``folder`` for observation rows
    (rows, size), normalised with the folder's own VecNormalize statistics (never updated).
    ``config`` is the run's ``config.json`` (in the folder, or in its parent for a run's
    ``best/``, ``final/``). Loading unpickles the folder's model: load only
    folders from sources you trust."""

    def __init__(self, folder: str | Path) -> None:
        from .runs import check_policy_folder, load_policy

        folder = Path(folder)
        if not folder.is_absolute() and not folder.exists():
            folder = REPOSITORY / folder  # a shipped policy names its escorts from the repository's root
        self.folder = check_policy_folder(folder)
        path = self.folder / "config.json"
        if not path.is_file():
            path = self.folder.parent / "config.json"  # runs/<name>/best/ beside runs/<name>/config.json
        if not path.is_file():
            raise ValueError(
                f"no config.json for the policy in {self.folder} (looked there and in its parent): "
                "a frozen policy needs its run's configuration"
            )
        self.config = json.loads(path.read_text())
        self.model, _ = load_policy(self.folder)
        self.mean = self.var = None
        stats = self.folder / "vecnormalize.npz"
        if stats.is_file():
            with np.load(stats, allow_pickle=False) as data:
                settings = json.loads(str(data["settings"]))
                if settings.get("norm_obs", True):
                    self.mean, self.var = data["obs_mean"].copy(), data["obs_var"].copy()
                    self.clip, self.epsilon = float(settings["clip_obs"]), float(settings["epsilon"])
        self.size = int(self.model.observation_space.shape[0])

    def act(self, rows: Array) -> Array:
        """Actions (rows, 3) in [-1, 1] for observation rows (rows, size)."""
        if rows.shape[-1] != self.size:
            raise ValueError(f"{self.folder}: the policy reads rows of {self.size} values, got {rows.shape[-1]}")
        x = rows
        if self.mean is not None:  # as VecNormalize.normalize_obs
            x = np.clip((rows - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip, self.clip)
        return np.asarray(self.model.predict(x.astype(np.float32), deterministic=True)[0], dtype=float)
