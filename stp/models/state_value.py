"""V(s) of single states, and a plan's value as the sum of V over its planned states.

Diffusion Veteran ranks locomotion plans this way: V is learnt by TD(0) on the data's
transitions (training/state_value.py), which generalises across states more smoothly
than the plan critic's Monte-Carlo regression, and the plan's current state s_k, shared
by every candidate, is left out of the sum.
"""

from __future__ import annotations

import torch
from torch import nn

from stp.models.mlp import mlp


class StateValue(nn.Module):
    """An MLP V(s) over one normalised state."""

    def __init__(self, obs_dim: int, hidden: int = 256, layers: int = 3):
        super().__init__()
        self.net = mlp(obs_dim, hidden, 1, layers)

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        """states (..., obs_dim) -> (...) values."""
        return self.net(states).squeeze(-1)


class PlannedStatesValue(nn.Module):
    """Scores plans like PlanCritic does: (..., H, obs_dim) -> sum_{j >= 1} V(s_j)."""

    def __init__(self, value: StateValue):
        super().__init__()
        self.value = value

    def forward(self, plans: torch.Tensor) -> torch.Tensor:
        return self.value(plans[..., 1:, :]).sum(dim=-1)
