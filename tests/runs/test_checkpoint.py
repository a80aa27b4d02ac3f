"""The checkpoint format: atomic save, checked load, meta, payload, size estimate, refusals."""

from __future__ import annotations

import dataclasses
import errno
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from stp.data.windows import Normalizer, PlanCoordinates, ReturnScaler
from stp.models.config import ModelConfig, model_preset
from stp.models.networks import STPNetworks
from stp.objectives.config import ShortcutObjectiveConfig
from stp.runs import checkpoint as checkpoint_module
from stp.runs.checkpoint import (
    META_KEYS,
    CheckpointError,
    check_compatible,
    checkpoint_bytes,
    checkpoint_payload,
    load_checkpoint,
    run_meta,
    save_checkpoint,
)
from stp.runs.config import TrainConfig, config_to_dict, resolve_config
from stp.tasks import get_task
from stp.training.trainer import make_optimizer

MODEL = ModelConfig(hidden=16, depth=1, heads=2, critic_hidden=16, id_hidden=16)


def _config(tmp_path: Path, **objective) -> TrainConfig:
    return resolve_config(
        TrainConfig(
            task="maze2d-umaze",
            horizon=8,
            stride=5,
            run_dir=tmp_path / "run",
            model=MODEL,
            objective=ShortcutObjectiveConfig(**objective),
        )
    )


def _dataset() -> SimpleNamespace:
    """What the checkpoint reads of a WindowDataset."""
    return SimpleNamespace(
        obs_dim=4,
        action_dim=2,
        normalizer=Normalizer(np.array([1, 2, 3, 4], np.float32), np.full(4, 2, np.float32)),
        return_scaler=ReturnScaler(-3.0, 7.0),
        plan_coordinates=PlanCoordinates(np.full((8, 4), 0.5, np.float32)),
    )


@dataclasses.dataclass
class _RunsCodeWhenLoaded:
    """Unpickled, it creates the file `marker`."""

    marker: Path

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def _meta(**changes) -> dict:
    meta = {key: 0 for key in META_KEYS}
    meta.update(task="maze2d-umaze", obs_dim=4, horizon=8, data_fingerprint="abc")
    meta.update(changes)
    return meta


# --- save and load -------------------------------------------------------------------


def test_a_saved_checkpoint_loads_back_and_leaves_no_temporary_file(tmp_path: Path):
    path = tmp_path / "checkpoints" / "last.pt"
    path.parent.mkdir()
    payload = {"meta": _meta(), "weights": torch.arange(5.0)}
    save_checkpoint(path, payload)
    loaded = load_checkpoint(path)
    assert loaded["meta"] == payload["meta"]
    assert torch.equal(loaded["weights"], payload["weights"])
    assert [p.name for p in path.parent.iterdir()] == ["last.pt"]


@pytest.mark.parametrize("failure", ["oserror", "runtimeerror"])
def test_a_failed_save_names_the_file_its_reason_and_what_to_do(
    tmp_path: Path, monkeypatch, failure: str
):
    run = tmp_path / "run"
    path = run / "checkpoints" / "step_20.pt"
    path.parent.mkdir(parents=True)

    def full_disk(payload, file):
        if failure == "oserror":
            raise OSError(errno.ENOSPC, "No space left on device")
        raise RuntimeError("[enforce fail at inline_container.cc] file write failed\ndetails")

    monkeypatch.setattr(checkpoint_module.torch, "save", full_disk)
    # The reason as the OS or torch says it, one line; not the temporary file's name.
    reason = "No space left on device"
    if failure == "runtimeerror":
        reason = "[enforce fail at inline_container.cc] file write failed"
    with pytest.raises(CheckpointError) as first:
        save_checkpoint(path, {"meta": _meta()}, kept=run / "checkpoints" / "last.pt")
    assert str(first.value) == (
        f"{path}: could not write the checkpoint ({reason}); no checkpoint was written yet. "
        "Free disk space (or fix permissions), then run the command again"
    )
    kept = run / "checkpoints" / "last.pt"
    kept.write_bytes(b"an earlier checkpoint")
    with pytest.raises(CheckpointError) as second:
        save_checkpoint(path, {"meta": _meta()}, kept=kept)
    assert str(second.value) == (
        f"{path}: could not write the checkpoint ({reason}); {kept} is intact. Free disk "
        f"space (or fix permissions), then resume with `stp train --resume {run}`"
    )
    assert kept.read_bytes() == b"an earlier checkpoint"
    assert sorted(p.name for p in path.parent.iterdir()) == ["last.pt"]


def test_a_failed_save_without_kept_names_the_file_itself(tmp_path: Path, monkeypatch):
    path = tmp_path / "run" / "checkpoints" / "last.pt"
    path.parent.mkdir(parents=True)
    path.write_bytes(b"the previous last.pt")

    def full_disk(payload, file):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(checkpoint_module.torch, "save", full_disk)
    with pytest.raises(CheckpointError, match=r"last\.pt is intact"):
        save_checkpoint(path, {"meta": _meta()})
    assert path.read_bytes() == b"the previous last.pt"


def test_loading_refuses_what_is_not_this_stps_checkpoint(tmp_path: Path):
    missing = tmp_path / "last.pt"
    with pytest.raises(CheckpointError) as error:
        load_checkpoint(missing)
    assert str(error.value) == f"{missing}: no checkpoint here; train first with `stp train TASK`"

    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a torch file")
    with pytest.raises(CheckpointError) as error:
        load_checkpoint(garbage)
    assert (
        str(error.value)
        == f"{garbage}: not a readable stp checkpoint (truncated, or not a torch file)"
    )

    empty, truncated = tmp_path / "empty.pt", tmp_path / "truncated.pt"
    empty.write_bytes(b"")
    torch.save({"meta": _meta()}, truncated)
    truncated.write_bytes(truncated.read_bytes()[:100])
    with pytest.raises(CheckpointError) as error:
        load_checkpoint(empty)
    assert str(error.value) == f"{empty}: not a readable stp checkpoint (the file is empty)"
    with pytest.raises(CheckpointError) as error:
        load_checkpoint(truncated)
    assert str(error.value).startswith(
        f"{truncated}: not a readable stp checkpoint (PytorchStreamReader failed reading zip"
    )
    assert "\n" not in str(error.value)

    # A pickled Python object is never built: loading a file must not run its code.
    code = tmp_path / "code.pt"
    torch.save({"meta": _meta(), "hook": _RunsCodeWhenLoaded(tmp_path / "ran")}, code)
    with pytest.raises(CheckpointError) as error:
        load_checkpoint(code)
    named = "builtins.getattr, pathlib.Path, pathlib.PosixPath"  # Path.touch, as pickled
    assert str(error.value) == (
        f"{code}: not an stp checkpoint: it holds Python objects ({named}) besides "
        "tensors and plain data, which stp does not load (they could run code)"
    )
    assert not (tmp_path / "ran").exists()

    for name, payload in (("list.pt", [1, 2]), ("no-meta.pt", {"networks": {}})):
        torch.save(payload, tmp_path / name)
        with pytest.raises(CheckpointError) as error:
            load_checkpoint(tmp_path / name)
        assert str(error.value) == f"{tmp_path / name}: not an stp checkpoint (no 'meta' entry)"

    old = _meta()
    del old["step"], old["world_size"]
    torch.save({"meta": old}, tmp_path / "old.pt")
    with pytest.raises(CheckpointError) as error:
        load_checkpoint(tmp_path / "old.pt")
    assert str(error.value) == (
        f"{tmp_path / 'old.pt'}: written by another stp version (no world_size, step in its "
        "meta); train the run again with this one"
    )


def test_a_checkpoint_with_every_meta_key_loads(tmp_path: Path):
    torch.save({"meta": _meta()}, tmp_path / "ok.pt")
    assert load_checkpoint(tmp_path / "ok.pt")["meta"]["task"] == "maze2d-umaze"


# --- what a checkpoint holds -----------------------------------------------------------


@pytest.mark.parametrize("lambda_sc,conditioned", [(1.0, True), (0.0, False)])
def test_run_meta_says_what_planning_and_resuming_need(
    tmp_path: Path, lambda_sc: float, conditioned: bool
):
    config = _config(tmp_path, lambda_sc=lambda_sc, min_step=1 / 64)
    meta = run_meta(get_task("antmaze-medium-play"), config, _dataset(), "f00d", 2, "cuda:0")
    assert meta == {
        "task": "antmaze-medium-play",
        "obs_dim": 4,
        "action_dim": 2,
        "horizon": 8,
        "stride": 5,
        "relative_xy": get_task("antmaze-medium-play").relative_xy,
        "data_fingerprint": "f00d",
        "step_conditioned": conditioned,
        "min_trained_step": 2 / 64,
        "world_size": 2,
        "generator_device": "cuda:0",
    }
    assert set(META_KEYS) == {*meta, "step"}


@pytest.mark.parametrize("ranks", [1, 2])
def test_the_payload_holds_everything_a_resume_needs(tmp_path: Path, ranks: int):
    config = _config(tmp_path)
    torch.manual_seed(0)
    networks = STPNetworks(4, 2, 8, MODEL, relative_xy=True)
    optimizer = torch.optim.AdamW(networks.parameters())
    generators = [torch.Generator().manual_seed(rank).get_state() for rank in range(ranks)]
    payload = checkpoint_payload({"step": 3}, config, networks, optimizer, _dataset(), generators)
    expected = {"meta", "config", "networks", "optimizer", "generator", "normalizer",
                "return_scaler", "plan_coordinates"}  # fmt: skip
    assert set(payload) == (expected | {"generators"} if ranks > 1 else expected)
    assert payload["meta"] == {"step": 3}
    assert payload["config"] == config_to_dict(config)
    assert payload["networks"].keys() == networks.state_dict().keys()
    assert payload["optimizer"] == optimizer.state_dict()
    assert torch.equal(payload["generator"], generators[0])
    if ranks > 1:
        assert all(
            torch.equal(a, b) for a, b in zip(payload["generators"], generators, strict=True)
        )
    assert payload["normalizer"] == {"mean": [1, 2, 3, 4], "std": [2, 2, 2, 2]}
    assert payload["return_scaler"] == {"low": -3.0, "high": 7.0}
    assert payload["plan_coordinates"] == {"scale": [[0.5] * 4] * 8}


@pytest.mark.parametrize("domain,obs_dim,action_dim,horizon", [("maze2d", 4, 2, 32),
                                                              ("antmaze", 29, 8, 40)])  # fmt: skip
def test_the_size_estimate_is_just_above_the_file(
    tmp_path: Path, domain: str, obs_dim: int, action_dim: int, horizon: int
):
    """The cpu preset's networks, with AdamW's moments: the free-space check asks for this."""
    torch.manual_seed(0)
    networks = STPNetworks(obs_dim, action_dim, horizon, model_preset("cpu", domain), True)
    config = _config(tmp_path)
    optimizer = make_optimizer(networks, config)
    for group in optimizer.param_groups:  # AdamW's two moments exist after one step
        for p in group["params"]:
            p.grad = torch.zeros_like(p)
    optimizer.step()
    path = tmp_path / "last.pt"
    payload = checkpoint_payload(
        {"step": 1}, config, networks, optimizer, _dataset(), [torch.zeros(8)]
    )
    save_checkpoint(path, payload)
    size, estimate = path.stat().st_size, checkpoint_bytes(networks)
    assert size <= estimate <= 1.04 * size, (size, estimate)


# --- refusals on resume ----------------------------------------------------------------


def test_a_compatible_checkpoint_passes_and_each_mismatch_is_named(tmp_path: Path):
    path = tmp_path / "last.pt"
    payload = {"meta": _meta()}
    check_compatible(path, payload, "maze2d-umaze", 4, 8, "abc")

    with pytest.raises(CheckpointError) as error:
        check_compatible(path, payload, "maze2d-large", 4, 8, "abc")
    assert str(error.value) == (
        f"{path}: checkpoint is for task 'maze2d-umaze', not 'maze2d-large'; "
        "use a run directory of maze2d-large"
    )
    for obs_dim, horizon in ((5, 8), (4, 16)):
        with pytest.raises(CheckpointError) as error:
            check_compatible(path, payload, "maze2d-umaze", obs_dim, horizon, "abc")
        assert str(error.value) == (
            f"{path}: checkpoint has obs_dim=4 H=8, but this data gives "
            f"obs_dim={obs_dim} H={horizon}; start a new run directory"
        )
    with pytest.raises(CheckpointError) as error:
        check_compatible(path, payload, "maze2d-umaze", 4, 8, "def")
    assert str(error.value) == (
        f"{path}: checkpoint was trained on other data (fingerprint abc, this data def): the "
        "dataset changed since the run started; resume with its original data or start a new "
        "run directory"
    )


def test_a_read_error_without_a_message_is_named_by_its_type(tmp_path: Path, monkeypatch):
    path = tmp_path / "last.pt"
    path.write_bytes(b"some bytes")

    def silent_failure(*args, **kwargs):
        raise EOFError()

    monkeypatch.setattr(checkpoint_module.torch, "load", silent_failure)
    with pytest.raises(CheckpointError) as error:
        load_checkpoint(path)
    assert str(error.value) == f"{path}: not a readable stp checkpoint (EOFError)"
