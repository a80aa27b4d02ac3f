"""V_alpha(x): the plan's predicted return (scaled to [-1, 1] by the dataset's range)."""

from __future__ import annotations

import torch
from torch import nn

from stp.models.mlp import mlp


class PlanCritic(nn.Module):
    """An MLP over the whole normalised plan (current state included)."""

    def __init__(self, obs_dim: int, horizon: int, hidden: int = 256, layers: int = 3):
        super().__init__()
        self.net = mlp(obs_dim * horizon, hidden, 1, layers)

    def forward(self, plans: torch.Tensor) -> torch.Tensor:
        """plans (..., H, obs_dim) -> (...) values."""
        return self.net(plans.flatten(-2)).squeeze(-1)
