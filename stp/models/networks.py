"""The three STP networks together, plus the EMA copy of the planner used for sampling."""

from __future__ import annotations

import torch
from torch import nn
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

from stp.models.critic import PlanCritic
from stp.models.dit import ShortcutDiT
from stp.models.inverse_dynamics import InverseDynamics
from stp.training.config import ModelConfig


class STPNetworks(nn.Module):
    """Shortcut planner S_theta, critic V_alpha and inverse dynamics h_phi."""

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
        self.planner = ShortcutDiT(
            obs_dim, horizon, config.hidden, config.depth, config.heads, config.mlp_ratio
        )
        self.critic = PlanCritic(obs_dim, horizon, config.critic_hidden, config.critic_layers)
        self.inverse_dynamics = InverseDynamics(
            obs_dim, action_dim, config.id_hidden, config.id_layers, relative_xy=relative_xy
        )
        self.ema_planner = AveragedModel(
            self.planner, multi_avg_fn=get_ema_multi_avg_fn(ema_decay), use_buffers=True
        )
        self.ema_planner.requires_grad_(False)

    def trainable_groups(self) -> dict[str, list[nn.Parameter]]:
        return {
            "planner": list(self.planner.parameters()),
            "critic": list(self.critic.parameters()),
            "inverse_dynamics": list(self.inverse_dynamics.parameters()),
        }

    @torch.no_grad()
    def update_ema(self) -> None:
        self.ema_planner.update_parameters(self.planner)

    @property
    def sampling_planner(self) -> nn.Module:
        """The EMA planner (its `.module`), which sampling uses."""
        return self.ema_planner.module
