"""RUN_DIR/state_value.pt and RUN_DIR/action_value.pt, the run's values trained by `stp
train-value` (V(s), or IQL's Q(s, a) with `--kind action`): where they are, how they are
read back and checked. Written by training/value.py."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch import nn

from stp.models.action_value import ActionValue
from stp.models.state_value import StateValue
from stp.runs.checkpoint import CheckpointError
from stp.runs.config import ValueKind


def value_path(run_dir: Path, kind: ValueKind = "state") -> Path:
    return Path(run_dir) / f"{kind}_value.pt"


def train_hint(run_dir: Path, kind: ValueKind) -> str:
    """The command that trains (or resumes) this value."""
    return f"stp train-value {run_dir}" + (" --kind action" if kind == "action" else "")


def read_value(path: Path) -> dict[str, Any]:
    kind: ValueKind = "action" if path.name.startswith("action") else "state"
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # truncated, foreign or unreadable
        reason = (str(error).splitlines() or [type(error).__name__])[0]
        raise CheckpointError(
            f"{path}: not a readable {kind} value ({reason}); delete it and run "
            f"`{train_hint(path.parent, kind)}` again"
        ) from None
    if not isinstance(payload, dict) or "value" not in payload or "config" not in payload:
        raise CheckpointError(
            f"{path}: not an stp {kind} value; delete it and run `{train_hint(path.parent, kind)}`"
        )
    return payload


def value_settings(saved: dict[str, Any]) -> dict[str, Any]:
    """What identifies a trained value: its settings and the steps it took (how often it
    was written does not change it). Evaluations it ranked record this, so a value trained
    again under other settings is never mistaken for the one that made a score."""
    settings = {k: v for k, v in saved["config"].items() if k != "checkpoint_every"}
    return {**settings, "trained_steps": saved["step"]}


def build_value(
    kind: ValueKind, obs_dim: int, action_dim: int, config: dict[str, Any]
) -> nn.Module:
    """The untrained network of a value of this kind and settings."""
    if kind == "action":
        return ActionValue(obs_dim, action_dim, config["hidden"], config["layers"])
    return StateValue(obs_dim, config["hidden"], config["layers"])


def load_value(
    run_dir: Path, data_fingerprint: str, kind: ValueKind = "state"
) -> tuple[nn.Module, dict[str, Any]] | None:
    """RUN_DIR's trained value of `kind` in eval mode and its `value_settings`, None if it
    has none; refused if unfinished or trained on other data than the run's last checkpoint."""
    path = value_path(run_dir, kind)
    if not path.exists():
        return None
    saved = read_value(path)
    hint = train_hint(run_dir, kind)
    if saved["step"] < saved["config"]["steps"]:
        raise CheckpointError(
            f"{path} stopped at step {saved['step']} of {saved['config']['steps']}; run "
            f"`{hint}` again to finish it"
        )
    if saved["run_data_fingerprint"] != data_fingerprint:
        raise CheckpointError(
            f"{path} was trained for another version of this run's data; run `{hint}` again "
            "after deleting it"
        )
    value = build_value(kind, saved["obs_dim"], saved.get("action_dim", 0), saved["config"])
    value.load_state_dict(saved["value"])
    return value.eval(), value_settings(saved)
