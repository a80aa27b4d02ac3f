"""The paper's tasks: environment, planning settings, episode length and D4RL references.

Planning settings follow the paper (appendix "Planning horizon and stride" and
"Inference settings"): H and M per domain, K = 2 for AntMaze and 3 elsewhere, C = 30.
Reference returns are D4RL's, used for the normalised score 100 * (R - min) / (max - min).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import gymnasium as gym

D4RL_URL = "http://rail.eecs.berkeley.edu/datasets/offline_rl"  # D4RL's dataset server

FeasibilityMode = Literal["any", "prefix", "count"]  # Psi's rules, see envs/maze.py
# How the critic target continues past an episode that timed out (data/windows.py)
TimeoutTail = Literal["none", "mean"]


@dataclass(frozen=True)
class TaskSpec:
    """Everything the pipeline needs to know about one benchmark task."""

    name: str  # our task name, D4RL style, e.g. "maze2d-umaze"
    domain: str  # "maze2d", "antmaze", "locomotion", "kitchen" or "adroit"
    env_id: str  # Gymnasium id of the evaluation environment (gymnasium-robotics / MuJoCo)
    horizon: int  # H: planned states per plan, the current state included
    stride: int  # M: environment steps between consecutive planned states
    sampling_steps: int  # K: shortcut steps per plan (d = 1/K)
    candidates: int  # C: candidate plans scored per planning step
    episode_length: int  # evaluation episode length in environment steps
    # D4RL reference returns of a random policy and of an expert (None: a user's dataset
    # without them, scored by its raw return)
    ref_min_score: float | None
    ref_max_score: float | None
    d4rl_name: str  # D4RL dataset name (file <name>.hdf5 under ~/.d4rl/datasets)
    minari_id: str | None  # Minari dataset id, when Minari hosts this dataset
    # how `stp data generate` collects its data: "waypoints" (maze2d), "sac" (locomotion),
    # "ant-waypoints" (antmaze), "kitchen-scripts" (scripted Franka controllers, not
    # D4RL's human demonstrations), None (only users' files)
    collector: str | None
    # D4RL's download URL; D4RL caches the file under its last part (see data/paths.py).
    d4rl_url: str | None = None
    maze: str | None = None  # maze layout name ("umaze", "medium", "large") for mazes
    discount: float = 0.99  # gamma of the critic's return-to-go target
    reward_shift: float = 0.0  # added to every reward in the critic target (mazes: -1)
    absorbing_end: bool = False  # critic treats an episode's last state as absorbing (mazes)
    terminal_penalty: float = 0.0  # added to a terminal step's reward in the critic target
    relative_xy: bool = False  # inverse dynamics ignores the absolute position (mazes)
    reports_success: bool = True  # the env sets info["success"]; False prints success n/a
    train_steps: int = 6000  # gradient steps when --steps is not given (cpu preset)
    width: int | None = None  # DiT width when --width is not given (cpu preset; None: its 64)
    # x, y weight in the shortcut loss under the cpu preset (see ShortcutObjectiveConfig)
    position_weight: float = 1.0
    # the inverse dynamics' own batch and learning rate when --id-batch-size / --id-lr are
    # not given (None: the planner's --batch-size / --lr)
    id_batch_size: int | None = None
    id_lr: float | None = None
    velocity_dims: tuple[int, ...] = ()  # observation dims zeroed where a plan rests (mazes)
    # Psi's rule when --feasibility-mode is not given (see PlannerConfig.feasibility_mode)
    feasibility_mode: FeasibilityMode = "any"
    # --warm-start-shift when not given: move the previous plan one environment step on
    # before the warm start (see PlannerConfig.warm_start_shift)
    warm_start_shift: bool = False
    # --timeout-tail when not given (see TrainConfig.timeout_tail)
    timeout_tail: TimeoutTail = "none"
    # --top-actions when not given (see PlannerConfig.top_actions)
    top_actions: int = 1
    env_kwargs: dict = field(default_factory=dict)  # extra gym.make arguments
    # AntMaze only: "d4rl" (D4RL's ant and maze, where D4RL's files and ours were
    # recorded) or "gymnasium-robotics" (where Minari's were); a run records which.
    environment: str | None = None
    # Minari datasets as tasks (`minari:<id>`): the recording environment's EnvSpec JSON
    # and the packages Minari says it needs
    env_spec: str | None = None
    requirements: tuple[str, ...] = ()

    @property
    def normalized(self) -> bool:
        """Whether scores are D4RL-normalised (else they are raw returns)."""
        return self.ref_min_score is not None and self.ref_max_score is not None

    def normalize_score(self, episode_return: float) -> float:
        """D4RL normalised score (x100); the return itself without reference returns."""
        if self.ref_min_score is None or self.ref_max_score is None:
            return float(episode_return)
        span = self.ref_max_score - self.ref_min_score
        return 100.0 * (episode_return - self.ref_min_score) / span

    def make_env(self) -> gym.Env:
        """A fresh evaluation environment, truncated at `episode_length`."""
        return _ENV_FACTORIES[self.domain](self)


def _make_maze2d(spec: TaskSpec) -> gym.Env:
    from stp.envs.maze import make_maze2d_env

    assert spec.maze is not None
    return make_maze2d_env(spec.maze, spec.episode_length)


def _make_antmaze(spec: TaskSpec) -> gym.Env:
    assert spec.maze is not None
    if spec.environment == "gymnasium-robotics":  # where Minari's antmaze data were recorded
        from stp.envs.gym_antmaze import make_gym_antmaze_env

        return make_gym_antmaze_env(spec.maze, spec.episode_length)
    if spec.environment not in (None, "d4rl"):
        raise ValueError(f"unknown AntMaze environment {spec.environment!r}")
    from stp.envs.antmaze import make_antmaze_env

    return make_antmaze_env(spec.maze, spec.episode_length)


def _make_kitchen(spec: TaskSpec) -> gym.Env:
    from stp.envs.kitchen import make_kitchen_env

    return make_kitchen_env(spec.env_id, spec.episode_length, **spec.env_kwargs)


ADROIT_REWARD_NOTE = (
    "gymnasium-robotics changed the dense rewards of AdroitHand{Door,Hammer,Relocate}-v1 in "
    "its 1.2.1 without a new version (its PR 220), so returns may not compare with those "
    "recorded under 1.2.0 or with D4RL's reference returns"
)


def _make_gym(spec: TaskSpec) -> gym.Env:
    import gymnasium_robotics

    from stp.envs.mujoco_warnings import drop_gymnasium_model_deprecation

    drop_gymnasium_model_deprecation()

    if spec.domain == "adroit" and not spec.env_id.startswith("AdroitHandPen"):
        warnings.warn(ADROIT_REWARD_NOTE, stacklevel=2)  # once per process

    gym.register_envs(gymnasium_robotics)
    return gym.make(spec.env_id, max_episode_steps=spec.episode_length, **spec.env_kwargs)


def _make_recorded(spec: TaskSpec) -> gym.Env:
    from stp.envs.recorded import make_recorded_env

    assert spec.env_spec is not None and spec.minari_id is not None
    return make_recorded_env(
        spec.env_spec, spec.episode_length, spec.minari_id, list(spec.requirements)
    )


_ENV_FACTORIES: dict[str, Callable[[TaskSpec], gym.Env]] = {
    "minari": _make_recorded,
    "maze2d": _make_maze2d,
    "antmaze": _make_antmaze,
    "locomotion": _make_gym,
    "kitchen": _make_kitchen,
    "adroit": _make_gym,
}


def _maze2d_tasks() -> list[TaskSpec]:
    """D4RL maze2d on PointMaze: U-Maze, Medium, Large."""
    tasks: list[TaskSpec] = []
    maze_refs = {
        "umaze": ("UMaze", 300, 23.85, 161.86),
        "medium": ("Medium", 600, 13.13, 277.39),
        "large": ("Large", 800, 6.7, 273.99),
    }
    for maze, (gym_name, length, lo, hi) in maze_refs.items():
        tasks.append(
            TaskSpec(
                name=f"maze2d-{maze}",
                domain="maze2d",
                env_id=f"PointMaze_{gym_name}-v3",
                horizon=32,
                stride=15,
                sampling_steps=3,
                candidates=30,
                episode_length=length,
                ref_min_score=lo,
                ref_max_score=hi,
                d4rl_name=f"maze2d-{maze}-sparse-v1",
                minari_id=f"D4RL/pointmaze/{maze}-v2",
                collector="waypoints",
                maze=maze,
                # Diffusion Veteran's maze target: reward - 1, gamma = 1 (minus the steps
                # to the goal), on goal-directed paths (data/maze_paths.py).
                discount=1.0,
                reward_shift=-1.0,
                absorbing_end=True,
                relative_xy=True,
                velocity_dims=(2, 3),
                # Large trains 24k steps, the others 6k (docs/design.md, "Training length
                # and the AntMaze position weight").
                train_steps=24_000 if maze == "large" else 6000,
            )
        )
    return tasks


def _antmaze_tasks() -> list[TaskSpec]:
    """D4RL's antmaze-v2 in D4RL's own ant and maze: medium and large, play and diverse."""
    tasks: list[TaskSpec] = []
    for size in ("medium", "large"):
        for kind in ("play", "diverse"):
            # AntMaze-Large's C is not given in the paper; 30 is kept (see README).
            # Evaluation: D4RL's antmaze-v2 environment (envs/antmaze.py); data:
            # generated the D4RL way under D4RL's physics (data/generate/antmaze.py).
            tasks.append(
                TaskSpec(
                    name=f"antmaze-{size}-{kind}",
                    domain="antmaze",
                    env_id=f"antmaze-{size}-v2 (D4RL's ant and maze, stp.envs.antmaze)",
                    horizon=40,
                    stride=25,
                    sampling_steps=2,
                    candidates=30,
                    episode_length=1000,
                    ref_min_score=0.0,
                    ref_max_score=1.0,
                    d4rl_name=f"antmaze-{size}-{kind}-v2",
                    minari_id=f"D4RL/antmaze/{size}-{kind}-v1",
                    collector="ant-waypoints",
                    maze=size,
                    # reward - 1 with an absorbing goal (the arrival is terminal): minus the
                    # discounted steps to the goal, -1 / (1 - gamma) for a path that never
                    # gets there. gamma = 0.997 keeps plans that arrive in 500 steps
                    # (-259) apart from those that never do (-333).
                    discount=0.997,
                    reward_shift=-1.0,
                    absorbing_end=True,
                    relative_xy=True,
                    velocity_dims=tuple(range(15, 29)),  # qvel in D4RL's 29-dim layout
                    # The cpu preset weighs x, y 30 : 1 and trains 24k steps; the paper
                    # preset keeps the plain MSE (docs/design.md, "Training length and
                    # the AntMaze position weight").
                    train_steps=24_000,
                    position_weight=30.0,
                    # h on 256 tuples per step at lr 1e-3: with the planner's 64 at 3e-4
                    # it follows the plans' subgoals worse; 95.3 against 74.7 on
                    # medium-play (docs/design.md, "The inverse dynamics' batch").
                    id_batch_size=256,
                    id_lr=1e-3,
                    environment="d4rl",
                    # When every candidate touches a wall, the plan clear for the most
                    # tokens wins: chosen on episode seeds 1000..1019 of medium-play and
                    # large-play (docs/design.md, "Feasibility penalty Psi").
                    feasibility_mode="prefix",
                )
            )
    return tasks


def _locomotion_tasks() -> list[TaskSpec]:
    """D4RL's MuJoCo medium and medium-replay files on Gymnasium's v5 robots."""
    tasks: list[TaskSpec] = []
    loco_refs = {
        "hopper": ("Hopper-v5", -20.272305, 3234.3),
        "walker2d": ("Walker2d-v5", 1.629008, 4592.3),
        "halfcheetah": ("HalfCheetah-v5", -280.178953, 12135.0),
    }
    for robot, (env_id, lo, hi) in loco_refs.items():
        for kind in ("medium", "medium-replay"):
            tasks.append(
                TaskSpec(
                    name=f"{robot}-{kind}",
                    domain="locomotion",
                    env_id=env_id,
                    horizon=4,
                    stride=1,
                    sampling_steps=3,
                    candidates=30,
                    episode_length=1000,
                    ref_min_score=lo,
                    ref_max_score=hi,
                    d4rl_name=f"{robot}-{kind}-v2",
                    minari_id=f"mujoco/{robot}/medium-v0" if kind == "medium" else None,
                    collector="sac",
                    d4rl_url=f"{D4RL_URL}/gym_mujoco_v2/{robot}_{kind.replace('-', '_')}-v2.hdf5",
                    # Critic target of Diffusion Veteran's locomotion pipeline, the planner
                    # whose H / M table STP uses: gamma 0.997 and -100 on falling.
                    discount=0.997,
                    terminal_penalty=-100.0,
                    reports_success=False,  # a score, not a goal
                    # 24k steps, not 6k (docs/design.md, "Training length and the
                    # AntMaze position weight").
                    train_steps=24_000,
                    # With M = 1 the unshifted warm start pulls each plan a step behind:
                    # halfcheetah-medium 14.6 unshifted, 37.2 shifted (docs/design.md,
                    # "Warm start").
                    warm_start_shift=True,
                    # A timed-out window's return continues at its episode's mean reward:
                    # hopper-medium 80.8 without, 91.5 with (docs/design.md, "Critic target").
                    timeout_tail="mean",
                    # The mean first action of the 10 best of 30 plans, not the best plan's:
                    # SAC's data hold sampled actions, and one plan carries their noise
                    # (docs/design.md, "Top actions").
                    top_actions=10,
                )
            )
    return tasks


def _kitchen_tasks() -> list[TaskSpec]:
    """FrankaKitchen with D4RL's kitchen-mixed and kitchen-partial targets."""
    tasks: list[TaskSpec] = []
    # D4RL: kitchen-mixed is KitchenMicrowaveKettleBottomBurnerLightV0, kitchen-partial
    # KitchenMicrowaveKettleLightSliderV0 (targets, and the file D4RL downloads).
    kitchen_tasks = {
        "mixed": (
            ["microwave", "kettle", "bottom burner", "light switch"],
            "kitchen_microwave_kettle_bottomburner_light-v0.hdf5",
        ),
        "partial": (
            ["microwave", "kettle", "light switch", "slide cabinet"],
            "kitchen_microwave_kettle_light_slider-v0.hdf5",
        ),
    }
    for kind, (kitchen_goal, d4rl_file) in kitchen_tasks.items():
        tasks.append(
            TaskSpec(
                name=f"kitchen-{kind}",
                domain="kitchen",
                env_id="FrankaKitchen-v1",
                horizon=32,
                stride=4,
                sampling_steps=3,
                candidates=30,
                episode_length=280,
                ref_min_score=0.0,
                ref_max_score=4.0,
                d4rl_name=f"kitchen-{kind}-v0",
                minari_id=f"D4RL/kitchen/{kind}-v2",
                # D4RL's are human demonstrations; stp generates scripted ones instead
                collector="kitchen-scripts",
                d4rl_url=f"{D4RL_URL}/kitchen/{d4rl_file}",
                # The four targets; envs/kitchen.py adds D4RL's episode rules.
                env_kwargs={"tasks_to_complete": kitchen_goal},
                # FrankaKitchen-v1 reports completed subtasks, not info["success"].
                reports_success=False,
                # 24k steps: on episode seeds 1000..1019 seed 0 scored 1.2 / 7.5 / 15.0 /
                # 11.2 (partial) and 1.2 / 1.2 / 7.5 / 8.8 (mixed) at 6k / 12k / 18k / 24k,
                # and 8.8 at 48k on partial (docs/design.md, "The inverse dynamics' batch").
                train_steps=24_000,
                # A DiT of width 128, not the cpu preset's 64: seed 0 on partial scored 38.8
                # against 11.2 on those episodes at 24k; over 3 seeds on episodes 0..49 28.2
                # against 15.0, training 2.8x as long (docs/design.md).
                width=128,
                # h on 256 tuples per step at lr 1e-3, as AntMaze's: walking the data's own
                # subgoals it completes 2.4 / 1.6 targets per episode (partial / mixed;
                # the data 2.8 / 1.5), on the planner's 64 at 3e-4 0.8 / 0.6
                # (docs/design.md, "The inverse dynamics' batch").
                id_batch_size=256,
                id_lr=1e-3,
            )
        )
    return tasks


def _adroit_tasks() -> list[TaskSpec]:
    """Adroit's expert files (DAPG experts) on gymnasium-robotics' AdroitHand-v1."""
    tasks: list[TaskSpec] = []
    adroit_refs = {
        "pen": ("AdroitHandPen-v1", 100, 96.262799, 3076.8331017826877),
        "door": ("AdroitHandDoor-v1", 200, -56.512833, 2880.5693087298737),
        "hammer": ("AdroitHandHammer-v1", 200, -274.856578, 12794.134825156867),
        "relocate": ("AdroitHandRelocate-v1", 200, -6.425911, 4233.877797728884),
    }
    for tool, (env_id, length, lo, hi) in adroit_refs.items():
        tasks.append(
            TaskSpec(
                name=f"{tool}-expert",
                domain="adroit",
                env_id=env_id,
                horizon=32,
                stride=2,
                sampling_steps=3,
                candidates=30,
                episode_length=length,
                ref_min_score=lo,
                ref_max_score=hi,
                d4rl_name=f"{tool}-expert-v1",
                minari_id=f"D4RL/{tool}/expert-v2",
                collector=None,  # DAPG experts: read D4RL's or Minari's data
                d4rl_url=f"{D4RL_URL}/hand_dapg_v1/{tool}-expert-v1.hdf5",
            )
        )
    return tasks


TASKS: dict[str, TaskSpec] = {
    task.name: task
    for build in (_maze2d_tasks, _antmaze_tasks, _locomotion_tasks, _kitchen_tasks, _adroit_tasks)
    for task in build()
}


def get_task(name: str) -> TaskSpec:
    """The task called `name`, or a one-line error listing the known names."""
    try:
        return TASKS[name]
    except KeyError:
        known = ", ".join(TASKS)
        raise ValueError(
            f"unknown task {name!r}; known tasks: {known}, or minari:<dataset-id> for a "
            "local Minari dataset"
        ) from None
