"""Psi on U-Maze: segments between tokens, the agent's radius, the current state, modes."""

from __future__ import annotations

import numpy as np

from stp.envs.maze import AGENT_RADIUS, MAZE_LAYOUTS
from stp.planning.feasibility import disc_in_wall, feasibility_penalty

# U-Maze (5 x 5):   row 1 = 1 0 0 0 1,  row 2 = 1 1 1 0 1,  row 3 = 1 0 0 0 1
UMAZE = MAZE_LAYOUTS["umaze"]


def _segment(start_cell, end_cell, num: int) -> np.ndarray:
    a = UMAZE.cell_center(np.array(start_cell))
    b = UMAZE.cell_center(np.array(end_cell))
    return a + np.linspace(0.0, 1.0, num)[:, None] * (b - a)


def test_feasibility_penalty_straight_corridor_is_zero() -> None:
    plan = _segment((1, 1), (1, 3), 11)  # along the free top corridor
    assert not UMAZE.in_wall(plan).any()
    assert feasibility_penalty(UMAZE, plan) == 0.0


def test_feasibility_penalty_counts_states_in_walls() -> None:
    # From (1,1) straight down to (3,1): crosses wall cell (2,1).
    # y = 1.0, 0.8, ..., -1.0: the five with |y| < 0.5 lie in wall cell (2, 1).
    plan = _segment((1, 1), (3, 1), 11)
    assert UMAZE.walls[2, 1]
    np.testing.assert_array_equal(
        UMAZE.xy_to_cell(plan)[:, 0] == 2, np.abs(plan[:, 1]) < 0.5 - 1e-9
    )
    penalty = feasibility_penalty(UMAZE, plan, mode="count")
    assert np.shape(penalty) == () and np.asarray(penalty).dtype == np.float64
    assert penalty == 5.0
    # A state outside the map counts too.
    plan_out = plan.copy()
    plan_out[0] = [100.0, 100.0]
    assert feasibility_penalty(UMAZE, plan_out, mode="count") == 6.0
    # The paper's rule: a plan that touches a wall is infeasible, however much of it does.
    assert feasibility_penalty(UMAZE, plan) == 1.0


def test_feasibility_checks_the_segments_between_tokens() -> None:
    # Two tokens, both in free cells, whose straight segment jumps over wall cell (2, 1).
    plan = _segment((1, 1), (3, 1), 2)
    assert not UMAZE.in_wall(plan).any()
    assert feasibility_penalty(UMAZE, plan, mode="count") == 0.0
    assert feasibility_penalty(UMAZE, plan) == 1.0


def test_feasibility_includes_the_agents_radius() -> None:
    # Along the top corridor of the U-Maze; the wall row (2, 1..3) has its edge at y = 0.5.
    edge = UMAZE.cell_center(np.array((2, 1)))[1] + 0.5
    for gap, expected in ((0.05, 1.0), (0.3, 0.0)):  # agent radius 0.1
        plan = _segment((1, 1), (1, 3), 6)
        plan[:, 1] = edge + gap
        assert not UMAZE.in_wall(plan).any()
        assert feasibility_penalty(UMAZE, plan) == expected, gap


def test_feasibility_ignores_the_current_state() -> None:
    # The agent itself sits against the wall; a plan that leaves the wall is feasible.
    edge = UMAZE.cell_center(np.array((2, 1)))[1] + 0.5
    plan = _segment((1, 1), (1, 3), 6)
    plan[:, 1] = edge + 0.4
    plan[0, 1] = edge + 0.05
    assert disc_in_wall(UMAZE, plan[0], AGENT_RADIUS)
    assert feasibility_penalty(UMAZE, plan) == 0.0
    # One that stays against it is not.
    assert feasibility_penalty(UMAZE, plan[[0, 0, 0]]) == 1.0


def test_feasibility_penalty_batched_shapes() -> None:
    n, c, h = 3, 4, 11
    free = _segment((1, 1), (1, 3), h)
    crossing = _segment((1, 1), (3, 1), h)
    plans = np.broadcast_to(free, (n, c, h, 2)).copy()
    plans[1, 2] = crossing
    plans[2, 0, :3] = [10.0, 10.0]  # three states outside the map
    penalty = feasibility_penalty(UMAZE, plans, mode="count")
    assert penalty.shape == (n, c)
    assert penalty.dtype == np.float64
    expected = np.zeros((n, c))
    expected[1, 2] = 5.0
    expected[2, 0] = 3.0
    np.testing.assert_array_equal(penalty, expected)
    np.testing.assert_array_equal(feasibility_penalty(UMAZE, plans), expected > 0)


def test_prefix_mode_ranks_plans_that_touch_by_how_long_they_stay_clear() -> None:
    early = _segment((1, 1), (3, 1), 6)  # into wall cell (2, 1) on its first segments
    late = _segment((1, 1), (1, 3), 6)
    late[-1] = UMAZE.cell_center(np.array((2, 2)))  # clear until its last token, a wall
    free = _segment((1, 1), (1, 3), 6)
    plans = np.stack([early, late, free])
    penalty = feasibility_penalty(UMAZE, plans, mode="prefix")
    assert penalty[2] == 0.0
    assert 1.0 < penalty[1] < penalty[0] <= 2.0
    np.testing.assert_array_equal(feasibility_penalty(UMAZE, plans), [1.0, 1.0, 0.0])
