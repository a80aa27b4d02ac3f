"""L_V: TD(0) regression of V(s) on r + gamma V_target(s'), no bootstrap past a terminal;
expectile regression for tau != 0.5 (tau = 0.5 is half the squared error: the mean)."""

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
    expectile: float = 0.5,
) -> torch.Tensor:
    """states, next_states (B, obs_dim), rewards (B,), terminals (B,) bool -> mean squared
    TD error against the (slow-moving) target network's bootstrap, each error weighted
    tau where V is below the target and 1 - tau where above, times 2 (so tau = 0.5 is the
    plain mean squared error)."""
    with torch.no_grad():
        bootstrap = target(next_states) * (~terminals).to(rewards.dtype)
        goal = rewards + discount * bootstrap
    return expectile_loss(goal - value(states), expectile)


def expectile_loss(error: torch.Tensor, expectile: float) -> torch.Tensor:
    """Mean of error^2 weighted tau where the error (target - prediction) is positive and
    1 - tau where negative, times 2: tau = 0.5 is the plain mean squared error."""
    if expectile == 0.5:
        return F.mse_loss(error, torch.zeros_like(error))
    weight = torch.where(error > 0, expectile, 1.0 - expectile)
    return 2.0 * (weight * error.square()).mean()
