"""Atomic checkpoints: a killed run never leaves a half-written file behind."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from stp.atomic import atomic_write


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
    """Read a checkpoint onto the CPU, whatever device wrote it; callers move what they use."""
    if not path.is_file():
        raise CheckpointError(f"{path}: no checkpoint here; train first with `stp train TASK`")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as error:  # unpickling, truncation, foreign formats
        raise CheckpointError(f"{path}: not a readable stp checkpoint ({error})") from None
    if not isinstance(payload, dict) or "meta" not in payload:
        raise CheckpointError(f"{path}: not an stp checkpoint (no 'meta' entry)")
    return _upgrade(payload)


def _upgrade(payload: dict[str, Any]) -> dict[str, Any]:
    """Checkpoints of stp 0.1 before the shortcut model was renamed load as today's."""
    renames = {"ema_planner.": "ema_shortcut_model.", "planner.": "shortcut_model."}
    networks = {}
    for key, value in payload["networks"].items():
        old = next((o for o in renames if key.startswith(o)), None)
        networks[renames[old] + key[len(old) :] if old else key] = value
    payload["networks"] = networks
    objective = payload["config"]["objective"]
    payload["meta"].setdefault("step_conditioned", objective["lambda_sc"] > 0)
    payload["meta"].setdefault("min_trained_step", 2 * objective["min_step"])
    # Checkpoints from before data-parallel training and --device: one process, on the CPU.
    payload["meta"].setdefault("world_size", 1)
    payload["meta"].setdefault("generator_device", "cpu")
    return payload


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
    # Checkpoints written before fingerprints existed carry none and are let through.
    trained_on = meta.get("data_fingerprint")
    if trained_on is not None and trained_on != data_fingerprint:
        raise CheckpointError(
            f"{path}: checkpoint was trained on other data (fingerprint {trained_on}, this data "
            f"{data_fingerprint}): the dataset changed since the run started; resume with "
            "its original data or start a new run directory"
        )
