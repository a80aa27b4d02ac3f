"""resolve_config: the task's defaults are filled in, what the user gave wins."""

from __future__ import annotations

import pytest

from stp.runs.config import (
    RunConfig,
    TrainConfig,
    config_from_dict,
    config_to_dict,
    resolve_config,
)


def test_antmaze_and_kitchen_train_their_inverse_dynamics_on_their_own_batch_and_rate():
    ant = resolve_config(TrainConfig(task="antmaze-medium-play"))
    kitchen = resolve_config(TrainConfig(task="kitchen-mixed"))
    maze = resolve_config(TrainConfig(task="maze2d-umaze"))
    assert (ant.id_batch_size, ant.id_lr) == (256, 1e-3)
    assert (kitchen.id_batch_size, kitchen.id_lr) == (256, 1e-3)
    assert (maze.id_batch_size, maze.id_lr) == (None, None)  # the planner's batch and lr
    given = resolve_config(TrainConfig(task="antmaze-medium-play", id_batch_size=64, id_lr=3e-4))
    assert (given.id_batch_size, given.id_lr) == (64, 3e-4)


def test_width_and_depth_resize_the_presets_dit_and_name_the_run():
    default = resolve_config(TrainConfig(task="maze2d-umaze"))
    wide = resolve_config(TrainConfig(task="maze2d-umaze", width=128))
    deep = resolve_config(TrainConfig(task="antmaze-medium-play", preset="paper", depth=4))
    assert (default.model.hidden, default.model.depth, default.width) == (64, 2, None)
    assert (wide.model.hidden, wide.model.depth, wide.model.heads) == (128, 2, 4)
    assert (deep.model.hidden, deep.model.depth) == (256, 4)  # not the paper's AntMaze 8
    assert wide.model.critic_hidden == default.model.critic_hidden  # the DiT's alone
    assert str(default.run_dir) == "runs/maze2d-umaze-cpu-seed0"
    assert str(wide.run_dir) == "runs/maze2d-umaze-cpu-w128-seed0"
    assert str(deep.run_dir) == "runs/antmaze-medium-play-paper-d4-seed0"


def test_the_kitchen_widens_the_cpu_presets_dit_unless_told_otherwise():
    kitchen = resolve_config(TrainConfig(task="kitchen-mixed"))
    narrow = resolve_config(TrainConfig(task="kitchen-mixed", width=64))
    paper = resolve_config(TrainConfig(task="kitchen-mixed", preset="paper"))
    assert (kitchen.width, kitchen.model.hidden) == (128, 128)  # saved as what ran
    assert str(kitchen.run_dir) == "runs/kitchen-mixed-cpu-w128-seed0"
    assert (narrow.model.hidden, str(narrow.run_dir)) == (64, "runs/kitchen-mixed-cpu-w64-seed0")
    assert (paper.width, paper.model.hidden) == (None, 256)  # the paper preset's own


def test_a_width_the_heads_do_not_divide_is_refused():
    with pytest.raises(ValueError, match="--width a positive multiple"):
        TrainConfig(task="kitchen-partial", width=66)
    with pytest.raises(ValueError, match="--depth >= 1"):
        TrainConfig(task="kitchen-partial", depth=0)


@pytest.mark.parametrize(
    ("task", "option", "resolved"),
    [
        ("hopper-medium", None, "mean"),  # locomotion continues a timed-out return
        ("halfcheetah-medium-replay", None, "mean"),
        ("hopper-medium", "none", "none"),  # the paper's target, on request
        ("kitchen-mixed", None, "none"),
        ("kitchen-mixed", "mean", "mean"),
        ("maze2d-umaze", None, "none"),
    ],
)
def test_the_timeout_tail_defaults_to_the_tasks_and_an_option_overrides_it(
    task: str, option: str | None, resolved: str
) -> None:
    assert resolve_config(TrainConfig(task=task, timeout_tail=option)).timeout_tail == resolved


def test_a_saved_config_without_a_timeout_tail_reads_as_none() -> None:
    saved = config_to_dict(resolve_config(TrainConfig(task="hopper-medium")))
    del saved["timeout_tail"]
    loaded = config_from_dict(saved)
    assert isinstance(loaded, RunConfig) and loaded.timeout_tail == "none"
