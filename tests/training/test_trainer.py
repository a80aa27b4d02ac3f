"""Training: logs and checkpoints, resume after kill -9, refusals, divergence."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest
import torch

from stp.runs.checkpoint import CheckpointError, load_checkpoint
from stp.runs.config import TrainConfig, config_to_dict
from stp.runs.run_dir import RunPaths, load_run, read_config
from stp.training import trainer
from stp.training.trainer import TrainingDiverged, resume_training, train


def read_log(run_dir: Path) -> list[dict[str, str]]:
    with open(RunPaths(run_dir).log_csv) as f:
        return list(csv.DictReader(f))


def test_run_directory_holds_config_checkpoints_and_logs(tiny_config: TrainConfig):
    run_dir = train(tiny_config, progress=False)
    paths = RunPaths(run_dir)
    assert read_config(run_dir).steps == 30
    meta = load_checkpoint(paths.last)["meta"]
    # What planning needs from the objective is recorded, so it never reads training config.
    assert meta["step_conditioned"] is True and meta["min_trained_step"] == 2 / 128
    assert len(load_checkpoint(paths.last)["normalizer"]["mean"]) == 4
    assert paths.last.is_file() and paths.periodic(10).is_file() and paths.periodic(30).is_file()
    assert [int(r["step"]) for r in read_log(run_dir)] == [5, 10, 15, 20, 25, 30]
    assert any(paths.tensorboard.iterdir())
    run = load_run(run_dir)
    assert run.step == 30 and run.horizon == 8 and run.stride == 5


@pytest.mark.parametrize(("keep", "left"), [(0, []), (1, [30]), (2, [20, 30])])
def test_keep_checkpoints_prunes_the_older_step_files(
    tiny_config: TrainConfig, keep: int, left: list[int]
):
    run_dir = train(dataclasses.replace(tiny_config, keep_checkpoints=keep), progress=False)
    paths = RunPaths(run_dir)
    assert sorted(paths.last.parent.glob("step_*.pt")) == [paths.periodic(s) for s in left]
    assert load_checkpoint(paths.last)["meta"]["step"] == 30
    # Bookkeeping, like --checkpoint-every: a resume with another value is the same run.
    longer = dataclasses.replace(tiny_config, keep_checkpoints=None, steps=40)
    train(longer, resume=True, progress=False)
    assert load_run(run_dir).step == 40 and paths.periodic(40).is_file()


def test_refuses_to_overwrite_an_existing_run(tiny_config: TrainConfig):
    train(tiny_config, progress=False)
    before = RunPaths(tiny_config.run_dir).last.read_bytes()
    with pytest.raises(FileExistsError, match="--resume"):
        train(tiny_config, progress=False)
    assert RunPaths(tiny_config.run_dir).last.read_bytes() == before


def test_resume_after_kill_matches_an_uninterrupted_run(tiny_config: TrainConfig, tmp_path: Path):
    """kill -9 a training process mid-run, resume it, compare with a clean run."""
    reference = train(
        TrainConfig(**{**tiny_config.__dict__, "run_dir": tmp_path / "ref", "steps": 400}),
        progress=False,
    )
    killed = tmp_path / "killed"
    config_file = tmp_path / "killed.json"
    config = TrainConfig(**{**tiny_config.__dict__, "run_dir": killed, "steps": 400})
    config_file.write_text(json.dumps(config_to_dict(config)))
    script = (
        "import json, sys; from stp.runs.config import config_from_dict; "
        "from stp.training.trainer import train; "
        "train(config_from_dict(json.load(open(sys.argv[1]))), progress=False)"
    )
    process = subprocess.Popen(
        [sys.executable, "-c", script, str(config_file)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={**os.environ, "OMP_NUM_THREADS": "1"},  # the same thread count as this process
    )
    last = RunPaths(killed).last
    deadline = time.time() + 120
    while time.time() < deadline:
        if last.exists() and 20 <= load_checkpoint(last)["meta"]["step"] < 400:
            break
        if process.poll() is not None:
            pytest.fail(process.stderr.read().decode())
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()
    interrupted_at = load_checkpoint(last)["meta"]["step"]
    assert interrupted_at < 400
    # A kill during a write can leave its temporary file; the resume removes it.
    resume_training(killed, progress=False)
    assert not list(last.parent.glob(".*.tmp*"))
    ref_rows, resumed_rows = read_log(reference), read_log(killed)
    steps = [r["step"] for r in resumed_rows]
    assert steps == [r["step"] for r in ref_rows], "each logged step once, in order"
    losses = ("loss_fm", "loss_sc", "loss_critic", "loss_id")
    assert [resumed_rows[-1][k] for k in losses] == [ref_rows[-1][k] for k in losses]
    # On the CPU a resumed run is the uninterrupted one bit for bit.
    ref_state = load_checkpoint(RunPaths(reference).last)["networks"]
    new_state = load_checkpoint(last)["networks"]
    assert ref_state.keys() == new_state.keys()
    for name, tensor in ref_state.items():
        assert torch.equal(new_state[name], tensor), name


def test_checkpoint_of_another_task_or_shape_is_refused(tiny_run: Path):
    run_dir = tiny_run
    paths = RunPaths(run_dir)
    payload = load_checkpoint(paths.last)
    payload["meta"]["horizon"] = 99
    torch.save(payload, paths.last)
    with pytest.raises(CheckpointError, match=r"last\.pt.*H=99"):
        resume_training(run_dir, progress=False)
    payload["meta"]["task"] = "maze2d-large"
    torch.save(payload, paths.last)
    with pytest.raises(CheckpointError, match=r"last\.pt.*maze2d-large"):
        resume_training(run_dir, progress=False)


def test_resume_on_changed_data_is_refused(tiny_config: TrainConfig, tmp_path: Path):
    data_dir = tmp_path / "data"
    shutil.copytree(tiny_config.data.data_dir, data_dir)
    config = dataclasses.replace(
        tiny_config, data=dataclasses.replace(tiny_config.data, data_dir=data_dir)
    )
    run_dir = train(config, progress=False)
    resume_training(run_dir, steps=40, progress=False)  # same data: resumes
    (data_file,) = data_dir.glob("maze2d-umaze-*.hdf5")
    with h5py.File(data_file, "r+") as f:
        f["rewards"][:] = 1.0 - f["rewards"][:]  # every step, so the trained paths too
    before = RunPaths(run_dir).last.read_bytes()
    with pytest.raises(CheckpointError, match=r"last\.pt.*trained on other data"):
        resume_training(run_dir, steps=50, progress=False)
    assert RunPaths(run_dir).last.read_bytes() == before


def test_nan_loss_stops_training_and_keeps_the_last_good_checkpoint(
    tiny_config: TrainConfig, monkeypatch: pytest.MonkeyPatch
):
    real_loss = trainer.shortcut_loss
    calls = {"n": 0}

    def poisoned(prediction, targets, lambda_sc, *weights):
        calls["n"] += 1
        loss, terms = real_loss(prediction, targets, lambda_sc, *weights)
        return (loss * float("nan") if calls["n"] == 15 else loss), terms

    monkeypatch.setattr(trainer, "shortcut_loss", poisoned)
    with pytest.raises(TrainingDiverged, match="step 14") as error:
        train(tiny_config, progress=False)
    assert f"the last good checkpoint is {RunPaths(tiny_config.run_dir).last}" in str(error.value)
    payload = load_checkpoint(RunPaths(tiny_config.run_dir).last)
    assert payload["meta"]["step"] == 10
    assert all(torch.isfinite(t).all() for t in payload["networks"].values())
    # Before the first checkpoint the message names none.
    calls["n"] = 10
    early = dataclasses.replace(tiny_config, run_dir=tiny_config.run_dir.with_name("early"))
    with pytest.raises(TrainingDiverged, match="step 4") as error:
        train(early, progress=False)
    assert "no checkpoint was written" in str(error.value) and "last.pt" not in str(error.value)


def test_resume_with_more_steps_extends_a_finished_run(tiny_config: TrainConfig):
    run_dir = train(dataclasses.replace(tiny_config, steps=20), progress=False)
    resume_training(run_dir, steps=30, progress=False)
    assert read_config(run_dir).steps == 30 and load_run(run_dir).step == 30
    assert [int(r["step"]) for r in read_log(run_dir)] == [5, 10, 15, 20, 25, 30]
    # Same result as training 30 steps at once.
    straight = train(
        dataclasses.replace(tiny_config, run_dir=run_dir.parent / "straight"), progress=False
    )
    extended, reference = load_run(run_dir).networks, load_run(straight).networks
    for (name, a), b in zip(
        extended.state_dict().items(), reference.state_dict().values(), strict=True
    ):
        assert torch.equal(a, b), name  # bit for bit on the CPU
    with pytest.raises(ValueError, match="already at step 30; --steps must be at least that"):
        resume_training(run_dir, steps=10, progress=False)
    assert read_config(run_dir).steps == 30  # the refused call changed nothing


def test_steps_default_to_the_tasks_when_not_given(tiny_config: TrainConfig):
    from stp.runs.config import resolve_config

    config = resolve_config(dataclasses.replace(tiny_config, steps=None))
    assert config.steps == 6000
    hopper = resolve_config(dataclasses.replace(tiny_config, task="hopper-medium", steps=None))
    assert hopper.steps == 24_000
    large = resolve_config(dataclasses.replace(tiny_config, task="maze2d-large", steps=None))
    assert large.steps == 24_000
    assert resolve_config(dataclasses.replace(tiny_config, steps=30)).steps == 30
    ant = resolve_config(dataclasses.replace(tiny_config, task="antmaze-large-play", steps=None))
    assert ant.steps == 24_000


def test_position_weight_defaults_to_the_tasks_under_the_cpu_preset(tiny_config: TrainConfig):
    from stp.objectives.config import ShortcutObjectiveConfig
    from stp.runs.config import resolve_config

    def weight(task: str, preset: str = "cpu", given: float | None = None) -> float | None:
        objective = ShortcutObjectiveConfig(position_weight=given)
        config = dataclasses.replace(
            tiny_config, task=task, preset=preset, model=None, objective=objective
        )
        return resolve_config(config).objective.position_weight

    assert weight("antmaze-medium-play") == 30.0
    assert weight("antmaze-medium-play", preset="paper") == 1.0  # the paper's plain MSE
    assert weight("antmaze-medium-play", given=1.0) == 1.0
    assert weight("maze2d-umaze") == weight("hopper-medium") == 1.0


def test_a_checkpoint_without_the_facts_planning_needs_is_refused(tiny_run: Path):
    run_dir = tiny_run
    paths = RunPaths(run_dir)
    payload = torch.load(paths.last, weights_only=False)
    del payload["meta"]["min_trained_step"]
    torch.save(payload, paths.last)
    with pytest.raises(CheckpointError, match=r"last\.pt: written by another stp version"):
        load_run(run_dir)


def test_inverse_dynamics_gets_its_own_learning_rate(tiny_config):
    from stp.models.networks import STPNetworks
    from stp.runs.config import resolve_config
    from stp.training.trainer import make_optimizer

    config = resolve_config(dataclasses.replace(tiny_config, id_lr=1e-3))
    networks = STPNetworks(4, 2, config.horizon, config.model)
    groups = {g["name"]: g["lr"] for g in make_optimizer(networks, config).param_groups}
    assert groups == {"shortcut_model": config.lr, "critic": config.lr, "inverse_dynamics": 1e-3}
    plain = make_optimizer(networks, resolve_config(tiny_config)).param_groups
    assert {g["lr"] for g in plain} == {tiny_config.lr}


def test_fused_adamw_step_matches_the_plain_one(tiny_config: TrainConfig):
    """The fast path (fused AdamW, foreach clipping) takes the plain loop's steps."""
    import copy

    from stp.data.sources import load_task_episodes
    from stp.data.windows import WindowDataset
    from stp.runs.config import resolve_config
    from stp.tasks import get_task
    from stp.training.distributed import Ranks
    from stp.training.trainer import build, make_optimizer, train_step

    config = resolve_config(tiny_config)
    task = get_task(config.task)
    episodes = load_task_episodes(
        task, data_dir=config.data.data_dir, num_transitions=config.data.num_transitions
    )
    dataset = WindowDataset(episodes, config.horizon, config.stride, config.discount)
    ranks = Ranks(0, 1, torch.device("cpu"))
    fast = build(config, task, dataset, None, ranks)
    plain = copy.deepcopy(fast)
    plain.optimizer = make_optimizer(plain.networks, config, fused=False)
    assert fast.optimizer.param_groups[0]["fused"] and not plain.optimizer.param_groups[0]["fused"]
    batches = [
        dataset.sample(config.batch_size, torch.Generator().manual_seed(i)) for i in range(5)
    ]
    for batch in batches:
        generator_state = fast.generator.get_state()
        train_step(fast, batch, config)
        plain.generator.set_state(generator_state)
        train_step(plain, batch, config)
    for (name, a), b in zip(
        fast.networks.state_dict().items(), plain.networks.state_dict().values(), strict=True
    ):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4, msg=name)
    assert not torch.equal(
        fast.networks.state_dict()["critic.net.0.weight"],
        build(config, task, dataset, None, ranks).networks.state_dict()["critic.net.0.weight"],
    )  # the steps moved the weights


@pytest.mark.parametrize(("weight", "value"), [("position_weight", 4.0), ("return_weight", 2.0)])
def test_a_loss_weight_trains_a_different_planner_and_is_saved(
    weight: str, value: float, tiny_config: TrainConfig
):
    plain = load_run(train(tiny_config, progress=False))
    objective = dataclasses.replace(tiny_config.objective, **{weight: value})
    weighted_config = dataclasses.replace(
        tiny_config, objective=objective, run_dir=tiny_config.run_dir.parent / "weighted"
    )
    weighted_dir = train(weighted_config, progress=False)
    assert getattr(read_config(weighted_dir).objective, weight) == value
    weighted = load_run(weighted_dir)
    # Same seed and batches: only the loss weights differ, so the planners differ and the
    # critic and inverse dynamics (separate losses) do not.
    planner = [p for n, p in plain.networks.named_parameters() if n.startswith("shortcut_model")]
    other = [p for n, p in weighted.networks.named_parameters() if n.startswith("shortcut_model")]
    assert not all(torch.equal(a, b) for a, b in zip(planner, other, strict=True))
    for (name, a), b in zip(plain.networks.critic.named_parameters(),
                            weighted.networks.critic.parameters(), strict=True):  # fmt: skip
        torch.testing.assert_close(a, b, msg=name)


def test_relative_plan_coordinates_are_fitted_saved_and_kept_on_resume(tiny_config: TrainConfig):
    objective = dataclasses.replace(tiny_config.objective, plan_coordinates="relative")
    run_dir = train(dataclasses.replace(tiny_config, objective=objective, steps=20), progress=False)
    run, config = load_run(run_dir), read_config(run_dir)
    scale = run.plan_coordinates.scale
    assert scale is not None and scale.shape == (config.horizon, 4)  # maze2d: x, y, vx, vy
    episodes, id_episodes = trainer.training_episodes(run.task, config.data)
    fitted = trainer.training_windows(run.task, config, episodes, id_episodes=id_episodes)
    assert (fitted.plan_coordinates.scale == scale).all()  # its own windows' fit

    # Resuming keeps the checkpoint's coordinates (here doubled by hand), never refits.
    paths = RunPaths(run_dir)
    payload = load_checkpoint(paths.last)
    payload["plan_coordinates"] = {"scale": (2 * scale).tolist()}
    torch.save(payload, paths.last)
    resume_training(run_dir, steps=30, progress=False)
    resumed = load_run(run_dir)
    assert resumed.step == 30 and (resumed.plan_coordinates.scale == 2 * scale).all()

    # Same seed and batches, other coordinates: another planner.
    other_dir = tiny_config.run_dir.parent / "absolute"
    absolute = load_run(train(dataclasses.replace(tiny_config, run_dir=other_dir), progress=False))
    assert absolute.plan_coordinates.scale is None
    planner = [p for n, p in resumed.networks.named_parameters() if n.startswith("shortcut_model")]
    other = [p for n, p in absolute.networks.named_parameters() if n.startswith("shortcut_model")]
    assert not all(torch.equal(a, b) for a, b in zip(planner, other, strict=True))
