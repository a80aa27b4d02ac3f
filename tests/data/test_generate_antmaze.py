"""AntMaze data are collected the D4RL way and relabelled against the evaluation goal."""

from __future__ import annotations

import dataclasses
import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from stp.data.d4rl import read_d4rl_arrays
from stp.data.generate.ant_policy import (
    AntPolicyConfig,
    ant_policy_path,
    load_ant_policy,
    train_ant_policy,
)
from stp.data.generate.antmaze import (
    BFSWaypoints,
    collect_antmaze,
    commanded_goal_success,
    goal_cells,
)
from stp.data.generation import generate_dataset
from stp.data.sources import load_task_episodes, load_training_episodes
from stp.envs.antmaze import ANTMAZE_LAYOUTS, PLAY_GOAL_CELLS, mean_goal_xy
from stp.envs.gym_antmaze import GYM_ANTMAZE_LAYOUTS
from stp.tasks import get_task

TINY_SAC = AntPolicyConfig(sac_steps=200, learning_starts=100, checkpoint_every=100)


@pytest.fixture(scope="module")
def ant_data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("stp-ant")
    train_ant_policy(0, ant_policy_path(0, root), TINY_SAC, progress=False)
    return root


def test_ant_policy_resumes_after_a_kill(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    from stp.data.generate import ant_policy

    path = ant_policy_path(0, tmp_path)
    config = AntPolicyConfig(sac_steps=200, learning_starts=50, checkpoint_every=100)
    save_partial = ant_policy.save_partial

    def killed_after_first_checkpoint(model, policy_path: Path, record) -> None:
        save_partial(model, policy_path, record)
        raise KeyboardInterrupt

    monkeypatch.setattr(ant_policy, "save_partial", killed_after_first_checkpoint)
    with pytest.raises(KeyboardInterrupt):
        train_ant_policy(0, path, config, progress=False)
    assert not path.exists() and path.with_name(f"{path.stem}.partial.zip").is_file()
    monkeypatch.setattr(ant_policy, "save_partial", save_partial)
    record = train_ant_policy(0, path, config, progress=False)
    assert record.sac_steps == 200  # continued from step 100, not restarted
    assert [step for step, _ in record.evaluations] == [100, 200]
    assert load_ant_policy(path).num_timesteps == 200
    assert not path.with_name(f"{path.stem}.partial.zip").exists()


def test_a_missing_ant_is_installed_from_the_shipped_one_and_train_ant_trains(
    ant_data_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    import shutil

    from stp.data.generate import ant_policy

    shipped = tmp_path / "assets"
    shipped.mkdir()
    for suffix in (".zip", ".json"):
        shutil.copy(ant_policy_path(0, ant_data_dir).with_suffix(suffix), shipped)
    monkeypatch.setattr(ant_policy, "SHIPPED_DIR", shipped)
    trained: list[int] = []

    def tiny_training(seed: int, path: Path, config=None, progress: bool = True):
        trained.append(seed)
        return train_ant_policy(seed, path, TINY_SAC, progress=False)

    monkeypatch.setattr(ant_policy, "train_ant_policy", tiny_training)
    task = get_task("antmaze-medium-play")
    installed = tmp_path / "installed"
    generate_dataset(task, 300, 0, installed, progress=False)
    assert trained == []  # seed 0: the shipped ant, copied with its record
    copied = ant_policy_path(0, installed)
    assert copied.read_bytes() == (shipped / copied.name).read_bytes()
    assert ant_policy_path(0, installed).with_suffix(".json").is_file()
    generate_dataset(task, 300, 0, tmp_path / "own", progress=False, train_ant=True)
    generate_dataset(task, 300, 1, installed, progress=False)  # no shipped ant for seed 1
    assert trained == [0, 1]


def test_the_shipped_ant_is_the_default_recipes_full_run():
    from stp.data.generate.ant_policy import SHIPPED_DIR, AntPolicyRecord

    path = SHIPPED_DIR / ant_policy_path(0, Path()).name
    if not path.is_file():
        pytest.skip("no ant policy shipped in this checkout")
    record = AntPolicyRecord(**json.loads(path.with_suffix(".json").read_text()))
    assert record.sac_steps == AntPolicyConfig().sac_steps == load_ant_policy(path).num_timesteps
    assert record.config == dataclasses.asdict(AntPolicyConfig())


def test_waypoints_follow_a_shortest_grid_path():
    layout = ANTMAZE_LAYOUTS["medium"]
    navigator = BFSWaypoints(layout, np.random.default_rng(0))
    goal_cell = (6, 6)
    goal_xy = layout.cell_center(np.array(goal_cell))
    start = layout.cell_center(np.array((1, 1)))
    waypoint = navigator.waypoint(start, goal_cell, goal_xy)
    # From (1, 1) the shortest path to (6, 6) leaves through (2, 1) or (1, 2).
    assert tuple(layout.xy_to_cell(waypoint)) in {(2, 1), (1, 2)}
    assert np.array_equal(navigator.waypoint(goal_xy + 0.3, goal_cell, goal_xy), goal_xy)


def test_the_controller_places_the_ant_as_d4rl_does():
    """D4RL's `_xy_to_rowcol`: int(1 + max(y, 1e-4) / 4), int(1 + max(x, 1e-4) / 4)."""
    navigator = BFSWaypoints(ANTMAZE_LAYOUTS["medium"], np.random.default_rng(0))
    rng = np.random.default_rng(1)
    for x, y in rng.uniform(-2.0, 26.0, (200, 2)):
        expected = (int(1 + max(y, 1e-4) / 4), int(1 + max(x, 1e-4) / 4))
        assert navigator.controller_cell(np.array([x, y])) == expected
    # From the centre of cell (5, 6) to half a cell past it, the ant counts as in (5, 6).
    assert navigator.controller_cell(np.array([20.0, 16.0])) == (5, 6)
    assert navigator.controller_cell(np.array([20.0, 19.9])) == (5, 6)
    assert navigator.controller_cell(np.array([20.0, 20.0])) == (6, 6)


def test_play_goals_are_d4rl_hand_picked_cells_and_diverse_any_free_cell():
    assert goal_cells("medium", "play") == list(PLAY_GOAL_CELLS["medium"])
    assert len(goal_cells("large", "diverse")) == int((~ANTMAZE_LAYOUTS["large"].walls).sum())
    with pytest.raises(ValueError, match="play or diverse"):
        goal_cells("medium", "mixed")


def test_commanded_goal_success_counts_episodes_that_reach_their_goal():
    goals = np.zeros((6, 2))
    xy = np.array([[3, 0], [0.2, 0], [3, 0], [3, 0], [3, 0], [0.4, 0.1]])
    ends = np.array([False, True, False, True, False, True])
    assert commanded_goal_success(xy, goals, ends) == pytest.approx(2 / 3)


def test_collected_file_has_d4rl_layout_and_rewards_at_the_evaluation_goal(ant_data_dir: Path):
    task = get_task("antmaze-medium-play")
    path = generate_dataset(task, 1200, 0, ant_data_dir, progress=False)
    arrays, attrs = read_d4rl_arrays(path)
    assert arrays["observations"].shape == (1200, 29)
    assert arrays["actions"].shape == (1200, 8)
    for key in ("infos/goal", "infos/qpos", "infos/qvel", "next_observations"):
        assert key in arrays
    # As in D4RL's files: infos/qpos, infos/qvel are the state after the step.
    np.testing.assert_array_equal(arrays["next_observations"][:, :15], arrays["infos/qpos"])
    np.testing.assert_array_equal(arrays["next_observations"][:, 15:], arrays["infos/qvel"])
    assert attrs["task"] == task.name and 0.0 <= attrs["behaviour_success"] <= 1.0
    assert attrs["environment"] == "d4rl"
    distance = np.linalg.norm(
        arrays["next_observations"][:, :2] - mean_goal_xy(ANTMAZE_LAYOUTS["medium"]), axis=1
    )
    np.testing.assert_array_equal(arrays["rewards"] > 0, distance <= 0.5)
    np.testing.assert_array_equal(arrays["terminals"], arrays["rewards"] > 0)
    # Commanded goals are play goal cells; actions stay in the box after the noise.
    cells = {tuple(c) for c in ANTMAZE_LAYOUTS["medium"].xy_to_cell(arrays["infos/goal"])}
    assert cells <= set(PLAY_GOAL_CELLS["medium"])
    assert np.abs(arrays["actions"]).max() <= 1.0
    episodes = load_task_episodes(
        task, data_dir=ant_data_dir, num_transitions=1200, maze_paths="arrivals"
    )
    assert episodes.obs_dim == 29 and episodes.num_transitions == 1200


def test_episodes_stay_whole_within_each_environment_stream(ant_data_dir: Path):
    policy = load_ant_policy(ant_policy_path(0, ant_data_dir))
    arrays, _ = collect_antmaze(policy, "medium", "diverse", 600, 1, episode_length=100,
                                num_envs=3, progress=False)  # fmt: skip
    ends = arrays["timeouts"] | arrays["terminals"]
    # Consecutive steps of one episode are consecutive in time: each next observation
    # is the following step's observation, except across an episode's end.
    follows = np.all(arrays["next_observations"][:-1] == arrays["observations"][1:], axis=1)
    assert np.all(follows | ends[:-1])
    assert arrays["timeouts"][199] and arrays["timeouts"][399]  # each stream's cut end


def test_collection_episodes_are_1001_transitions_as_d4rl(ant_data_dir: Path):
    policy = load_ant_policy(ant_policy_path(0, ant_data_dir))
    arrays, _ = collect_antmaze(policy, "medium", "play", 2100, 0, num_envs=1, progress=False)
    # A new episode starts where the next observation is not the following step's.
    restarts = np.any(arrays["next_observations"][:-1] != arrays["observations"][1:], axis=1)
    assert np.flatnonzero(restarts).tolist() == [1000, 2001]


def test_minari_antmaze_reads_as_d4rl_layout_relabelled_at_the_evaluation_goal(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    """A Minari AntMaze dataset recorded by Minari's DataCollector on AntMaze-v4."""
    import gymnasium as gym
    import gymnasium_robotics

    minari = pytest.importorskip("minari")
    pytest.importorskip(
        "jax", reason='Minari\'s DataCollector needs jax: pip install "minari[create]"'
    )

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    gym.register_envs(gymnasium_robotics)
    env = gym.make("AntMaze_Medium_Diverse_GR-v4", continuing_task=True, max_episode_steps=40)
    collector = minari.DataCollector(env, data_format="hdf5")
    layout = GYM_ANTMAZE_LAYOUTS["medium"]  # Minari's data are in gymnasium-robotics' frame
    starts = []  # each episode's first observation
    for episode in range(2):
        starts.append(collector.reset(seed=episode)[0])
        collector.action_space.seed(episode)
        for step in range(30):
            if episode == 1 and step == 9:  # onto the evaluation goal: step 9 ends there
                collector.unwrapped.data.qpos[:2] = mean_goal_xy(layout)
            collector.step(collector.action_space.sample())
    # Minari's rewards refer to its own commanded goals; the loader relabels them.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # no eval_env, no reference scores: tests only
        collector.create_dataset(
            "D4RL/antmaze/medium-diverse-v1", algorithm_name="random", author="stp tests"
        )
    collector.close()
    task = get_task("antmaze-medium-diverse")
    plans, episodes = load_training_episodes(task, source="minari")
    assert episodes.obs_dim == 29 and episodes.action_dim == 8
    np.testing.assert_allclose(episodes.observations[0, :2], starts[0]["achieved_goal"], rtol=1e-6)
    np.testing.assert_allclose(episodes.observations[0, 2:], starts[0]["observation"], rtol=1e-6)
    # Step 9 of episode 1 leads onto the goal: rewarded, terminal, and the episode ends there.
    rewarded = np.flatnonzero(episodes.rewards > 0)
    assert 30 + 9 in rewarded and episodes.terminals[30 + 9]
    assert 30 in episodes.starts and 40 in episodes.starts
    assert not (episodes.rewards[:30] > 0).any()  # episode 0 never came near the goal
    # Plans learn from episode 1 up to its arrival only.
    assert plans.lengths.tolist() == [10]
    np.testing.assert_array_equal(plans.observations, episodes.observations[30:40])
