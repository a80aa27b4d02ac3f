"""The checkpoint format, in one place: what a checkpoint holds, how it is written
atomically (a killed run never leaves a half-written file behind), read back and checked.

A checkpoint is a dict: `meta` (the facts resuming and planning need, below), `config`
(the resolved TrainConfig), `networks`, `optimizer`, `generator` (rank 0's; `generators`
holds every rank's under torchrun), `normalizer`, `return_scaler` and `plan_coordinates`
(the flow's space; a checkpoint without it is absolute).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from stp.atomic import atomic_write
from stp.runs.config import RunConfig, config_to_dict

if TYPE_CHECKING:
    from stp.data.windows import WindowDataset
    from stp.models.networks import STPNetworks
    from stp.tasks import TaskSpec

# What every checkpoint's meta says; one without them was not written by this stp.
META_KEYS = (
    "task", "obs_dim", "action_dim", "horizon", "stride", "relative_xy", "data_fingerprint",
    "step_conditioned", "min_trained_step", "world_size", "generator_device", "step",
)  # fmt: skip


class CheckpointError(ValueError):
    """A checkpoint is missing or belongs to another task or model shape."""


def save_checkpoint(path: Path, payload: dict[str, Any], kept: Path | None = None) -> None:
    """torch.save to a temporary file beside `path`, fsync, then rename over it.

    A failed write (a full disk) leaves the previous checkpoint as it was, so the run
    resumes from it once the cause is fixed. `kept` is the checkpoint a resume would
    start from (default `path`), named in the error; `path` sits in a run's checkpoints/.
    """
    kept = path if kept is None else kept
    try:
        atomic_write(path, lambda tmp: torch.save(payload, tmp))
    except (OSError, RuntimeError) as error:  # torch reports a full disk as RuntimeError
        reason = getattr(error, "strerror", None) or str(error).splitlines()[0]
        previous = f"{kept} is intact" if kept.exists() else "no checkpoint was written yet"
        then = (
            f"resume with `stp train --resume {path.parent.parent}`"
            if kept.exists()
            else "run the command again"
        )
        raise CheckpointError(
            f"{path}: could not write the checkpoint ({reason}); {previous}. Free disk "
            f"space (or fix permissions), then {then}"
        ) from None


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Read a checkpoint onto the CPU, whatever device wrote it; callers move what they use.

    Only tensors and plain data are unpickled (`weights_only`): all a checkpoint holds, so a
    file from elsewhere cannot run code when it is loaded.
    """
    if not path.is_file():
        raise CheckpointError(f"{path}: no checkpoint here; train first with `stp train TASK`")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # unpickling, truncation, foreign formats
        text = str(error)
        if objects := _python_objects(path):  # torch refused to build them
            named = ", ".join(objects[:3]) + (
                f" and {len(objects) - 3} more" if len(objects) > 3 else ""
            )
            raise CheckpointError(
                f"{path}: not an stp checkpoint: it holds Python objects ({named}) besides "
                "tensors and plain data, which stp does not load (they could run code)"
            ) from None
        # torch's unpickling errors run to many lines of advice; the file is just unreadable.
        reason = "truncated, or not a torch file" if "Weights only load" in text else text
        reason = (reason.splitlines() or [type(error).__name__])[0]
        if path.stat().st_size == 0:
            reason = "the file is empty"
        raise CheckpointError(f"{path}: not a readable stp checkpoint ({reason})") from None
    if not isinstance(payload, dict) or "meta" not in payload:
        raise CheckpointError(f"{path}: not an stp checkpoint (no 'meta' entry)")
    missing = [key for key in META_KEYS if key not in payload["meta"]]
    if missing:
        raise CheckpointError(
            f"{path}: written by another stp version (no {', '.join(missing)} in its meta); "
            "train the run again with this one"
        )
    return payload


def run_meta(
    task: TaskSpec,
    config: RunConfig,
    dataset: WindowDataset,
    data_fingerprint: str,
    world_size: int,
    generator_device: str,
) -> dict[str, Any]:
    """A run's meta, less its step: what it is, and what planning and resuming need."""
    return {
        "task": task.name,
        "obs_dim": dataset.obs_dim,
        "action_dim": dataset.action_dim,
        "horizon": config.horizon,
        "stride": config.stride,
        "relative_xy": task.relative_xy,
        "data_fingerprint": data_fingerprint,
        # What inference needs to know about the objective, so planning never reads it.
        "step_conditioned": config.objective.lambda_sc > 0,
        "min_trained_step": 2 * config.objective.min_step,
        # How it was trained: resuming needs the same world size (one generator per rank).
        "world_size": world_size,
        "generator_device": generator_device,
    }


def checkpoint_payload(
    meta: dict[str, Any],
    config: RunConfig,
    networks: STPNetworks,
    optimizer: torch.optim.Optimizer,
    dataset: WindowDataset,
    generators: list[torch.Tensor],
) -> dict[str, Any]:
    """What `save_checkpoint` writes: enough to resume exactly and to plan.

    `generators` holds every rank's generator state; rank 0's is also `generator`, so a
    one-process checkpoint has no `generators`.
    """
    return {
        "meta": meta,
        "config": config_to_dict(config),
        "networks": networks.state_dict(),
        "optimizer": optimizer.state_dict(),
        "generator": generators[0],
        **({"generators": generators} if len(generators) > 1 else {}),
        "normalizer": dataset.normalizer.state_dict(),
        "return_scaler": dataset.return_scaler.state_dict(),
        "plan_coordinates": dataset.plan_coordinates.state_dict(),
    }


def saved_generator_state(payload: dict[str, Any], rank: int) -> torch.Tensor:
    """Rank `rank`'s generator state in a checkpoint from `checkpoint_payload`."""
    return (payload.get("generators") or [payload["generator"]])[rank]


def checkpoint_bytes(networks: STPNetworks) -> int:
    """About the size of one checkpoint of `networks`: their tensors (EMA copy included),
    AdamW's two moments per trainable parameter, and a margin for the file's own records
    (about 1 KB per tensor) and the rest."""
    weights = networks.state_dict()
    tensors = sum(t.numel() * t.element_size() + 1024 for t in weights.values())
    trained = [p for p in networks.parameters() if p.requires_grad]
    moments = sum(2 * p.numel() * p.element_size() for p in trained)
    return tensors + 3 * 1024 * len(trained) + moments + 2**16


def check_compatible(
    path: Path,
    payload: dict[str, Any],
    task: str,
    obs_dim: int,
    horizon: int,
    data_fingerprint: str,
) -> None:
    """Refuse a checkpoint trained for another task, other dimensions or other data.

    `path` is the checkpoint's file, named in the error so a library caller resuming
    many runs knows which one was refused.
    """
    meta = payload["meta"]
    if meta["task"] != task:
        raise CheckpointError(
            f"{path}: checkpoint is for task {meta['task']!r}, not {task!r}; "
            f"use a run directory of {task}"
        )
    if (meta["obs_dim"], meta["horizon"]) != (obs_dim, horizon):
        raise CheckpointError(
            f"{path}: checkpoint has obs_dim={meta['obs_dim']} H={meta['horizon']}, "
            "but this data gives "
            f"obs_dim={obs_dim} H={horizon}; start a new run directory"
        )
    trained_on = meta["data_fingerprint"]
    if trained_on != data_fingerprint:
        raise CheckpointError(
            f"{path}: checkpoint was trained on other data (fingerprint {trained_on}, this data "
            f"{data_fingerprint}): the dataset changed since the run started; resume with "
            "its original data or start a new run directory"
        )


def _python_objects(path: Path) -> list[str]:
    """The classes and functions a torch file would build that `weights_only` refuses."""
    try:
        return sorted(torch.serialization.get_unsafe_globals_in_checkpoint(path))
    except Exception:  # not a readable torch file at all
        return []
