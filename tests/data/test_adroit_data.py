"""Adroit data from D4RL's expert-v1 and Minari's expert-v2 layouts, checked against
the AdroitHand*-v1 environments they are evaluated in."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from user_formats import ADROIT_LENGTHS

from stp.cli import main
from stp.data.checks import check_task_dimensions
from stp.data.sources import load_task_episodes
from stp.tasks import get_task

# D4RL's hand_dapg observation and action sizes; the v1 environments must match them.
D4RL_ADROIT_DIMS = {
    "pen-expert": (45, 24),
    "door-expert": (39, 28),
    "hammer-expert": (46, 26),
    "relocate-expert": (39, 30),
}


@pytest.mark.parametrize("name", list(D4RL_ADROIT_DIMS))
def test_environments_have_d4rls_sizes(name):
    env = get_task(name).make_env()
    try:
        assert (env.observation_space.shape[0], env.action_space.shape[0]) == D4RL_ADROIT_DIMS[name]
    finally:
        env.close()


@pytest.mark.parametrize("name", ["pen-expert", "door-expert"])
def test_d4rl_and_minari_layouts_give_the_same_episodes(user_data, monkeypatch, name):
    monkeypatch.setenv("D4RL_DATASET_DIR", str(user_data.d4rl_dir))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(user_data.minari_root))
    task = get_task(name)
    d4rl = load_task_episodes(task, source="d4rl")
    minari = load_task_episodes(task, source="minari")
    with h5py.File(user_data.d4rl_file(name)) as f:
        assert f["metadata/algorithm"][()] == b"DAPG"  # D4RL's string metadata is read past
        np.testing.assert_array_equal(d4rl.observations, f["observations"][()])
        np.testing.assert_array_equal(d4rl.rewards, f["rewards"][()])  # kept as recorded
    assert d4rl.lengths.tolist() == minari.lengths.tolist() == list(ADROIT_LENGTHS)
    assert (d4rl.obs_dim, d4rl.action_dim) == D4RL_ADROIT_DIMS[name]
    np.testing.assert_allclose(minari.observations, d4rl.observations, rtol=1e-6)
    np.testing.assert_allclose(minari.actions, d4rl.actions, rtol=1e-6)
    np.testing.assert_allclose(minari.rewards, d4rl.rewards, rtol=1e-6)
    check_task_dimensions(task, d4rl)  # accepted by its own task


def test_another_tools_file_is_refused_in_one_line(user_data, tmp_path, capsys):
    pen = user_data.d4rl_file("pen-expert")
    with pytest.raises(SystemExit):
        main(["train", "door-expert", "--data.path", str(pen), "--run-dir", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert f"{pen}: 45-dim observations and 24-dim actions" in err
    assert "door-expert (AdroitHandDoor-v1) has 39 and 28" in err
