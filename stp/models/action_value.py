"""IQL's Q(s, a) and V(s), and a plan's value as Q of its state and its first action.

Ranking by the plan critic or by V of the planned states values where a plan goes; Q
values what the planner will do now: the action the inverse dynamics model reads off the
plan's first stride, from the current state every candidate shares. Q is learnt by IQL
(training/value.py, objectives/action_value.py), which values actions the data took
without querying actions it never saw.
"""

from __future__ import annotations

import torch
from torch import nn

from stp.models.mlp import mlp


class ActionValue(nn.Module):
    """Twin MLPs Q1, Q2 over (normalised state, action), and the V(s) they bootstrap from."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: int = 256, layers: int = 3):
        super().__init__()
        self.q1 = mlp(obs_dim + action_dim, hidden, 1, layers)
        self.q2 = mlp(obs_dim + action_dim, hidden, 1, layers)
        self.v = mlp(obs_dim, hidden, 1, layers)

    def twin(
        self, states: torch.Tensor, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(..., obs_dim), (..., action_dim) -> Q1 and Q2, each (...)."""
        pairs = torch.cat([states, actions], dim=-1)
        return self.q1(pairs).squeeze(-1), self.q2(pairs).squeeze(-1)

    def forward(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """The pessimistic Q: min(Q1, Q2), (...)."""
        return torch.minimum(*self.twin(states, actions))

    def state_value(self, states: torch.Tensor) -> torch.Tensor:
        """V(s), (...)."""
        return self.v(states).squeeze(-1)


class PlannedActionValue(nn.Module):
    """Scores plans (..., H, obs_dim) by Q(s_0, a_0), a_0 = h(s_0, s_1) clipped to the
    action space: the action the planner would execute from that plan."""

    def __init__(
        self,
        value: ActionValue,
        inverse_dynamics: nn.Module,
        action_low: torch.Tensor,
        action_high: torch.Tensor,
    ):
        super().__init__()
        self.value = value
        self.inverse_dynamics = inverse_dynamics
        self.action_low, self.action_high = action_low, action_high  # on the planner's device

    def forward(self, plans: torch.Tensor) -> torch.Tensor:
        first, second = plans[..., 0, :], plans[..., 1, :]
        flat = first.reshape(-1, first.shape[-1]), second.reshape(-1, second.shape[-1])
        actions = self.inverse_dynamics(*flat).view(*first.shape[:-1], -1)
        actions = torch.clamp(actions, self.action_low, self.action_high)
        return self.value(first, actions)
