"""K-step shortcut sampling of plans, from noise or warm-started from a previous plan.

x_{t+d} = x_t + d S(x_t, t, d | s_k), with token 0 held at s_k after every step. From
noise t runs 0 -> 1 with d = 1/K; a warm start begins at t_start (0.3 in the paper) and
takes K steps of d = (1 - t_start) / K. A model trained by flow matching alone is always
asked for d = 0 (its only trained step), which makes this plain Euler integration.
Large batches are sampled in chunks of 512 plans, which keeps the activations in
cache on a CPU (benchmarks/planning_latency.py measures the effect).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import torch


@runtime_checkable
class GroupedShortcut(Protocol):
    """A shortcut model that embeds a group's conditioning once for all its plans (the DiT)."""

    def condition(self, t: torch.Tensor, d: torch.Tensor, state: torch.Tensor) -> torch.Tensor: ...

    def velocity(self, x_t: torch.Tensor, c: torch.Tensor) -> torch.Tensor: ...


# S(x_t, t, d, state) -> velocity, or a model that splits it into condition and velocity.
ShortcutModel = GroupedShortcut | Callable[..., torch.Tensor]


def sample_plans(
    model: ShortcutModel,
    state: torch.Tensor,
    x_start: torch.Tensor,
    steps: int,
    t_start: float = 0.0,
    condition_on_step: bool = True,
    chunk_size: int = 512,
    min_trained_step: float = 0.0,
) -> torch.Tensor:
    """state (G, D), x_start (G*R, H, D) at signal level t_start -> plans (G*R, H, D) at t = 1.

    Plan rows come in consecutive groups of R that share a current state (the planner's
    C candidates of one environment; R = 1 when state has a row per plan). A model with
    `condition` / `velocity` (the DiT) embeds each group's conditioning once per step;
    any other callable S(x, t, d, state) gets the state repeated for every plan.
    """
    with torch.no_grad():
        if steps < 1:
            raise ValueError(f"sampling steps K must be >= 1, got {steps}")
        groups, per_group = state.shape[0], x_start.shape[0] // max(state.shape[0], 1)
        if groups * per_group != x_start.shape[0]:
            raise ValueError(f"{x_start.shape[0]} plans do not split into {groups} states")
        if x_start.shape[0] > chunk_size and groups > 1:
            chunk = max(chunk_size // per_group, 1)  # whole groups per chunk
            return torch.cat([
                sample_plans(
                    model, s, x, steps, t_start, condition_on_step, chunk_size, min_trained_step
                )
                for s, x in zip(state.split(chunk), x_start.split(chunk * per_group), strict=True)
            ])  # fmt: skip
        d = (1.0 - t_start) / steps
        # Steps below the smallest trained one are taken as infinitesimal (d = 0).
        d_model = d if condition_on_step and d >= min_trained_step else 0.0
        grouped = isinstance(model, GroupedShortcut)
        rows = groups if grouped else groups * per_group
        d_cond = torch.full((rows,), d_model, device=state.device)
        cond_state = state if grouped else state.repeat_interleave(per_group, dim=0)
        x = x_start.clone()
        held = x.view(groups, per_group, *x.shape[1:])  # token 0 of every plan, by group
        held[:, :, 0] = state[:, None]
        for i in range(steps):
            t = torch.full((rows,), t_start + i * d, device=state.device)
            if isinstance(model, GroupedShortcut):
                velocity = model.velocity(x, model.condition(t, d_cond, cond_state))
            else:
                velocity = model(x, t, d_cond, cond_state)
            x = x + d * velocity
            x.view(groups, per_group, *x.shape[1:])[:, :, 0] = state[:, None]
        return x


def warm_start(
    previous_plans: torch.Tensor, noise: torch.Tensor, t_start: float = 0.3
) -> torch.Tensor:
    """x_{t_start} = (1 - t_start) noise + t_start previous plan (0.7 / 0.3 in the paper)."""
    return (1.0 - t_start) * noise + t_start * previous_plans
