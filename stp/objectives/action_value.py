"""IQL's losses (Kostrikov et al., 2022) for Q(s, a) and V(s) on the data's transitions:
V regresses on the target copy's min(Q1, Q2)(s, a) by expectile tau, and each Q on
r + gamma V(s'), with no bootstrap past a terminal. Q never meets an action outside the
data, so it needs no constraint to stay sane there."""

from __future__ import annotations

import torch
from torch.nn import functional as F

from stp.models.action_value import ActionValue
from stp.objectives.state_value import expectile_loss


def iql_loss(
    value: ActionValue,
    target: ActionValue,
    states: torch.Tensor,
    actions: torch.Tensor,
    rewards: torch.Tensor,
    next_states: torch.Tensor,
    terminals: torch.Tensor,
    discount: float,
    expectile: float = 0.7,
) -> torch.Tensor:
    """states, next_states (B, obs_dim), actions (B, action_dim), rewards (B,), terminals
    (B,) bool -> the V loss plus both Q losses (they train disjoint parameters, so one
    optimiser on their sum steps each as its own would)."""
    with torch.no_grad():
        q_target = target(states, actions)
        bootstrap = value.state_value(next_states) * (~terminals).to(rewards.dtype)
        goal = rewards + discount * bootstrap
    v_loss = expectile_loss(q_target - value.state_value(states), expectile)
    q1, q2 = value.twin(states, actions)
    return v_loss + F.mse_loss(q1, goal) + F.mse_loss(q2, goal)
