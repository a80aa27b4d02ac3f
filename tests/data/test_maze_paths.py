"""Goal-directed maze paths: where they end, how long they are, and plans that rest."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from stp.data.episodes import DatasetError, Episodes
from stp.data.maze_paths import first_arrival_paths, goal_directed_paths, goal_passes
from stp.data.windows import WindowDataset, returns_to_go

GOAL = np.array([0.0, 0.0])


def stream(x: np.ndarray, episode_ends: list[int] | None = None) -> Episodes:
    """A point moving along x at y = 0 (velocity 1), rewarded within 0.5 of the origin."""
    n = len(x)
    observations = np.stack([x, np.zeros(n), np.ones(n), np.zeros(n)], axis=1)
    ends = np.zeros(n, dtype=bool)
    ends[episode_ends or []] = True
    return Episodes.from_flat(
        observations=observations,
        actions=np.zeros((n, 2)),
        rewards=(np.abs(x) <= 0.5).astype(np.float32),
        terminals=np.zeros(n, dtype=bool),
        episode_ends=ends,
    )


def test_goal_passes_finds_each_run_inside_the_radius() -> None:
    distance = np.array([2.0, 0.4, 0.1, 0.6, 3.0, 0.2, 0.3])
    assert goal_passes(distance, 0.5) == [(1, 2), (5, 6)]
    assert goal_passes(np.array([1.0, 2.0]), 0.5) == []


def test_paths_end_at_the_closest_approach_of_each_pass() -> None:
    # Two passes through the goal: x = -3 .. 3 then back 3 .. -3, steps of 0.25.
    x = np.concatenate([np.arange(-3, 3.01, 0.25), np.arange(3, -3.01, -0.25)])
    paths = goal_directed_paths(stream(x), GOAL, 0.5, max_path_length=1000, continuous=True)
    assert paths.num_episodes == 2
    last = paths.starts + paths.lengths - 1
    np.testing.assert_allclose(paths.observations[last, 0], [0.0, 0.0])
    # The first path starts at the stream's start, the second right after the first's end.
    assert paths.starts[0] == 0 and paths.lengths[0] == 13
    np.testing.assert_allclose(paths.observations[13, 0], 0.25)
    # Real states are never edited: the velocity at the end is still the data's.
    np.testing.assert_allclose(paths.observations[last, 2], 1.0)
    assert not paths.terminals.any()


def test_paths_keep_at_most_max_path_length_steps_before_the_goal() -> None:
    x = np.arange(-10, 0.01, 0.25)
    paths = goal_directed_paths(stream(x), GOAL, 0.5, max_path_length=5, continuous=True)
    assert paths.lengths.tolist() == [5]
    np.testing.assert_allclose(paths.observations[:, 0], [-1.0, -0.75, -0.5, -0.25, 0.0])


def test_separate_episodes_are_cut_on_their_own_unless_continuous() -> None:
    # Episode 0 wanders away from the goal, episode 1 reaches it.
    x = np.concatenate([np.arange(1, 3.01, 0.5), np.arange(-2, 0.01, 0.5)])
    episodes = stream(x, episode_ends=[4])
    alone = goal_directed_paths(episodes, GOAL, 0.5, 1000, continuous=False)
    assert alone.lengths.tolist() == [5]  # episode 1 only
    joined = goal_directed_paths(episodes, GOAL, 0.5, 1000, continuous=True)
    assert joined.lengths.tolist() == [10]  # the stream from its start


def test_a_file_that_never_reaches_the_goal_is_refused() -> None:
    with pytest.raises(DatasetError, match=r"no step comes within 0\.5.*maze-paths arrivals"):
        goal_directed_paths(stream(np.arange(2, 5.0, 0.5)), GOAL, 0.5, 100, continuous=True)


def test_windows_past_the_end_rest_at_the_last_position() -> None:
    x = np.arange(-3, 0.01, 0.5)  # 7 steps, ending on the goal with velocity 1
    episodes = stream(x, episode_ends=[6])
    ds = WindowDataset(episodes, horizon=4, stride=2, discount=1.0, rest_dims=(2, 3))
    raw = ds.normalizer.unnormalize(ds._states[ds.window_indices(torch.tensor([4]))])[0]
    # Steps 4, 6 are real; the two tokens past the end hold x = 0 at rest.
    np.testing.assert_allclose(raw[:, 0].numpy(), [-1.0, 0.0, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(raw[:, 2].numpy(), [1.0, 1.0, 0.0, 0.0], atol=1e-6)
    assert len(ds) == 7  # padding rows are never drawn as window starts
    plain = WindowDataset(episodes, horizon=4, stride=2, discount=1.0)
    raw_plain = plain.normalizer.unnormalize(plain._states[plain.window_indices(torch.tensor([4]))])
    np.testing.assert_allclose(raw_plain[0, :, 2].numpy(), [1.0, 1.0, 1.0, 1.0], atol=1e-6)


def test_shifted_reward_with_gamma_one_counts_the_steps_to_the_goal() -> None:
    x = np.arange(-3, 0.01, 0.5)  # rewarded on the last two steps (|x| <= 0.5)
    rtg = returns_to_go(stream(x), discount=1.0, absorbing_end=True, reward_shift=-1.0)
    np.testing.assert_allclose(rtg, [-5, -4, -3, -2, -1, 0, 0])


def collection(pieces: list[tuple[int, bool]], resets: tuple[int, ...] = ()) -> Episodes:
    """AntMaze-style episodes as the loaders give them: (length, ends on an arrival).

    The ant stands 5 away from the goal at (0, 0), except on the first step after an
    arrival, which is on the goal unless the piece is in `resets` (a new collection
    episode began there, which no flag records). The last state dimension is the row.
    """
    n = sum(length for length, _ in pieces)
    ends, terminals = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    last = np.cumsum([length for length, _ in pieces]) - 1
    ends[last] = True
    terminals[last[[arrives for _, arrives in pieces]]] = True
    row = np.arange(n, dtype=np.float32)
    xy = np.full((n, 2), 5.0, dtype=np.float32)
    for piece in range(1, len(pieces)):
        if pieces[piece - 1][1] and piece not in resets:
            xy[last[piece - 1] + 1] = GOAL
    return Episodes.from_flat(
        observations=np.column_stack([xy, row]),
        actions=np.zeros((n, 2)),
        rewards=terminals.astype(np.float32),
        terminals=terminals,
        episode_ends=ends,
    )


def test_first_arrival_paths_keep_each_reaching_episode_up_to_its_first_arrival() -> None:
    # Episode A times out; B arrives at step 4, wanders, arrives again 3 steps later and
    # times out 2 steps after that; C arrives at its step 6; D times out.
    episodes = collection([(5, False), (4, True), (3, True), (2, False), (6, True), (8, False)])
    paths = first_arrival_paths(episodes, GOAL, 0.5)
    assert paths.lengths.tolist() == [4, 6]
    np.testing.assert_array_equal(paths.observations[:, 2], [5, 6, 7, 8, 14, 15, 16, 17, 18, 19])
    assert paths.terminals.tolist() == [False] * 3 + [True] + [False] * 5 + [True]
    # The critic's target: every step to the arrival costs 1, the arrival nothing.
    rtg = returns_to_go(paths, discount=1.0, absorbing_end=True, reward_shift=-1.0)
    np.testing.assert_allclose(rtg[:4], [-3, -2, -1, 0])


def test_first_arrival_paths_keep_an_episode_that_follows_one_ended_inside_the_goal() -> None:
    # A arrives at its step 4 and the collection episode ends there, inside the goal; B
    # begins outside the goal (a reset) and arrives at its step 3. Only where it begins
    # tells B from a continuation of A after its arrival, like C.
    pieces = [(4, True), (3, True), (2, True), (5, False)]
    after_a_reset = first_arrival_paths(collection(pieces, resets=(1,)), GOAL, 0.5)
    assert after_a_reset.lengths.tolist() == [4, 3]
    assert first_arrival_paths(collection(pieces), GOAL, 0.5).lengths.tolist() == [4]


def test_first_arrival_paths_refuse_a_file_that_never_arrives() -> None:
    with pytest.raises(DatasetError, match=r"no episode reaches the evaluation goal.*arrivals"):
        first_arrival_paths(collection([(5, False), (7, False)]), GOAL, 0.5)


def test_inverse_dynamics_tuples_and_statistics_come_from_id_episodes() -> None:
    steps = collection([(5, False), (4, True), (3, True), (2, False), (6, True), (8, False)])
    paths = first_arrival_paths(steps, GOAL, 0.5)
    ds = WindowDataset(paths, horizon=3, stride=2, discount=1.0, id_episodes=steps)
    np.testing.assert_allclose(ds.normalizer.mean, steps.observations.mean(0), rtol=1e-5)
    assert len(ds) == paths.num_transitions  # windows start only on the paths
    batch = ds.sample(512, torch.Generator().manual_seed(0))
    s = ds.normalizer.unnormalize(batch.id_states)[:, 2].numpy()
    s_next = ds.normalizer.unnormalize(batch.id_next_states)[:, 2].numpy()
    np.testing.assert_allclose(s_next - s, 2.0, atol=1e-4)  # s_{k+M} within k's episode
    # Tuples are drawn from the timed-out episodes too (A: rows 0..2, D: rows 20..25).
    assert (s < 3).any() and (s >= 20).any()
    with pytest.raises(DatasetError, match="inverse-dynamics episodes have 2-dim states"):
        odd = Episodes.from_flat(np.zeros((6, 2)), np.zeros((6, 2)), np.zeros(6),
                                 np.zeros(6, bool), np.zeros(6, bool))  # fmt: skip
        WindowDataset(paths, horizon=3, stride=2, discount=1.0, id_episodes=odd)


def test_the_public_loader_cuts_maze2d_data_into_goal_paths(tiny_data_dir) -> None:
    """Through `load_task_episodes`, as training reads them: every path is a slice of the
    stream that ends at its pass's closest approach to the goal, no longer than an
    evaluation episode, in stream order and without overlap."""
    from stp.data.sources import load_task_episodes
    from stp.envs.maze import D4RL_GOAL_RADIUS, MAZE_LAYOUTS
    from stp.tasks import get_task

    task = get_task("maze2d-umaze")
    read = dict(data_dir=tiny_data_dir, num_transitions=3000)
    stream_obs = load_task_episodes(task, maze_paths="arrivals", **read).observations
    paths = load_task_episodes(task, **read)
    goal = MAZE_LAYOUTS["umaze"].goal_xy
    distance = np.linalg.norm(stream_obs[:, :2] - goal, axis=1)
    passes = goal_passes(distance, D4RL_GOAL_RADIUS)
    assert paths.num_episodes == len(passes) >= 2
    previous_end = -1
    for start, length, (first, last) in zip(paths.starts, paths.lengths, passes, strict=True):
        path = paths.observations[start : start + length]
        where = int(np.flatnonzero((stream_obs == path[0]).all(axis=1))[0])
        np.testing.assert_array_equal(stream_obs[where : where + length], path)  # a slice
        end = where + length - 1
        assert where > previous_end  # in order, no overlap
        assert length <= task.episode_length
        assert end == first + int(np.argmin(distance[first : last + 1]))  # closest approach
        assert distance[end] <= D4RL_GOAL_RADIUS
        previous_end = end


def test_d4rl_frame_cell_centres_land_on_pointmazes() -> None:
    """D4RL's maze XML puts wall cell (i, j) at (i + 1, j + 1) and the particle's body at
    (1.2, 1.2), so qpos (i - 0.2, j - 0.2) is cell (i, j)'s centre."""
    from stp.data.sources import d4rl_maze_to_pointmaze
    from stp.envs.maze import MAZE_LAYOUTS

    layout = MAZE_LAYOUTS["large"]
    cells = layout.free_cells()
    qpos = cells.astype(np.float32) - 0.2
    obs = np.concatenate([qpos, np.zeros_like(qpos)], axis=1)
    mapped, _ = d4rl_maze_to_pointmaze(obs, np.zeros_like(qpos), layout.rows, layout.cols)
    centres = np.array([layout.cell_center(np.array(c)) for c in cells])
    np.testing.assert_allclose(mapped[:, :2], centres, atol=1e-5)


def test_a_step_on_the_radius_is_inside_the_goal() -> None:
    assert goal_passes(np.array([1.0, 0.5, 1.0, 0.5]), 0.5) == [(1, 1), (3, 3)]


def test_cut_paths_keep_their_source_and_carry_no_terminals() -> None:
    episodes = dataclasses.replace(stream(np.arange(-3, 0.01, 0.5)), source="maze.hdf5")
    paths = goal_directed_paths(episodes, GOAL, 0.5, max_path_length=2, continuous=True)
    assert paths.lengths.tolist() == [2]  # the shortest allowed path
    assert paths.source == "maze.hdf5"
    assert paths.terminals.dtype == bool and not paths.terminals.any()
    assert paths.lengths.dtype == np.int64 and paths.starts.dtype == np.int64


def test_a_path_never_ends_in_the_next_episode() -> None:
    # Episode A ends inside the goal disc at 0.25; B starts right on the goal's centre.
    x = np.array([-1.0, -0.75, -0.5, -0.25, 0.0, 1.0, 2.0])
    episodes = stream(x, episode_ends=[3])
    paths = goal_directed_paths(episodes, GOAL, 0.5, 1000, continuous=False)
    assert paths.lengths.tolist() == [4, 1]
    np.testing.assert_allclose(paths.observations[:, 0], [-1.0, -0.75, -0.5, -0.25, 0.0])


def test_refusals_are_exact_single_lines() -> None:
    with pytest.raises(ValueError) as error:
        goal_directed_paths(stream(np.zeros(3)), GOAL, 0.5, max_path_length=1, continuous=True)
    assert str(error.value) == "max_path_length must be at least 2, got 1"
    with pytest.raises(DatasetError) as error:
        goal_directed_paths(stream(np.arange(2, 5.0, 0.5)), GOAL, 0.5, 100, continuous=True)
    assert str(error.value) == (
        "<memory>: no step comes within 0.5 of the evaluation goal [0.0, 0.0], so no "
        "goal-directed path can be cut; check that the file is this maze's, or train on "
        "arrival-to-arrival episodes with --data.maze-paths arrivals"
    )
    with pytest.raises(DatasetError) as error:
        first_arrival_paths(collection([(5, False), (7, False)]), GOAL, 0.5)
    assert str(error.value) == (
        "<memory>: no episode reaches the evaluation goal (no terminal step), so no "
        "goal-reaching path can be cut; check that the file is this maze's, or train on all "
        "episodes with --data.maze-paths arrivals"
    )


@pytest.mark.parametrize(
    "offset,begins_a_new_episode",
    [(0.0, False), (0.5 + 5e-4, False), (0.5 + 3e-3, True), (1.0, True)],
)
def test_a_piece_after_an_arrival_is_a_new_episode_when_it_starts_off_the_goal(
    offset: float, begins_a_new_episode: bool
) -> None:
    """Off the goal disc by more than float32's rounding: a reset; on it: a continuation.
    The goal is away from the origin, so the distance is measured from it."""
    goal = np.array([3.0, -2.0])
    episodes = collection([(4, True), (3, True), (5, False)])
    xy = np.full((12, 2), 9.0, dtype=np.float32)
    xy[4] = goal + np.array([0.0, offset])  # the first step after A's arrival
    episodes = Episodes(
        observations=np.column_stack([xy, episodes.observations[:, 2]]),
        actions=episodes.actions,
        rewards=episodes.rewards,
        terminals=episodes.terminals,
        starts=episodes.starts,
        lengths=episodes.lengths,
        source="collection.hdf5",
    )
    paths = first_arrival_paths(episodes, goal, 0.5)
    assert paths.lengths.tolist() == ([4, 3] if begins_a_new_episode else [4])
    assert paths.source == "collection.hdf5"
