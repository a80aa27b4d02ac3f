"""Psi, the feasibility penalty: how much a candidate plan runs through a maze's walls.

The planner subtracts lambda_fea x Psi from each candidate's critic value (paper eq. 8).
A plan is checked as the agent would move along it: its disc (the layout's agent radius)
on the straight segments between consecutive tokens, in the maze's raw x, y.
"""

from __future__ import annotations

import numpy as np

from stp.envs.maze import MazeLayout

# Points checked on each straight segment between consecutive plan tokens (M steps apart):
# a segment covers at most 0.75 (15 steps at the velocity clip), so the gap between
# checked points stays below the agent's diameter.
SEGMENT_POINTS = 4


def disc_in_wall(layout: MazeLayout, xy: np.ndarray, radius: float) -> np.ndarray:
    """(..., 2) -> (...) bool: a disc of `radius` around xy overlaps a wall (or leaves the map).

    Checked at the centre and eight points on the disc's edge, which is exact for wall
    cells wider than the disc but for a corner sliver under 0.08 * radius deep.
    """
    angles = np.arange(8) * (np.pi / 4)
    offsets = radius * np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # (8, 2)
    points = np.concatenate([xy[..., None, :], xy[..., None, :] + offsets], axis=-2)
    return np.asarray(layout.in_wall(points).any(axis=-1))


def plan_path_points(xy: np.ndarray, per_segment: int = SEGMENT_POINTS) -> np.ndarray:
    """(..., H, 2) plan tokens -> (..., (H - 1) * per_segment, 2) points on the straight
    segments between them, each segment from just after its start token to its end token."""
    fractions = np.arange(1, per_segment + 1) / per_segment  # (P,) in (0, 1]
    start, end = xy[..., :-1, None, :], xy[..., 1:, None, :]  # (..., H-1, 1, 2)
    points = start + fractions[:, None] * (end - start)  # (..., H-1, P, 2)
    return points.reshape(*xy.shape[:-2], -1, 2)


def feasibility_penalty(layout: MazeLayout, xy: np.ndarray, mode: str = "any") -> np.ndarray:
    """Psi(x) for plans (..., H, 2) of xy -> (...) float.

    "any" (the paper's rule, "a trajectory that intersects a wall should not be
    selected"): 1.0 when the agent's disc, moved along the straight segments between the
    plan's tokens, touches a wall anywhere after the current state; else 0.0. With
    critic values in [-1, 1] and lambda_fea = 5 no such plan outranks a feasible one,
    and when none is feasible the critic alone chooses. "prefix": the same, plus the share
    of the plan's path after its first wall contact (in (1, 2] for a plan that touches),
    so that when none is feasible the plan that stays clear longest wins. "count": the
    number of plan tokens whose centre lies in a wall (an ablation).
    """
    if mode == "count":
        return layout.in_wall(xy).sum(axis=-1).astype(np.float64)
    if mode not in ("any", "prefix"):
        raise ValueError(f"unknown feasibility mode {mode!r}; use any, prefix or count")
    hits = disc_in_wall(layout, plan_path_points(xy), layout.agent_radius)  # (..., points)
    touches = np.asarray(hits.any(axis=-1))
    if mode == "any":
        return touches.astype(np.float64)
    first = np.where(touches, hits.argmax(axis=-1), hits.shape[-1])
    return np.where(touches, 2.0 - first / hits.shape[-1], 0.0)
