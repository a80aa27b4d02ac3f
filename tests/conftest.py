"""Shared fixtures: a tiny generated maze2d dataset and a tiny training config."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from stp.data.sources import generate_dataset
from stp.tasks import get_task
from stp.training.config import DataConfig, ModelConfig, TrainConfig

TINY_STEPS = 3000


@pytest.fixture(autouse=True)
def _one_thread():
    """Tests are small; one intra-op thread keeps them fast and repeatable on 2 cores."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def tiny_data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("stp-data")
    generate_dataset(get_task("maze2d-umaze"), TINY_STEPS, seed=0, root=root, progress=False)
    return root


@pytest.fixture
def tiny_config(tiny_data_dir: Path, tmp_path: Path) -> TrainConfig:
    """A model and run small enough to train in about a second."""
    return TrainConfig(
        task="maze2d-umaze",
        steps=30,
        batch_size=16,
        log_every=5,
        checkpoint_every=10,
        horizon=8,
        stride=5,
        run_dir=tmp_path / "run",
        data=DataConfig(num_steps=TINY_STEPS, data_dir=tiny_data_dir),
        model=ModelConfig(hidden=16, depth=1, heads=2, critic_hidden=32, id_hidden=32),
    )


def with_(config: TrainConfig, **changes) -> TrainConfig:
    return dataclasses.replace(config, **changes)
