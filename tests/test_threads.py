"""The default thread count: one per core that other work leaves free, and results that
do not depend on it."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import pytest
import torch

from stp import threads
from stp.runs.config import ModelConfig, TrainConfig
from stp.runs.run_dir import RunPaths
from stp.training.trainer import train


@pytest.fixture
def unset_omp(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)


def _fake_stat(monkeypatch, busy_share: float, cores: int = 2, affinity: int = 2) -> None:
    """/proc/stat as if others used `busy_share` of all cores over the sample."""
    samples = iter([(0, 0), (int(1000 * busy_share), 1000)])
    monkeypatch.setattr(threads, "_cpu_times", lambda: next(samples))
    monkeypatch.setattr(threads.time, "sleep", lambda s: None)
    monkeypatch.setattr(threads.os, "cpu_count", lambda: cores)
    monkeypatch.setattr(threads, "usable_cores", lambda: affinity)


@pytest.mark.parametrize(
    ("busy_share", "affinity", "expected"),
    [
        (0.0, 2, 2),  # idle: one per core, torch's own default
        (0.5, 2, 1),  # one core's worth of other work
        (1 / 3, 2, 1),  # a host stealing a third of the time
        (1.0, 2, 1),  # never fewer than one
        (0.0, 1, 1),  # pinned to one core by taskset
    ],
)
def test_default_threads_from_the_cores_left_free(
    unset_omp, monkeypatch, busy_share, affinity, expected
):
    _fake_stat(monkeypatch, busy_share, affinity=affinity)
    assert threads.default_threads() == expected


def test_omp_num_threads_is_the_users_choice(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    monkeypatch.setattr(threads, "_cpu_times", lambda: pytest.fail("sampled"))
    assert threads.default_threads() == 3


def test_busy_cores_measures_real_load(unset_omp):
    """With a spinning process on every core, at most one thread is chosen."""
    hogs = [
        subprocess.Popen([sys.executable, "-c", "while True: pass"])
        for _ in range(os.cpu_count() or 1)
    ]
    for cpu, hog in enumerate(hogs):  # one per core, also when pytest runs under taskset
        os.sched_setaffinity(hog.pid, {cpu})
    try:
        import time

        time.sleep(0.5)  # let them start spinning
        busy = threads.busy_cores(0.5)
        assert busy is not None and busy > 0.6 * (os.cpu_count() or 1), busy
        assert threads.default_threads() == 1
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()


def test_training_is_bitwise_the_same_at_one_and_two_threads(tiny_config: TrainConfig):
    """The cpu preset's networks (not the tests' tiny ones) after 20 steps; each log row
    says the thread count."""
    weights = []
    for count in (1, 2):
        torch.set_num_threads(count)
        config = dataclasses.replace(
            tiny_config,
            model=ModelConfig(),
            steps=20,
            run_dir=tiny_config.run_dir.with_name(f"run-{count}"),
        )
        run_dir = train(config, progress=False)
        header, *rows = RunPaths(run_dir).log_csv.read_text().splitlines()
        assert header.endswith(",steps_per_s,torch_threads")
        assert {row.split(",")[-1] for row in rows} == {str(count)}  # logged, not configured
        weights.append(torch.load(RunPaths(run_dir).last, weights_only=False)["networks"])
    assert weights[0].keys() == weights[1].keys()
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])
