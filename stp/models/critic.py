"""V_alpha(x): the plan's predicted return (scaled to [-1, 1] by the dataset's range)."""

from __future__ import annotations

import torch
from torch import nn


def mlp(in_dim: int, hidden: int, out_dim: int, layers: int) -> nn.Sequential:
    """`layers` hidden layers of width `hidden` with Mish activations."""
    modules: list[nn.Module] = []
    for i in range(layers):
        modules += [nn.Linear(in_dim if i == 0 else hidden, hidden), nn.Mish()]
    modules.append(nn.Linear(hidden, out_dim))
    return nn.Sequential(*modules)


class PlanCritic(nn.Module):
    """An MLP over the whole normalised plan (current state included)."""

    def __init__(self, obs_dim: int, horizon: int, hidden: int = 256, layers: int = 3):
        super().__init__()
        self.net = mlp(obs_dim * horizon, hidden, 1, layers)

    def forward(self, plans: torch.Tensor) -> torch.Tensor:
        """plans (..., H, obs_dim) -> (...) values."""
        return self.net(plans.flatten(-2)).squeeze(-1)
