"""The single training stage, top to bottom: shortcut model, critic and inverse dynamics at once.

`train` reads as the loop it runs: restore a checkpoint (when resuming), load the data,
build the networks and optimiser, then step, log and checkpoint. Each step draws one batch
of windows and inverse-dynamics tuples and takes one AdamW step on
L_STP + L_critic + L_ID (the networks share no parameters: three regressions in one loop).
All randomness flows from one `torch.Generator` saved in every checkpoint, so a resumed
run replays the same batches. Data are never generated here: `stp run` and
`stp data generate` do that as their own step.

Everything lives on the chosen device (windows, generator, networks, EMA copy), so a step
copies no data between host and device. Under torchrun each rank draws its own batches
from its own generator (seeded from the run seed and its rank, `rank_seed`), DDP averages
the gradients, and rank 0 alone writes the run directory; a checkpoint keeps every
rank's generator, so a run resumes exactly under the same world size.
"""

from __future__ import annotations

import math
import sys
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from stp.atomic import remove_stale_temporaries_in
from stp.data.checks import check_task_dimensions, check_windows
from stp.data.episodes import Episodes
from stp.data.sources import load_training_episodes
from stp.data.windows import (
    Normalizer,
    PlanCoordinates,
    ReturnScaler,
    WindowBatch,
    WindowDataset,
)
from stp.device import check_bf16
from stp.models.networks import STPNetworks
from stp.objectives.critic import critic_loss
from stp.objectives.inverse_dynamics import inverse_dynamics_loss
from stp.objectives.shortcut import plan_weights, shortcut_loss, shortcut_targets, state_weights
from stp.runs.checkpoint import (
    CheckpointError,
    check_compatible,
    checkpoint_bytes,
    checkpoint_payload,
    run_meta,
    save_checkpoint,
    saved_generator_state,
)
from stp.runs.config import (
    DataConfig,
    RunConfig,
    TrainConfig,
    resolve_config,
    run_task,
)
from stp.runs.run_dir import RunPaths, check_config_matches, load_weights
from stp.storage import check_writable
from stp.tasks import TaskSpec
from stp.training.distributed import Ranks, process_group, rank_seed
from stp.training.logs import SilentLog, TrainingLog
from stp.training.replicas import Replicas
from stp.training.resuming import resume_checkpoint, resume_config, write_config
from stp.training.run_lock import run_lock


class TrainingDiverged(ValueError):
    """The loss became NaN or inf; the last good checkpoint is kept."""


@dataclass
class TrainingState:
    """Everything a step changes, and so everything a checkpoint holds."""

    networks: STPNetworks
    optimizer: torch.optim.Optimizer
    generator: torch.Generator  # the one source of randomness: batches, noise, t and d
    step: int  # gradient steps taken
    replicas: Replicas  # the networks as a step calls them: DDP replicas, bf16 autocast
    ranks: Ranks  # this process's place in a data-parallel run (one rank without torchrun)
    state_weights: torch.Tensor | None = None  # shortcut loss weight per state dim (None: 1)
    plan_coordinates: PlanCoordinates = field(default_factory=PlanCoordinates)  # the flow's


def train(
    config: TrainConfig,
    resume: bool = False,
    progress: bool = True,
    device: str | torch.device = "cpu",
    bf16: bool = False,
) -> Path:
    """Train all three networks of `config`; returns the run directory.

    `resume` continues the run in `config.run_dir` from its last checkpoint (see
    `run_dir.resumes` and `resume_training`); without it the directory must be new.
    `device` (auto, cpu, cuda, cuda:N, mps) and `bf16` (autocast, CUDA only) say how it
    runs, not what it is: neither is saved in the config, and a run resumes on any device.
    Under torchrun this process is one rank of a data-parallel run.
    """
    config = config if isinstance(config, RunConfig) else resolve_config(config)
    task = run_task(config)
    paths = RunPaths(config.run_dir)
    with process_group(device) as ranks, ExitStack() as held:
        check_bf16(bf16, ranks.device)

        def open_run() -> dict[str, Any] | None:
            # Rank 0 holds the run directory's lock for the whole run and reads its checkpoint.
            held.enter_context(run_lock(paths.root))
            payload = restore(paths, config, ranks.world_size) if resume else None
            if payload is None and paths.checkpoints():
                raise FileExistsError(
                    f"{paths.root} already holds a run; continue it with "
                    f"`stp train --resume {paths.root}` or choose another --run-dir"
                )
            remove_stale_temporaries_in(paths.last.parent)
            return payload

        payload = ranks.from_rank0(open_run)
        return _train(config, task, paths, payload, progress, ranks, bf16)


def _train(
    config: RunConfig,
    task: TaskSpec,
    paths: RunPaths,
    payload: dict[str, Any] | None,
    progress: bool,
    ranks: Ranks,
    bf16: bool,
) -> Path:
    """`train`'s body, run while rank 0 holds the run directory's lock.

    `payload` is the checkpoint to resume from (None for a new run), read by rank 0; the
    checkpoint keeps the statistics the run was started with.
    """
    # 1. Data: windows, critic targets and inverse-dynamics tuples (every rank loads them).
    episodes, id_episodes = training_episodes(task, config.data)
    check_task_dimensions(task, episodes)
    check_windows(episodes, config.horizon, config.stride)
    fingerprint = episodes.fingerprint()
    if payload is not None:
        check_compatible(
            paths.last, payload, task.name, episodes.obs_dim, config.horizon, fingerprint
        )
    dataset = training_windows(
        task,
        config,
        episodes,
        normalizer=Normalizer.from_state_dict(payload["normalizer"]) if payload else None,
        return_scaler=ReturnScaler.from_state_dict(payload["return_scaler"]) if payload else None,
        id_episodes=id_episodes,
        plan_coordinates=PlanCoordinates.from_state_dict(payload.get("plan_coordinates"))
        if payload
        else None,
    ).to(ranks.device)

    # 2. Build: networks, optimiser and the generator, restored when resuming.
    state = build(config, task, dataset, payload, ranks, bf16)
    if ranks.writes:
        # Before minutes of steps: room for last.pt and the temporary file that replaces
        # it (a periodic checkpoint that finds the disk full later stops the run there,
        # with last.pt intact).
        check_writable(paths.last.parent, 2 * checkpoint_bytes(state.networks), "checkpoints")
        write_config(paths, config)
    meta = run_meta(task, config, dataset, fingerprint, ranks.world_size, ranks.device.type)

    # 3. Step, log, checkpoint.
    steps = config.steps
    with TrainingLog(paths, state.step) if ranks.writes else SilentLog() as log:
        bar = tqdm(
            range(state.step, steps),
            initial=state.step,
            total=steps,
            desc=f"train {task.name}",
            disable=not (progress and ranks.writes),
        )
        for step in bar:
            batch = dataset.sample(config.batch_size, state.generator, config.id_batch_size)
            losses = train_step(state, batch, config)
            if not math.isfinite(losses["loss"]):
                kept = (
                    f"the last good checkpoint is {paths.last}"
                    if paths.last.exists()
                    else "no checkpoint was written"
                )
                raise TrainingDiverged(
                    f"loss became {losses['loss']} at step {step}; {kept}. Start a new "
                    "--run-dir with a lower --lr or --grad-clip, or check the data for outliers"
                )
            done = state.step
            if done % config.log_every == 0 or done == steps:
                rate = log.write(done, losses)
                bar.set_postfix(
                    fm=f"{losses['loss_fm']:.3f}",
                    sc=f"{losses['loss_sc']:.3f}",
                    v=f"{losses['loss_critic']:.3f}",
                    id=f"{losses['loss_id']:.3f}",
                    sps=f"{rate:.1f}",
                )
            if done % config.checkpoint_every == 0 or done == steps:
                # Every rank hands its generator in; rank 0 writes them all.
                generators = ranks.gather(state.generator.get_state())
                if ranks.writes:
                    snapshot = checkpoint_payload(
                        {**meta, "step": state.step},
                        config,
                        state.networks,
                        state.optimizer,
                        dataset,
                        generators,
                    )
                    save_checkpoint(paths.last, snapshot)
                    if done % config.checkpoint_every == 0 and config.keep_checkpoints != 0:
                        save_checkpoint(paths.periodic(done), snapshot, kept=paths.last)
                    paths.prune_periodic(config.keep_checkpoints)
    ranks.barrier()  # no rank returns before rank 0 has written the last checkpoint
    return paths.root


def training_episodes(task: TaskSpec, data: DataConfig) -> tuple[Episodes, Episodes]:
    """(plans, steps): the episodes a run with these data settings trains its planner and
    critic on, and its inverse dynamics on (benchmarks read them too)."""
    return load_training_episodes(
        task,
        source=data.source,
        path=data.path,
        data_dir=data.data_dir,
        num_transitions=data.num_transitions,
        seed=data.seed,
        maze_paths=data.maze_paths,
        minari_id=data.minari_id,
    )


def training_windows(
    task: TaskSpec,
    config: RunConfig,
    episodes: Episodes,
    normalizer: Normalizer | None = None,
    return_scaler: ReturnScaler | None = None,
    id_episodes: Episodes | None = None,
    plan_coordinates: PlanCoordinates | None = None,
) -> WindowDataset:
    """The windows a run with `config` trains on (statistics from `id_episodes`, else
    `episodes`, unless given), with the flow's coordinates its objective asks for."""
    dataset = WindowDataset(
        episodes,
        config.horizon,
        config.stride,
        config.discount,
        task.absorbing_end,
        normalizer=normalizer,
        return_scaler=return_scaler,
        terminal_penalty=task.terminal_penalty,
        reward_shift=config.reward_shift,
        # AntMaze pads at rest under both settings, as its runs before goal paths did.
        rest_dims=task.velocity_dims
        if config.data.maze_paths == "goal" or task.domain == "antmaze"
        else (),
        id_episodes=None if id_episodes is episodes else id_episodes,
        timeout_tail=config.timeout_tail,
    )
    if plan_coordinates is not None:
        dataset.plan_coordinates = plan_coordinates
    elif config.objective.plan_coordinates == "relative":
        dataset.plan_coordinates = PlanCoordinates.fit(dataset)
    return dataset


def resume_training(
    run_dir: Path,
    steps: int | None = None,
    progress: bool = True,
    device: str | torch.device = "cpu",
    bf16: bool = False,
) -> Path:
    """Continue the run in `run_dir` with its saved config; `steps` moves its end.

    On any device; under torchrun rank 0 reads the config and shares it.
    """
    with process_group(device) as ranks:
        config = ranks.from_rank0(lambda: resolve_config(resume_config(run_dir, steps)))
        return train(config, resume=True, progress=progress, device=device, bf16=bf16)


def restore(paths: RunPaths, config: RunConfig, world_size: int = 1) -> dict[str, Any]:
    """The checkpoint of the run to resume: last.pt, else the newest readable step_*.pt
    (said in one line); a run without any is refused rather than started over.

    Refused under another world size: each rank's generator and the global batch
    (world size x --batch-size) are part of the run, so it would not continue the same run.
    """
    found = resume_checkpoint(paths)
    if found is None:
        raise CheckpointError(
            f"{paths.root} holds no checkpoint to resume from (the run stopped before its "
            "first, or they were deleted); delete it and start the run again"
        )
    source, payload = found
    if source != paths.last:
        print(
            f"stp: {paths.last} is missing or unreadable; resuming from {source.name} "
            f"(step {payload['meta']['step']})",
            file=sys.stderr,
        )
    check_config_matches(paths, config, payload)
    if payload["meta"]["step"] > config.steps:
        raise ValueError(
            f"{paths.root} is already at step {payload['meta']['step']}; "
            "--steps must be at least that"
        )
    trained_by = payload["meta"]["world_size"]
    if trained_by != world_size:
        how = "without torchrun" if trained_by == 1 else (
            f"with {trained_by} processes in all (torchrun --nproc-per-node {trained_by})"
        )  # fmt: skip
        raise CheckpointError(
            f"{paths.last}: this run was trained by {trained_by} process(es) (global batch "
            f"{trained_by} x {config.batch_size}), not {world_size}; resume it {how}, or "
            "start a new --run-dir"
        )
    return payload


def build(
    config: RunConfig,
    task: TaskSpec,
    dataset: WindowDataset,
    payload: dict[str, Any] | None,
    ranks: Ranks,
    bf16: bool = False,
) -> TrainingState:
    """Fresh networks seeded by `config.seed`, or the checkpoint's state when resuming.

    The networks are made (and restored) on the CPU, so their initial weights do not depend
    on the device, then moved to `ranks.device` before the optimiser is made.
    """
    torch.manual_seed(config.seed)
    networks = STPNetworks(
        dataset.obs_dim,
        dataset.action_dim,
        config.horizon,
        config.model,
        ema_decay=config.ema_decay,
        relative_xy=task.relative_xy,
    )
    if payload is not None:
        load_weights(networks, payload["networks"], RunPaths(config.run_dir))
    networks.to(ranks.device)
    optimizer = make_optimizer(networks, config)
    step = payload["meta"]["step"] if payload is not None else 0
    generator = torch.Generator(device=ranks.device)
    if payload is None:
        generator.manual_seed(rank_seed(config.seed, ranks.rank))
    else:
        optimizer.load_state_dict(payload["optimizer"])  # moves its state to the device
        restore_generator(generator, payload, config.seed, ranks.rank)
    replicas = Replicas.of(networks, ranks.device, ranks.parallel, bf16)
    position_weight = config.objective.position_weight  # filled in by resolve_config
    weights = state_weights(dataset.obs_dim, position_weight)
    if weights is not None:
        weights = weights.to(ranks.device)
    return TrainingState(
        networks, optimizer, generator, step, replicas, ranks, weights, dataset.plan_coordinates
    )


def restore_generator(
    generator: torch.Generator, payload: dict[str, Any], seed: int, rank: int
) -> None:
    """This rank's saved generator state; on another kind of device, a fresh stream.

    A CPU generator's state does not fit a CUDA one (or the reverse), so a run resumed on
    another device type goes on with a generator seeded from (seed, rank, step), and says so.
    """
    meta = payload["meta"]
    if meta["generator_device"] == generator.device.type:
        generator.set_state(saved_generator_state(payload, rank))
        return
    generator.manual_seed(rank_seed(seed, rank, meta["step"]))
    if rank == 0:
        print(
            f"note: this run's random generator was on {meta['generator_device']}, this one is "
            f"on {generator.device.type}; from step {meta['step']} batches and noise come "
            "from a new stream of the same seed (the run goes on, but not bit for bit as it "
            f"would on {meta['generator_device']})",
            file=sys.stderr,
        )


def make_optimizer(
    networks: STPNetworks, config: TrainConfig, fused: bool = True
) -> torch.optim.AdamW:
    """AdamW with one parameter group per network.

    `fused` takes torch's single-kernel AdamW (CPU and CUDA), the same update as the
    per-parameter loop within float rounding (tests/training/test_trainer.py).
    """
    device = next(networks.parameters()).device
    return torch.optim.AdamW(
        [
            {"params": p, "name": n, "lr": lr_of(n, config)}
            for n, p in networks.trainable_groups().items()
        ],
        weight_decay=config.weight_decay,
        fused=(fused and device.type in ("cpu", "cuda")) or None,  # others: the loop
    )


def lr_of(network: str, config: TrainConfig) -> float:
    """The learning rate of one network's optimiser group (`id_lr` for h, else `lr`)."""
    if network == "inverse_dynamics" and config.id_lr is not None:
        return config.id_lr
    return config.lr


def train_step(state: TrainingState, batch: WindowBatch, config: TrainConfig) -> dict[str, float]:
    """One AdamW step on L_STP + L_critic + L_ID; returns the total and its four terms.

    A non-finite total is returned without a step, so the caller can stop on it.
    """
    networks, objective = state.networks, config.objective
    replicas = state.replicas  # the networks under DDP and bf16 autocast, where enabled
    condition = batch.windows[:, 0]  # (B, obs_dim) the current state s_k
    # Shortcut model: flow matching + self-consistency (objectives/shortcut.py), in the
    # flow's coordinates. Its bootstrap targets come from the EMA copy unless
    # `ema_targets` is off.
    teacher = replicas.ema_teacher if objective.ema_targets else replicas.online_teacher
    plans = state.plan_coordinates.to_flow(batch.windows)
    targets = shortcut_targets(plans, condition, teacher, objective, state.generator)
    prediction = replicas.shortcut_model(targets.x_t, targets.t, targets.d, condition)
    loss_shortcut, terms = shortcut_loss(
        prediction,
        targets,
        objective.lambda_sc,
        state.state_weights,
        plan_weights(batch.returns, objective.return_weight),
    )
    loss_critic = critic_loss(replicas.critic, batch.windows, batch.returns)
    loss_id = inverse_dynamics_loss(
        replicas.inverse_dynamics, batch.id_states, batch.id_next_states, batch.id_actions
    )
    loss = loss_shortcut + loss_critic + loss_id
    losses = {"loss": loss.item(), **terms, "loss_critic": loss_critic.item()}
    losses["loss_id"] = loss_id.item()
    losses = state.ranks.mean_losses(losses)  # the global batch's; NaN on all ranks at once
    if not math.isfinite(losses["loss"]):
        return losses

    state.optimizer.zero_grad(set_to_none=True)
    loss.backward()
    for group in state.optimizer.param_groups:
        torch.nn.utils.clip_grad_norm_(group["params"], config.grad_clip, foreach=True)
    state.optimizer.step()
    networks.update_ema()
    state.step += 1
    return losses
