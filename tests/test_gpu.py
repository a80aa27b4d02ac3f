"""CUDA paths: a run moves between GPU and CPU, bf16 trains, the planner plans on the GPU.

Skipped without a CUDA GPU (the CPU build and CPU-only CI never run them).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from stp.evaluation.evaluate import evaluate_run
from stp.planning.config import PlannerConfig
from stp.planning.planner import STPPlanner
from stp.runs.checkpoint import load_checkpoint
from stp.runs.config import TrainConfig
from stp.runs.run_dir import RunPaths, load_run
from stp.training.trainer import resume_training, train

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")


def test_a_run_trained_on_cuda_resumes_on_cpu_and_plans_on_cuda(
    tiny_config: TrainConfig, capsys: pytest.CaptureFixture
):
    run_dir = train(dataclasses.replace(tiny_config, steps=20), progress=False, device="cuda")
    payload = load_checkpoint(RunPaths(run_dir).last)
    assert payload["meta"]["generator_device"] == "cuda"
    assert all(t.device.type == "cpu" for t in payload["networks"].values())  # map_location
    resume_training(run_dir, steps=30, progress=False, device="cpu")
    assert "new stream of the same seed" in capsys.readouterr().err
    assert load_checkpoint(RunPaths(run_dir).last)["meta"]["step"] == 30

    run = load_run(run_dir, "cuda")
    assert next(run.networks.parameters()).device.type == "cuda"
    space_low, space_high = -np.ones(2), np.ones(2)
    planner = STPPlanner(run, PlannerConfig().resolve(run.task), space_low, space_high)
    step = planner.act(np.zeros((3, 4)))
    assert step.actions.shape == (3, 2) and step.candidate_plans.device.type == "cuda"
    assert step.candidates.shape[:2] == (3, 30) and step.best.shape == (3,)
    summary, _ = evaluate_run(
        run_dir, PlannerConfig(), episodes=2, parallel=2, plot=False, progress=False, device="cuda"
    )
    assert summary.episodes == 2


def test_bf16_trains_finite_float32_weights_that_plan_on_the_cpu(tiny_config: TrainConfig):
    run_dir = train(
        dataclasses.replace(tiny_config, steps=50), progress=False, device="cuda", bf16=True
    )
    last = RunPaths(run_dir).log_csv.read_text().splitlines()[-1].split(",")
    assert last[0] == "50" and all(np.isfinite([float(v) for v in last[1:5]]))
    weights = load_checkpoint(RunPaths(run_dir).last)["networks"]
    assert all(t.dtype != torch.bfloat16 for t in weights.values())  # autocast, not a cast
    run = load_run(run_dir, "cpu")
    step = STPPlanner(run, PlannerConfig().resolve(run.task), -np.ones(2), np.ones(2)).act(
        np.zeros((2, 4))
    )
    assert np.isfinite(step.actions).all()
