"""Goal-directed maze training paths, as the pipeline the paper builds on cuts them.

D4RL's maze2d stream never resets: its `timeouts` mark the collecting controller's
arrivals at random goal cells, so arrival-to-arrival episodes head for the evaluation
goal only about once in 26 (Medium) or 46 (Large). Diffusion Veteran's maze2d dataset
instead ends a path where the stream reaches the evaluation goal and keeps at most
`max_path_length` steps before it, so every training plan heads for that goal.

A path ends at the step of each pass through the goal disc that comes closest to the
goal's centre, so that plans end at the goal, not on the disc's edge still moving;
`WindowDataset(rest_dims=...)` then pads the plan tokens after that end with the same
position at rest, without editing any real state.

AntMaze (`first_arrival_paths`): Diffusion Veteran's antmaze planner dataset keeps only
the collection episodes that reach the evaluation goal, each cut at its first step
rewarded there (D4RL's terminal); the inverse dynamics learn from every episode.
"""

from __future__ import annotations

import numpy as np

from stp.data.episodes import DatasetError, Episodes


def goal_passes(distance: np.ndarray, radius: float) -> list[tuple[int, int]]:
    """(first, last) index of each run of steps within `radius` of the goal."""
    inside = np.concatenate([[False], distance <= radius, [False]])
    edges = np.flatnonzero(np.diff(inside.astype(np.int8)))
    return list(zip(edges[::2].tolist(), (edges[1::2] - 1).tolist(), strict=True))


def goal_directed_paths(
    episodes: Episodes,
    goal_xy: np.ndarray,
    radius: float,
    max_path_length: int,
    continuous: bool,
) -> Episodes:
    """Paths that each end at their closest approach to `goal_xy`, at most `max_path_length` long.

    `continuous` reads the whole file as one stream (D4RL's and our generated maze
    files: episodes there are cut only at arrivals at random goals); otherwise each
    episode (a Minari reset) is cut on its own. Steps after a stream's last goal pass,
    or more than `max_path_length` before a pass, are left out.
    """
    if max_path_length < 2:
        raise ValueError(f"max_path_length must be at least 2, got {max_path_length}")
    if continuous:
        segments = [(0, episodes.num_transitions)]
    else:
        ends = episodes.starts + episodes.lengths
        segments = list(zip(episodes.starts.tolist(), ends.tolist(), strict=True))
    distance = np.linalg.norm(episodes.observations[:, :2] - goal_xy, axis=1)
    path_starts, path_lengths = [], []
    for seg_start, seg_end in segments:
        begin = seg_start  # the first step not yet in a path
        for first, last in goal_passes(distance[seg_start:seg_end], radius):
            end = (
                seg_start
                + first
                + int(np.argmin(distance[seg_start + first : seg_start + last + 1]))
            )
            start = max(begin, end - max_path_length + 1)
            path_starts.append(start)
            path_lengths.append(end + 1 - start)
            begin = end + 1
    if not path_starts:
        raise DatasetError(
            f"{episodes.source}: no step comes within {radius} of the evaluation goal "
            f"{goal_xy.tolist()}, so no goal-directed path can be cut; check that the file "
            "is this maze's, or train on arrival-to-arrival episodes with "
            "--data.maze-paths arrivals"
        )
    index = np.concatenate(
        [np.arange(s, s + n) for s, n in zip(path_starts, path_lengths, strict=True)]
    )
    lengths = np.asarray(path_lengths, dtype=np.int64)
    return Episodes(
        observations=episodes.observations[index],
        actions=episodes.actions[index],
        rewards=episodes.rewards[index],
        terminals=np.zeros(len(index), dtype=bool),
        starts=np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64),
        lengths=lengths,
        source=episodes.source,
    )


def first_arrival_paths(episodes: Episodes, goal_xy: np.ndarray, radius: float) -> Episodes:
    """Each collection episode that reaches the evaluation goal, up to its first arrival.

    The loaders end an AntMaze episode at every arrival (a terminal step), so a path is a
    piece that ends on a terminal and begins a collection episode. No flag marks a
    collection episode that ended inside the goal, but an arrival is rewarded for where
    it leads: a piece that continues one starts within `radius` of `goal_xy`, so a piece
    after an arrival that starts outside the goal disc began a new collection episode.
    What an episode does after arriving is left out.
    """
    ends = episodes.starts + episodes.lengths - 1
    arrives = episodes.terminals[ends]
    first_xy = episodes.observations[episodes.starts[1:], :2]
    # The tolerance absorbs float32 storage of the positions the rewards were computed on.
    reset = np.linalg.norm(first_xy - goal_xy, axis=1) > radius + 1e-3
    begins_episode = np.concatenate([[True], ~arrives[:-1] | reset])
    keep = np.flatnonzero(arrives & begins_episode)
    if not len(keep):
        raise DatasetError(
            f"{episodes.source}: no episode reaches the evaluation goal (no terminal step), "
            "so no goal-reaching path can be cut; check that the file is this maze's, or "
            "train on all episodes with --data.maze-paths arrivals"
        )
    starts, lengths = episodes.starts[keep], episodes.lengths[keep]
    index = np.concatenate([np.arange(s, s + n) for s, n in zip(starts, lengths, strict=True)])
    return Episodes(
        observations=episodes.observations[index],
        actions=episodes.actions[index],
        rewards=episodes.rewards[index],
        terminals=episodes.terminals[index],
        starts=np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64),
        lengths=lengths.astype(np.int64),
        source=episodes.source,
    )
