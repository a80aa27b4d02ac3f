"""The three STP networks together, plus the EMA copy of the shortcut model used for sampling."""

from __future__ import annotations

from typing import cast

import torch
from torch import nn
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

from stp.models.config import ModelConfig
from stp.models.critic import PlanCritic
from stp.models.dit import ShortcutDiT
from stp.models.inverse_dynamics import InverseDynamics


class STPNetworks(nn.Module):
    """Shortcut model S_theta, critic V_alpha and inverse dynamics h_phi."""

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        horizon: int,
        config: ModelConfig,
        ema_decay: float = 0.995,
        relative_xy: bool = False,
    ):
        super().__init__()
        self.shortcut_model = ShortcutDiT(
            obs_dim, horizon, config.hidden, config.depth, config.heads, config.mlp_ratio
        )
        self.critic = PlanCritic(obs_dim, horizon, config.critic_hidden, config.critic_layers)
        self.inverse_dynamics = InverseDynamics(
            obs_dim, action_dim, config.id_hidden, config.id_layers, relative_xy=relative_xy
        )
        self.ema_shortcut_model = AveragedModel(
            self.shortcut_model, multi_avg_fn=get_ema_multi_avg_fn(ema_decay), use_buffers=True
        )
        self.ema_shortcut_model.requires_grad_(False)

    def trainable_groups(self) -> dict[str, list[nn.Parameter]]:
        """Parameters per network: each gets its own optimiser group and gradient clip."""
        return {
            "shortcut_model": list(self.shortcut_model.parameters()),
            "critic": list(self.critic.parameters()),
            "inverse_dynamics": list(self.inverse_dynamics.parameters()),
        }

    @torch.no_grad()
    def update_ema(self) -> None:
        self.ema_shortcut_model.update_parameters(self.shortcut_model)

    @property
    def sampling_model(self) -> ShortcutDiT:
        """The EMA shortcut model (its `.module`): sampling and bootstrap targets use it."""
        return cast(ShortcutDiT, self.ema_shortcut_model.module)  # a deep copy of the DiT
