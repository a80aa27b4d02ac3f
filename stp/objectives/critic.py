"""L_critic: the critic regresses each window's scaled return-to-go (paper eq. critic loss)."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F


def critic_loss(critic: nn.Module, windows: torch.Tensor, returns: torch.Tensor) -> torch.Tensor:
    """windows (B, H, D) clean plans, returns (B,) targets in [-1, 1] -> mean squared error."""
    return F.mse_loss(critic(windows), returns)
