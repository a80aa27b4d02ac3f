"""The command line: subcommands listed, bad input refused with one line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from stp.cli import main


def test_help_lists_every_subcommand():
    result = subprocess.run(
        [sys.executable, "-m", "stp.cli", "--help"], capture_output=True, text=True, check=True
    )
    for command in ("tasks", "data", "train", "evaluate", "run"):
        assert command in result.stdout


def test_the_command_line_is_parsed_without_importing_torch():
    """`stp --help`, option errors and maze2d generation answer in about a second; torch
    (2-4 s to import here) is imported by the commands that compute with it."""
    heavy = "('torch', 'stable_baselines3')"
    script = f"import sys, stp.cli; print(sorted(m for m in {heavy} if m in sys.modules))"
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True
    )
    assert result.stdout.strip() == "[]"


def test_tasks_prints_the_registry(capsys):
    main(["tasks"])
    out = capsys.readouterr().out
    assert "| maze2d-large | PointMaze_Large-v3 | 32 | 15 | 3 | 30 | any | 800 |" in out
    assert "| 40 | 25 | 2 | 30 | prefix | 1000 |" in out  # AntMaze's Psi rule
    assert "| 6.7 | 273.99 | generated | 24000 |" in out  # Large trains 24k steps
    assert "antmaze-large-diverse" in out and "relocate-expert" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["data", "generate", "maze2d-nowhere"], "unknown task 'maze2d-nowhere'"),
        (["data", "generate", "pen-expert"], "maze2d, antmaze, locomotion and kitchen"),
        (["evaluate", "/nonexistent/run"], "/nonexistent/run: no such run directory"),
        (["evaluate", "/"], "/: not a run directory (no config.json or checkpoints/last.pt)"),
        (["evaluate", "/nonexistent/run", "--device", "tpu"], "unknown --device 'tpu'"),
        (["train", "maze2d-umaze", "--device", "cpu", "--bf16"], "--bf16 is offered on CUDA"),
        (["run", "maze2d-umaze", "--device", "cpu", "--bf16"], "--bf16 is offered on CUDA"),
        (["evaluate", "/nonexistent/run", "--threads", "0"], "need --threads >= 1"),
        (["train", "maze2d-umaze", "--threads", "0"], "need --threads >= 1"),
    ],
)
def test_bad_input_is_one_line_error(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_threads_option_sets_torchs_threads():
    import torch

    from stp.cli import _use_threads

    before = torch.get_num_threads()
    try:
        _use_threads(2)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_run_refuses_a_run_directory_with_other_settings(tiny_run: Path, capsys):

    run_dir = tiny_run
    before = (run_dir / "checkpoints" / "last.pt").read_bytes()
    with pytest.raises(SystemExit):
        main(["run", "maze2d-umaze", "--run-dir", str(run_dir), "--steps", "31"])
    err = capsys.readouterr().err
    assert "other settings" in err and "steps" in err
    assert (run_dir / "checkpoints" / "last.pt").read_bytes() == before


def test_how_often_a_run_writes_is_not_what_the_run_is(tiny_run: Path, tiny_config):
    import dataclasses

    from stp.runs.config import resolve_config
    from stp.training.resuming import resumes
    from stp.training.trainer import resume_training, train

    run_dir = tiny_run
    same = dataclasses.replace(resolve_config(tiny_config), checkpoint_every=7, log_every=3)
    assert resumes(same)
    assert train(same, resume=True, progress=False) == run_dir  # finished: nothing to do
    resume_training(run_dir, steps=40, progress=False)  # on to 40 with the new cadence
    assert (run_dir / "checkpoints" / "step_00000035.pt").is_file()  # every 7 steps now
    with pytest.raises(FileExistsError, match="other settings \\(lr"):
        resumes(dataclasses.replace(same, lr=1e-3))


def test_train_on_missing_data_names_the_command_and_generates_nothing(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "maze2d-medium", "--data.data-dir", str(tmp_path / "data"),
              "--run-dir", str(tmp_path / "run")])  # fmt: skip
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "not generated yet; run `stp data generate maze2d-medium --num-transitions" in err
    assert not (tmp_path / "data").exists() or not any((tmp_path / "data").iterdir())


@pytest.mark.parametrize("command", ["evaluate", "run"])
def test_one_process_commands_refuse_torchrun(command, monkeypatch, capsys):
    monkeypatch.setenv("WORLD_SIZE", "2")
    argv = [command, "/nonexistent/run"] if command == "evaluate" else [command, "maze2d-umaze"]
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    err = capsys.readouterr().err.strip()
    assert exit_info.value.code == 2 and len(err.splitlines()) == 1
    assert f"`stp {command}` runs in one process, but torchrun started 2" in err
