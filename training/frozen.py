"""A saved policy, frozen, as a plain function of observation rows: what drives the escorts
while another policy (the HOV's) learns beside them (``ResidualConfig.escort_policy``)."""

from __future__ import annotations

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
        from .runs import check_policy_folder, load_policy, policy_config, read_normalization

        folder = Path(folder)
        if not folder.is_absolute() and not folder.exists():
            folder = REPOSITORY / folder  # a shipped policy names its escorts from the repository's root
        self.folder = check_policy_folder(folder)
        self.config = policy_config(self.folder)
        self.model, _ = load_policy(self.folder)
        self.mean = self.var = None
        stats = read_normalization(self.folder)
        if stats is not None and stats["settings"]["norm_obs"]:
            self.mean, self.var = stats["obs_mean"], stats["obs_var"]
            self.clip, self.epsilon = float(stats["settings"]["clip_obs"]), float(stats["settings"]["epsilon"])
        self.size = int(self.model.observation_space.shape[0])

    def act(self, rows: Array) -> Array:
        """Actions (rows, 3) in [-1, 1] for observation rows (rows, size)."""
        if rows.shape[-1] != self.size:
            raise ValueError(f"{self.folder}: the policy reads rows of {self.size} values, got {rows.shape[-1]}")
        x = rows
        if self.mean is not None:  # as VecNormalize.normalize_obs
            x = np.clip((rows - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip, self.clip)
        return np.asarray(self.model.predict(x.astype(np.float32), deterministic=True)[0], dtype=float)
