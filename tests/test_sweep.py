"""The benchmark harness's Maze2D sweep on a local Ray instance: same records as without Ray."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Any

import pytest

from stp.training.config import TrainConfig

ray = pytest.importorskip("ray")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import maze2d  # noqa: E402
from _sweep import LocalJobs, Needs, RayJobs  # noqa: E402


class CountedRayJobs(RayJobs):
    """RayJobs that keeps what it submitted: proof the jobs were Ray tasks, and their needs."""

    def __init__(self, **init: Any):
        super().__init__(**init)
        self.submitted: list[tuple[str, Needs, Any]] = []

    def submit(self, job, *args, needs=Needs()):  # noqa: B008
        handle = super().submit(job, *args, needs=needs)
        self.submitted.append((job.__name__, needs, handle))
        return handle


def test_a_tiny_sweep_on_ray_gives_the_records_of_a_local_one(
    tiny_config: TrainConfig, tmp_path: Path
):
    base = dataclasses.replace(tiny_config, checkpoint_every=20)
    variants = ["stp-k1", "stp-k1-no-warm-start"]  # K = 1: the quickest evaluations
    sweep = maze2d.Sweep(["maze2d-umaze"], [0, 1], variants, 20, 1, 0, tmp_path / "ray")
    jobs = CountedRayJobs(num_cpus=2, include_dashboard=False)
    try:
        on_ray = maze2d.run_sweep(sweep, jobs, "cpu", Needs(cpus=1), base)
    finally:
        jobs.close()
    here = maze2d.run_sweep(
        dataclasses.replace(sweep, root=tmp_path / "local"), LocalJobs(), base=base
    )

    kinds = [name for name, _, _ in jobs.submitted]
    assert kinds == ["prepared_data"] + ["trained_run"] * 2 + ["evaluated"] * 4
    assert all(isinstance(handle, ray.ObjectRef) for _, _, handle in jobs.submitted)
    assert all(needs == Needs(cpus=1, gpus=0) for _, needs, _ in jobs.submitted)
    # 1 task x 2 variants x 2 protocols, each over both seeds; identical to the local sweep.
    assert [(r["variant"], r["protocol"], r["seeds"]) for r in on_ray] == [
        (v, p, 2) for v in variants for p in ("d4rl", "sticky")
    ]
    drop_date = [{k: v for k, v in r.items() if k != "date"} for r in on_ray]
    assert drop_date == [{k: v for k, v in r.items() if k != "date"} for r in here]
    assert sorted(p.name for p in (tmp_path / "ray").iterdir()) == [
        "maze2d-umaze-seed0",
        "maze2d-umaze-seed1",
    ]
