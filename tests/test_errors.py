"""A careless user's mistakes: each is one line on stderr, exit status 2, and nothing is lost."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from cli_errors import one_line_error

from stp.atomic import atomic_write, remove_stale_temporaries, remove_stale_temporaries_in
from stp.cli import main
from stp.data.d4rl import write_d4rl
from stp.runs import checkpoint as checkpoint_module
from stp.runs.config import TrainConfig, config_to_dict
from stp.runs.run_dir import RunPaths, load_run
from stp.training.trainer import resume_training, train


def trained_tiny(tiny_config: TrainConfig) -> Path:
    return train(tiny_config, progress=False)


# --- one writer per run directory ---------------------------------------------------


def _start_training(config: TrainConfig, tmp_path: Path, steps: int) -> subprocess.Popen:
    config_file = tmp_path / "writer.json"
    config_file.write_text(json.dumps(config_to_dict(dataclasses.replace(config, steps=steps))))
    script = (
        "import json, sys; from stp.runs.config import config_from_dict; "
        "from stp.training.trainer import train; "
        "train(config_from_dict(json.load(open(sys.argv[1]))), progress=False)"
    )
    return subprocess.Popen([sys.executable, "-c", script, str(config_file)])


def _wait_for(path: Path, process: subprocess.Popen, seconds: float = 60.0) -> None:
    deadline = time.monotonic() + seconds
    while not path.exists():
        assert process.poll() is None, "the first writer exited early"
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.05)


def test_a_second_writer_is_refused_and_a_dead_writers_lock_is_taken_over(
    tiny_config: TrainConfig, tmp_path: Path, capsys
):
    first = _start_training(tiny_config, tmp_path, steps=100_000)
    paths = RunPaths(tiny_config.run_dir)  # type: ignore[arg-type]
    try:
        _wait_for(paths.root / "run.lock.pid", first)
        # Before its first checkpoint the run is already protected.
        argv = ["train", "maze2d-umaze", "--run-dir", str(paths.root)]
        err = one_line_error([*argv, "--data.data-dir", str(tiny_config.data.data_dir)], capsys)
        assert f"another stp process (PID {first.pid})" in err
        _wait_for(paths.last, first)
    finally:
        first.send_signal(signal.SIGKILL)
        first.wait()
    # The killed writer's lock went with it: the run resumes.
    resume_training(paths.root, steps=20, progress=False)
    assert load_run(paths.root).step == 20


def test_run_dir_or_data_dir_naming_a_file(tmp_path: Path, capsys):
    a_file = tmp_path / "file"
    a_file.write_text("not a directory")
    err = one_line_error(["train", "maze2d-umaze", "--run-dir", str(a_file)], capsys)
    assert "is a file, not a directory" in err
    err = one_line_error(["data", "generate", "maze2d-umaze", "--data-dir", str(a_file)], capsys)
    assert "is a file, not a directory" in err


# --- evaluation keeps its score --------------------------------------------------------


def test_evaluation_refuses_an_unwritable_results_folder_before_it_starts(tiny_run: Path, capsys):
    run_dir = tiny_run
    (run_dir / "eval").write_text("a file where the results folder should be")
    tick = time.perf_counter()
    err = one_line_error(["evaluate", str(run_dir), "--episodes", "50"], capsys)
    assert "cannot write evaluation results" in err
    assert time.perf_counter() - tick < 30  # refused before 50 episodes of rollouts


def test_the_table_is_printed_before_anything_is_written(tiny_run: Path, monkeypatch, capsys):
    from stp.evaluation import evaluate

    run_dir = tiny_run

    def full_disk(path, write, suffix=""):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(evaluate, "atomic_write", full_disk)
    with pytest.raises(SystemExit):
        main(["evaluate", str(run_dir), "--episodes", "2", "--parallel", "2", "--candidates", "2"])
    captured = capsys.readouterr()
    assert "| K3-C2-warm-fea5-step30-n2-seed0 | maze2d-umaze | 2 |" in captured.out


def test_absurd_candidates_and_sampling_steps_are_refused(tiny_run: Path, capsys):
    run_dir = tiny_run
    err = one_line_error(["evaluate", str(run_dir), "--candidates", "100000000"], capsys)
    assert "GiB for the candidate plans" in err
    err = one_line_error(["evaluate", str(run_dir), "--sampling-steps", "1000000000"], capsys)
    assert "--sampling-steps in [1, 1000]" in err


def test_steps_below_the_smallest_trained_step_are_announced(tiny_run: Path, capsys):
    from stp.planning.config import PlannerConfig
    from stp.planning.planner import STPPlanner

    run = load_run(tiny_run)
    bounds = -np.ones(2), np.ones(2)
    STPPlanner(run, PlannerConfig(sampling_steps=3), *bounds)
    assert "below the smallest step size" not in capsys.readouterr().err
    STPPlanner(run, PlannerConfig(sampling_steps=100), *bounds)
    assert "below the smallest step size this run was trained on" in capsys.readouterr().err


# --- data for another task, or windows it cannot fill --------------------------------------


def _maze_arrays(n: int, obs_dim: int = 4) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {
        "observations": rng.normal(size=(n, obs_dim)).astype(np.float32),
        "actions": rng.uniform(-1, 1, size=(n, 2)).astype(np.float32),
        "rewards": np.zeros(n, np.float32),
        "terminals": np.zeros(n, bool),
        "timeouts": np.zeros(n, bool),
    }


def test_position_weight_on_a_task_without_positions_is_refused(tmp_path: Path, capsys):
    run = ["--run-dir", str(tmp_path / "run"), "--objective.position-weight", "4"]
    err = one_line_error(["train", "hopper-medium", *run], capsys)
    assert "hopper-medium has no position dims" in err
    assert not (tmp_path / "run").exists()


def test_a_timeout_tail_on_a_task_with_an_absorbing_end_is_refused(tmp_path: Path, capsys):
    run = ["--run-dir", str(tmp_path / "run"), "--timeout-tail", "mean"]
    err = one_line_error(["train", "maze2d-umaze", *run], capsys)
    assert "already treats an episode's end as absorbing; leave it at none" in err
    assert not (tmp_path / "run").exists()


def test_a_file_of_another_shape_or_task_is_refused_before_training(tmp_path: Path, capsys):
    maze_file = write_d4rl(tmp_path / "maze.hdf5", _maze_arrays(500))
    run = ["--run-dir", str(tmp_path / "run"), "--steps", "10"]
    err = one_line_error(["train", "hopper-medium", "--data.path", str(maze_file), *run], capsys)
    assert "4-dim observations and 2-dim actions, but hopper-medium" in err
    umaze_file = write_d4rl(tmp_path / "umaze.hdf5", _maze_arrays(500), {"task": "maze2d-umaze"})
    err = one_line_error(["train", "maze2d-medium", "--data.path", str(umaze_file), *run], capsys)
    assert "holds maze2d-umaze data, not maze2d-medium" in err
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_windows_the_episodes_cannot_fill_are_refused(tiny_config: TrainConfig, tmp_path, capsys):
    data = ["--data.data-dir", str(tiny_config.data.data_dir), "--data.num-transitions", "3000"]
    run = ["--run-dir", str(tmp_path / "run"), "--steps", "10"]
    argv = ["train", "maze2d-umaze", "--horizon", "1000", "--stride", "100", *data, *run]
    err = one_line_error(argv, capsys)
    assert "not even a quarter of a plan" in err
    # One 100-step episode cannot fill a quarter of H x M = 32 x 15 either.
    single = write_d4rl(tmp_path / "single.hdf5", _maze_arrays(100))
    argv = ["train", "maze2d-umaze", "--data.path", str(single), "--data.maze-paths", "arrivals",
            *run]  # fmt: skip
    assert "the longest episode has 100 steps" in one_line_error(argv, capsys)


def test_checkpoint_from_before_a_config_key_was_added_still_loads(tiny_run: Path):
    # A run saved by an older version has no `data.minari_id` in either file; loading it
    # must fill the default, not call the two files contradictory.
    run_dir = tiny_run
    paths = RunPaths(run_dir)
    payload = torch.load(paths.last, weights_only=False)
    del payload["config"]["data"]["minari_id"]
    torch.save(payload, paths.last)
    raw = json.loads(paths.config.read_text())
    del raw["data"]["minari_id"]
    paths.config.write_text(json.dumps(raw))
    assert load_run(run_dir).step == payload["meta"]["step"]
    # A key that really differs is still refused.
    payload["config"]["data"]["seed"] = 7
    torch.save(payload, paths.last)
    with pytest.raises(checkpoint_module.CheckpointError, match="on data"):
        load_run(run_dir)


def test_config_json_that_disagrees_with_its_checkpoint(tiny_run: Path, capsys):
    run_dir = tiny_run
    config_file = RunPaths(run_dir).config
    original = config_file.read_text()
    # Another model size: refused by evaluate and resume, naming both files.
    edited = json.loads(original)
    edited["model"]["hidden"] = 32
    config_file.write_text(json.dumps(edited))
    err = one_line_error(["evaluate", str(run_dir)], capsys)
    assert "config.json disagrees with" in err and "last.pt on model" in err
    err = one_line_error(["train", "--resume", str(run_dir)], capsys)
    assert "last.pt on model" in err
    # Another task.
    edited = json.loads(original)
    edited["task"] = "maze2d-medium"
    config_file.write_text(json.dumps(edited))
    assert "on task" in one_line_error(["evaluate", str(run_dir)], capsys)
    # Not JSON at all.
    config_file.write_text("{ this is not json")
    err = one_line_error(["evaluate", str(run_dir)], capsys)
    assert "config.json: not valid JSON" in err
    # Deleted: the checkpoint's copy is used.
    config_file.unlink()
    assert load_run(run_dir).step == 30


# --- interrupted and failed writes ---------------------------------------------------------


def test_a_checkpoint_write_that_fails_midway_keeps_the_last_one(
    tiny_config: TrainConfig, monkeypatch, capsys
):
    run_dir = train(dataclasses.replace(tiny_config, steps=10), progress=False)
    paths = RunPaths(run_dir)
    before = paths.last.read_bytes()
    real_save = torch.save

    def disk_full_midway(obj, f, *args, **kwargs):
        real_save({"partial": True}, f)  # some bytes reach the temporary file
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(checkpoint_module.torch, "save", disk_full_midway)
    err = one_line_error(["train", "--resume", str(run_dir), "--steps", "20"], capsys)
    assert "could not write the checkpoint (No space left on device)" in err
    assert paths.last.read_bytes() == before
    assert not [p for p in paths.last.parent.iterdir() if p.name.endswith(".tmp")]
    monkeypatch.setattr(checkpoint_module.torch, "save", real_save)
    resume_training(run_dir, steps=20, progress=False)
    assert load_run(run_dir).step == 20


def test_stale_temporary_files_of_dead_processes_are_removed(tmp_path: Path):
    target = tmp_path / "data.hdf5"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".data.hdf5.{dead.pid}.tmp"
    mine = tmp_path / f".data.hdf5.{os.getpid()}.tmp"
    other_target = tmp_path / f".other.hdf5.{dead.pid}.tmp"
    for path in (stale, mine, other_target):
        path.write_bytes(b"half written")
    assert remove_stale_temporaries(target) == [stale]
    assert mine.exists() and other_target.exists()
    mine.unlink()
    atomic_write(target, lambda tmp: tmp.write_text("done"))
    assert sorted(p.name for p in tmp_path.iterdir()) == [other_target.name, "data.hdf5"]
    # A directory-wide sweep (a resumed run's checkpoints) takes the other target's too.
    assert remove_stale_temporaries_in(tmp_path) == [other_target]
    assert [p.name for p in tmp_path.iterdir()] == ["data.hdf5"]


def _killed_then_rerun(argv: list[str], log: Path, pattern: str) -> None:
    """Start `stp argv` (stderr to `log`), kill -9 it as soon as `pattern` shows in its
    stderr (a progress bar part way), then run it again to the end."""
    with log.open("w") as stderr:
        process = subprocess.Popen([sys.executable, "-m", "stp", *argv], stderr=stderr)
        deadline = time.monotonic() + 120
        while not re.search(pattern, log.read_text()):
            assert process.poll() is None, f"it finished before {pattern!r} showed"
            assert time.monotonic() < deadline, f"{pattern!r} never showed"
            time.sleep(0.01)  # polling the log, not timing the kill
        process.send_signal(signal.SIGKILL)
        assert process.wait() == -signal.SIGKILL, "it finished before the kill; lengthen the job"
    subprocess.run([sys.executable, "-m", "stp", *argv], check=True, capture_output=True)


def test_killed_data_generation_and_evaluation_finish_as_if_uninterrupted(
    tiny_run: Path, tmp_path: Path
):
    from stp.data.generation import generate_dataset
    from stp.tasks import get_task

    data = tmp_path / "data"
    generate = ["data", "generate", "maze2d-umaze", "--num-transitions", "10000",
                "--data-dir", str(data)]  # fmt: skip
    log = tmp_path / "stderr.log"
    # Killed part way through the collection: its progress bar between 10% and 89%.
    _killed_then_rerun(generate, log, r"maze2d-umaze:\s+[1-8]\d%")
    clean = generate_dataset(get_task("maze2d-umaze"), 10000, 0, tmp_path / "clean", False)
    with h5py.File(data / clean.name) as a, h5py.File(clean) as b:
        np.testing.assert_array_equal(a["observations"][()], b["observations"][()])
    assert sorted(p.name for p in data.iterdir()) == [clean.name]  # no temporary file left

    run_dir = tiny_run
    evaluate = ["evaluate", str(run_dir), "--episodes", "2", "--parallel", "1",
                "--candidates", "4", "--no-plot"]  # fmt: skip
    # Killed inside the second of two episodes (300 steps each).
    _killed_then_rerun(evaluate, log, r"evaluate maze2d-umaze:\s+[6-8]\d%")
    (result,) = (run_dir / "eval").glob("*.json")
    after_kill = json.loads(result.read_text())
    result.unlink()
    main(evaluate)  # uninterrupted, in this process
    assert json.loads(result.read_text())["returns"] == after_kill["returns"]


def test_an_unexpected_error_is_one_line_naming_its_traceback_log(monkeypatch, capsys):
    import stp.cli

    def broken() -> None:
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(stp.cli, "tasks_command", broken)
    with pytest.raises(SystemExit) as exit_info:
        main(["tasks"])
    assert exit_info.value.code == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "ZeroDivisionError: a bug" in err
    log = Path(err.split("traceback in ")[1].split(";")[0])
    assert "ZeroDivisionError" in log.read_text()


def test_odd_dtypes_train_and_extreme_values_are_refused(tmp_path: Path, capsys):
    arrays = _maze_arrays(400)
    arrays["observations"] = (arrays["observations"] * 10).astype(np.int16)  # integer states
    arrays["actions"] = arrays["actions"].astype(np.float64)
    arrays["rewards"] = np.zeros(400, dtype=bool)
    arrays["timeouts"][199] = True
    odd = write_d4rl(tmp_path / "odd.hdf5", arrays, {"task": "maze2d-umaze"})
    data = ["--data.path", str(odd), "--data.maze-paths", "arrivals"]
    windows = ["--horizon", "4", "--stride", "2", "--run-dir", str(tmp_path / "run")]
    main(["train", "maze2d-umaze", *data, "--steps", "3", *windows])
    assert load_run(tmp_path / "run").step == 3
    arrays["observations"] = arrays["observations"].astype(np.float32)
    arrays["observations"][5, 0] = 3e30  # finite, but no maze is that large
    huge = write_d4rl(tmp_path / "huge.hdf5", arrays)
    argv = ["train", "maze2d-umaze", "--data.path", str(huge), "--run-dir", str(tmp_path / "r2")]
    assert "holds values up to 3e+30" in one_line_error(argv, capsys)
