"""K-step shortcut sampling of plans, from noise or warm-started from a previous plan.

x_{t+d} = x_t + d S(x_t, t, d | s_k), with token 0 held at s_k after every step. From
noise t runs 0 -> 1 with d = 1/K; a warm start begins at t_start (0.3 in the paper) and
takes K steps of d = (1 - t_start) / K. A model trained by flow matching alone is always
asked for d = 0 (its only trained step), which makes this plain Euler integration.
Large batches are sampled in chunks of 512 plans, which keeps the activations in
cache on a CPU (benchmarks/planning_latency.py measures the effect).
"""

from __future__ import annotations

import torch
from torch import nn


@torch.no_grad()
def sample_plans(
    model: nn.Module,
    state: torch.Tensor,
    x_start: torch.Tensor,
    steps: int,
    t_start: float = 0.0,
    condition_on_step: bool = True,
    chunk_size: int = 512,
    min_trained_step: float = 0.0,
) -> torch.Tensor:
    """state (B, D), x_start (B, H, D) at signal level t_start -> plans (B, H, D) at t = 1."""
    if steps < 1:
        raise ValueError(f"sampling steps K must be >= 1, got {steps}")
    if state.shape[0] > chunk_size:
        return torch.cat([
            sample_plans(
                model, s, x, steps, t_start, condition_on_step, chunk_size, min_trained_step
            )
            for s, x in zip(state.split(chunk_size), x_start.split(chunk_size), strict=True)
        ])  # fmt: skip
    batch = state.shape[0]
    d = (1.0 - t_start) / steps
    # Steps below the smallest trained one are taken as infinitesimal (d = 0).
    d_cond = torch.full((batch,), d if condition_on_step and d >= min_trained_step else 0.0)
    x = x_start.clone()
    x[:, 0] = state
    for i in range(steps):
        t = torch.full((batch,), t_start + i * d)
        x = x + d * model(x, t, d_cond, state)
        x[:, 0] = state
    return x


def warm_start(
    previous_plans: torch.Tensor, noise: torch.Tensor, t_start: float = 0.3
) -> torch.Tensor:
    """x_{t_start} = (1 - t_start) noise + t_start previous plan (0.7 / 0.3 in the paper)."""
    return (1.0 - t_start) * noise + t_start * previous_plans
