"""Feature extractors a saved model may name: a module of its own, so that loading a model
(``training.trust``) can supply the class without importing the trainers."""

from __future__ import annotations

import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

__all__ = ["AgentTypeSplit"]


class AgentTypeSplit(BaseFeaturesExtractor):
    """Features of observation rows (N, D) that give a layer on top separate weights per agent
    type: an escort's row in the first D columns (zeros after them); the HOV's row in the last D
    (``hov_features="all"``, zeros before them), or the HOV's flag alone in one last column
    (``"constant"``: on top of it the HOV's action is one learned constant). The type is read
    from the flag column, after VecNormalize too: the flag is 0 or 1, and its normalised value is
    positive for the HOV only (its running mean lies between 0 and 1)."""

    def __init__(self, observation_space, agent_type_column: int, hov_features: str = "all") -> None:
        if hov_features not in ("all", "constant"):
            raise ValueError(f"hov_features must be 'all' or 'constant', got {hov_features!r}")
        size = int(observation_space.shape[0])
        super().__init__(observation_space, size + (size if hov_features == "all" else 1))
        self.agent_type_column = int(agent_type_column)
        self.hov_features = hov_features

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        x = observations.flatten(start_dim=1)
        hov = (x[:, self.agent_type_column : self.agent_type_column + 1] > 0).to(x.dtype)
        return torch.cat((x * (1.0 - hov), x * hov if self.hov_features == "all" else hov), dim=1)
