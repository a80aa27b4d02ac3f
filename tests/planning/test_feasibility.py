"""Psi on U-Maze: segments between tokens, the agent's radius, the current state, modes."""

from __future__ import annotations

import numpy as np
import pytest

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


def test_path_points_cover_each_segment_from_just_after_its_start_to_its_end() -> None:
    from stp.planning.feasibility import plan_path_points

    plan = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 8.0]])
    expected = [[1, 0], [2, 0], [3, 0], [4, 0], [4, 2], [4, 4], [4, 6], [4, 8]]
    np.testing.assert_allclose(plan_path_points(plan), expected)
    batch = np.stack([plan, plan + 1.0])[None]  # (1, 2, H, 2)
    assert plan_path_points(batch).shape == (1, 2, 8, 2)
    np.testing.assert_allclose(plan_path_points(batch)[0, 1], np.array(expected) + 1.0)


@pytest.mark.parametrize("side", ["below", "above", "left"])
def test_the_disc_touches_a_wall_straight_beside_it(side: str) -> None:
    """U-Maze cell (1, 1) (x in [-1.5, -0.5], y in [0.5, 1.5]) has walls below, above and
    to its left. A centre 0.97 radii from one of them touches it only along the axis."""
    gap = 0.97 * AGENT_RADIUS
    xy = {"below": [-1.0, 0.5 + gap], "above": [-1.0, 1.5 - gap], "left": [-1.5 + gap, 1.0]}
    assert disc_in_wall(UMAZE, np.array(xy[side]), AGENT_RADIUS)
    clear = {"below": [-1.0, 0.6 + gap], "above": [-1.0, 1.4 - gap], "left": [-1.4 + gap, 1.0]}
    assert not disc_in_wall(UMAZE, np.array(clear[side]), AGENT_RADIUS)


def test_an_unknown_mode_is_named() -> None:
    with pytest.raises(ValueError) as error:
        feasibility_penalty(UMAZE, _segment((1, 1), (1, 3), 4), mode="sum")
    assert str(error.value) == "unknown feasibility mode 'sum'; use any, prefix or count"


@pytest.mark.parametrize("mode", ["any", "prefix", "count"])
def test_a_batch_of_batches_scores_each_plan_as_on_its_own(mode: str) -> None:
    plans = np.stack(
        [
            _segment((1, 1), (3, 1), 6),  # through the wall row
            _segment((1, 1), (1, 3), 6),  # clear
            _segment((3, 1), (3, 3), 6),  # clear
            _segment((1, 3), (1, 1), 6) + np.array([0.0, -0.45]),  # grazes the wall below late
            _segment((1, 1), (1, 2), 6) + np.array([0.0, 1.0]),  # in the top wall throughout
            _segment((2, 3), (1, 3), 6),  # clear
        ]
    ).reshape(2, 3, 6, 2)
    batched = feasibility_penalty(UMAZE, plans, mode)
    assert batched.shape == (2, 3) and batched.dtype == np.float64
    single = [[feasibility_penalty(UMAZE, plan, mode) for plan in row] for row in plans]
    np.testing.assert_array_equal(batched, single)
    if mode == "prefix":  # the plans that touch are told apart
        assert len(set(batched.ravel().tolist())) >= 3
