"""L_V: TD(0) regression of V(s) on r + gamma V_target(s'), no bootstrap past a terminal."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F


def td_loss(
    value: nn.Module,
    target: nn.Module,
    states: torch.Tensor,
    rewards: torch.Tensor,
    next_states: torch.Tensor,
    terminals: torch.Tensor,
    discount: float,
) -> torch.Tensor:
    """states, next_states (B, obs_dim), rewards (B,), terminals (B,) bool -> mean squared
    TD error against the (slow-moving) target network's bootstrap."""
    with torch.no_grad():
        bootstrap = target(next_states) * (~terminals).to(rewards.dtype)
        goal = rewards + discount * bootstrap
    return F.mse_loss(value(states), goal)
