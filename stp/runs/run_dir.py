"""A run directory: where its config, checkpoints, logs and evaluations are, and how a
run is read back for planning."""

from __future__ import annotations

import contextlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from stp.data.windows import Normalizer, PlanCoordinates
from stp.device import resolve_device
from stp.models.action_value import ActionValue
from stp.models.networks import STPNetworks
from stp.models.state_value import StateValue
from stp.runs.checkpoint import CheckpointError, load_checkpoint
from stp.runs.config import (
    RESOLVED_FIELDS,
    RunConfig,
    TrainConfig,
    ValueKind,
    config_from_dict,
    config_to_dict,
    run_task,
)
from stp.runs.value_file import load_value, train_hint
from stp.tasks import TaskSpec


@dataclass(frozen=True)
class RunPaths:
    root: Path

    @property
    def config(self) -> Path:
        return self.root / "config.json"

    @property
    def last(self) -> Path:
        return self.root / "checkpoints" / "last.pt"

    def periodic(self, step: int) -> Path:
        return self.root / "checkpoints" / f"step_{step:08d}.pt"

    @property
    def log_csv(self) -> Path:
        return self.root / "log.csv"

    @property
    def tensorboard(self) -> Path:
        return self.root / "tensorboard"

    def evaluation(self, label: str, step: int, episodes: int, seed: int) -> Path:
        """An evaluation's JSON: planner label, the checkpoint's training step, episodes
        and first seed are in the name, so a different evaluation (a run trained further
        included) never overwrites it; the picture is the same name in .png."""
        return self.root / "eval" / f"{label}-step{step}-n{episodes}-seed{seed}.json"

    def periodic_checkpoints(self) -> list[Path]:
        """The run's step_*.pt files, newest first."""
        return sorted(self.last.parent.glob("step_*.pt"), reverse=True)

    def prune_periodic(self, keep: int | None) -> None:
        """Delete all but the newest `keep` step_*.pt files (None keeps them all)."""
        if keep is None:
            return
        for path in self.periodic_checkpoints()[keep:]:
            path.unlink(missing_ok=True)

    def checkpoints(self) -> list[Path]:
        """The run's checkpoint files, last.pt first, then step_*.pt newest first."""
        return ([self.last] if self.last.exists() else []) + self.periodic_checkpoints()


def trained_step(run_dir: Path) -> int:
    """The training step of the run's last checkpoint (what an evaluation plays)."""
    return int(load_checkpoint(RunPaths(run_dir).last)["meta"]["step"])


def read_config(run_dir: Path) -> RunConfig:
    """The run's saved config: config.json, or where it is lost the checkpoint's copy."""
    paths = RunPaths(Path(run_dir))
    if not paths.config.is_file():
        if paths.last.is_file():  # config.json lost: every checkpoint keeps a copy
            return _saved(config_from_dict(load_checkpoint(paths.last)["config"]), paths.last)
        if not paths.root.is_dir():
            raise FileNotFoundError(f"{paths.root}: no such run directory")
        raise FileNotFoundError(
            f"{paths.root}: not a run directory (no config.json or checkpoints/last.pt); "
            "pass the folder that `stp train` wrote"
        )
    fix = "fix it, or delete it to use the copy kept in checkpoints/last.pt"
    try:
        return _saved(config_from_dict(json.loads(paths.config.read_text())), paths.config)
    except json.JSONDecodeError as error:
        raise CheckpointError(
            f"{paths.config}: not valid JSON ({error.msg} at line {error.lineno}); {fix}"
        ) from None
    except (TypeError, KeyError, ValueError, AttributeError) as error:
        raise CheckpointError(
            f"{paths.config}: not an stp training config ({error}); {fix}"
        ) from None


def _saved(config: TrainConfig, source: Path) -> RunConfig:
    if not isinstance(config, RunConfig):
        missing = [name for name in RESOLVED_FIELDS if getattr(config, name) is None]
        raise CheckpointError(
            f"{source}: a run's config names every setting, this one leaves "
            f"{', '.join(missing)} unset; restore the run's config.json"
        )
    return config


# Settings that say where a run lives and how often it writes, not what it learns: two
# configs that differ only in these describe the same run.
BOOKKEEPING = ("run_dir", "checkpoint_every", "keep_checkpoints", "log_every")


def changed_keys(saved: dict, wanted: dict, ignored: tuple[str, ...]) -> list[str]:
    """The top-level config keys (sections) on which two config dicts disagree."""
    return sorted(k for k in wanted if k not in ignored and saved.get(k) != wanted[k])


@dataclass
class TrainedRun:
    """Everything the planner needs from a finished (or interrupted) training run."""

    task: TaskSpec
    networks: STPNetworks
    normalizer: Normalizer
    horizon: int
    stride: int
    step: int
    step_conditioned: bool  # trained with lambda_SC > 0: sampling passes d to the model
    min_trained_step: float  # smallest d > 0 it was trained on; smaller steps run as d = 0
    # The space its shortcut model samples plans in (default: the normalised states).
    plan_coordinates: PlanCoordinates = field(default_factory=PlanCoordinates)
    # V(s) or IQL's Q(s, a), when `stp train-value` has trained one and it was asked for
    # (training/value.py).
    state_value: StateValue | None = None
    action_value: ActionValue | None = None
    # The loaded value's settings and trained steps (value_file.value_settings).
    value_settings: dict[str, Any] | None = None


def load_run(
    run_dir: Path, device: str | torch.device = "cpu", value: ValueKind | None = None
) -> TrainedRun:
    """Rebuild the networks of `run_dir` from its last checkpoint, in eval mode on `device`
    (any device: the checkpoint is read onto the CPU first, whichever device trained it);
    with `value` ("state" or "action"), also the value of that kind that `stp train-value`
    trained for it (refused if there is none)."""
    paths = RunPaths(Path(run_dir))
    config = read_config(paths.root)
    payload = load_checkpoint(paths.last)
    check_config_matches(paths, config, payload)
    meta = payload["meta"]
    task = run_task(config)
    networks = STPNetworks(
        meta["obs_dim"],
        meta["action_dim"],
        meta["horizon"],
        config.model,
        relative_xy=meta["relative_xy"],
    )
    load_weights(networks, payload["networks"], paths)
    networks.to(resolve_device(device)).eval()
    trained, settings = None, None
    if value is not None:
        loaded = load_value(paths.root, meta["data_fingerprint"], value)
        if loaded is None:
            raise CheckpointError(
                f"{paths.root} has no {value} value to rank plans with; train one with "
                f"`{train_hint(paths.root, value)}`, or rank with the critic (--ranking critic)"
            )
        trained, settings = loaded
        trained.to(resolve_device(device))
    return TrainedRun(
        task=task,
        networks=networks,
        normalizer=Normalizer.from_state_dict(payload["normalizer"]),
        horizon=meta["horizon"],
        stride=meta["stride"],
        step=meta["step"],
        step_conditioned=meta["step_conditioned"],
        min_trained_step=meta["min_trained_step"],
        plan_coordinates=PlanCoordinates.from_state_dict(payload.get("plan_coordinates")),
        state_value=trained if isinstance(trained, StateValue) else None,
        action_value=trained if isinstance(trained, ActionValue) else None,
        value_settings=settings,
    )


def load_weights(networks: STPNetworks, weights: dict, paths: RunPaths) -> None:
    """Load a checkpoint's weights; a config.json whose sizes disagree is one clear error."""
    try:
        networks.load_state_dict(weights)
    except RuntimeError as error:
        first = str(error).splitlines()[1].strip() if "\n" in str(error) else str(error)
        raise CheckpointError(
            f"{paths.last}: its weights do not fit the network sizes in {paths.config} "
            f"({first}); restore the run's config.json (or delete it to use the copy in "
            "the checkpoint)"
        ) from None


def check_config_matches(paths: RunPaths, config: RunConfig, payload: dict) -> None:
    """config.json must describe the run its checkpoint holds (its end may have moved)."""
    saved = payload.get("config")
    if saved is None:
        return
    # Keys missing from the checkpoint's copy get their defaults; keys this version does
    # not know are compared as they are.
    with contextlib.suppress(TypeError, KeyError):
        saved = config_to_dict(config_from_dict(saved))
    wanted = config_to_dict(config)
    changed = changed_keys(saved, wanted, ignored=("steps", *BOOKKEEPING))
    if changed:
        raise CheckpointError(
            f"{paths.config} disagrees with {paths.last} on {', '.join(changed)}; restore "
            "the run's config.json (or delete it to use the checkpoint's copy)"
        )
