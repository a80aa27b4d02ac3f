"""h_phi(s_k, s_{k+M}) -> a_k: recovers the action that starts a planned stride.

It sees the current state and the displacement to the planned next state. With
`relative_xy` the current state's position is hidden (for mazes), so the model learns
how to move by a displacement rather than where in the maze it is, as in the reference.
"""

from __future__ import annotations

import torch
from torch import nn

from stp.models.mlp import mlp


class InverseDynamics(nn.Module):
    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        hidden: int = 256,
        layers: int = 3,
        relative_xy: bool = False,
    ):
        super().__init__()
        self.relative_xy = relative_xy
        self.net = mlp(2 * obs_dim, hidden, action_dim, layers)

    def forward(self, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        """state, next_state (B, obs_dim), normalised -> (B, action_dim)."""
        current = state
        if self.relative_xy:
            current = torch.cat([torch.zeros_like(state[:, :2]), state[:, 2:]], dim=-1)
        return self.net(torch.cat([current, next_state - state], dim=-1))
