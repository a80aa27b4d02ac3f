"""The single training stage, top to bottom: planner, critic and inverse dynamics at once.

Each step draws one batch of windows and inverse-dynamics tuples and takes one AdamW
step on L_STP + L_critic + L_ID (the three networks share no parameters, so this is
three independent regressions in one loop). All randomness flows from one
`torch.Generator` saved in every checkpoint, so a resumed run replays the same batches.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from pathlib import Path

import torch
from torch.nn import functional as F
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from stp.data.sources import load_task_episodes
from stp.data.windows import Normalizer, ReturnScaler, WindowDataset
from stp.models.networks import STPNetworks
from stp.objectives.shortcut import shortcut_loss, shortcut_targets
from stp.tasks import get_task
from stp.training.checkpoint import check_compatible, load_checkpoint, save_checkpoint
from stp.training.config import TrainConfig, config_to_dict, model_preset
from stp.training.run_dir import RunPaths, read_config, write_config


class TrainingDiverged(ValueError):
    """The loss became NaN or inf; the last good checkpoint is kept."""


def default_run_dir(config: TrainConfig) -> Path:
    return Path("runs") / f"{config.task}-{config.preset}-seed{config.seed}"


def resolve_config(config: TrainConfig) -> TrainConfig:
    """Fill the task-dependent defaults so the saved config says exactly what ran."""
    task = get_task(config.task)
    return dataclasses.replace(
        config,
        steps=config.steps if config.steps is not None else task.train_steps,
        horizon=task.horizon if config.horizon is None else config.horizon,
        stride=task.stride if config.stride is None else config.stride,
        discount=config.discount if config.discount is not None else task.discount,
        model=config.model or model_preset(config.preset, task.domain),
        run_dir=config.run_dir or default_run_dir(config),
    )


def train(
    config: TrainConfig | None = None,
    resume: Path | None = None,
    progress: bool = True,
    steps: int | None = None,
) -> Path:
    """Train all three networks; returns the run directory.

    `resume` continues the run in that directory with its saved config (`config` is
    then ignored); `steps` then moves its end, e.g. to train a finished run further.
    """
    if resume is not None:
        config = dataclasses.replace(read_config(resume), run_dir=Path(resume))
        if steps is not None:
            config = dataclasses.replace(config, steps=steps)
    if config is None:
        raise ValueError("train() needs a config, or resume= a run directory")
    config = resolve_config(config)
    task = get_task(config.task)
    paths = RunPaths(Path(config.run_dir))  # type: ignore[arg-type]
    if resume is None and paths.last.exists():
        raise FileExistsError(
            f"{paths.root} already holds a run; continue it with "
            f"`stp train --resume {paths.root}` or choose another --run-dir"
        )
    assert config.horizon and config.stride and config.model and config.discount is not None

    # A resumed run keeps its checkpoint's statistics rather than refitting them.
    payload = load_checkpoint(paths.last) if resume is not None and paths.last.exists() else None
    if payload is not None and payload["meta"]["step"] > config.steps:
        raise ValueError(
            f"{paths.root} is already at step {payload['meta']['step']}; "
            "--steps must be at least that"
        )

    # Data: windows, critic targets and inverse-dynamics tuples.
    episodes = load_task_episodes(
        task,
        source=config.data.source,
        path=config.data.path,
        data_dir=config.data.data_dir,
        num_steps=config.data.num_steps,
        seed=config.data.seed,
        generate_if_missing=True,
        progress=progress,
    )
    data_fingerprint = episodes.fingerprint()
    if payload is not None:
        check_compatible(
            paths.last, payload, task.name, episodes.obs_dim, config.horizon, data_fingerprint
        )
    dataset = WindowDataset(
        episodes,
        config.horizon,
        config.stride,
        config.discount,
        task.absorbing_end,
        normalizer=Normalizer.from_state_dict(payload["normalizer"]) if payload else None,
        return_scaler=ReturnScaler.from_state_dict(payload["return_scaler"]) if payload else None,
        terminal_penalty=task.terminal_penalty,
    )

    # Networks, optimiser, randomness.
    torch.manual_seed(config.seed)
    networks = STPNetworks(
        episodes.obs_dim,
        episodes.action_dim,
        config.horizon,
        config.model,
        ema_decay=config.ema_decay,
        relative_xy=task.relative_xy,
    )
    optimizer = torch.optim.AdamW(
        [{"params": p, "name": n} for n, p in networks.trainable_groups().items()],
        lr=config.lr,
        weight_decay=config.weight_decay,
    )
    generator = torch.Generator().manual_seed(config.seed)
    start_step = 0
    if payload is not None:
        networks.load_state_dict(payload["networks"])
        optimizer.load_state_dict(payload["optimizer"])
        generator.set_state(payload["generator"])
        start_step = payload["meta"]["step"]
    write_config(paths, config)
    paths.statistics.write_text(
        json.dumps(
            {
                "normalizer": dataset.normalizer.state_dict(),
                "return_scaler": dataset.return_scaler.state_dict(),
            },
            indent=2,
        )
        + "\n"
    )
    meta = {
        "task": task.name,
        "obs_dim": episodes.obs_dim,
        "action_dim": episodes.action_dim,
        "horizon": config.horizon,
        "stride": config.stride,
        "relative_xy": task.relative_xy,
        "data_fingerprint": data_fingerprint,
    }

    def checkpoint(step: int) -> dict:
        return {
            "meta": {**meta, "step": step},
            "config": config_to_dict(config),
            "networks": networks.state_dict(),
            "optimizer": optimizer.state_dict(),
            "generator": generator.get_state(),
            "normalizer": dataset.normalizer.state_dict(),
            "return_scaler": dataset.return_scaler.state_dict(),
        }

    objective = config.objective
    target_planner = networks.sampling_planner if objective.ema_targets else networks.planner
    writer = SummaryWriter(str(paths.tensorboard), purge_step=start_step or None)
    new_log = start_step == 0 or not paths.log_csv.exists()
    if not new_log:
        # Rows logged after the checkpoint we resume from will be logged again.
        rows = paths.log_csv.read_text().splitlines(keepends=True)
        kept = rows[:1] + [r for r in rows[1:] if int(r.split(",")[0]) <= start_step]
        paths.log_csv.write_text("".join(kept))
    with open(paths.log_csv, "w" if new_log else "a", newline="") as log_file:
        log = csv.writer(log_file)
        if new_log:
            log.writerow(["step", "loss_fm", "loss_sc", "loss_critic", "loss_id", "steps_per_s"])
        bar = tqdm(
            range(start_step, config.steps),
            initial=start_step,
            total=config.steps,
            desc=f"train {task.name}",
            disable=not progress,
        )
        tick = time.perf_counter()
        for step in bar:
            batch = dataset.sample(config.batch_size, generator)
            state = batch.plans[:, 0]  # (B, obs_dim) the condition s_k

            # Shortcut planner: flow matching + self-consistency (objectives/shortcut.py).
            targets = shortcut_targets(batch.plans, state, target_planner, objective, generator)
            prediction = networks.planner(targets.x_t, targets.t, targets.d, state)
            loss_planner, terms = shortcut_loss(prediction, targets, objective.lambda_sc)
            # Critic: plan -> scaled discounted return. Inverse dynamics: (s_k, s_k+M) -> a_k.
            loss_critic = F.mse_loss(networks.critic(batch.plans), batch.returns)
            loss_id = F.mse_loss(
                networks.inverse_dynamics(batch.id_states, batch.id_next_states),
                batch.id_actions,
            )
            loss = loss_planner + loss_critic + loss_id
            if not math.isfinite(loss.item()):
                raise TrainingDiverged(
                    f"loss became {loss.item()} at step {step}; the last good checkpoint "
                    f"is {paths.last} - lower --lr or check the data for outliers"
                )

            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            for group in optimizer.param_groups:
                torch.nn.utils.clip_grad_norm_(group["params"], config.grad_clip)
            optimizer.step()
            networks.update_ema()

            done = step + 1
            if done % config.log_every == 0 or done == config.steps:
                rate = config.log_every / max(time.perf_counter() - tick, 1e-9)
                tick = time.perf_counter()
                row = {**terms, "loss_critic": loss_critic.item(), "loss_id": loss_id.item()}
                log.writerow(
                    [
                        done,
                        *(
                            f"{row[k]:.6g}"
                            for k in ("loss_fm", "loss_sc", "loss_critic", "loss_id")
                        ),
                        f"{rate:.2f}",
                    ]
                )
                log_file.flush()
                for key, value in row.items():
                    writer.add_scalar(f"train/{key}", value, done)
                bar.set_postfix(
                    fm=f"{row['loss_fm']:.3f}",
                    sc=f"{row['loss_sc']:.3f}",
                    v=f"{row['loss_critic']:.3f}",
                    id=f"{row['loss_id']:.3f}",
                    sps=f"{rate:.1f}",
                )
            if done % config.checkpoint_every == 0 or done == config.steps:
                snapshot = checkpoint(done)
                save_checkpoint(paths.last, snapshot)
                if done % config.checkpoint_every == 0:
                    save_checkpoint(paths.periodic(done), snapshot)
    writer.close()
    return paths.root
