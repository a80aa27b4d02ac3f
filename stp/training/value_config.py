"""`stp train-value`'s settings, apart from its torch code: the CLI parses them without torch."""

from __future__ import annotations

from dataclasses import dataclass

from stp.runs.config import ValueKind


@dataclass
class ValueConfig:
    # "state": V(s) by TD(0), for --ranking state-value (Diffusion Veteran's); "action":
    # IQL's Q(s, a) with its V(s), for --ranking action-value.
    kind: ValueKind = "state"
    steps: int = 50_000  # gradient steps (Diffusion Veteran: 1M, IQL: 1M)
    batch_size: int = 256  # transitions per step
    lr: float = 3e-4  # Adam learning rate
    target_decay: float = 0.995  # the target copy moves (1 - decay) of the way each step
    # tau of the expectile regression, default 0.5 for "state" and 0.7 (IQL's locomotion
    # value) for "action". For "state" it is on the TD target: 0.5 is the mean (plain
    # TD(0), the behaviour's value); above it V leans to the better outcomes seen from
    # similar states. For "action" it is V's on Q: the share of the data's actions that V
    # ranks below, so Q bootstraps from the better of them (IQL's implicit maximum).
    expectile: float | None = None
    hidden: int = 256  # MLP width
    layers: int = 3  # MLP hidden layers
    seed: int = 0  # initial weights and batches
    checkpoint_every: int = 5000  # steps between writes of the value file

    def __post_init__(self) -> None:
        if self.expectile is None:
            self.expectile = 0.7 if self.kind == "action" else 0.5
        for name in ("steps", "batch_size", "hidden", "layers", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"invalid option: need --{name.replace('_', '-')} >= 1")
        if not 0.0 < self.lr < 1.0 or not 0.0 <= self.target_decay < 1.0:
            raise ValueError("invalid option: need --lr in (0, 1) and --target-decay in [0, 1)")
        if not 0.0 < self.expectile < 1.0:
            raise ValueError("invalid option: need --expectile in (0, 1)")
