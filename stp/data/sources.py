"""Load a task's training data: our generated file, a D4RL file, or a Minari dataset."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from stp.data.checks import check_file_task
from stp.data.d4rl import load_d4rl, read_d4rl_attrs
from stp.data.episodes import DatasetError, Episodes
from stp.data.generation import generated_file
from stp.data.paths import d4rl_dataset_path
from stp.tasks import TaskSpec

if TYPE_CHECKING:
    from stp.envs.maze import MazeLayout


def missing_d4rl_file(task: TaskSpec, file: Path) -> DatasetError:
    """One line naming D4RL's file of `task`, where it goes and how to fetch it."""
    fetch = (
        f"on a connected machine fetch it with `wget -P {file.parent} {task.d4rl_url}`"
        if task.d4rl_url
        else f"copy D4RL's {file.name} there"
    )
    return DatasetError(
        f"{file}: no such file (D4RL's {task.d4rl_name} for {task.name}); {fetch}, set "
        "D4RL_DATASET_DIR to the folder that holds it, or pass --data.path FILE"
    )


def d4rl_maze_to_pointmaze(
    observations: np.ndarray, actions: np.ndarray, rows: int, cols: int
) -> tuple[np.ndarray, np.ndarray]:
    """D4RL maze2d (x, y, vx, vy) and (ax, ay) -> PointMaze's frame.

    D4RL's x runs along the map's rows and y along its columns, with cell (i, j)
    centred near (i - 0.2, j - 0.2) (from D4RL's maze XML; not checked against a live
    D4RL environment, whose mujoco-py does not install on current Python). PointMaze
    centres the map at the origin with x along the columns and y pointing up the rows;
    forces rotate like velocities.
    """
    row, col = observations[:, 0] + 0.2, observations[:, 1] + 0.2
    obs = np.empty_like(observations)
    obs[:, 0] = col + 0.5 - cols / 2
    obs[:, 1] = rows / 2 - 0.5 - row
    obs[:, 2] = observations[:, 3]
    obs[:, 3] = -observations[:, 2]
    act = np.stack([actions[:, 1], -actions[:, 0]], axis=1)
    return obs, act


def _to_pointmaze_task(task: TaskSpec, episodes: Episodes, from_d4rl_frame: bool) -> Episodes:
    """Maze2D episodes from elsewhere, in PointMaze's frame and rewarded like D4RL's eval.

    Rewards are relabelled against the fixed evaluation goal (1 within 0.5 of it), since
    Minari's PointMaze data were collected against moving goals with a 0.45 radius.
    """
    from stp.envs.maze import MAZE_LAYOUTS, goal_reward

    layout = MAZE_LAYOUTS[task.maze or ""]
    obs, act = episodes.observations, episodes.actions
    if from_d4rl_frame:
        obs, act = d4rl_maze_to_pointmaze(obs, act, layout.rows, layout.cols)
    rewards = goal_reward(layout, obs[:, :2])
    return dataclasses.replace(
        episodes,
        observations=obs.astype(np.float32),
        actions=act.astype(np.float32),
        rewards=rewards.astype(np.float32),
    )


def load_task_episodes(
    task: TaskSpec,
    source: str = "generated",
    path: Path | None = None,
    data_dir: Path | None = None,
    num_transitions: int | None = None,
    seed: int = 0,
    maze_paths: str = "goal",
    minari_id: str | None = None,
) -> Episodes:
    """The episodes `task`'s planner and critic train on (see `load_training_episodes`)."""
    plans, _ = load_training_episodes(
        task, source, path, data_dir, num_transitions, seed, maze_paths, minari_id
    )
    return plans


def load_training_episodes(
    task: TaskSpec,
    source: str = "generated",
    path: Path | None = None,
    data_dir: Path | None = None,
    num_transitions: int | None = None,
    seed: int = 0,
    maze_paths: str = "goal",
    minari_id: str | None = None,
) -> tuple[Episodes, Episodes]:
    """(plans, steps): what the planner and critic learn from, and what the inverse
    dynamics and the state statistics do (the same object except on AntMaze's goal paths).

    Read from `path` or the Minari dataset `minari_id` if given, else from `source`
    (with the task's own D4RL file or Minari id). A maze2d file that is not one of ours
    (no `generator` attribute) is taken to be D4RL's and converted to PointMaze's frame.
    With `maze_paths="goal"` (data/maze_paths.py) Maze2D's stream is cut into paths that
    end at the evaluation goal, and AntMaze keeps for its plans only the episodes that
    reach it, up to the arrival; `"arrivals"` keeps the file's episodes. Kitchen data
    become the 30-dim state with D4RL's rewards (data/kitchen.py).
    """
    if path is not None and minari_id is not None:
        raise DatasetError(
            f"both --data.path {path} and --data.minari-id {minari_id} name a dataset; "
            "pass one of them"
        )
    if maze_paths not in ("goal", "arrivals"):
        raise DatasetError(f"unknown maze_paths {maze_paths!r}; use goal or arrivals")
    if task.domain == "antmaze":  # positions in the frame of the data's own environment
        environment = recorded_environment(task, source, path, minari_id)
        task = dataclasses.replace(task, environment=environment)
    episodes, continuous = _load_episodes(
        task, source, path, data_dir, num_transitions, seed, minari_id
    )
    if task.domain == "kitchen":
        from stp.data.kitchen import kitchen_task_episodes

        episodes = kitchen_task_episodes(task, episodes)
    if task.domain not in ("maze2d", "antmaze") or maze_paths == "arrivals":
        return episodes, episodes
    from stp.data.maze_paths import first_arrival_paths, goal_directed_paths

    if task.domain == "antmaze":
        from stp.envs.antmaze import D4RL_GOAL_RADIUS, mean_goal_xy

        goal_xy = mean_goal_xy(_layout(task))
        return first_arrival_paths(episodes, goal_xy, D4RL_GOAL_RADIUS), episodes
    from stp.envs.maze import D4RL_GOAL_RADIUS, MAZE_LAYOUTS

    goal = MAZE_LAYOUTS[task.maze or ""].goal_xy
    # A path longer than an evaluation episode cannot show how to reach the goal in one.
    paths = goal_directed_paths(
        episodes, goal, D4RL_GOAL_RADIUS, task.episode_length, continuous=continuous
    )
    return paths, paths


def relabel_antmaze(task: TaskSpec, episodes: Episodes) -> Episodes:
    """AntMaze episodes rewarded (and ended) at the evaluation goal, as D4RL relabelled them.

    Minari's AntMaze rewards refer to the goals its collector was sent to, not to the
    evaluation goal. Each step's reward is recomputed from the next step's position
    (the episode's own last step from its last position, one step early), 1 within 0.5
    of the evaluation goal's expected position, and such a step is terminal.
    """
    from stp.data.generate.antmaze import relabel_rewards

    xy = episodes.observations[:, :2]
    ends = episodes.episode_ends()
    next_xy = np.where(ends[:, None], xy, np.roll(xy, -1, axis=0))
    rewards = relabel_rewards(next_xy, _layout(task))
    return Episodes.from_flat(
        episodes.observations, episodes.actions, rewards, rewards > 0, ends, episodes.source
    )


def recorded_environment(
    task: TaskSpec, source: str, path: Path | None, minari_id: str | None
) -> str | None:
    """Which AntMaze the data were recorded in, and so where a run on them is evaluated:
    Minari's in gymnasium-robotics', D4RL's files and ours in D4RL's. None off AntMaze."""
    if task.domain != "antmaze":
        return None
    minari = minari_id is not None or (source == "minari" and path is None)
    return "gymnasium-robotics" if minari else "d4rl"


def _check_recorded_in_d4rl_antmaze(task: TaskSpec, attrs: dict, path: Path) -> None:
    """A file of ours records its AntMaze; one from gymnasium-robotics' ant is refused."""
    if "generator" in attrs and attrs.get("environment") != "d4rl":
        raise DatasetError(
            f"{path}: collected in gymnasium-robotics' AntMaze by stp's 0.1 generator, not in "
            f"D4RL's, where {task.name} is evaluated; delete it and run "
            f"`stp data generate {task.name}`"
        )


def _layout(task: TaskSpec) -> MazeLayout:
    """The AntMaze task's wall map, in the frame of the environment its data come from."""
    from stp.envs.layouts import task_layout

    layout = task_layout(task)
    assert layout is not None, task.name
    return layout


def _load_episodes(
    task: TaskSpec,
    source: str,
    path: Path | None,
    data_dir: Path | None,
    num_transitions: int | None,
    seed: int,
    minari_id: str | None = None,
) -> tuple[Episodes, bool]:
    """The file's episodes, and whether they form one stream (D4RL-style maze files)."""
    if path is not None:
        episodes = load_d4rl(path)
        attrs = read_d4rl_attrs(path)
        check_file_task(task, attrs, str(path))
        if task.domain == "maze2d" and "generator" not in attrs:
            episodes = _to_pointmaze_task(task, episodes, from_d4rl_frame=True)
        if task.domain == "antmaze":
            _check_recorded_in_d4rl_antmaze(task, attrs, path)
        return episodes, True
    if minari_id is not None:
        source = "minari"  # a named Minari dataset overrides the source
    if source == "generated":
        n, file = generated_file(task, num_transitions, seed, data_dir)
        if not file.is_file():
            raise DatasetError(
                f"{file}: not generated yet; run `stp data generate {task.name}"
                + (f" --num-transitions {n}" if n is not None else "")
                + f" --seed {seed}"
                + (f" --data-dir {data_dir}`" if data_dir is not None else "`")
            )
        attrs = read_d4rl_attrs(file)
        check_file_task(task, attrs, str(file))
        if task.domain == "antmaze":
            _check_recorded_in_d4rl_antmaze(task, attrs, file)
        return load_d4rl(file), True
    if source == "d4rl":
        file = d4rl_dataset_path(task.d4rl_name, task.d4rl_url)
        if not file.is_file():
            raise missing_d4rl_file(task, file)
        episodes = load_d4rl(file)
        if task.domain == "maze2d":
            episodes = _to_pointmaze_task(task, episodes, from_d4rl_frame=True)
        return episodes, True
    if source == "minari":
        from stp.data.minari import load_minari

        dataset_id = minari_id or task.minari_id
        if dataset_id is None:
            raise DatasetError(
                f"{task.name}: Minari hosts no such dataset; name a local one with "
                "--data.minari-id ID, or pass a D4RL file with --data.path"
            )
        episodes = load_minari(dataset_id, with_position=task.domain == "antmaze")
        if task.domain == "maze2d":
            episodes = _to_pointmaze_task(task, episodes, from_d4rl_frame=False)
        if task.domain == "antmaze":
            episodes = relabel_antmaze(task, episodes)
        return episodes, False
    raise DatasetError(f"unknown data source {source!r}; use generated, d4rl or minari")
