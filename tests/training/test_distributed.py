"""Data-parallel training: 2 ranks on the CPU (gloo) under torchrun, and --device choices."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

from stp.device import DeviceError, check_bf16, resolve_device
from stp.runs.checkpoint import CheckpointError, load_checkpoint
from stp.runs.config import TrainConfig, config_to_dict
from stp.runs.run_dir import RunPaths
from stp.training.distributed import rank_seed
from stp.training.trainer import resume_training

REPO = Path(__file__).resolve().parents[2]

# One torchrun launch trains run A for 20 steps, resumes it to 30, and trains run B for 30
# straight; every rank saves its weights after each and its first batch of B.
WORKER = textwrap.dedent(
    """
    import json, sys
    from pathlib import Path

    import torch
    import torch.distributed as dist

    from stp.training import trainer
    from stp.runs.config import config_from_dict

    configs, out = json.loads(Path(sys.argv[1]).read_text()), Path(sys.argv[2])
    torch.set_num_threads(1)
    dist.init_process_group("gloo")  # one group for the launch; train() uses it as it is
    rank = dist.get_rank()
    seen = {}
    real_step = trainer.train_step

    def spy(state, batch, config):
        seen.setdefault(config.run_dir, batch.windows.clone())
        seen["networks"] = state.networks
        return real_step(state, batch, config)

    trainer.train_step = spy

    def save(name):
        torch.save(seen["networks"].state_dict(), out / f"{name}-rank{rank}.pt")

    trainer.train(config_from_dict(configs["A"]), progress=False)
    save("A20")
    trainer.resume_training(Path(configs["A"]["run_dir"]), steps=30, progress=False)
    save("A30")
    b = config_from_dict(configs["B"])
    trainer.train(b, progress=False)
    save("B30")
    torch.save(seen[b.run_dir], out / f"B-first-batch-rank{rank}.pt")
    dist.destroy_process_group()
    """
)


def torchrun(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """2 ranks on this machine; --standalone picks a free port for the rendezvous."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone"]
    return subprocess.run(
        [*command, "--nproc-per-node", "2", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def assert_same_weights(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor], **tol) -> None:
    assert a.keys() == b.keys()
    for name in a:
        if tol:
            torch.testing.assert_close(a[name], b[name], msg=name, **tol)
        else:
            assert torch.equal(a[name], b[name]), name


def test_two_ranks_train_one_run_with_identical_weights_and_resume(
    tiny_config: TrainConfig, tmp_path: Path
):
    runs, out = tmp_path / "runs", tmp_path / "out"
    out.mkdir()
    configs = {
        "A": dataclasses.replace(tiny_config, steps=20, run_dir=runs / "A"),
        "B": dataclasses.replace(tiny_config, steps=30, run_dir=runs / "B"),
    }
    (tmp_path / "configs.json").write_text(
        json.dumps({k: config_to_dict(c) for k, c in configs.items()})
    )
    (tmp_path / "worker.py").write_text(WORKER)
    result = torchrun("worker.py", "configs.json", str(out), cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]

    weights = {p.stem: torch.load(p) for p in out.glob("*-rank*.pt")}
    # DDP keeps the ranks identical, bit for bit, after a fresh start and after a resume.
    for name in ("A20", "A30", "B30"):
        assert_same_weights(weights[f"{name}-rank0"], weights[f"{name}-rank1"])
    # Each rank drew its own batch from its own generator.
    assert not torch.equal(weights["B-first-batch-rank0"], weights["B-first-batch-rank1"])
    # The resumed run is the uninterrupted one (each rank's generator came back).
    assert_same_weights(weights["A30-rank0"], weights["B30-rank0"], rtol=1e-5, atol=1e-6)

    # Rank 0 alone wrote: one directory per run, each step logged once, and the
    # checkpoint holds rank 0's weights and both ranks' generators.
    assert sorted(p.name for p in runs.iterdir()) == ["A", "B"]
    for name, sessions in (("A", 2), ("B", 1)):
        paths = RunPaths(runs / name)
        steps = [int(r.split(",")[0]) for r in paths.log_csv.read_text().splitlines()[1:]]
        assert steps == [5, 10, 15, 20, 25, 30]
        assert len(list(paths.tensorboard.glob("events.*"))) == sessions
        payload = load_checkpoint(paths.last)
        assert payload["meta"]["world_size"] == 2 and payload["meta"]["step"] == 30
        first, second = payload["generators"]
        assert torch.equal(first, payload["generator"]) and not torch.equal(first, second)
        assert_same_weights(payload["networks"], weights[f"{name}30-rank0"])

    # Another world size is refused in one line, and the run is left as it was.
    before = RunPaths(runs / "A").last.read_bytes()
    with pytest.raises(CheckpointError, match="trained by 2 process") as refused:
        resume_training(runs / "A", steps=40, progress=False)
    assert "torchrun --nproc-per-node 2" in str(refused.value)
    assert len(str(refused.value).splitlines()) == 1
    assert RunPaths(runs / "A").last.read_bytes() == before

    # The command line under torchrun: each rank joins the group itself; one rank reports.
    result = torchrun("-m", "stp", "train", "--resume", str(runs / "A"), "--steps", "40",
                      "--device", "cpu", cwd=tmp_path)  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.count("run directory:") == 1
    assert load_checkpoint(RunPaths(runs / "A").last)["meta"]["step"] == 40


def test_rank_seeds_keep_rank_0_and_differ_elsewhere():
    assert rank_seed(7, 0) == 7  # a one-process run draws what it always drew
    seeds = {rank_seed(7, r, s) for r in range(4) for s in (0, 100)}
    assert len(seeds) == 8 and rank_seed(7, 1) == rank_seed(7, 1)
    assert rank_seed(7, 1) != rank_seed(8, 1)
    assert rank_seed(-3, 1) != rank_seed(-3, 2)  # a negative run seed works on every rank


def test_device_names_resolve_or_fail_in_one_line():
    assert resolve_device("cpu") == torch.device("cpu")
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert resolve_device("auto").type == expected
    for bad, message in (("tpu", "unknown --device 'tpu'"), ("cuda:x", "unknown --device")):
        if bad.startswith("cuda") and not torch.cuda.is_available():
            message = "torch sees no CUDA GPU"
        with pytest.raises(DeviceError, match=message) as error:
            resolve_device(bad)
        assert len(str(error.value).splitlines()) == 1
    with pytest.raises(DeviceError, match="--bf16 is offered on CUDA GPUs only"):
        check_bf16(True, torch.device("cpu"))
    check_bf16(False, torch.device("cpu"))


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the refusal on a CPU-only machine")
def test_cuda_on_a_cpu_only_machine_is_one_line_error(capsys, tiny_config: TrainConfig):
    from stp.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(["train", "maze2d-umaze", "--device", "cuda", "--run-dir", str(tiny_config.run_dir)])
    err = capsys.readouterr().err.strip()
    assert exit_info.value.code == 2 and len(err.splitlines()) == 1
    assert "--device cuda: torch sees no CUDA GPU" in err and "use --device cpu" in err
    assert not Path(tiny_config.run_dir).exists()  # refused before anything was written


def test_resume_on_another_device_type_goes_on_with_a_new_stream(
    tiny_config: TrainConfig, capsys: pytest.CaptureFixture
):
    """A CUDA generator's state does not fit a CPU one: stands in for a GPU-trained run."""
    from stp.training.trainer import train

    run_dir = train(dataclasses.replace(tiny_config, steps=20), progress=False)
    paths = RunPaths(run_dir)
    payload = load_checkpoint(paths.last)
    payload["meta"]["generator_device"] = "cuda"
    payload["generator"] = torch.zeros(16, dtype=torch.uint8)  # a CUDA state's size
    torch.save(payload, paths.last)
    resume_training(run_dir, steps=30, progress=False)
    err = capsys.readouterr().err
    assert "generator was on cuda, this one is on cpu" in err and "from step 20" in err
    resumed = load_checkpoint(paths.last)
    assert resumed["meta"]["step"] == 30 and resumed["meta"]["generator_device"] == "cpu"
