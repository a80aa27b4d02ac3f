"""Scripted kitchen data in D4RL's layout, composed the way D4RL's kitchen files are.

These are scripted demonstrations, not D4RL's human (VR teleoperated) ones, which cannot
be regenerated. Each episode starts from FrankaKitchen's reset and runs the scripted
controllers of `stp.envs.kitchen_subtasks` through four distinct subtasks in a random
order, with per-episode N(0, sigma^2) action noise and per-attempt speeds, approach
points and grasp offsets. Which four follows D4RL's datasets (Fu et al. 2020):

- partial: undirected sequences; `PARTIAL_TARGET_SHARE` of the episodes do exactly the
  task's four targets, the rest four subtasks of the seven that are not all of them;
- mixed: every episode does one to three targets and other subtasks, never all four
  targets, so a planner must stitch pieces of episodes to score 4.

The hinge cabinet comes after the subtasks its open door blocks (`SHADED_BY_HINGE_DOOR`).

An unplanned completion (the arm knocking another object onto its goal) is kept and
counted; in a mixed episode the rows from the first state that satisfies all four targets
on are dropped, so the rule holds. Rows are D4RL's: observations = robot qpos (9) +
object qpos (21) as FrankaKitchen observes them + the task's 30-dim goal vector; actions
in [-1, 1]; rewards = targets satisfied in the row's state; `terminals` marks the last
row of each episode, as in D4RL's kitchen files; `timeouts` the last row of an episode
cut short by the requested size.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from stp.envs.kitchen import (
    OBS_ELEMENT_GOALS,
    OBS_ELEMENT_INDICES,
    kitchen_state,
    satisfied_task_count,
)
from stp.envs.kitchen_controller import CartesianController
from stp.envs.kitchen_subtasks import (
    MAX_ATTEMPTS,
    SUBTASKS,
    SubtaskScripts,
    SubtaskVariation,
    completed_subtasks,
)

if TYPE_CHECKING:
    from gymnasium_robotics.envs.franka_kitchen import KitchenEnv

KITCHEN_KINDS = ("mixed", "partial")
SUBTASKS_PER_EPISODE = 4  # D4RL's kitchen demonstrations each do four subtasks
PARTIAL_TARGET_SHARE = 0.3  # partial episodes that do exactly the four targets
ACTION_NOISE = (0.02, 0.1)  # per-episode range of the action noise's standard deviation
MAX_EPISODE_STEPS = 600  # a bound on a scripted episode, retries included
# The hinge cabinet's right door swings out in front of the slide cabinet's handle and
# over knob 4: after it, both failed every time (measured, 6 of 6), so plans open it
# after them.
SHADED_BY_HINGE_DOOR = ("slide cabinet", "top burner")


@dataclass
class KitchenCollection:
    """What a collection did, per episode, for the file's attributes and reports."""

    planned: list[list[str]] = field(default_factory=list)  # the subtasks asked for
    completed: list[list[str]] = field(default_factory=list)  # done at the episode's end
    unplanned: list[list[str]] = field(default_factory=list)  # done without being asked
    lengths: list[int] = field(default_factory=list)
    attempts: Counter = field(default_factory=Counter)  # subtask -> attempts made
    successes: Counter = field(default_factory=Counter)  # subtask -> attempts that did it
    steps: dict[str, list[int]] = field(default_factory=dict)  # subtask -> steps per success
    targets_completed: list[int] = field(default_factory=list)  # most targets in one state

    def summary(self) -> dict[str, object]:
        """Counts for the file's attributes (plain JSON types)."""
        return {
            "episodes": len(self.lengths),
            "episodes_by_targets_completed": {
                str(k): int(v) for k, v in sorted(Counter(self.targets_completed).items())
            },
            "unplanned_completions": int(sum(len(u) for u in self.unplanned)),
            "subtask_success_rate": {
                t: round(self.successes[t] / self.attempts[t], 3) for t in sorted(self.attempts)
            },
        }


def goal_vector(targets: list[str]) -> np.ndarray:
    """D4RL's goal vector (30,): each target's goal at its indices, zero elsewhere."""
    goal = np.zeros(30)
    for target in targets:
        goal[OBS_ELEMENT_INDICES[target]] = OBS_ELEMENT_GOALS[target]
    return goal


def episode_plan(kind: str, targets: list[str], rng: np.random.Generator) -> list[str]:
    """Four distinct subtasks in a random order, chosen by D4RL's rule for `kind`."""
    others = [t for t in SUBTASKS if t not in targets]
    if kind == "partial":
        if rng.random() < PARTIAL_TARGET_SHARE:
            chosen = list(targets)
        else:
            while sorted(chosen := list(rng.choice(SUBTASKS, 4, replace=False))) == sorted(targets):
                pass
    elif kind == "mixed":
        # as many targets as the other subtasks leave room for, and never all four
        lowest = max(1, SUBTASKS_PER_EPISODE - len(others))
        count = int(rng.integers(lowest, SUBTASKS_PER_EPISODE))
        chosen = list(rng.choice(targets, count, replace=False)) + list(
            rng.choice(others, SUBTASKS_PER_EPISODE - count, replace=False)
        )
    else:
        raise ValueError(f"unknown kitchen dataset kind {kind!r}; use mixed or partial")
    return ordered_plan(chosen, rng)


def ordered_plan(subtasks: list[str], rng: np.random.Generator) -> list[str]:
    """`subtasks` in a random order in which the hinge cabinet comes after what it shades."""
    plan = [str(t) for t in rng.permutation(subtasks)]
    if "hinge cabinet" in plan:  # opened, its door blocks the way to what it shades
        plan.remove("hinge cabinet")
        after = max((plan.index(t) + 1 for t in SHADED_BY_HINGE_DOOR if t in plan), default=0)
        plan.insert(int(rng.integers(after, len(plan) + 1)), "hinge cabinet")
    return plan


def make_collection_env() -> KitchenEnv:
    """FrankaKitchen-v1 as D4RL recorded: nothing removed or ended when a task is done."""
    import gymnasium_robotics

    import stp.envs.kitchen  # noqa: F401  (the mujoco patch FrankaKitchen needs)

    gym.register_envs(gymnasium_robotics)
    env = gym.make(
        "FrankaKitchen-v1",
        remove_task_when_completed=False,
        terminate_on_tasks_completed=False,
        disable_env_checker=True,
    )
    return env.unwrapped  # no step limit: episodes end with their scripts


def collect_kitchen(
    targets: list[str],
    kind: str,
    num_transitions: int,
    seed: int,
    progress: bool = True,
) -> tuple[dict[str, np.ndarray], KitchenCollection]:
    """Collect `num_transitions` rows of D4RL kitchen data (see the module docstring)."""
    if kind not in KITCHEN_KINDS:
        raise ValueError(f"unknown kitchen dataset kind {kind!r}; use mixed or partial")
    rng = np.random.default_rng(seed)
    env = make_collection_env()
    goal = goal_vector(targets)
    record = KitchenCollection()
    keys = ("states", "actions", "satisfied", "ends", "cuts")
    parts: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    collected = 0
    bar = tqdm(total=num_transitions, desc=f"kitchen-{kind}", disable=not progress)
    while collected < num_transitions:
        plan = episode_plan(kind, targets, rng)
        states, actions = run_episode(env, plan, rng, record)
        satisfied = satisfied_task_count(states, targets)  # D4RL's reward of each row
        if kind == "mixed":  # drop the rows from the first all-targets state on
            full = np.flatnonzero(satisfied >= len(targets))
            if len(full):
                states, actions, satisfied = (a[: full[0]] for a in (states, actions, satisfied))
        keep = min(len(states), num_transitions - collected)
        if keep == 0:
            continue
        ends = np.zeros(keep, dtype=bool)
        cuts = np.zeros(keep, dtype=bool)
        (ends if keep == len(states) else cuts)[-1] = True
        rows = (states[:keep], actions[:keep], satisfied[:keep], ends, cuts)
        for key, value in zip(keys, rows, strict=True):
            parts[key].append(value)
        record.lengths.append(keep)
        record.targets_completed.append(int(satisfied[:keep].max()))
        collected += keep
        bar.update(keep)
    bar.close()
    env.close()
    states = np.concatenate(parts["states"])
    observations = np.concatenate([states, np.tile(goal, (len(states), 1))], axis=1)
    arrays = {
        "observations": observations.astype(np.float32),
        "actions": np.concatenate(parts["actions"]).astype(np.float32),
        "rewards": np.concatenate(parts["satisfied"]).astype(np.float32),
        "terminals": np.concatenate(parts["ends"]),
        "timeouts": np.concatenate(parts["cuts"]),
    }
    return arrays, record


def run_episode(
    env: KitchenEnv, plan: list[str], rng: np.random.Generator, record: KitchenCollection
) -> tuple[np.ndarray, np.ndarray]:
    """One scripted episode doing `plan`: its states (T, 30), each as observed when its
    action was chosen, and its actions (T, 9); `record` gets its completions and
    per-subtask counts."""
    observation, _ = env.reset(seed=int(rng.integers(2**31)))
    states: list[np.ndarray] = []
    actions: list[np.ndarray] = []
    for action in scripted_actions(env, plan, rng, record):
        states.append(kitchen_state(observation["observation"]))
        actions.append(action)
        observation, *_ = env.step(action)
        if len(actions) >= MAX_EPISODE_STEPS:
            break
    completed = completed_subtasks(env.data.qpos)
    record.planned.append(plan)
    record.completed.append(completed)
    record.unplanned.append([t for t in completed if t not in plan])
    return np.array(states).reshape(-1, 30), np.array(actions).reshape(-1, 9)


def scripted_actions(
    env: KitchenEnv, plan: list[str], rng: np.random.Generator, record: KitchenCollection
) -> Iterator[np.ndarray]:
    """The noisy actions that do `plan` in the just-reset FrankaKitchen `env` (unwrapped),
    each subtask tried up to MAX_ATTEMPTS times; the caller steps `env` with each one.

    The episode's noise level is drawn first, then per attempt its variation and per step
    its noise, all from `rng`; `record` counts the attempts and their successes.
    """
    noise = rng.uniform(*ACTION_NOISE)
    controller = CartesianController(env.model, env.data, env.robot_env.frame_skip)
    scripts = SubtaskScripts(env.model, env.data, controller)
    steps = 0
    for task in plan:
        for _ in range(MAX_ATTEMPTS):
            script = scripts.script(task, SubtaskVariation.sample(rng))
            record.attempts[task] += 1
            start = steps
            while True:
                try:
                    action = next(script)
                except StopIteration as finished:
                    done = bool(finished.value)
                    break
                steps += 1
                yield np.clip(action + rng.normal(0.0, noise, 9), -1.0, 1.0)
            if done:
                record.successes[task] += 1
                record.steps.setdefault(task, []).append(steps - start)
                break
