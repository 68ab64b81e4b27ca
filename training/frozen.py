"""A saved policy, frozen, as a plain function of observation rows: what drives the escorts
while another policy (the HOV's) learns beside them (``ResidualConfig.escort_policy``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

Array = np.ndarray

__all__ = ["FrozenPolicy"]


class FrozenPolicy:
    """The deterministic action (rows, 3) of the policy saved in ``folder`` for observation rows
    (rows, size), normalised with the folder's own VecNormalize statistics (never updated).
    ``config`` is the run's ``config.json`` (in the folder, or in its parent for a run's
    ``best/``, ``final/``). ``folder`` is a path as the caller means it (a folder that a saved
    config names was resolved against that config's folder first: ``runs.policy_config``); it is
    loaded as ``runs.load_policy`` loads (checked against its manifest, nothing unpickled)."""

    def __init__(self, folder: str | Path, trust_unverified: bool = False) -> None:
        from .runs import check_policy_folder, load_policy, policy_config, read_normalization

        self.folder = check_policy_folder(folder)
        self.model, _ = load_policy(self.folder, trust_unverified=trust_unverified)  # verified first
        self.config = policy_config(self.folder)
        self.mean = self.var = None
        stats = read_normalization(self.folder, trust_unverified)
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
