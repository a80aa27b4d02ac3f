"""resolve_config: the task's defaults are filled in, what the user gave wins."""

from __future__ import annotations

from stp.runs.config import TrainConfig, resolve_config


def test_antmaze_and_kitchen_train_their_inverse_dynamics_on_their_own_batch_and_rate():
    ant = resolve_config(TrainConfig(task="antmaze-medium-play"))
    kitchen = resolve_config(TrainConfig(task="kitchen-mixed"))
    maze = resolve_config(TrainConfig(task="maze2d-umaze"))
    assert (ant.id_batch_size, ant.id_lr) == (256, 1e-3)
    assert (kitchen.id_batch_size, kitchen.id_lr) == (256, 1e-3)
    assert (maze.id_batch_size, maze.id_lr) == (None, None)  # the planner's batch and lr
    given = resolve_config(TrainConfig(task="antmaze-medium-play", id_batch_size=64, id_lr=3e-4))
    assert (given.id_batch_size, given.id_lr) == (64, 3e-4)
