"""Generate a task's dataset the way D4RL made its own: maze2d's waypoint controller,
locomotion's SAC behaviour policies, AntMaze's BFS waypoints and SAC ant; Kitchen's
with scripted controllers where D4RL had human demonstrations.

Every default size is D4RL's, resolved once in `generated_file`; files are written
atomically, and a folder without room is refused before the work.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from stp.data.d4rl import write_d4rl
from stp.data.episodes import DatasetError
from stp.data.generate.provenance import generated_attrs
from stp.data.paths import generated_dataset_path, read_instead, resolve_data_dir
from stp.storage import check_writable
from stp.tasks import TaskSpec

if TYPE_CHECKING:
    from stp.data.generate.ant_policy import AntPolicyConfig
    from stp.data.generate.behaviour_config import BehaviourConfig

# D4RL's dataset sizes for maze2d (the Minari regeneration used 1M for every maze).
D4RL_MAZE2D_STEPS = {"umaze": 1_000_000, "medium": 2_000_000, "large": 4_000_000}
D4RL_MEDIUM_STEPS = 1_000_000  # D4RL's locomotion "medium" datasets
D4RL_ANTMAZE_STEPS = 1_000_000  # every D4RL antmaze-v2 dataset
D4RL_KITCHEN_STEPS = 137_000  # about the size of D4RL's kitchen-mixed and kitchen-partial


def is_replay_task(task: TaskSpec) -> bool:
    return task.collector == "sac" and task.name.endswith("-medium-replay")


def default_num_transitions(task: TaskSpec) -> int | None:
    """D4RL's size for `task`'s data; None where the size is not chosen (a replay buffer).

    The one list of the collectors: a task without one is refused here.
    """
    if task.collector == "waypoints" and task.maze is not None:
        return D4RL_MAZE2D_STEPS[task.maze]
    if task.collector == "sac":
        return None if is_replay_task(task) else D4RL_MEDIUM_STEPS
    if task.collector == "ant-waypoints":
        return D4RL_ANTMAZE_STEPS
    if task.collector == "kitchen-scripts":
        return D4RL_KITCHEN_STEPS
    raise DatasetError(
        f"{task.name}: stp generates the maze2d, antmaze, locomotion and kitchen tasks' data "
        f"only; {read_instead(task)}"
    )


def generate_if_missing(
    task: TaskSpec,
    num_transitions: int | None = None,
    seed: int = 0,
    data_dir: Path | None = None,
    progress: bool = True,
) -> Path:
    """The generated dataset of `task`, generated first if it is not on disk yet."""
    n, file = generated_file(task, num_transitions, seed, data_dir)
    if file.is_file():
        return file
    return generate_dataset(task, n, seed, data_dir, progress=progress)


def generated_file(
    task: TaskSpec, num_transitions: int | None, seed: int, data_dir: Path | None
) -> tuple[int | None, Path]:
    """The size (D4RL's when not given) and path of `task`'s generated dataset."""
    n = num_transitions if num_transitions is not None else default_num_transitions(task)
    return n, generated_dataset_path(task.name, n, seed, data_dir)


# The least a generated transition takes on disk: maze2d's, the smallest, take 36 bytes
# (gzip level 1); the exact size is checked again before the file is written.
MIN_BYTES_PER_TRANSITION = 16


def check_generation_room(folder: Path, num_transitions: int) -> None:
    """Refuse a generation whose file cannot fit the folder or whose arrays cannot fit
    this machine's memory, before the work."""
    least = num_transitions * MIN_BYTES_PER_TRANSITION
    try:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):  # no sysconf (Windows): not checked
        memory = None
    if memory is not None and least > memory:
        raise DatasetError(
            f"--num-transitions {num_transitions} needs more than {least / 2**30:.0f} GB of "
            f"memory and this machine has {memory / 2**30:.0f} GB; ask for fewer"
        )
    check_writable(folder, least, "the dataset")


def generate_dataset(
    task: TaskSpec,
    num_transitions: int | None = None,
    seed: int = 0,
    data_dir: Path | None = None,
    progress: bool = True,
    behaviour: BehaviourConfig | None = None,
    ant_policy: AntPolicyConfig | None = None,
    train_ant: bool = False,
) -> Path:
    """Generate `task`'s dataset into the data directory (atomically) and return its path.

    `behaviour` trains locomotion's SAC policies, `ant_policy` AntMaze's low-level ant;
    `train_ant` trains that ant here even where stp ships one for the seed.
    """
    if num_transitions is not None and num_transitions < 1:
        raise DatasetError(
            f"--num-transitions must be a positive number of transitions, got {num_transitions}"
        )
    if task.domain == "minari":
        raise DatasetError(
            f"{task.name} trains on its own Minari dataset, so there is nothing to "
            f"generate; run `stp train {task.name}`"
        )
    default_num_transitions(task)  # refuses a task that stp cannot generate
    if is_replay_task(task) and num_transitions is not None:
        raise DatasetError(
            f"{task.name}: its size is set by the behaviour policy's training run "
            "(the replay buffer up to the stop); drop --num-transitions"
        )
    n, path = generated_file(task, num_transitions, seed, data_dir)
    # A bad data directory or one without room is refused before minutes of work.
    check_generation_room(resolve_data_dir(data_dir), n or 1_000_000)
    if task.collector == "sac":
        return _generate_locomotion(task, n, path, seed, data_dir, progress, behaviour)
    assert n is not None
    if task.collector == "ant-waypoints":
        return _generate_antmaze(task, n, path, seed, data_dir, progress, ant_policy, train_ant)
    if task.collector == "kitchen-scripts":
        return _generate_kitchen(task, n, path, seed, progress)
    from stp.data.generate.maze import generate_maze2d
    from stp.envs.maze import MAZE_LAYOUTS

    assert task.maze is not None
    arrays = generate_maze2d(
        MAZE_LAYOUTS[task.maze], n, seed, task.episode_length, progress=progress
    )
    attrs = generated_attrs(task.name, seed, "stp waypoint controller (D4RL)")
    return write_d4rl(path, arrays, attrs)


def _generate_locomotion(
    task: TaskSpec,
    num_transitions: int | None,
    path: Path,
    seed: int,
    data_dir: Path | None,
    progress: bool,
    behaviour: BehaviourConfig | None,
) -> Path:
    """medium: collect with the saved SAC policy (trained first if absent).

    medium-replay: the replay buffer written when that policy was trained.
    """
    from stp.data.generate import locomotion

    robot = locomotion.robot_name(task)
    policy_path = locomotion.behaviour_policy_path(task, seed, resolve_data_dir(data_dir))
    replay_path = generated_dataset_path(f"{robot}-medium-replay", None, seed, data_dir)
    if is_replay_task(task):
        if replay_path.is_file():
            return replay_path
        if policy_path.is_file():
            raise DatasetError(
                f"{replay_path}: missing, but the policy {policy_path} that made it exists; "
                "delete that policy (and its .json) to train both again"
            )
    if not policy_path.is_file():
        locomotion.train_behaviour_policy(
            task, seed, policy_path, replay_path, behaviour, progress=progress
        )
    if is_replay_task(task):
        return replay_path
    record = json.loads(policy_path.with_suffix(".json").read_text())
    if not record["reached_target"]:
        print(
            f"note: {policy_path.name} stopped at score {record['stop_score']:.1f} after "
            f"{record['sac_steps']} SAC steps, short of its target; the data will be weaker "
            "than D4RL's medium (delete the policy and its .json to train again)",
            file=sys.stderr,
        )
    model = locomotion.load_behaviour_policy(policy_path)
    assert num_transitions is not None  # medium: D4RL's size unless given
    arrays = locomotion.collect_with_policy(model, task, num_transitions, seed, progress=progress)
    attrs = generated_attrs(
        task.name,
        seed,
        f"stp SAC behaviour policy {policy_path.name} (D4RL medium)",
        behaviour_score=locomotion.dataset_score(arrays, task),
    )
    return write_d4rl(path, arrays, attrs)


def _generate_antmaze(
    task: TaskSpec,
    num_transitions: int,
    path: Path,
    seed: int,
    data_dir: Path | None,
    progress: bool,
    ant_policy_config: AntPolicyConfig | None,
    train_ant: bool,
) -> Path:
    """Collect with the saved direction-following ant: if absent, the shipped one is
    installed (seed 0) or, with `train_ant`, a custom config or no shipped one, trained."""
    from stp.data.generate import ant_policy
    from stp.data.generate.antmaze import collect_antmaze

    assert task.maze is not None
    sac = ant_policy_config or ant_policy.AntPolicyConfig()
    policy_path = ant_policy.ant_policy_path(seed, resolve_data_dir(data_dir))
    # The shipped ant is the default recipe's: a custom one (ant_policy_config) trains.
    install = not train_ant and ant_policy_config is None and not policy_path.is_file()
    if install and ant_policy.install_shipped_ant_policy(seed, policy_path):
        print(
            f"using the ant policy shipped with stp (seed {seed}, {sac.sac_steps:,} SAC "
            f"steps of the default recipe), copied to {policy_path}; --train-ant trains "
            "one here",
            file=sys.stderr,
        )
    if not policy_path.is_file():
        print(
            f"training the low-level ant policy {policy_path} first ({sac.sac_steps:,} SAC "
            "steps, about 20 min per 150k on a CPU core; interrupt-safe: run the command "
            "again to go on)",
            file=sys.stderr,
        )
        ant_policy.train_ant_policy(seed, policy_path, ant_policy_config, progress=progress)
    kind = task.name.rsplit("-", 1)[1]
    arrays, success = collect_antmaze(
        ant_policy.load_ant_policy(policy_path),
        task.maze,
        kind,
        num_transitions,
        seed,
        progress=progress,
    )
    attrs = generated_attrs(
        task.name,
        seed,
        f"stp BFS waypoints + SAC ant {policy_path.name} (D4RL antmaze)",
        environment="d4rl",  # recorded in D4RL's AntMaze (stp.envs.antmaze)
        behaviour_success=success,  # share of episodes reaching their commanded goal
    )
    return write_d4rl(path, arrays, attrs)


def _generate_kitchen(
    task: TaskSpec, num_transitions: int, path: Path, seed: int, progress: bool
) -> Path:
    """Collect with the scripted subtask controllers (data/generate/kitchen.py)."""
    from stp.data.generate.kitchen import collect_kitchen
    from stp.data.kitchen import kitchen_targets

    kind = task.name.removeprefix("kitchen-")
    arrays, collection = collect_kitchen(
        kitchen_targets(task), kind, num_transitions, seed, progress=progress
    )
    attrs = generated_attrs(
        task.name,
        seed,
        f"stp scripted Franka controllers (D4RL kitchen-{kind} composition)",
        # said plainly in the file: D4RL's kitchen data are human demonstrations
        note="scripted demonstrations, not D4RL's human demonstrations",
        collection=json.dumps(collection.summary()),
    )
    return write_d4rl(path, arrays, attrs)
