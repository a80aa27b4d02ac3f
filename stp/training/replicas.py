"""The networks as one training step calls them: DDP replicas under torchrun, bf16 on CUDA.

`STPNetworks` stays the one object that is saved, restored and planned with; `Replicas`
only wraps its trained modules for the forward passes of a step. Under torchrun each
trained network is its own DistributedDataParallel replica, whose backward averages the
gradients over ranks (the EMA teacher is never trained, so never wrapped); with `bf16`
the forward passes run under bf16 autocast and hand float32 back, so the losses and
the optimiser stay float32.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.nn.parallel import DistributedDataParallel

from stp.models.networks import STPNetworks


class Autocast(nn.Module):
    """`module` under bf16 autocast on `device_type`, returning float32."""

    def __init__(self, module: nn.Module, device_type: str):
        super().__init__()
        self.module, self.device_type = module, device_type

    def forward(self, *args: torch.Tensor) -> torch.Tensor:
        with torch.autocast(self.device_type, dtype=torch.bfloat16):
            return self.module(*args).float()


@dataclass
class Replicas:
    """What `train_step` calls: the three trained networks and the two possible teachers."""

    shortcut_model: nn.Module
    critic: nn.Module
    inverse_dynamics: nn.Module
    ema_teacher: nn.Module  # the EMA shortcut model: bootstrap targets (and sampling)
    online_teacher: nn.Module  # the online shortcut model, without DDP: `ema_targets` off

    @classmethod
    def of(
        cls, networks: STPNetworks, device: torch.device, parallel: bool, bf16: bool
    ) -> Replicas:
        def prepare(module: nn.Module, trained: bool) -> nn.Module:
            if bf16:
                module = Autocast(module, device.type)
            if trained and parallel:
                # Buffers are constants (positional embeddings): nothing to broadcast per step.
                ids = [device.index] if device.type == "cuda" else None
                module = DistributedDataParallel(module, device_ids=ids, broadcast_buffers=False)
            return module

        return cls(
            shortcut_model=prepare(networks.shortcut_model, trained=True),
            critic=prepare(networks.critic, trained=True),
            inverse_dynamics=prepare(networks.inverse_dynamics, trained=True),
            ema_teacher=prepare(networks.sampling_model, trained=False),
            online_teacher=prepare(networks.shortcut_model, trained=False),
        )
