"""Typed training configuration; saved in the run directory and read back on resume."""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import tyro

from stp.data.minari_tasks import task_named
from stp.data.sources import recorded_environment
from stp.models.config import PRESETS, ModelConfig, Preset, model_preset
from stp.objectives.config import ShortcutObjectiveConfig
from stp.tasks import TaskSpec, TimeoutTail

# Which value `stp train-value` adds to a run, as RUN_DIR/<kind>_value.pt.
ValueKind = Literal["state", "action"]


@dataclass
class DataConfig:
    source: Literal["generated", "d4rl", "minari"] = "generated"  # where the episodes come from
    path: Path | None = None  # explicit dataset file (D4RL layout); overrides `source`
    # A local Minari dataset to read, e.g. D4RL/kitchen/mixed-v2 (default with
    # `source` minari: the task's); overrides `source`.
    minari_id: str | None = None
    # Where generated data live (default $STP_DATA_DIR or ~/.cache/stp).
    data_dir: Path | None = None
    # Transitions to generate (default: D4RL's size for the task).
    num_transitions: int | None = None
    seed: int = 0  # data-generation seed
    # Mazes: "goal" cuts paths that end at the evaluation goal and plans that rest there
    # (data/maze_paths.py; AntMaze: plans and critic learn only from the episodes that
    # reach it, up to the arrival, the inverse dynamics from all); "arrivals" keeps the
    # file's episodes (Maze2D: with gamma 0.99 on the 0/1 reward as the critic target).
    maze_paths: Literal["goal", "arrivals"] = "goal"


@dataclass
class TrainConfig:
    # task name from `stp tasks`, or minari:<dataset-id> for a local Minari dataset
    task: tyro.conf.Positional[str] = "maze2d-umaze"
    preset: Preset = "cpu"  # network sizes, see PRESETS
    width: int | None = None  # the shortcut model's DiT width; default: the task's, else preset's
    depth: int | None = None  # its DiT blocks; default: the preset's
    steps: int | None = None  # gradient steps; default: the task's train_steps
    batch_size: int = 64  # windows per step and process (torchrun: world size x this in all)
    lr: float = 3e-4  # AdamW learning rate for all three networks
    # inverse-dynamics tuples per step; default: the task's (AntMaze 256), else batch_size
    id_batch_size: int | None = None
    id_lr: float | None = None  # inverse dynamics' learning rate; default: the task's, else lr
    weight_decay: float = 0.0  # AdamW weight decay
    grad_clip: float = 1.0  # global gradient-norm clip per network
    ema_decay: float = 0.995  # EMA of the planner, used for sampling and bootstrap targets
    horizon: int | None = None  # H; default: the task's
    stride: int | None = None  # M; default: the task's
    discount: float | None = None  # critic gamma; default: the task's
    reward_shift: float | None = None  # added to rewards in the critic target; default: task's
    # Critic target past an episode that timed out (no terminal): "none" stops the return
    # there (the paper's); "mean" continues it at the episode's mean reward, r / (1 - gamma),
    # so a late window is not worth less for being late (tasks without an absorbing end).
    # Default: the task's (locomotion "mean", else "none").
    timeout_tail: TimeoutTail | None = None
    seed: int = 0  # training seed (network init and batch sampling)
    log_every: int = 100  # steps between log rows (CSV and TensorBoard)
    checkpoint_every: int = 1000  # steps between checkpoints (last.pt is always kept)
    # step_*.pt files kept besides last.pt, newest first (None: all). They are what a
    # resume falls back on when last.pt is unreadable, and a run's earlier steps to play.
    keep_checkpoints: int | None = None
    run_dir: Path | None = None  # default: runs/<task>-<preset>[-w<width>][-d<depth>]-seed<seed>
    objective: ShortcutObjectiveConfig = field(default_factory=ShortcutObjectiveConfig)
    data: DataConfig = field(default_factory=DataConfig)
    # Network sizes; filled from `preset` by the trainer and saved with the run.
    model: tyro.conf.Suppress[ModelConfig | None] = None
    # AntMaze: the environment the data were recorded in, and so the one the run is
    # evaluated in ("gymnasium-robotics" for Minari's datasets, else "d4rl"); filled by
    # the trainer and saved with the run.
    environment: tyro.conf.Suppress[str | None] = None

    def __post_init__(self) -> None:
        checks = {
            "--steps >= 1": self.steps is None or self.steps >= 1,
            "--batch-size >= 2": self.batch_size >= 2,
            "--lr finite and > 0": 0 < self.lr < math.inf,
            "--id-batch-size >= 1": self.id_batch_size is None or self.id_batch_size >= 1,
            "--id-lr finite and > 0": self.id_lr is None or 0 < self.id_lr < math.inf,
            "--weight-decay finite and >= 0": 0 <= self.weight_decay < math.inf,
            "--grad-clip finite and > 0": 0 < self.grad_clip < math.inf,
            "--ema-decay in (0, 1)": 0 < self.ema_decay < 1,
            "--width a positive multiple of the preset's attention heads": self.width is None
            or (self.width > 0 and self.width % PRESETS[self.preset].heads == 0),
            "--depth >= 1": self.depth is None or self.depth >= 1,
            "--seed in [0, 2^32)": 0 <= self.seed < 2**32,
            "--data.seed in [0, 2^32)": 0 <= self.data.seed < 2**32,
            "--data.num-transitions >= 1": self.data.num_transitions is None
            or self.data.num_transitions >= 1,
            "--reward-shift finite": self.reward_shift is None or math.isfinite(self.reward_shift),
            "--log-every >= 1": self.log_every >= 1,
            "--checkpoint-every >= 1": self.checkpoint_every >= 1,
            "--keep-checkpoints >= 0": self.keep_checkpoints is None or self.keep_checkpoints >= 0,
            "--horizon >= 2": self.horizon is None or self.horizon >= 2,
            "--stride >= 1": self.stride is None or self.stride >= 1,
            "--discount in [0, 1]": self.discount is None or 0.0 <= self.discount <= 1.0,
            "--objective.bootstrap-fraction in [0, 1)": 0 <= self.objective.bootstrap_fraction < 1,
            "--objective.min-step in (0, 0.5)": 0 < self.objective.min_step < 0.5,
            "--objective.target-clip finite and > 0": 0 < self.objective.target_clip < math.inf,
            "--objective.lambda-sc finite and >= 0": 0 <= self.objective.lambda_sc < math.inf,
            "--objective.position-weight finite and > 0": self.objective.position_weight is None
            or 0 < self.objective.position_weight < math.inf,
            "--objective.return-weight finite and >= 0": 0
            <= self.objective.return_weight
            < math.inf,
        }
        for what, ok in checks.items():
            if not ok:
                raise ValueError(f"invalid option: need {what}")


def config_to_dict(config: TrainConfig) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(config), default=str))


def config_from_dict(raw: dict) -> TrainConfig:
    raw = dict(raw)
    raw.setdefault("timeout_tail", "none")  # runs saved without the key had no tail
    objective = ShortcutObjectiveConfig(**raw.pop("objective"))
    data = dict(raw.pop("data"))
    for key in ("path", "data_dir"):
        data[key] = Path(data[key]) if data[key] is not None else None
    model = raw.pop("model")
    run_dir = raw.pop("run_dir")
    fields = dict(
        **raw,
        objective=objective,
        data=DataConfig(**data),
        model=ModelConfig(**model) if model is not None else None,
        run_dir=Path(run_dir) if run_dir is not None else None,
    )
    resolved = [f.name for f in dataclasses.fields(RunConfig) if f.name in RESOLVED_FIELDS]
    if all(fields[name] is not None for name in resolved):
        return RunConfig(**fields)  # what a run saves
    return TrainConfig(**fields)


# What resolve_config fills in; a RunConfig has none of them None.
RESOLVED_FIELDS = (
    "steps", "horizon", "stride", "discount", "reward_shift", "timeout_tail", "run_dir", "model",
)  # fmt: skip


@dataclass(kw_only=True)
class RunConfig(TrainConfig):
    """A TrainConfig with every task-dependent default filled in (`resolve_config`): what a
    run saves in config.json and all that training and loading read."""

    steps: int
    horizon: int
    stride: int
    discount: float
    reward_shift: float
    timeout_tail: TimeoutTail
    run_dir: Path
    model: tyro.conf.Suppress[ModelConfig]


def resolve_config(config: TrainConfig) -> RunConfig:
    """Fill every task-dependent default, so the saved config says exactly what ran.

    The only place these defaults are resolved; everything downstream reads the result.
    """
    task = task_named(config.task)
    weight = config.objective.position_weight
    if weight is not None and weight != 1.0 and not task.relative_xy:
        raise ValueError(
            f"--objective.position-weight weighs a maze state's x, y; {task.name} has no "
            "position dims (leave it at 1)"
        )
    if config.timeout_tail not in (None, "none") and task.absorbing_end:
        raise ValueError(
            f"--timeout-tail {config.timeout_tail}: {task.name}'s critic already treats an "
            "episode's end as absorbing; leave it at none"
        )
    if weight is None:
        weight = task.position_weight if config.preset == "cpu" else 1.0
    width = config.width
    if width is None and config.preset == "cpu":
        width = task.width
    sized = dataclasses.replace(config, width=width)
    discount, reward_shift = task.discount, task.reward_shift
    if task.domain == "maze2d" and config.data.maze_paths == "arrivals":
        discount, reward_shift = 0.99, 0.0  # the sparse-reward target of those episodes
    data = config.data
    if task.domain == "minari" and data.path is None and data.minari_id is None:
        data = dataclasses.replace(data, source="minari")  # the task is its dataset
    environment = recorded_environment(task, data.source, data.path, data.minari_id)
    given = {f.name: getattr(config, f.name) for f in dataclasses.fields(TrainConfig)}
    return RunConfig(
        **{
            **given,
            "environment": environment,
            "data": data,
            "steps": config.steps if config.steps is not None else task.train_steps,
            "horizon": task.horizon if config.horizon is None else config.horizon,
            "stride": task.stride if config.stride is None else config.stride,
            "discount": config.discount if config.discount is not None else discount,
            "reward_shift": reward_shift if config.reward_shift is None else config.reward_shift,
            "width": width,
            "model": config.model or model_preset(config.preset, task.domain, width, config.depth),
            "run_dir": config.run_dir or Path("runs") / default_run_name(sized),
            "objective": dataclasses.replace(config.objective, position_weight=weight),
            "id_batch_size": config.id_batch_size or task.id_batch_size,
            "id_lr": config.id_lr or task.id_lr,
            "timeout_tail": config.timeout_tail or task.timeout_tail,
        }
    )


def default_run_name(config: TrainConfig) -> str:
    """<task>-<preset>[-w<width>][-d<depth>]-seed<seed>: sizes that differ, differ by name."""
    sizes = f"-w{config.width}" if config.width is not None else ""
    sizes += f"-d{config.depth}" if config.depth is not None else ""
    return f"{config.task}-{config.preset}{sizes}-seed{config.seed}"


def run_task(config: TrainConfig) -> TaskSpec:
    """The task as a (resolved) run uses it: AntMaze in the environment its data come from."""
    task = task_named(config.task)
    if task.domain == "antmaze":
        task = dataclasses.replace(task, environment=config.environment)
    return task
