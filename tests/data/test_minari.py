"""Reading Minari datasets that Minari itself wrote (offline, into a tmp root)."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest

minari = pytest.importorskip("minari")
gym = pytest.importorskip("gymnasium")

from minari.data_collector import EpisodeBuffer  # noqa: E402

from stp.data.episodes import DatasetError  # noqa: E402
from stp.data.minari import (  # noqa: E402
    load_minari,
    load_minari_metadata,
    minari_dataset_dir,
    minari_root,
)

MAZE_ID = "test/pointmaze/tiny-v0"
PENDULUM_ID = "test/pendulum/tiny-v0"
NESTED_ID = "test/nested/tiny-v0"
MAZE_LENGTHS = [20, 35, 27]
# 12 episodes, so lexical order (episode_10 before episode_2) would show.
PENDULUM_LENGTHS = [5 + (7 * i) % 11 for i in range(12)]
PENDULUM_TERMINAL = {3, 10}


def _rollout(env, lengths: list[int], terminal: set[int] = frozenset()) -> list[EpisodeBuffer]:
    """Random-action episodes cut at `lengths`; those in `terminal` end as terminations."""
    buffers = []
    for i, length in enumerate(lengths):
        obs, _ = env.reset(seed=i)
        env.action_space.seed(i)
        observations, actions, rewards, terms, truncs = [obs], [], [], [], []
        for t in range(length):
            action = env.action_space.sample()
            obs, reward, term, trunc, _ = env.step(action)
            last = t == length - 1
            observations.append(obs)
            actions.append(action)
            rewards.append(reward)
            terms.append(bool(term) or (last and i in terminal))
            truncs.append(bool(trunc) or (last and i not in terminal))
        if isinstance(observations[0], dict):
            observations = {k: [o[k] for o in observations] for k in observations[0]}
        buffers.append(
            EpisodeBuffer(
                id=i,
                observations=observations,
                actions=actions,
                rewards=rewards,
                terminations=terms,
                truncations=truncs,
            )
        )
    return buffers


def _nested_buffers(lengths: list[int]) -> tuple[list[EpisodeBuffer], gym.spaces.Dict]:
    """Dict observations without an `observation` key, one of them nested."""
    space = gym.spaces.Dict(
        {
            "z": gym.spaces.Box(-1, 1, (1,), np.float32),
            "inner": gym.spaces.Dict(
                {
                    "y": gym.spaces.Box(-1, 1, (2,), np.float32),
                    "x": gym.spaces.Box(-1, 1, (1,), np.float32),
                }
            ),
        }
    )
    rng = np.random.default_rng(0)
    buffers = []
    for i, length in enumerate(lengths):

        def rows(dim: int, n: int = length + 1) -> list[np.ndarray]:
            return list(rng.standard_normal((n, dim)).astype(np.float32))

        buffers.append(
            EpisodeBuffer(
                id=i,
                observations={"z": rows(1), "inner": {"y": rows(2), "x": rows(1)}},
                actions=rows(2, length),
                rewards=list(rng.standard_normal(length)),
                terminations=[False] * length,
                truncations=[False] * (length - 1) + [True],
            )
        )
    return buffers, space


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    """A Minari root holding three tiny datasets written by Minari itself."""
    import gymnasium_robotics

    root = tmp_path_factory.mktemp("minari_root")
    with pytest.MonkeyPatch.context() as mp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mp.setenv("MINARI_DATASETS_PATH", str(root))
        gym.register_envs(gymnasium_robotics)
        common = {"algorithm_name": "random", "author": "stp", "data_format": "hdf5"}
        maze = gym.make("PointMaze_UMaze-v3", max_episode_steps=100)
        minari.create_dataset_from_buffers(
            MAZE_ID,
            _rollout(maze, MAZE_LENGTHS),
            env=maze,
            ref_min_score=-1.5,
            ref_max_score=2.5,
            **common,
        )
        pendulum = gym.make("Pendulum-v1", max_episode_steps=100)
        minari.create_dataset_from_buffers(
            PENDULUM_ID,
            _rollout(pendulum, PENDULUM_LENGTHS, PENDULUM_TERMINAL),
            env=pendulum,
            **common,
        )
        buffers, space = _nested_buffers([4, 6])
        minari.create_dataset_from_buffers(
            NESTED_ID,
            buffers,
            observation_space=space,
            action_space=gym.spaces.Box(-1, 1, (2,), np.float32),
            **common,
        )
    return root


def _minari_episodes(root: Path, dataset_id: str) -> list:
    """The episodes as Minari's own reader returns them."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MINARI_DATASETS_PATH", str(root))
        return list(minari.load_dataset(dataset_id).iterate_episodes())


def _copy(root: Path, dataset_id: str, tmp_path: Path) -> tuple[Path, Path]:
    """A writable copy of a dataset; returns (new root, its main_data.hdf5)."""
    new_root = tmp_path / "root"
    shutil.copytree(minari_dataset_dir(dataset_id, root), minari_dataset_dir(dataset_id, new_root))
    return new_root, minari_dataset_dir(dataset_id, new_root) / "data" / "main_data.hdf5"


def test_layout_minari_writes(root):
    data = root / "test" / "pointmaze" / "tiny-v0" / "data"
    assert minari_dataset_dir(MAZE_ID, root) == data.parent
    assert (data / "main_data.hdf5").is_file()
    assert (data / "metadata.json").is_file()


def test_root_from_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    assert minari_root() == tmp_path
    assert minari_dataset_dir("D4RL/pointmaze/umaze-v2") == tmp_path / "D4RL/pointmaze/umaze-v2"
    monkeypatch.delenv("MINARI_DATASETS_PATH")
    monkeypatch.setenv("HOME", str(tmp_path))
    assert minari_root() == tmp_path / ".minari" / "datasets"


def test_bad_dataset_id():
    with pytest.raises(DatasetError, match="not a Minari dataset id"):
        minari_dataset_dir("../escape-v0")


def test_goal_conditioned_keeps_agent_state(root):
    episodes = load_minari(MAZE_ID, root)
    reference = _minari_episodes(root, MAZE_ID)
    assert episodes.num_episodes == len(MAZE_LENGTHS) == len(reference)
    assert episodes.lengths.tolist() == [len(ep.actions) for ep in reference] == MAZE_LENGTHS
    assert episodes.starts.tolist() == np.cumsum([0, *MAZE_LENGTHS[:-1]]).tolist()
    assert episodes.obs_dim == 4
    assert episodes.action_dim == 2
    for i, ep in enumerate(reference):
        cut = slice(episodes.starts[i], episodes.starts[i] + episodes.lengths[i])
        assert len(ep.observations["observation"]) == episodes.lengths[i] + 1
        np.testing.assert_allclose(
            episodes.observations[cut], ep.observations["observation"][:-1], rtol=1e-6
        )
        np.testing.assert_allclose(episodes.actions[cut], ep.actions, rtol=1e-6)
        np.testing.assert_allclose(episodes.rewards[cut], ep.rewards, rtol=1e-6)
        np.testing.assert_array_equal(episodes.terminals[cut], ep.terminations)
    assert episodes.observations.dtype == np.float32
    assert str(minari_dataset_dir(MAZE_ID, root)) in episodes.source


def test_flat_observations_numeric_episode_order(root):
    episodes = load_minari(PENDULUM_ID, root)
    reference = _minari_episodes(root, PENDULUM_ID)
    assert [ep.id for ep in reference] == list(range(len(PENDULUM_LENGTHS)))
    assert episodes.lengths.tolist() == PENDULUM_LENGTHS
    assert episodes.obs_dim == 3
    assert episodes.action_dim == 1
    observations = np.concatenate([ep.observations[:-1] for ep in reference])
    np.testing.assert_allclose(episodes.observations, observations, rtol=1e-6)
    np.testing.assert_allclose(
        episodes.rewards, np.concatenate([ep.rewards for ep in reference]), rtol=1e-6
    )
    terminals = np.concatenate([ep.terminations for ep in reference])
    np.testing.assert_array_equal(episodes.terminals, terminals)
    ends = episodes.starts + episodes.lengths - 1
    assert set(np.flatnonzero(episodes.terminals).tolist()) == {
        int(ends[i]) for i in PENDULUM_TERMINAL
    }


def test_other_dict_observations_concatenate_sorted_keys(root):
    episodes = load_minari(NESTED_ID, root)
    assert episodes.lengths.tolist() == [4, 6]
    assert episodes.obs_dim == 4
    path = minari_dataset_dir(NESTED_ID, root) / "data" / "main_data.hdf5"
    with h5py.File(path, "r") as f:
        expected = np.concatenate(
            [
                np.concatenate(
                    [
                        f[f"episode_{i}/observations/inner/x"][:-1],
                        f[f"episode_{i}/observations/inner/y"][:-1],
                        f[f"episode_{i}/observations/z"][:-1],
                    ],
                    axis=1,
                )
                for i in range(2)
            ]
        )
    np.testing.assert_array_equal(episodes.observations, expected)


def test_uses_environment_root(root, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    assert load_minari(NESTED_ID).num_transitions == 10


def test_metadata(root):
    metadata = load_minari_metadata(MAZE_ID, root)
    assert metadata["ref_min_score"] == -1.5
    assert metadata["ref_max_score"] == 2.5
    assert metadata["total_episodes"] == len(MAZE_LENGTHS)
    assert metadata["total_steps"] == sum(MAZE_LENGTHS)
    assert "ref_min_score" not in load_minari_metadata(PENDULUM_ID, root)


def test_missing_dataset_names_where_it_looked(tmp_path):
    with pytest.raises(DatasetError) as error:
        load_minari("D4RL/pointmaze/umaze-v2", tmp_path)
    message = str(error.value)
    assert str(tmp_path / "D4RL" / "pointmaze" / "umaze-v2") in message
    assert "MINARI_DATASETS_PATH" in message
    assert "\n" not in message


def test_missing_main_file(root, tmp_path):
    new_root, path = _copy(root, MAZE_ID, tmp_path)
    path.unlink()
    with pytest.raises(DatasetError, match=r"main_data\.hdf5"):
        load_minari(MAZE_ID, new_root)


def test_episode_missing_key(root, tmp_path):
    new_root, path = _copy(root, MAZE_ID, tmp_path)
    with h5py.File(path, "a") as f:
        del f["episode_1/rewards"]
    with pytest.raises(DatasetError, match=r"episode_1 has no 'rewards'") as error:
        load_minari(MAZE_ID, new_root)
    assert "\n" not in str(error.value)


def test_truncated_observations(root, tmp_path):
    new_root, path = _copy(root, MAZE_ID, tmp_path)
    with h5py.File(path, "a") as f:
        f["episode_2/observations/observation"].resize(MAZE_LENGTHS[2], axis=0)
    with pytest.raises(DatasetError, match=r"episode_2.*'observations' has 27 rows.*T\+1"):
        load_minari(MAZE_ID, new_root)


def test_short_rewards(root, tmp_path):
    new_root, path = _copy(root, PENDULUM_ID, tmp_path)
    with h5py.File(path, "a") as f:
        f["episode_0/rewards"].resize(PENDULUM_LENGTHS[0] - 1, axis=0)
    with pytest.raises(DatasetError, match=r"episode_0: 'rewards'"):
        load_minari(PENDULUM_ID, new_root)


def test_nan_observation(root, tmp_path):
    new_root, path = _copy(root, PENDULUM_ID, tmp_path)
    with h5py.File(path, "a") as f:
        f["episode_1/observations"][2, 0] = np.nan
    with pytest.raises(DatasetError, match=r"episode_1.*NaN"):
        load_minari(PENDULUM_ID, new_root)


def _empty_episode(f: h5py.File, name: str, like: str) -> None:
    """An episode group with no steps: the reset observation alone, zero-length arrays."""
    group = f.create_group(name)
    source = f[like]
    for key in ("actions", "rewards", "terminations", "truncations"):
        shape = source[key].shape[1:]
        group.create_dataset(key, shape=(0, *shape), dtype=source[key].dtype)
    group.create_dataset("observations", data=source["observations"][:1])


def test_empty_episodes_are_skipped(root, tmp_path):
    new_root, path = _copy(root, PENDULUM_ID, tmp_path)
    before = load_minari(PENDULUM_ID, new_root)
    with h5py.File(path, "a") as f:
        _empty_episode(f, "episode_5000", like="episode_0")
    after = load_minari(PENDULUM_ID, new_root)
    assert after.lengths.tolist() == before.lengths.tolist()
    np.testing.assert_array_equal(after.observations, before.observations)


def test_a_dataset_of_empty_episodes_is_refused(root, tmp_path):
    new_root, path = _copy(root, PENDULUM_ID, tmp_path)
    with h5py.File(path, "a") as f:
        _empty_episode(f, "episode_5000", like="episode_0")
        for i in range(len(PENDULUM_LENGTHS)):
            del f[f"episode_{i}"]
    with pytest.raises(DatasetError, match="every episode is empty") as error:
        load_minari(PENDULUM_ID, new_root)
    assert "\n" not in str(error.value)


def test_a_goal_conditioned_dataset_as_a_task_plans_over_the_agent_state(root):
    from stp.data.minari_tasks import minari_task

    task = minari_task(MAZE_ID, root)
    assert task.env_id == "PointMaze_UMaze-v3" and task.episode_length == 100
    assert (task.ref_min_score, task.ref_max_score) == (-1.5, 2.5)
    env = task.make_env()
    observation, _ = env.reset(seed=0)
    episodes = load_minari(MAZE_ID, root)
    assert observation.shape == env.observation_space.shape == (episodes.obs_dim,)
    # the same four numbers the loader keeps of a recorded step: the agent's x, y, vx, vy
    first = _minari_episodes(root, MAZE_ID)[0].observations["observation"][0]
    env.reset(seed=0)
    np.testing.assert_array_equal(env.reset(seed=0)[0], first.astype(np.float32))
    env.close()
