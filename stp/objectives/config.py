"""The shortcut objective's settings, apart from its torch code: they serialise with the
run's config, which the CLI parses without importing torch."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass
class ShortcutObjectiveConfig:
    lambda_sc: float = 1.0  # weight of the self-consistency term; 0 gives plain flow matching
    bootstrap_fraction: float = 0.25  # share of the batch given bootstrap (2d) targets
    step_sampling: Literal["loguniform", "dyadic", "dyadic+thirds"] = "loguniform"  # see doc
    min_step: float = 1.0 / 128  # smallest half step d (the thirds family reaches min_step/3)
    target_clip: float = 4.0  # bootstrap targets are clipped to [-clip, clip]
    ema_targets: bool = True  # bootstrap targets from the EMA network (True) or the online one
    # Weight of x, y (a maze state's first two dims) in the loss against 1 for every other
    # dim, the mean weight kept at 1; 1 is the paper's plain MSE. Mazes only. Default: the
    # task's under the cpu preset (AntMaze 30, measured), 1 under the paper preset.
    position_weight: float | None = None
    # The flow's space: "absolute" runs it on the normalised states (the paper's);
    # "relative" on each token's move from s_k, scaled to unit std per token
    # (stp/data/windows.py, PlanCoordinates), so near tokens are learnt as finely as far ones.
    plan_coordinates: Literal["absolute", "relative"] = "absolute"
    # beta of a return-weighted loss: each plan's error is weighted exp(beta * (R - 1)), R
    # its critic target in [-1, 1], so the model leans to the data's better plans (Diffusion
    # Veteran's locomotion planner uses beta = 2). 0 is the paper's unweighted loss.
    return_weight: float = 0.0
