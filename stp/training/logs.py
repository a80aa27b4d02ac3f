"""A run's training log: log.csv and TensorBoard, written by rank 0 and cut back on resume."""

from __future__ import annotations

import csv
import time
from contextlib import nullcontext, suppress

import torch
from torch.utils.tensorboard import SummaryWriter

from stp.atomic import atomic_write
from stp.runs.run_dir import RunPaths

LOSS_KEYS = ("loss_fm", "loss_sc", "loss_critic", "loss_id")


class TrainingLog:
    """log.csv and TensorBoard; on resume, rows past the checkpoint are dropped first."""

    def __init__(self, paths: RunPaths, start_step: int):
        self.paths, self.start_step = paths, start_step

    def __enter__(self) -> TrainingLog:
        # torch_threads: the thread count of the process that logged the row (--threads),
        # a fact about the machine, so it is logged here and not saved in the config.
        header = ",".join(["step", *LOSS_KEYS, "steps_per_s", "torch_threads"]) + "\r\n"
        kept = [header]
        if self.start_step > 0 and self.paths.log_csv.is_file():
            # Rows logged after the checkpoint we resume from will be logged again; a
            # row that is not a log row (a torn or edited line) is dropped with them.
            kept += [r for r in self.paths.log_csv.read_text().splitlines(keepends=True)[1:]
                     if (step := _row_step(r)) is not None and step <= self.start_step]  # fmt: skip
        text = "".join(kept)
        atomic_write(self.paths.log_csv, lambda tmp: tmp.write_text(text))
        self.file = open(self.paths.log_csv, "a", newline="")
        self.csv = csv.writer(self.file)
        self.tensorboard = SummaryWriter(
            str(self.paths.tensorboard), purge_step=self.start_step or None
        )
        self.last_step, self.tick = self.start_step, time.perf_counter()
        return self

    def write(self, step: int, losses: dict[str, float]) -> float:
        """Log one row at `step`; returns the steps per second since the previous row."""
        now = time.perf_counter()
        rate = (step - self.last_step) / max(now - self.tick, 1e-9)
        self.last_step, self.tick = step, now
        losses_text = (f"{losses[k]:.6g}" for k in LOSS_KEYS)
        self.csv.writerow([step, *losses_text, f"{rate:.2f}", torch.get_num_threads()])
        self.file.flush()
        for key, value in losses.items():
            self.tensorboard.add_scalar(f"train/{key}", value, step)
        return rate

    def __exit__(self, kind: type[BaseException] | None, *exc: object) -> None:
        # Closing on a full disk fails too; that second error must not hide the first.
        with suppress(OSError) if kind is not None else nullcontext():
            self.file.close()
        with suppress(OSError) if kind is not None else nullcontext():
            self.tensorboard.close()


def _row_step(row: str) -> int | None:
    """The step of a log.csv row, or None for a line that is not one."""
    try:
        return int(row.split(",")[0])
    except ValueError:
        return None


class SilentLog:
    """The log of ranks other than 0: they write nothing (rank 0 logs the global batch)."""

    def __enter__(self) -> SilentLog:
        return self

    def write(self, step: int, losses: dict[str, float]) -> float:
        return 0.0

    def __exit__(self, *exc: object) -> None:
        pass
