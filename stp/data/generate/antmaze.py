"""AntMaze data made the way D4RL made antmaze-v2's (its generate_ant_maze_datasets.py),
in D4RL's AntMaze (envs/antmaze.py) with an ant of D4RL's physics.

Each 1001-step episode starts in a random free cell (with D4RL's start noise) and
commands one goal: for "play" one of D4RL's hand-picked goal cells, for "diverse" any
free cell. At every step the next cell of a breadth-first-search path to the goal cell
is the waypoint (its centre plus D4RL's U(0, 1) jitter, the goal itself in the goal's
cell), and the low-level ant (data/generate/ant_policy.py) walks towards it; its mean
action gets N(0, 0.2^2) noise, clipped to [-1, 1], as D4RL's `--noisy` collection did.
The episode does not end at the goal. Afterwards rewards and terminals are relabelled
against the evaluation goal: 1 (and terminal) where the next position is within 0.5 of
the evaluation goal's expected position. As in D4RL's files, `infos/qpos` and
`infos/qvel` are the state after the step, and the stored float32 action is the one
executed.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch
from tqdm import tqdm

from stp.envs.ant_direction import direction_frame
from stp.envs.antmaze import (
    ANTMAZE_LAYOUTS,
    D4RL_GOAL_RADIUS,
    PLAY_GOAL_CELLS,
    AntMazeEnv,
    mean_goal_xy,
)
from stp.envs.maze import MazeLayout
from stp.envs.maze_controller import grid_distances

if TYPE_CHECKING:
    from stable_baselines3 import SAC

ACTION_NOISE = 0.2  # D4RL's --noisy collection
COLLECTION_EPISODE_STEPS = 1001  # D4RL's script: a timeout once ts reaches 1000, counted from 0
WAYPOINT_JITTER = 1.0  # D4RL's _rowcol_to_xy(add_random_noise=True): U(0, 0.25 x 4) per axis
_NEIGHBOURS = ((1, 0), (-1, 0), (0, 1), (0, -1))


class BFSWaypoints:
    """D4RL's navigation policy: head for the next cell of a shortest grid path, from the
    cell D4RL's controller places the ant in (`controller_cell`)."""

    def __init__(self, layout: MazeLayout, rng: np.random.Generator):
        if layout.origin_cell is None:
            raise ValueError(f"{layout.name}: D4RL's waypoints need a layout in D4RL's frame")
        self.layout = layout
        self.rng = rng
        self._distances: dict[tuple[int, int], np.ndarray] = {}

    def controller_cell(self, xy: np.ndarray) -> tuple[int, int]:
        """D4RL's `_xy_to_rowcol`: (int(r0 + max(y, 1e-4) / s), int(c0 + max(x, 1e-4) / s)),
        which truncates where rounding was meant, so the ant counts as in a cell from that
        cell's centre to half a cell past it. It keeps the ant heading for a cell's centre
        until it is there: through a dead-end corridor's last cell (medium's evaluation
        goal) it walks to the centre before it turns (measured: medium-play holds 23
        goal-reaching paths, 182 steps in all, with the true cell; 156 paths, 30.9k steps,
        with this)."""
        assert self.layout.origin_cell is not None
        r0, c0 = self.layout.origin_cell
        x, y = (max(float(v), 1e-4) / self.layout.cell_size for v in xy)
        return int(r0 + y), int(c0 + x)

    def waypoint(
        self, xy: np.ndarray, goal_cell: tuple[int, int], goal_xy: np.ndarray
    ) -> np.ndarray:
        """The point the ant walks towards from `xy` on its way to `goal_cell`."""
        if goal_cell not in self._distances:
            self._distances[goal_cell] = grid_distances(self.layout, goal_cell)
        dist = self._distances[goal_cell]
        row, col = self.controller_cell(xy)
        here = dist[row, col] if self._free(row, col) else np.inf
        if here == 0:
            return goal_xy
        options = [(row + dr, col + dc) for dr, dc in _NEIGHBOURS if self._free(row + dr, col + dc)]
        if not options:  # pushed into a wall cell's edge: make for the nearest free cell
            return goal_xy
        nxt = min(options, key=lambda c: dist[c])
        if nxt == goal_cell:
            return goal_xy
        jitter = self.rng.uniform(0.0, WAYPOINT_JITTER, 2) * self.layout.row_axis
        return self.layout.cell_center(np.array(nxt)) + jitter

    def _free(self, row: int, col: int) -> bool:
        inside = 0 <= row < self.layout.rows and 0 <= col < self.layout.cols
        return inside and not self.layout.walls[row, col]


def noisy_actions(
    policy: SAC,
    navigators: list[BFSWaypoints],
    obs: np.ndarray,
    goal_cells: list[tuple[int, int]],
    envs: list[AntMazeEnv],
    noise: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """The ant's mean action towards each environment's next waypoint, plus N(0, noise^2)
    noise, clipped to the action box."""
    waypoints = np.stack(
        [nav.waypoint(obs[i, :2], goal_cells[i], envs[i].goal) for i, nav in enumerate(navigators)]
    )
    mean = actions_towards(policy, obs, waypoints)
    return np.clip(mean + rng.normal(0.0, noise, mean.shape), -1.0, 1.0)


def actions_towards(policy: SAC, obs: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(N, 29) D4RL-layout states, (N, 2) x, y targets -> the ant's (N, 8) mean actions,
    each commanded along the unit direction from its x, y to its target."""
    directions = np.empty((len(obs), 2))
    for i in range(len(obs)):
        offset = targets[i] - obs[i, :2]
        directions[i] = offset / max(float(np.linalg.norm(offset)), 1e-6)
    mean, _ = policy.predict(direction_frame(obs[:, 2:], directions), deterministic=True)
    return np.asarray(mean, dtype=np.float64)


def goal_cells(maze: str, kind: str) -> list[tuple[int, int]]:
    """The cells a collection episode may command: D4RL's "play" goals or any free cell."""
    if kind == "play":
        return list(PLAY_GOAL_CELLS[maze])
    if kind == "diverse":
        return [(int(row), int(col)) for row, col in ANTMAZE_LAYOUTS[maze].free_cells()]
    raise ValueError(f"unknown AntMaze dataset kind {kind!r}; use play or diverse")


def relabel_rewards(next_xy: np.ndarray, layout: MazeLayout) -> np.ndarray:
    """1.0 where the next position is within 0.5 of the evaluation goal's expected position."""
    distance = np.linalg.norm(next_xy - mean_goal_xy(layout), axis=-1)
    return (distance <= D4RL_GOAL_RADIUS).astype(np.float32)


def collect_antmaze(
    policy: SAC,
    maze: str,
    kind: str,
    num_transitions: int,
    seed: int,
    episode_length: int = COLLECTION_EPISODE_STEPS,
    num_envs: int = 16,
    progress: bool = True,
) -> tuple[dict[str, np.ndarray], float]:
    """`num_transitions` D4RL-style transitions, and the share of episodes that reached
    their commanded goal.

    `num_envs` environments step together so the policy runs on batches; each keeps its
    own stream of whole episodes (the last one cut), and the streams are concatenated.
    """
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    layout = ANTMAZE_LAYOUTS[maze]
    targets = goal_cells(maze, kind)
    starts = [(int(row), int(col)) for row, col in layout.free_cells()]
    envs = [AntMazeEnv(layout, terminate_on_success=False) for _ in range(num_envs)]
    navigators = [BFSWaypoints(layout, np.random.default_rng(rng.integers(2**63))) for _ in envs]
    keys = ["observations", "actions", "next_observations"]
    keys += ["infos/goal", "infos/qpos", "infos/qvel"]
    streams: list[dict[str, list[np.ndarray]]] = [{k: [] for k in keys} for _ in envs]
    ends: list[list[bool]] = [[] for _ in envs]

    def new_episode(i: int) -> tuple[np.ndarray, tuple[int, int]]:
        goal_cell = targets[rng.integers(len(targets))]
        start = starts[rng.integers(len(starts))]
        while start == goal_cell and len(starts) > 1:
            start = starts[rng.integers(len(starts))]
        options = {"reset_cell": start, "goal_cell": goal_cell}
        obs, _ = envs[i].reset(seed=int(rng.integers(2**31)), options=options)
        return obs, goal_cell

    episodes = [new_episode(i) for i in range(num_envs)]
    obs = np.stack([o for o, _ in episodes])
    goals = [g for _, g in episodes]
    elapsed = np.zeros(num_envs, dtype=np.int64)
    per_env = -(-num_transitions // num_envs)
    desc = f"collect antmaze-{maze}-{kind}"
    bar = tqdm(total=per_env * num_envs, desc=desc, disable=not progress)
    for _ in range(per_env):
        actions = noisy_actions(policy, navigators, obs, goals, envs, ACTION_NOISE, rng)
        actions = actions.astype(np.float32)  # stored as float32: step with exactly that
        for i, env in enumerate(envs):
            next_obs, _, _, _, _ = env.step(actions[i])
            qpos, qvel = env.data.qpos.copy(), env.data.qvel.copy()  # after the step, as D4RL
            values = (obs[i].copy(), actions[i], next_obs, env.goal.copy(), qpos, qvel)
            for key, value in zip(keys, values, strict=True):
                streams[i][key].append(np.asarray(value, dtype=np.float32))
            elapsed[i] += 1
            ends[i].append(bool(elapsed[i] >= episode_length))
            if elapsed[i] >= episode_length:
                next_obs, goals[i] = new_episode(i)
                elapsed[i] = 0
            obs[i] = next_obs
        bar.update(num_envs)
    bar.close()
    for env in envs:
        env.close()
    for stream_ends in ends:
        stream_ends[-1] = True  # each stream's last episode is cut here
    arrays = {k: np.concatenate([np.stack(s[k]) for s in streams])[:num_transitions] for k in keys}
    episode_ends = np.concatenate([np.asarray(e) for e in ends])[:num_transitions]
    episode_ends[-1] = True
    next_xy = arrays["next_observations"][:, :2]
    success = commanded_goal_success(next_xy, arrays["infos/goal"], episode_ends)
    arrays["rewards"] = relabel_rewards(next_xy, layout)
    arrays["terminals"] = arrays["rewards"] > 0
    arrays["timeouts"] = episode_ends & ~arrays["terminals"]
    return arrays, success


def commanded_goal_success(next_xy: np.ndarray, goals: np.ndarray, ends: np.ndarray) -> float:
    """Share of episodes in which the collecting ant came within 0.5 of its commanded goal.

    `ends` marks every episode's last step; episodes cut by the end of collection count.
    """
    last = np.flatnonzero(ends)
    first = np.r_[0, last[:-1] + 1]
    hits = (np.linalg.norm(next_xy - goals, axis=1) <= D4RL_GOAL_RADIUS).astype(np.int8)
    return float((np.maximum.reduceat(hits, first) > 0).mean())


def waypoint_following_success(
    policy: SAC,
    maze: str,
    episodes: int,
    seed: int,
    action_noise: float = 0.0,
    episode_length: int = 1000,
) -> tuple[float, float]:
    """How well the collecting ant follows BFS waypoints on D4RL's evaluation task.

    Episodes start at cell (1, 1) with the goal at the evaluation cell (D4RL's protocol,
    the episode ending on arrival); returns the success rate and the mean steps of the
    successful episodes (NaN if none).
    """
    rng = np.random.default_rng(seed)
    layout = ANTMAZE_LAYOUTS[maze]
    envs = [AntMazeEnv(layout) for _ in range(episodes)]
    navigators = [BFSWaypoints(layout, np.random.default_rng(rng.integers(2**63))) for _ in envs]
    obs = np.stack([env.reset(seed=seed + i)[0] for i, env in enumerate(envs)])
    done = np.zeros(episodes, dtype=bool)
    arrival = np.full(episodes, np.nan)
    for step in range(episode_length):
        goals = [layout.goal_cell] * episodes
        actions = noisy_actions(policy, navigators, obs, goals, envs, action_noise, rng)
        for i in np.flatnonzero(~done):
            obs[i], _, terminated, _, _ = envs[i].step(actions[i])
            if terminated:
                done[i], arrival[i] = True, step + 1
        if done.all():
            break
    for env in envs:
        env.close()
    mean_steps = float(np.nanmean(arrival)) if done.any() else float("nan")
    return float(done.mean()), mean_steps
