"""Data-parallel training under torchrun: which rank this is, and what the ranks share.

torchrun starts one process per GPU (or per CPU slot) with RANK, WORLD_SIZE and
LOCAL_RANK set; `process_group` joins them (nccl on CUDA, gloo otherwise) and gives every
rank its `Ranks`. Rank 0 alone touches the run directory: it reads the checkpoint and
shares it (`from_rank0`), so the other ranks need no shared file system for the run,
only the data. Without torchrun there is one rank and every helper here does nothing.
"""

from __future__ import annotations

import os
import pickle
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
import torch
import torch.distributed as dist

from stp.device import DeviceError, resolve_device

T = TypeVar("T")


def launched_world_size() -> int:
    """The number of processes torchrun started (1 without torchrun)."""
    return int(os.environ.get("WORLD_SIZE", "1"))


def launched_rank() -> int:
    """This process's rank as torchrun set it (0 without torchrun)."""
    return int(os.environ.get("RANK", "0"))


def refuse_torchrun(command: str) -> None:
    """`stp evaluate` and `stp run` run in one process; under torchrun they would run N times."""
    if launched_world_size() > 1:
        raise ValueError(
            f"`stp {command}` runs in one process, but torchrun started {launched_world_size()}; "
            "only `stp train` is data-parallel: train with torchrun, then run "
            f"`stp {command}` without it"
        )


@dataclass(frozen=True)
class Ranks:
    """This process's place among the ranks of one data-parallel run."""

    rank: int
    world_size: int
    device: torch.device  # where this rank computes: cuda:LOCAL_RANK under torchrun on GPUs

    @property
    def writes(self) -> bool:
        """Rank 0 alone writes the run directory (config, checkpoints, logs, TensorBoard)."""
        return self.rank == 0

    @property
    def parallel(self) -> bool:
        return self.world_size > 1

    def from_rank0(self, read: Callable[[], T]) -> T:
        """`read()` on rank 0, its result (or its error, raised on every rank) shared.

        So a refused resume or a missing checkpoint stops every rank with rank 0's one-line
        error, instead of leaving the others waiting in the next collective.
        """
        if not self.parallel:
            return read()
        outcome: list[Any] = [None, None]
        if self.writes:
            try:
                outcome = [read(), None]
            except Exception as error:
                outcome = [None, error if _picklable(error) else RuntimeError(str(error))]
        dist.broadcast_object_list(outcome, src=0)
        if outcome[1] is not None:
            raise outcome[1]
        return outcome[0]

    def gather(self, value: T) -> list[T]:
        """Every rank's `value`, in rank order (on every rank)."""
        if not self.parallel:
            return [value]
        values: list[Any] = [None] * self.world_size
        dist.all_gather_object(values, value)
        return values

    def mean_losses(self, losses: dict[str, float]) -> dict[str, float]:
        """The losses averaged over ranks: the global batch's, and non-finite on every rank
        as soon as on one, so all ranks stop at the same step."""
        if not self.parallel:
            return losses
        on = self.device if dist.get_backend() == "nccl" else torch.device("cpu")
        values = torch.tensor(list(losses.values()), dtype=torch.float64, device=on)
        dist.all_reduce(values)
        return dict(zip(losses, (values / self.world_size).tolist(), strict=True))

    def barrier(self) -> None:
        if self.parallel:
            dist.barrier()


def _picklable(value: object) -> bool:
    try:
        pickle.dumps(value)
    except Exception:
        return False
    return True


@contextmanager
def process_group(device: str | torch.device = "cpu") -> Iterator[Ranks]:
    """This process's `Ranks`, joining torchrun's process group for the body if needed.

    A group the caller already started (a script that trains several runs in one launch)
    is used as it is and left running; one started here is destroyed at the end, since
    a process group cannot be started twice in one torchrun launch.
    """
    if dist.is_initialized():
        world_size, rank = dist.get_world_size(), dist.get_rank()
        yield Ranks(rank, world_size, _rank_device(device, world_size))
        return
    world_size = launched_world_size()
    if world_size == 1:
        yield Ranks(0, 1, resolve_device(device))
        return
    chosen = _rank_device(device, world_size)
    if chosen.type == "cuda":
        torch.cuda.set_device(chosen)  # nccl's object collectives use the current device
    dist.init_process_group("nccl" if chosen.type == "cuda" else "gloo")
    try:
        yield Ranks(dist.get_rank(), world_size, chosen)
    finally:
        dist.destroy_process_group()


def _rank_device(device: str | torch.device, world_size: int) -> torch.device:
    if world_size == 1:
        return resolve_device(device)
    chosen = resolve_device(device, int(os.environ.get("LOCAL_RANK", "0")))
    if chosen.type == "mps":
        raise DeviceError(
            "--device mps cannot be shared by several torchrun ranks; run one process "
            "(without torchrun) on the Apple GPU"
        )
    return chosen


def rank_seed(seed: int, rank: int, step: int = 0) -> int:
    """Seed of rank `rank`'s random generator, started at gradient step `step`.

    Rank 0 of a new run keeps the run seed itself, so a one-process run is what it always
    was; every other (rank, step) gets an independent stream of the same run seed.
    """
    if rank == 0 and step == 0:
        return seed
    entropy = seed & 0xFFFF_FFFF_FFFF_FFFF  # SeedSequence takes no negative seed
    stream = np.random.SeedSequence(entropy, spawn_key=(rank, step))
    return int(stream.generate_state(1, np.uint64)[0])
