"""Tiny Kitchen and Adroit datasets in exactly the layouts users have, made by code.

D4RL files carry the keys, dtypes, dimensions and attributes D4RL ships (its kitchen
and hand_dapg generation scripts). Minari datasets are recorded by Minari's own
`DataCollector` (which needs jax: `pip install "minari[create]"`, in the dev extra)
wrapped around the real environments, replaying the D4RL episodes' actions as Minari
made `D4RL/kitchen/*-v2` and `D4RL/<tool>/expert-v2`: kitchen from the same reset seed
(with the same mid-episode edits), Adroit from each episode's first env state (the
`initial_state_dict` reset option), recording `infos` with `success` and the env
`state` as Minari's Adroit script did. Actions are random; kitchen episodes move some target
objects onto their goals midway (`place_on_goal`), so rewards are not all zero.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import h5py
import numpy as np
import pytest

from stp.envs.kitchen import OBS_ELEMENT_GOALS, OBS_ELEMENT_INDICES
from stp.tasks import get_task

KITCHEN_LENGTHS = (40, 48)  # H = 32, M = 4 needs 32 steps (a quarter of a plan)
ADROIT_LENGTHS = (36, 30)  # H = 32, M = 2 needs 16
KITCHEN_PLACED = {10: "microwave", 25: "light switch"}  # step -> target put on its goal
# Minari replayed D4RL's kitchen demonstrations with these settings (its metadata).
MINARI_KITCHEN_KWARGS = {"remove_task_when_completed": False, "max_episode_steps": 450}


@dataclass(frozen=True)
class KitchenEpisode:
    seed: int  # the reset seed (replayed for Minari)
    observations: np.ndarray  # (T + 1, 59) FrankaKitchen-v1 observations
    actions: np.ndarray  # (T, 9)
    rewards: np.ndarray  # (T,) as the environment returned them


def place_on_goal(env: gym.Env, target: str) -> None:
    """Move `target`'s joints onto FrankaKitchen's goal for it, at rest."""
    kitchen = env.unwrapped
    qpos, qvel = kitchen.data.qpos.copy(), kitchen.data.qvel.copy()
    qpos[OBS_ELEMENT_INDICES[target]] = OBS_ELEMENT_GOALS[target]
    kitchen.robot_env.set_state(qpos, np.zeros_like(qvel))


def make_kitchen(targets: list[str]) -> gym.Env:
    """FrankaKitchen-v1 with the targets and the settings Minari recorded it with."""
    import stp.envs.kitchen  # noqa: F401  (the mujoco patch FrankaKitchen needs)

    return gym.make(
        "FrankaKitchen-v1",
        tasks_to_complete=targets,
        disable_env_checker=True,
        **MINARI_KITCHEN_KWARGS,
    )


def play_kitchen(
    env: gym.Env, targets: list[str], seed: int, actions: np.ndarray | int
) -> KitchenEpisode:
    """One episode from `reset(seed)`: `actions` replayed, or that many random ones;
    the targets in KITCHEN_PLACED are put on their goals before their step."""
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    length = actions if isinstance(actions, int) else len(actions)
    observations, taken, rewards = [np.array(obs["observation"])], [], []
    for t in range(length):
        if KITCHEN_PLACED.get(t) in targets:
            place_on_goal(env, KITCHEN_PLACED[t])
        action = env.action_space.sample() if isinstance(actions, int) else actions[t]
        obs, reward, _, _, _ = env.step(action)
        observations.append(np.array(obs["observation"]))
        taken.append(action)
        rewards.append(reward)
    return KitchenEpisode(seed, np.array(observations), np.array(taken), np.array(rewards))


def kitchen_rollouts(targets: list[str], seed: int = 0) -> list[KitchenEpisode]:
    """Random-action FrankaKitchen-v1 episodes as Minari recorded them (no task removal)."""
    env = make_kitchen(targets)
    episodes = [play_kitchen(env, targets, seed + i, n) for i, n in enumerate(KITCHEN_LENGTHS)]
    env.close()
    return episodes


def positions(observations: np.ndarray) -> np.ndarray:
    """FrankaKitchen-v1 rows (..., 59) -> D4RL's qp ++ obj_qp (..., 30): no velocities."""
    return np.concatenate([observations[..., :9], observations[..., 18:39]], axis=-1)


def write_hdf5(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    """Write as D4RL's scripts did: gzip-compressed arrays, plain scalars (metadata)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        for key, value in arrays.items():
            if np.ndim(value) == 0:
                f[key] = value
            else:
                f.create_dataset(key, data=value, compression="gzip")
    return path


def d4rl_goal_vector(targets: list[str]) -> np.ndarray:
    """D4RL's `_get_task_goal`: each target's goal at its indices, zero elsewhere."""
    goal = np.zeros(30)
    for target in targets:
        goal[OBS_ELEMENT_INDICES[target]] = OBS_ELEMENT_GOALS[target]
    return goal


def d4rl_kitchen_reward(row: np.ndarray, targets: list[str]) -> float:
    """D4RL's `_get_reward_n_score` on one 60-dim row, without task removal (Markovian)."""
    qp, obj_qp, goal = row[:9], row[9:30], row[30:]
    return float(
        sum(
            np.linalg.norm(obj_qp[OBS_ELEMENT_INDICES[t] - len(qp)] - goal[OBS_ELEMENT_INDICES[t]])
            < 0.3
            for t in targets
        )
    )


def write_d4rl_kitchen(path: Path, task_name: str, episodes: list[KitchenEpisode]) -> Path:
    """A D4RL kitchen file as D4RL's generate_kitchen_datasets.py wrote it (float32, no attrs)."""
    targets = list(get_task(task_name).env_kwargs["tasks_to_complete"])
    goal = d4rl_goal_vector(targets)
    rows, actions, ends, demo = [], [], [], []
    for index, episode in enumerate(episodes):
        states = positions(episode.observations[:-1])  # D4RL keeps one row per action
        rows.append(np.concatenate([states, np.tile(goal, (len(states), 1))], axis=1))
        actions.append(episode.actions)
        ends.append(np.arange(len(states)) == len(states) - 1)
        demo.append(np.full(len(states), index))
    observations = np.concatenate(rows).astype("float32")
    rewards = [d4rl_kitchen_reward(row, targets) for row in observations]
    arrays = {
        "observations": observations,
        "actions": np.concatenate(actions).astype("float32"),
        "rewards": np.array(rewards, dtype="float32"),
        "terminals": np.concatenate(ends).astype("float32"),
        "timeouts": np.zeros(len(observations), dtype=bool),
        "infos": np.concatenate(demo),
    }
    return write_hdf5(path, arrays)


def write_minari_kitchen(dataset_id: str, task_name: str, episodes: list[KitchenEpisode]) -> None:
    """A Minari kitchen dataset (dict observations) into $MINARI_DATASETS_PATH: the
    episodes replayed in FrankaKitchen-v1 under Minari's DataCollector."""
    targets = list(get_task(task_name).env_kwargs["tasks_to_complete"])
    collector = _collector(make_kitchen(targets))
    for episode in episodes:
        replayed = play_kitchen(collector, targets, episode.seed, episode.actions)
        np.testing.assert_array_equal(replayed.observations, episode.observations)
    _create(collector, dataset_id)


@dataclass(frozen=True)
class AdroitEpisodes:
    observations: list[np.ndarray]  # per episode (T + 1, obs_dim)
    actions: list[np.ndarray]  # per episode (T, act_dim)
    rewards: list[np.ndarray]
    states: list[dict[str, np.ndarray]]  # per episode: env-state key -> (T + 1, ...)


def adroit_rollouts(task_name: str, seed: int = 0) -> AdroitEpisodes:
    """Random-action episodes of the task's AdroitHand*-v1 environment."""
    env = get_task(task_name).make_env()
    result = AdroitEpisodes([], [], [], [])
    for i, length in enumerate(ADROIT_LENGTHS):
        obs, _ = env.reset(seed=seed + i)
        env.action_space.seed(seed + i)
        observations, actions, rewards = [obs], [], []
        states = {k: [np.array(v)] for k, v in env.unwrapped.get_env_state().items()}
        for _ in range(length):
            action = env.action_space.sample()
            obs, reward, _, _, _ = env.step(action)
            observations.append(obs)
            actions.append(action)
            rewards.append(reward)
            for key, value in env.unwrapped.get_env_state().items():
                states[key].append(np.array(value))
        result.observations.append(np.array(observations))
        result.actions.append(np.array(actions))
        result.rewards.append(np.array(rewards))
        result.states.append({k: np.array(v) for k, v in states.items()})
    env.close()
    return result


def write_d4rl_adroit(path: Path, episodes: AdroitEpisodes) -> Path:
    """An expert-v1 file as D4RL's hand_dapg script wrote it: float32 arrays, bool flags,
    infos/<env state> (qpos, qvel, ...), action statistics and string metadata."""
    lengths = [len(a) for a in episodes.actions]
    timeouts = np.concatenate([np.arange(n) == n - 1 for n in lengths])
    actions = np.concatenate(episodes.actions).astype(np.float32)
    arrays = {
        "observations": np.concatenate([o[:-1] for o in episodes.observations]).astype("f4"),
        "actions": actions,
        "rewards": np.concatenate(episodes.rewards).astype(np.float32),
        "terminals": np.zeros(len(actions), dtype=np.bool_),
        "timeouts": timeouts,
        "infos/action_mean": actions,
        "infos/action_log_std": np.zeros_like(actions),
        **{
            f"infos/{key}": np.concatenate([s[key][:-1] for s in episodes.states]).astype("f4")
            for key in episodes.states[0]  # the state each action was taken in
        },
        "metadata/algorithm": np.bytes_("DAPG"),
        "metadata/policy/nonlinearity": np.bytes_("tanh"),
    }
    return write_hdf5(path, arrays)


def write_minari_adroit(dataset_id: str, task_name: str, episodes: AdroitEpisodes) -> None:
    """A Minari expert-v2 style dataset (flat observations, infos with success and state):
    each episode replayed from its first state under Minari's DataCollector."""
    collector = _collector(get_task(task_name).make_env(), adroit_step_data())
    for i, actions in enumerate(episodes.actions):
        first = {key: states[0] for key, states in episodes.states[i].items()}
        collector.reset(seed=i, options={"initial_state_dict": first})
        for action in actions:
            collector.step(action)
    _create(collector, dataset_id)


def adroit_step_data():
    """Minari's Adroit step callback: `infos` gain the env state (qpos, qvel, ...), and
    `success` (absent from reset's info) is False at the first observation."""
    from minari import StepDataCallback

    class AdroitStepData(StepDataCallback):
        def __call__(self, env, **kwargs):
            data = super().__call__(env, **kwargs)
            data["info"] = {
                "success": np.bool_(data["info"].get("success", False)),
                "state": env.unwrapped.get_env_state(),
            }
            return data

    return AdroitStepData


def _collector(env: gym.Env, step_data=None):
    """`env` under Minari's DataCollector, writing HDF5 (with `infos` for a callback)."""
    import minari

    kwargs = {"step_data_callback": step_data, "record_infos": True} if step_data else {}
    return minari.DataCollector(env, data_format="hdf5", **kwargs)


def _create(collector, dataset_id: str) -> None:
    """The collected episodes as Minari dataset `dataset_id`; then close the collector."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # no eval_env, no reference scores: tests only
        collector.create_dataset(dataset_id, algorithm_name="random", author="stp tests")
    collector.close()


@dataclass(frozen=True)
class UserData:
    """Where the fixtures are, as a user would keep them: D4RL's cache folder holding
    D4RL's file names, and a Minari root holding the tasks' own dataset ids."""

    d4rl_dir: Path  # what $D4RL_DATASET_DIR would be
    minari_root: Path  # what $MINARI_DATASETS_PATH would be
    # The episodes behind each kitchen task's data.
    kitchen: dict[str, list[KitchenEpisode]] = field(repr=False)

    def d4rl_file(self, task_name: str) -> Path:
        """Where D4RL keeps the task's file (its download URL's last part)."""
        task = get_task(task_name)
        return self.d4rl_dir / str(task.d4rl_url).rsplit("/", 1)[-1]


USER_DATA_TASKS = ("kitchen-mixed", "kitchen-partial", "pen-expert", "door-expert")


def build_user_data(root: Path) -> UserData:
    """D4RL files and Minari datasets for both kitchen tasks, pen and door (a few seconds)."""
    pytest.importorskip("minari")
    pytest.importorskip(
        "jax", reason='Minari\'s DataCollector needs jax: pip install "minari[create]"'
    )
    data = UserData(d4rl_dir=root / "d4rl", minari_root=root / "minari", kitchen={})
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MINARI_DATASETS_PATH", str(data.minari_root))
        for seed, name in enumerate(USER_DATA_TASKS):
            task = get_task(name)
            assert task.minari_id is not None
            if task.domain == "kitchen":
                targets = list(task.env_kwargs["tasks_to_complete"])
                episodes = data.kitchen[name] = kitchen_rollouts(targets, seed=10 * seed)
                write_d4rl_kitchen(data.d4rl_file(name), name, episodes)
                write_minari_kitchen(task.minari_id, name, episodes)
            else:
                adroit = adroit_rollouts(name, seed=10 * seed)
                write_d4rl_adroit(data.d4rl_file(name), adroit)
                write_minari_adroit(task.minari_id, name, adroit)
    return data
