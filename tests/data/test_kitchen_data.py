"""Kitchen data from D4RL's and Minari's layouts: one 30-dim state, D4RL's rewards."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from user_formats import KITCHEN_LENGTHS, KITCHEN_PLACED, positions, write_hdf5

from stp.cli import main
from stp.data.episodes import DatasetError
from stp.data.sources import load_task_episodes
from stp.tasks import get_task

KITCHEN = ["kitchen-mixed", "kitchen-partial"]


@pytest.fixture
def user_env(user_data, monkeypatch):
    """The fixtures where D4RL and Minari look for them by default."""
    monkeypatch.setenv("D4RL_DATASET_DIR", str(user_data.d4rl_dir))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(user_data.minari_root))
    return user_data


@pytest.mark.parametrize("name", KITCHEN)
def test_d4rl_file_keeps_positions_and_its_own_rewards(user_env, name):
    task = get_task(name)
    episodes = load_task_episodes(task, source="d4rl")
    with h5py.File(user_env.d4rl_file(name)) as f:
        rows, rewards = f["observations"][()], f["rewards"][()]
    assert rows.shape[1] == 60 and episodes.obs_dim == 30
    np.testing.assert_array_equal(episodes.observations, rows[:, :30])
    # D4RL's recorded reward is the Markovian count, so relabelling changes nothing...
    np.testing.assert_array_equal(episodes.rewards, rewards)
    assert episodes.lengths.tolist() == list(KITCHEN_LENGTHS)  # cut at its terminals
    # ...and it is not trivial: the placed targets are satisfied from their step on.
    placed = [t for t in KITCHEN_PLACED.values() if t in task.env_kwargs["tasks_to_complete"]]
    assert episodes.rewards.max() == len(placed) >= 1


@pytest.mark.parametrize("name", KITCHEN)
def test_minari_dataset_gets_d4rls_rewards_on_the_same_states(user_env, name):
    task = get_task(name)
    minari = load_task_episodes(task, source="minari")
    d4rl = load_task_episodes(task, source="d4rl")
    recorded = [e.rewards for e in user_env.kitchen[name]]
    # One state for both sources (the live environment's is checked in tests/envs).
    states = np.concatenate([positions(e.observations[:-1]) for e in user_env.kitchen[name]])
    np.testing.assert_allclose(minari.observations, states, rtol=1e-6)
    np.testing.assert_allclose(minari.observations, d4rl.observations, rtol=1e-6)
    np.testing.assert_array_equal(minari.rewards, d4rl.rewards)
    # Minari's recorded reward judged the state after each step: one step late.
    for start, length, steps in zip(minari.starts, minari.lengths, recorded, strict=True):
        relabelled = minari.rewards[start : start + length]
        assert relabelled[0] == 0.0
        np.testing.assert_array_equal(relabelled[1:], steps[:-1])
        assert not np.array_equal(relabelled, steps)


def test_a_d4rl_file_of_the_other_kitchen_task_is_refused(user_env):
    with pytest.raises(DatasetError) as error:
        load_task_episodes(get_task("kitchen-mixed"), path=user_env.d4rl_file("kitchen-partial"))
    message = str(error.value)
    assert str(user_env.d4rl_file("kitchen-partial")) in message
    assert "slide cabinet" in message and "bottom burner" in message
    assert len(message.splitlines()) == 1


def test_kitchen_rows_of_another_size_are_refused(tmp_path):
    file = write_hdf5(
        tmp_path / "pen.hdf5",
        {
            "observations": np.zeros((40, 45), np.float32),
            "actions": np.zeros((40, 9), np.float32),
            "rewards": np.zeros(40, np.float32),
            "terminals": np.zeros(40, bool),
        },
    )
    with pytest.raises(DatasetError, match=rf"{file}: 45-dim observations.*60-dim.*59-dim"):
        load_task_episodes(get_task("kitchen-mixed"), path=file)


def test_missing_data_names_the_file_and_the_command_that_fetches_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("D4RL_DATASET_DIR", str(tmp_path / "d4rl"))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    expected = {
        ("--data.source", "d4rl"): (
            f"{tmp_path / 'd4rl' / 'kitchen_microwave_kettle_bottomburner_light-v0.hdf5'}: "
            "no such file",
            f"wget -P {tmp_path / 'd4rl'} http://rail.eecs.berkeley.edu/datasets/offline_rl/"
            "kitchen/kitchen_microwave_kettle_bottomburner_light-v0.hdf5",
        ),
        ("--data.minari-id", "D4RL/kitchen/mixed-v2"): (
            "Minari dataset 'D4RL/kitchen/mixed-v2' not found",
            "minari download D4RL/kitchen/mixed-v2",
        ),
        ("--data.source", "generated"): (
            f"{tmp_path / 'data' / 'kitchen-mixed-n137000-seed0.hdf5'}: not generated yet",
            f"stp data generate kitchen-mixed --num-transitions 137000 --seed 0 "
            f"--data-dir {tmp_path / 'data'}",
        ),
    }
    folders = ["--run-dir", str(tmp_path / "run"), "--data.data-dir", str(tmp_path / "data")]
    for option, parts in expected.items():
        with pytest.raises(SystemExit):
            main(["train", "kitchen-mixed", *option, *folders])
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and all(part in err for part in parts), err


def test_one_dataset_at_a_time(user_env, tmp_path):
    with pytest.raises(DatasetError, match="pass one of them"):
        load_task_episodes(
            get_task("kitchen-mixed"),
            path=user_env.d4rl_file("kitchen-mixed"),
            minari_id="D4RL/kitchen/mixed-v2",
        )
