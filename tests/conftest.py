"""Shared fixtures: tiny generated maze2d and hopper datasets and a tiny training config."""

from __future__ import annotations

import dataclasses
import os
import shutil
from pathlib import Path

import pytest
import torch

from stp.data.generate.behaviour_config import BehaviourConfig
from stp.data.generation import generate_dataset
from stp.runs.config import DataConfig, ModelConfig, TrainConfig
from stp.tasks import get_task

TINY_STEPS = 3000
# The commands' default thread count (stp/threads.py) is this when it is set: tests run
# them in-process and in subprocesses at one thread, without sampling the cores.
os.environ["OMP_NUM_THREADS"] = "1"


@pytest.fixture(autouse=True, scope="session")
def _no_users_data_dir(tmp_path_factory: pytest.TempPathFactory):
    """The default data directory of every test (and of the commands it starts) is a
    temporary one: no test, nor a mutant under mutation testing, writes the user's cache."""
    os.environ["STP_DATA_DIR"] = str(tmp_path_factory.mktemp("default-data-dir"))
    yield
    del os.environ["STP_DATA_DIR"]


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
    generate_dataset(get_task("maze2d-umaze"), TINY_STEPS, seed=0, data_dir=root, progress=False)
    return root


@dataclasses.dataclass(frozen=True)
class TinyHopper:
    root: Path  # data dir holding the behaviour policy, hopper-medium and medium-replay
    sac: BehaviourConfig  # how the behaviour policy was trained
    medium_steps: int  # transitions in the hopper-medium file


@pytest.fixture(scope="session")
def tiny_hopper(tmp_path_factory: pytest.TempPathFactory) -> TinyHopper:
    """hopper-medium generated with a 300-step SAC policy (which also wrote medium-replay)."""
    hopper = TinyHopper(
        root=tmp_path_factory.mktemp("stp-hopper"),
        sac=BehaviourConfig(
            max_sac_steps=300, eval_every=150, eval_episodes=1, learning_starts=100
        ),
        medium_steps=500,
    )
    generate_dataset(
        get_task("hopper-medium"),
        hopper.medium_steps,
        0,
        hopper.root,
        progress=False,
        behaviour=hopper.sac,
    )
    return hopper


def _tiny_train_config(data_dir: Path, run_dir: Path) -> TrainConfig:
    """A model and run small enough to train in about a second."""
    return TrainConfig(
        task="maze2d-umaze",
        steps=30,
        batch_size=16,
        log_every=5,
        checkpoint_every=10,
        horizon=8,
        stride=5,
        run_dir=run_dir,
        data=DataConfig(num_transitions=TINY_STEPS, data_dir=data_dir),
        model=ModelConfig(hidden=16, depth=1, heads=2, critic_hidden=32, id_hidden=32),
    )


@pytest.fixture
def tiny_config(tiny_data_dir: Path, tmp_path: Path) -> TrainConfig:
    """The tiny run's config, its run directory `tmp_path / "run"` (not yet trained)."""
    return _tiny_train_config(tiny_data_dir, tmp_path / "run")


@pytest.fixture(scope="session")
def _tiny_run_once(tiny_data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from stp.training.trainer import train

    run_dir = tmp_path_factory.mktemp("tiny-run") / "run"
    return train(_tiny_train_config(tiny_data_dir, run_dir), progress=False)


@pytest.fixture
def tiny_run(_tiny_run_once: Path, tiny_config: TrainConfig) -> Path:
    """`tiny_config` trained, at its run directory: a copy of one run trained once per
    session (training is bitwise repeatable on a CPU, and a run directory may move), so a
    test that only needs a finished run, and may change it, does not train its own."""
    assert tiny_config.run_dir is not None
    return Path(shutil.copytree(_tiny_run_once, tiny_config.run_dir))


@pytest.fixture(scope="session")
def user_data(tmp_path_factory: pytest.TempPathFactory):
    """Kitchen and Adroit data in D4RL's and Minari's layouts (tests/user_formats.py)."""
    from user_formats import build_user_data

    return build_user_data(tmp_path_factory.mktemp("user-data"))
