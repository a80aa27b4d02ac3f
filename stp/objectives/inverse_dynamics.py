"""L_ID: the stride inverse dynamics model regresses a_k from (s_k, s_{k+M})."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F


def inverse_dynamics_loss(
    model: nn.Module, states: torch.Tensor, next_states: torch.Tensor, actions: torch.Tensor
) -> torch.Tensor:
    """states, next_states (B, D) normalised, actions (B, A) -> mean squared error."""
    return F.mse_loss(model(states, next_states), actions)
