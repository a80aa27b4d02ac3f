"""A Minari dataset of an environment no task names, recorded with Minari's own
DataCollector, trained, evaluated and scored end to end through the CLI (`minari:<id>`)."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from cli_errors import one_line_error

minari = pytest.importorskip("minari")
gym = pytest.importorskip("gymnasium")

from stp.cli import main  # noqa: E402
from stp.data.minari import load_minari, minari_dataset_dir  # noqa: E402
from stp.data.minari_tasks import minari_task  # noqa: E402

SCORED_ID = "test/invertedpendulum/random-v0"  # with reference returns
RAW_ID = "test/invertedpendulum/raw-v0"  # without them
REF_MIN, REF_MAX = 2.0, 50.0


def _record(dataset_id: str, episodes: int, **refs: float) -> None:
    env = minari.DataCollector(
        gym.make("InvertedPendulum-v5", max_episode_steps=50), data_format="hdf5"
    )
    env.action_space.seed(0)
    for episode in range(episodes):
        env.reset(seed=episode)
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(0.3 * env.action_space.sample())
            done = terminated or truncated
    env.create_dataset(dataset_id, algorithm_name="random", author="stp", **refs)
    env.close()


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("minari-tasks")
    with pytest.MonkeyPatch.context() as mp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mp.setenv("MINARI_DATASETS_PATH", str(root))
        _record(SCORED_ID, 40, ref_min_score=REF_MIN, ref_max_score=REF_MAX)
        _record(RAW_ID, 20)
    return root


@pytest.fixture
def minari_root(root: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


def test_the_task_comes_from_the_dataset(minari_root: Path):
    task = minari_task(SCORED_ID)
    assert (task.name, task.domain, task.env_id) == (
        f"minari:{SCORED_ID}",
        "minari",
        "InvertedPendulum-v5",
    )
    assert (task.horizon, task.stride, task.sampling_steps, task.candidates) == (4, 1, 3, 30)
    assert task.episode_length == 50  # the recorded spec's max_episode_steps
    assert task.normalized and task.normalize_score(26.0) == pytest.approx(50.0)
    assert not minari_task(RAW_ID).normalized
    assert minari_task(RAW_ID).normalize_score(7.0) == 7.0
    env = task.make_env()
    assert env.observation_space.shape == (load_minari(SCORED_ID).obs_dim,)
    env.close()


def test_stp_run_trains_evaluates_and_scores_a_minari_dataset(
    minari_root: Path, tmp_path: Path, capsys
):
    run = tmp_path / "run"
    main(
        [
            "run", f"minari:{SCORED_ID}", "--steps", "20", "--batch-size", "16",
            "--run-dir", str(run), "--evaluation.episodes", "3", "--evaluation.parallel", "3",
            "--planner.candidates", "4",
        ]
    )  # fmt: skip
    out = capsys.readouterr().out
    saved = json.loads((run / "config.json").read_text())
    assert saved["data"]["source"] == "minari" and saved["horizon"] == 4
    [result] = (run / "eval").glob("*.json")
    record = json.loads(result.read_text())
    assert record["normalized"] is True and record["episodes"] == 3
    expected = 100 * (np.mean(record["returns"]) - REF_MIN) / (REF_MAX - REF_MIN)
    assert record["score_mean"] == pytest.approx(expected)
    assert f"minari:{SCORED_ID}" in out and "raw return" not in out
    assert not list(run.glob("*.png")) and not list((run / "eval").glob("*.png"))  # no maze


def test_a_dataset_without_reference_returns_is_scored_by_its_return(
    minari_root: Path, tmp_path: Path, capsys
):
    run = tmp_path / "run"
    main(
        ["train", f"minari:{RAW_ID}", "--steps", "10", "--batch-size", "16", "--run-dir", str(run)]
    )
    main(["evaluate", str(run), "--episodes", "2", "--parallel", "2", "--candidates", "4"])
    out = capsys.readouterr().out
    assert "(raw return: no reference returns)" in out
    [result] = (run / "eval").glob("*.json")
    record = json.loads(result.read_text())
    assert record["normalized"] is False
    assert record["score_mean"] == pytest.approx(np.mean(record["returns"]))


def test_a_missing_dataset_is_one_line(minari_root: Path, capsys):
    err = one_line_error(["train", "minari:test/nothing/here-v0"], capsys)
    assert "test/nothing/here-v0" in err and "minari download" in err


def test_nothing_to_generate_for_a_minari_task(minari_root: Path, capsys):
    err = one_line_error(["data", "generate", f"minari:{SCORED_ID}"], capsys)
    assert "nothing to generate" in err and f"stp train minari:{SCORED_ID}" in err


def test_an_environment_that_cannot_be_built_names_what_to_install(
    minari_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
):
    import shutil

    copy = tmp_path / "root"
    shutil.copytree(minari_dataset_dir(SCORED_ID, minari_root), minari_dataset_dir(SCORED_ID, copy))
    metadata_file = minari_dataset_dir(SCORED_ID, copy) / "data" / "metadata.json"
    metadata = json.loads(metadata_file.read_text())
    spec = json.loads(metadata["env_spec"])
    spec["entry_point"] = "no_such_robot_package.envs:Robot"
    metadata["env_spec"] = json.dumps(spec)
    metadata["requirements"] = ["no-such-robot-package>=1.0"]
    metadata_file.write_text(json.dumps(metadata))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(copy))
    err = one_line_error(["train", f"minari:{SCORED_ID}", "--steps", "5"], capsys)
    assert f"minari:{SCORED_ID}: its environment InvertedPendulum-v5 cannot be built" in err
    assert "pip install 'no-such-robot-package>=1.0'" in err
