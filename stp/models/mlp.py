"""The small MLP the critic and the inverse dynamics model are built from."""

from __future__ import annotations

from torch import nn


def mlp(in_dim: int, hidden: int, out_dim: int, layers: int) -> nn.Sequential:
    """`layers` hidden layers of width `hidden` with Mish activations."""
    modules: list[nn.Module] = []
    for i in range(layers):
        modules += [nn.Linear(in_dim if i == 0 else hidden, hidden), nn.Mish()]
    modules.append(nn.Linear(hidden, out_dim))
    return nn.Sequential(*modules)
