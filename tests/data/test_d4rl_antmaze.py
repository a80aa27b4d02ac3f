"""D4RL's antmaze-v2 files train and are evaluated in D4RL's AntMaze; Minari's runs are
evaluated in gymnasium-robotics' AntMaze, where they were recorded."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from stp.cli import main
from stp.data.episodes import DatasetError
from stp.data.sources import load_training_episodes
from stp.envs.antmaze import ANTMAZE_LAYOUTS, AntMazeEnv, mean_goal_xy
from stp.envs.gym_antmaze import GymAntMazeEnv
from stp.runs.config import DataConfig, TrainConfig, resolve_config, run_task
from stp.runs.run_dir import read_config
from stp.tasks import get_task

STEPS = 300  # transitions in the small file: one 1001-step episode cut short
ARRIVAL = 280  # the step whose next state is put on the goal (a path of a quarter plan)


def write_d4rl_antmaze_file(path: Path) -> Path:
    """A small antmaze-medium-play-v2 file in D4RL's exact layout, recorded in D4RL's
    AntMaze: float32 arrays, bool flags, `infos/qpos` / `infos/qvel` after the step, and
    v2's relabelled rewards (= terminals) within 0.5 of the evaluation goal."""
    layout = ANTMAZE_LAYOUTS["medium"]
    env = AntMazeEnv(layout, terminate_on_success=False)
    obs, info = env.reset(seed=0, options={"reset_cell": (6, 4), "goal_cell": (6, 5)})
    rng = np.random.default_rng(0)
    goal = mean_goal_xy(layout)
    keys = ("observations", "actions", "infos/goal", "infos/qpos", "infos/qvel")
    rows: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    next_xy = []
    for t in range(STEPS):
        action = rng.uniform(-1, 1, 8).astype(np.float32)
        if t == ARRIVAL:  # a jump onto the goal, so the file holds one goal-reaching path
            qpos = env.data.qpos.copy()
            qpos[:2] = goal
            env.set_state(qpos, env.data.qvel.copy())
        next_obs, *_ = env.step(action)
        for key, value in zip(
            keys, (obs, action, info["goal"], env.data.qpos, env.data.qvel), strict=True
        ):
            rows[key].append(np.asarray(value, dtype=np.float32))
        next_xy.append(next_obs[:2])
        obs = next_obs
    arrays = {k: np.stack(v) for k, v in rows.items()}
    rewards = (np.linalg.norm(np.array(next_xy) - goal, axis=1) <= 0.5).astype(np.float32)
    timeouts = np.zeros(STEPS, bool)
    timeouts[-1] = True
    with h5py.File(path, "w") as f:  # D4RL's writer: plain datasets, no attributes
        for key, value in arrays.items():
            f.create_dataset(key, data=value)
        f.create_dataset("rewards", data=rewards)
        f.create_dataset("terminals", data=rewards > 0)
        f.create_dataset("timeouts", data=timeouts)
    return path


def test_a_d4rl_antmaze_file_loads_in_d4rl_frame_with_its_v2_labels(tmp_path: Path):
    path = write_d4rl_antmaze_file(tmp_path / "antmaze-medium-play-v2.hdf5")
    plans, steps = load_training_episodes(get_task("antmaze-medium-play"), path=path)
    assert steps.num_transitions == STEPS and steps.obs_dim == 29
    assert steps.rewards[ARRIVAL] == 1.0 and steps.terminals[ARRIVAL]
    # The goal path is the arrival's episode up to the arrival, positions as stored.
    assert plans.lengths.tolist() == [ARRIVAL + 1]
    with h5py.File(path) as f:
        np.testing.assert_array_equal(plans.observations, f["observations"][: ARRIVAL + 1])


def test_d4rl_file_trains_and_evaluates_in_d4rl_antmaze(tmp_path: Path, capsys):
    path = write_d4rl_antmaze_file(tmp_path / "antmaze-medium-play-v2.hdf5")
    run_dir = tmp_path / "run"
    main([
        "train", "antmaze-medium-play", "--data.path", str(path), "--steps", "3",
        "--batch-size", "8", "--run-dir", str(run_dir),
    ])  # fmt: skip
    assert read_config(run_dir).environment == "d4rl"
    assert isinstance(run_task(read_config(run_dir)).make_env().unwrapped, AntMazeEnv)
    main([
        "evaluate", str(run_dir), "--episodes", "1", "--candidates", "2", "--no-plot",
    ])  # fmt: skip
    out = capsys.readouterr().out
    assert "antmaze-medium-play" in out
    result = json.loads(next((run_dir / "eval").glob("*.json")).read_text())
    assert result["episodes"] == 1


def test_each_source_is_evaluated_where_it_was_recorded():
    base = TrainConfig(task="antmaze-large-diverse")
    sources = [
        (DataConfig(), "d4rl"),
        (DataConfig(source="d4rl"), "d4rl"),
        (DataConfig(path=Path("antmaze-large-diverse-v2.hdf5")), "d4rl"),
        (DataConfig(source="minari"), "gymnasium-robotics"),
        (DataConfig(minari_id="D4RL/antmaze/large-diverse-v1"), "gymnasium-robotics"),
    ]
    for data, environment in sources:
        config = resolve_config(dataclasses.replace(base, data=data))
        assert config.environment == environment
        env = run_task(config).make_env().env  # inside the time limit
        assert isinstance(env, AntMazeEnv if environment == "d4rl" else GymAntMazeEnv)
    assert resolve_config(TrainConfig(task="maze2d-umaze")).environment is None


def test_a_file_collected_in_gymnasium_robotics_antmaze_is_refused(tmp_path: Path):
    from stp.data.d4rl import write_d4rl

    n = 50
    arrays = {
        "observations": np.zeros((n, 29), np.float32),
        "actions": np.zeros((n, 8), np.float32),
        "rewards": np.zeros(n, np.float32),
        "terminals": np.zeros(n, bool),
        "timeouts": np.zeros(n, bool),
    }
    attrs = {"task": "antmaze-medium-play", "generator": "stp BFS waypoints + SAC ant"}
    path = write_d4rl(tmp_path / "old.hdf5", arrays, attrs)
    with pytest.raises(DatasetError, match="gymnasium-robotics' AntMaze") as error:
        load_training_episodes(get_task("antmaze-medium-play"), path=path)
    assert "\n" not in str(error.value) and str(path) in str(error.value)
