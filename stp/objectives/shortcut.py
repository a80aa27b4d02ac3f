"""Shortcut-model targets: flow matching at d = 0 plus the self-consistency bootstrap.

A batch of clean plans x_1 is split in two (Frans et al., 2025). The first
`bootstrap_fraction` of it gets a half step d and a time t with t + 2d <= 1, and the
target for S(x_t, t, 2d) is the mean of two d-steps, computed without gradient and
clipped (paper eq. S_target). The rest gets d = 0 and the flow-matching velocity
x_1 - x_0. Token 0, the current state, is held clean in x_t and left out of the loss.
`lambda_sc = 0` trains plain flow matching from the same code.

Step sizes: the reference code trains d = 2^-j only, so K = 3 (d = 1/3) and the warm
start's steps (from t = 0.3) are never trained there. By default the half step is drawn
log-uniformly from [min_step, 1/2], so every d = 2*half in [2*min_step, 1] is trained;
"dyadic" reproduces the reference's grid and "dyadic+thirds" adds the d = 3^-1 2^-j family.

Anchoring: only d = 0 (flow matching) and d >= 2 * min_step are ever trained, so the
two teacher steps ask for d = 0 whenever the half step is below 2 * min_step (an
infinitesimal step is the right answer there); without this the finest bootstrap
targets come from an untrained step embedding and the error climbs up the chain.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from stp.objectives.config import ShortcutObjectiveConfig

# S(x_t, t, d, s_k) -> velocity, all batched.
ShortcutFn = Callable[[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


@dataclass
class ShortcutTargets:
    """Inputs and regression targets for one forward pass of the shortcut model."""

    x_t: torch.Tensor  # (B, H, D) noisy plans, token 0 clean
    t: torch.Tensor  # (B,) signal level
    d: torch.Tensor  # (B,) step size the model is asked for (0 for flow matching)
    target: torch.Tensor  # (B, H, D) regression target
    bootstrap: torch.Tensor  # (B,) bool: row carries a self-consistency target


def sample_half_steps(
    n: int, config: ShortcutObjectiveConfig, generator: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """(half step d, time t) for n bootstrap rows, with t + 2d <= 1."""
    device = generator.device  # drawn where the generator lives: no host-device copy
    u = torch.rand(n, generator=generator, device=device)
    if config.step_sampling == "loguniform":
        log_lo, log_hi = torch.log(torch.tensor(config.min_step)), torch.log(torch.tensor(0.5))
        d = torch.exp(log_lo + u * (log_hi - log_lo))
        t = torch.rand(n, generator=generator, device=device) * (1.0 - 2.0 * d)
        return d, t
    levels = round(-torch.log2(torch.tensor(config.min_step)).item())
    dyadic = 2.0 ** -torch.arange(1, levels + 1, dtype=torch.float32, device=device)
    grid = dyadic
    if config.step_sampling == "dyadic+thirds":
        grid = torch.cat([dyadic, dyadic / 3.0])  # 2d in {2^-j} and {3^-1 2^-j}
    d = grid[torch.randint(len(grid), (n,), generator=generator, device=device)]
    # t on the grid of multiples of d with t + 2d <= 1, as in the reference code.
    slots = torch.floor((1.0 - 2.0 * d) / d + 1e-6) + 1
    t = torch.floor(torch.rand(n, generator=generator, device=device) * slots) * d
    return d, t


def shortcut_targets(
    x_1: torch.Tensor,
    state: torch.Tensor,
    target_fn: ShortcutFn,
    config: ShortcutObjectiveConfig,
    generator: torch.Generator,
) -> ShortcutTargets:
    """Build x_t, t, d and targets for a batch of clean plans x_1 (B, H, D).

    `target_fn` computes the bootstrap's two d-steps (the EMA or the online network);
    it runs under no_grad, which is the stop-gradient of the paper's L_SC.
    """
    batch = x_1.shape[0]
    n_boot = round(batch * config.bootstrap_fraction) if config.lambda_sc > 0 else 0
    device = x_1.device  # the generator's too: every draw stays on the device
    x_0 = torch.randn(x_1.shape, generator=generator, device=device)

    t = torch.rand(batch, generator=generator, device=device)
    d = torch.zeros(batch, device=device)
    if n_boot:
        half, t_boot = sample_half_steps(n_boot, config, generator)
        t[:n_boot] = t_boot
    x_t = (1 - t[:, None, None]) * x_0 + t[:, None, None] * x_1
    x_t[:, 0] = x_1[:, 0]
    target = x_1 - x_0

    if n_boot:
        xb, tb, sb = x_t[:n_boot], t[:n_boot], state[:n_boot]
        teacher_d = torch.where(half < 2 * config.min_step, torch.zeros_like(half), half)
        with torch.no_grad():
            v1 = target_fn(xb, tb, teacher_d, sb)
            x_mid = xb + half[:, None, None] * v1
            x_mid[:, 0] = x_1[:n_boot, 0]
            v2 = target_fn(x_mid, tb + half, teacher_d, sb)
        target = target.clone()
        target[:n_boot] = torch.clamp((v1 + v2) / 2, -config.target_clip, config.target_clip)
        d[:n_boot] = 2 * half
    bootstrap = torch.arange(batch, device=device) < n_boot
    return ShortcutTargets(x_t=x_t, t=t, d=d, target=target, bootstrap=bootstrap)


def state_weights(obs_dim: int, position_weight: float | None) -> torch.Tensor | None:
    """Per-dimension loss weights (mean 1) with x, y weighted `position_weight` : 1."""
    if position_weight is None or position_weight == 1.0:
        return None
    weights = torch.ones(obs_dim)
    weights[:2] = position_weight
    return weights * (obs_dim / weights.sum())


def plan_weights(returns: torch.Tensor, return_weight: float) -> torch.Tensor | None:
    """Per-plan loss weights exp(beta * (R - 1)) in (0, 1], from returns (B,) in [-1, 1].

    Not renormalised: the best plans keep the unweighted loss's scale and the others
    shrink towards exp(-2 beta), as in Diffusion Veteran's weighted regression.
    """
    if return_weight == 0.0:
        return None
    return torch.exp(return_weight * (returns - 1.0))


def shortcut_loss(
    prediction: torch.Tensor,
    targets: ShortcutTargets,
    lambda_sc: float,
    weights: torch.Tensor | None = None,
    row_weights: torch.Tensor | None = None,
) -> tuple[torch.Tensor, dict[str, float]]:
    """L_FM + lambda_SC * L_SC over planned tokens 1..H-1; also the two terms for logging.

    `weights` (obs_dim,), from `state_weights`, weighs each state dimension's error;
    `row_weights` (B,), from `plan_weights`, each plan's.
    """
    squared = (prediction - targets.target)[:, 1:] ** 2
    if weights is not None:
        squared = squared * weights
    error = squared.mean(dim=(1, 2))  # (B,)
    if row_weights is not None:
        error = error * row_weights
    boot = targets.bootstrap
    fm = error[~boot].mean()
    sc = error[boot].mean() if boot.any() else error.new_zeros(())
    total = fm + lambda_sc * sc
    return total, {"loss_fm": fm.item(), "loss_sc": sc.item()}
