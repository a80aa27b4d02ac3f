"""The run directory: config, statistics, checkpoints, logs and evaluation results."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from stp.data.windows import Normalizer, ReturnScaler
from stp.models.networks import STPNetworks
from stp.tasks import TaskSpec, get_task
from stp.training.checkpoint import load_checkpoint
from stp.training.config import TrainConfig, config_from_dict, config_to_dict


@dataclass(frozen=True)
class RunPaths:
    root: Path

    @property
    def config(self) -> Path:
        return self.root / "config.json"

    @property
    def statistics(self) -> Path:
        return self.root / "statistics.json"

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


def write_config(paths: RunPaths, config: TrainConfig) -> None:
    paths.root.mkdir(parents=True, exist_ok=True)
    paths.config.write_text(json.dumps(config_to_dict(config), indent=2) + "\n")


def read_config(run_dir: Path) -> TrainConfig:
    paths = RunPaths(Path(run_dir))
    if not paths.config.is_file():
        raise FileNotFoundError(f"{paths.config}: not a run directory (no config.json)")
    return config_from_dict(json.loads(paths.config.read_text()))


@dataclass
class TrainedRun:
    """Everything the planner needs from a finished (or interrupted) training run."""

    task: TaskSpec
    config: TrainConfig
    networks: STPNetworks
    normalizer: Normalizer
    return_scaler: ReturnScaler
    horizon: int
    stride: int
    step: int


def load_run(run_dir: Path) -> TrainedRun:
    """Rebuild the networks of `run_dir` from its last checkpoint, in eval mode."""
    paths = RunPaths(Path(run_dir))
    config = read_config(paths.root)
    payload = load_checkpoint(paths.last)
    meta = payload["meta"]
    task = get_task(meta["task"])
    networks = STPNetworks(
        meta["obs_dim"],
        meta["action_dim"],
        meta["horizon"],
        config.model,  # type: ignore[arg-type]  # filled in by the trainer
        relative_xy=meta["relative_xy"],
    )
    networks.load_state_dict(payload["networks"])
    networks.eval()
    return TrainedRun(
        task=task,
        config=config,
        networks=networks,
        normalizer=Normalizer.from_state_dict(payload["normalizer"]),
        return_scaler=ReturnScaler.from_state_dict(payload["return_scaler"]),
        horizon=meta["horizon"],
        stride=meta["stride"],
        step=meta["step"],
    )
