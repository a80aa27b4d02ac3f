"""Network sizes of the three STP networks, and the named presets."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

Preset = Literal["cpu", "paper"]


@dataclass
class ModelConfig:
    hidden: int = 64  # DiT width (d_model)
    depth: int = 2  # DiT blocks
    heads: int = 4  # attention heads per block
    mlp_ratio: float = 4.0  # DiT MLP width as a multiple of `hidden`
    critic_hidden: int = 256  # critic MLP width
    critic_layers: int = 3  # critic MLP hidden layers
    id_hidden: int = 256  # inverse-dynamics MLP width
    id_layers: int = 3  # inverse-dynamics MLP hidden layers


# `paper` is the closest public planner's scale; depth 8 for AntMaze is applied by
# `model_preset`. `cpu` trains the main job in minutes on 2 cores.
PRESETS: dict[Preset, ModelConfig] = {
    "cpu": ModelConfig(hidden=64, depth=2, heads=4),
    "paper": ModelConfig(hidden=256, depth=2, heads=4),
}


def model_preset(
    preset: Preset, domain: str, width: int | None = None, depth: int | None = None
) -> ModelConfig:
    """The preset's sizes for `domain`, with the DiT's width and depth where given."""
    config = dataclasses.replace(PRESETS[preset])
    if preset == "paper" and domain == "antmaze":
        config.depth = 8
    if width is not None:
        config.hidden = width
    if depth is not None:
        config.depth = depth
    return config
