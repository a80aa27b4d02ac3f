"""RUN_DIR/state_value.pt, the run's V(s) trained by `stp train-value`: where it is, how it
is read back and checked. Written by training/state_value.py."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from stp.models.state_value import StateValue
from stp.runs.checkpoint import CheckpointError

FILE_NAME = "state_value.pt"


def state_value_path(run_dir: Path) -> Path:
    return Path(run_dir) / FILE_NAME


def read_state_value(path: Path) -> dict[str, Any]:
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # truncated, foreign or unreadable
        reason = (str(error).splitlines() or [type(error).__name__])[0]
        raise CheckpointError(
            f"{path}: not a readable state value ({reason}); delete it and run "
            f"`stp train-value {path.parent}` again"
        ) from None
    if not isinstance(payload, dict) or "value" not in payload or "config" not in payload:
        raise CheckpointError(
            f"{path}: not an stp state value; delete it and run `stp train-value {path.parent}`"
        )
    return payload


def state_value_settings(saved: dict[str, Any]) -> dict[str, Any]:
    """What identifies a trained V: its settings and the steps it took (how often it was
    written does not change it). Evaluations it ranked record this, so a V trained again
    under other settings is never mistaken for the one that made a score."""
    settings = {k: v for k, v in saved["config"].items() if k != "checkpoint_every"}
    return {**settings, "trained_steps": saved["step"]}


def load_state_value(
    run_dir: Path, data_fingerprint: str
) -> tuple[StateValue, dict[str, Any]] | None:
    """RUN_DIR's trained V(s) in eval mode and its `state_value_settings`, None if it has
    none; refused if unfinished or trained on other data than the run's last checkpoint."""
    path = state_value_path(run_dir)
    if not path.exists():
        return None
    saved = read_state_value(path)
    if saved["step"] < saved["config"]["steps"]:
        raise CheckpointError(
            f"{path} stopped at step {saved['step']} of {saved['config']['steps']}; run "
            f"`stp train-value {run_dir}` again to finish it"
        )
    if saved["run_data_fingerprint"] != data_fingerprint:
        raise CheckpointError(
            f"{path} was trained for another version of this run's data; run "
            f"`stp train-value {run_dir}` again after deleting it"
        )
    config = saved["config"]
    value = StateValue(saved["obs_dim"], config["hidden"], config["layers"])
    value.load_state_dict(saved["value"])
    return value.eval(), state_value_settings(saved)
