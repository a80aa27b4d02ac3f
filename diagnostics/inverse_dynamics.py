"""Can a run's inverse dynamics steer? h(s_k, s_{k+M}) in closed loop on data states.

AntMaze: starts the environment in states taken from the run's training data (where
the data's ant covers at least `--min-move` in `--follow` steps: standing still says
nothing about steering) and, for `--follow` steps, acts with a_t = h(s_t, s_{k0+t+M}),
s_{k0+t+M} being the data's state M steps ahead of where the data was at time t: the
best subgoals a plan could give. Reports how far each way of acting ends from where the
data went, beside three yardsticks: standing still (zero actions), replaying the data's
own actions (what the simulator's chaos allows), and with `--behaviour` the SAC ant that
collected the data, walking towards the same subgoals' x, y. Also the models' open-loop
mean squared error on training tuples (the data's action noise is N(0, 0.2^2)).

Locomotion: starts the robot in `--starts` data states (x set to 0: the observation
leaves it out and no reward depends on it) and, for `--follow` steps or until it falls,
acts with a_t = h(s_t, s_{k0+t+M}), the data's own next states. Reports the reward per
step each way of acting earns beside the data's on the same steps, the share of starts
that fall, and how far (in the run's normalised units) the last state is from the data's.
With `--behaviour`, also whole episodes from the reset (`--episodes`, D4RL's score): the
SAC policy that collected the data, and h steered to the state that policy's sampled
action would reach from where the robot is (the simulator stepped ahead and put back),
so h follows reachable subgoals and its own error is all that separates the two.

Kitchen: plays the first `--starts` episodes of the data from the environment's reset
(where D4RL's and the generated episodes begin) under D4RL's protocol, acting with
a_t = h(s_t, s_{t+M}), s_{t+M} the episode's own state M steps on, and reports the
targets completed per episode, beside zero actions and the data's own actions, and how
close the robot's joints get to each subgoal (`diagnostics/plan_tracking.py` measures
the same for the planner's subgoals).

`--train-steps S` also trains a fresh inverse dynamics model for S steps (`--batch-size`,
`--lr`, `--hidden`, `--layers`; `--target xy` gives it the subgoal's x, y only) on the
same tuples; `--save-into DIR` then writes a copy of the run with that model in place,
so the planner can be evaluated with it (`stp evaluate DIR`).

    python diagnostics/inverse_dynamics.py runs/antmaze/antmaze-medium-play-seed0 \
        --behaviour --train-steps 20000 --batch-size 256 --lr 1e-3
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, cast

import gymnasium as gym
import numpy as np
import torch
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from torch import nn

from stp.data.episodes import Episodes
from stp.data.generate.ant_policy import ant_policy_path, load_ant_policy
from stp.data.generate.antmaze import actions_towards
from stp.data.generate.locomotion import behaviour_policy_path, load_behaviour_policy
from stp.data.paths import resolve_data_dir
from stp.data.windows import WindowDataset
from stp.envs.antmaze import AntMazeEnv, make_antmaze_env
from stp.envs.kitchen import FRANKA_ROBOT_POSITIONS
from stp.envs.rollout import action_bounds
from stp.models.inverse_dynamics import InverseDynamics
from stp.objectives.inverse_dynamics import inverse_dynamics_loss
from stp.runs.checkpoint import load_checkpoint, save_checkpoint
from stp.runs.run_dir import RunPaths, TrainedRun, load_run, read_config
from stp.tasks import TaskSpec
from stp.training.trainer import training_episodes, training_windows

if TYPE_CHECKING:
    from stable_baselines3 import SAC

# (raw state (D,), raw subgoal (D,), data index of the step) -> action
Policy = Callable[[np.ndarray, np.ndarray, int], np.ndarray]


def follow_data(
    policies: dict[str, Policy],
    episodes: Episodes,
    starts: np.ndarray,
    stride: int,
    follow: int,
    maze: str,
) -> dict[str, float]:
    """Mean x, y distance from the data's position after `follow` steps, per policy."""
    env = make_antmaze_env(maze, follow + 1, terminate_on_success=False)
    low, high = action_bounds(env)
    data = episodes.observations.astype(np.float64)
    errors: dict[str, list[float]] = {name: [] for name in policies}
    for i, k0 in enumerate(starts):
        for name, policy in policies.items():
            env.reset(seed=int(i))
            obs = data[k0]
            cast(AntMazeEnv, env.unwrapped).set_state(obs[:15], obs[15:29])  # qpos, qvel
            for t in range(follow):
                action = policy(obs, data[k0 + t + stride], int(k0 + t))
                obs, *_ = env.step(np.clip(action, low, high))
            errors[name].append(float(np.linalg.norm(obs[:2] - data[k0 + follow, :2])))
    env.close()
    return {name: float(np.mean(e)) for name, e in errors.items()}


def follow_locomotion_data(
    policies: dict[str, Policy],
    episodes: Episodes,
    starts: np.ndarray,
    stride: int,
    follow: int,
    task: TaskSpec,
    std: np.ndarray,
) -> dict[str, dict[str, float]]:
    """Per policy: reward per step, share of starts that fell, and the normalised distance
    of the last state from the data's, over `follow` steps from each data state."""
    env = task.make_env()
    low, high = action_bounds(env)
    mujoco_env = cast(MujocoEnv, env.unwrapped)
    nq = mujoco_env.model.nq  # qpos without x is the observation's first nq - 1 dims
    data = episodes.observations.astype(np.float64)
    measured: dict[str, dict[str, list[float]]] = {
        name: {"reward": [], "fell": [], "error": []} for name in policies
    }
    for i, k0 in enumerate(starts):
        for name, policy in policies.items():
            env.reset(seed=int(i))
            obs = data[k0]
            mujoco_env.set_state(np.concatenate([[0.0], obs[: nq - 1]]), obs[nq - 1 :])
            total, fell, t = 0.0, False, 0
            for t in range(follow):
                action = policy(obs, data[k0 + t + stride], int(k0 + t))
                obs, reward, fell, *_ = env.step(np.clip(action, low, high))
                total += float(reward)
                if fell:
                    break
            measured[name]["reward"].append(total / (t + 1))
            measured[name]["fell"].append(float(fell))
            measured[name]["error"].append(float(np.abs((obs - data[k0 + t + 1]) / std).mean()))
    env.close()
    return {
        name: {
            "reward_per_step": float(np.mean(m["reward"])),
            "fell": float(np.mean(m["fell"])),
            "state_error": float(np.mean(m["error"])),
        }
        for name, m in measured.items()
    }


def mean_episode_score(
    task: TaskSpec, episodes: int, act: Callable[[gym.Env, np.ndarray], np.ndarray]
) -> float:
    """D4RL score of `act(env, obs) -> action` over whole episodes from resets 0.. ."""
    env = task.make_env()
    low, high = action_bounds(env)
    scores = []
    for i in range(episodes):
        obs, _ = env.reset(seed=i)
        total = 0.0
        for _ in range(task.episode_length):
            obs, reward, terminated, truncated, _ = env.step(np.clip(act(env, obs), low, high))
            total += float(reward)
            if terminated or truncated:
                break
        scores.append(task.normalize_score(total))
    env.close()
    return float(np.mean(scores))


def h_to_behaviour_subgoals(
    model: nn.Module, run: TrainedRun, behaviour: SAC
) -> Callable[[gym.Env, np.ndarray], np.ndarray]:
    """h steered to the state the behaviour's sampled action reaches next (see the
    module's docstring)."""
    h = model_policy(model, run, "state")

    def act(env: gym.Env, obs: np.ndarray) -> np.ndarray:
        # The bare env: the TimeLimit must not count the look-ahead.
        inner = cast(MujocoEnv, env.unwrapped)
        action, _ = behaviour.predict(obs, deterministic=False)
        qpos, qvel = inner.data.qpos.copy(), inner.data.qvel.copy()
        subgoal, *_ = inner.step(np.clip(action, *action_bounds(env)))
        inner.set_state(qpos, qvel)
        return h(np.asarray(obs, np.float64), np.asarray(subgoal, np.float64), 0)

    return act


def follow_kitchen_episodes(
    policies: dict[str, Policy], episodes: Episodes, count: int, stride: int, task: TaskSpec
) -> dict[str, dict[str, float]]:
    """Per policy, over the data's first `count` episodes, each played from the reset
    towards the episode's own states: the mean targets completed (D4RL's protocol), and
    how far the robot's joints end from each subgoal M steps later (`reach_error`) and
    move in those steps (`executed_move`), as `diagnostics/plan_tracking.py` measures
    the planner's."""
    env = task.make_env()
    low, high = action_bounds(env)
    data = episodes.observations.astype(np.float64)
    joints = FRANKA_ROBOT_POSITIONS
    measured: dict[str, dict[str, list[float]]] = {
        name: {"targets": [], "reach": [], "move": []} for name in policies
    }
    for i in range(min(count, len(episodes.starts))):
        start, length = int(episodes.starts[i]), int(episodes.lengths[i])
        for name, policy in policies.items():
            obs, _ = env.reset(seed=i)
            total, states, subgoals = 0.0, [obs[joints]], []
            for t in range(min(length - 1, task.episode_length)):
                subgoal = data[start + min(t + stride, length - 1)]
                action = policy(np.asarray(obs, dtype=np.float64), subgoal, start + t)
                obs, reward, terminated, truncated, _ = env.step(np.clip(action, low, high))
                total += float(reward)
                states.append(obs[joints])
                subgoals.append(subgoal[joints])
                if terminated or truncated:
                    break
            reached = np.array(states[stride : len(subgoals)])
            measured[name]["targets"].append(total)
            measured[name]["reach"] += list(
                np.linalg.norm(reached - subgoals[: len(reached)], axis=-1)
            )
            measured[name]["move"] += list(
                np.linalg.norm(reached - np.array(states[: len(reached)]), axis=-1)
            )
    env.close()
    return {
        name: {
            "targets_completed": float(np.mean(m["targets"])),
            "reach_error": float(np.mean(m["reach"])),
            "executed_move": float(np.mean(m["move"])),
        }
        for name, m in measured.items()
    }


def model_subgoal(states: torch.Tensor, targets: torch.Tensor, target: str) -> torch.Tensor:
    """What a model is given as s_{k+M}: the whole subgoal ("state") or, for "xy", the
    subgoal with every dim but x, y set to the current state's."""
    if target == "xy":
        return torch.cat([targets[..., :2], states[..., 2:]], dim=-1)
    return targets


def model_policy(model: nn.Module, run: TrainedRun, target: str) -> Policy:
    def act(state: np.ndarray, subgoal: np.ndarray, _: int) -> np.ndarray:
        s = run.normalizer.normalize(torch.as_tensor(state[None], dtype=torch.float32))
        g = run.normalizer.normalize(torch.as_tensor(subgoal[None], dtype=torch.float32))
        g = model_subgoal(s, g, target)
        with torch.inference_mode():
            return model(s, g)[0].numpy().astype(np.float64)

    return act


def behaviour_policy(ant_seed: int) -> Policy:
    """The collecting SAC ant, commanded towards the subgoal's x, y."""
    ant = load_ant_policy(ant_policy_path(ant_seed, resolve_data_dir(None)))

    def act(state: np.ndarray, subgoal: np.ndarray, _: int) -> np.ndarray:
        return actions_towards(ant, state[None], subgoal[None, :2])[0]

    return act


def open_loop_mse(
    model: nn.Module,
    dataset: WindowDataset,
    generator: torch.Generator,
    target: str,
    n: int = 8192,
) -> float:
    batch = dataset.sample(n, generator)
    goal = model_subgoal(batch.id_states, batch.id_next_states, target)
    with torch.inference_mode():
        return float(inverse_dynamics_loss(model, batch.id_states, goal, batch.id_actions))


def train_fresh(
    args: argparse.Namespace, run: TrainedRun, dataset: WindowDataset, generator: torch.Generator
) -> InverseDynamics:
    model = InverseDynamics(
        dataset.obs_dim, dataset.action_dim, args.hidden, args.layers, run.task.relative_xy
    )
    optimizer = torch.optim.AdamW(model.parameters(), lr=args.lr)
    began = time.perf_counter()
    for step in range(1, args.train_steps + 1):
        batch = dataset.sample(args.batch_size, generator)
        goal = model_subgoal(batch.id_states, batch.id_next_states, args.target)
        loss = inverse_dynamics_loss(model, batch.id_states, goal, batch.id_actions)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if step % max(1, args.train_steps // 10) == 0:
            seconds = time.perf_counter() - began
            print(f"  step {step}: loss {loss.item():.4f} ({seconds:.0f} s)", flush=True)
    return model.eval()


def save_into(run_dir: Path, target: Path, model: InverseDynamics) -> None:
    """A copy of the run (config and last checkpoint) whose inverse dynamics is `model`."""
    source, out = RunPaths(run_dir), RunPaths(target)
    out.root.mkdir(parents=True, exist_ok=True)
    shutil.copy(source.config, out.config)
    payload = load_checkpoint(source.last)
    weights = payload["networks"]
    for name, value in model.state_dict().items():
        key = f"inverse_dynamics.{name}"
        if weights[key].shape != value.shape:
            raise SystemExit(
                f"{key}: the run's is {tuple(weights[key].shape)}, the fresh model's "
                f"{tuple(value.shape)}; give --hidden and --layers of the run's model"
            )
        weights[key] = value.clone()
    save_checkpoint(out.last, payload)


def moving_starts(
    episodes: Episodes, follow: int, stride: int, min_move: float, count: int, seed: int
) -> np.ndarray:
    """`count` data steps from which the data's ant covers `min_move` in `follow` steps."""
    ends = episodes.starts + episodes.lengths - (follow + stride + 1)
    steps = np.concatenate(
        [np.arange(s, e) for s, e in zip(episodes.starts, ends, strict=True) if e > s]
    )
    xy = episodes.observations[:, :2]
    moving = steps[np.linalg.norm(xy[steps + follow] - xy[steps], axis=-1) >= min_move]
    return np.random.default_rng(seed).choice(moving, count, replace=False)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("run_dir", type=Path)
    parser.add_argument(
        "--starts", type=int, default=30, help="data states (Kitchen: episodes) to start from"
    )
    parser.add_argument("--follow", type=int, default=50, help="steps to follow the data")
    parser.add_argument(
        "--min-move", type=float, default=1.0, help="x, y the data covers (AntMaze)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--behaviour", action="store_true", help="add the SAC policy that collected the data"
    )
    parser.add_argument(
        "--episodes", type=int, default=5, help="locomotion --behaviour: whole episodes"
    )
    parser.add_argument(
        "--ant-seed", type=int, default=0, help="the SAC ant's (locomotion: policy's) seed"
    )
    parser.add_argument("--train-steps", type=int, default=0)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--hidden", type=int, default=None, help="width (default: the run's)")
    parser.add_argument("--layers", type=int, default=None, help="depth (default: the run's)")
    parser.add_argument(
        "--target", choices=["state", "xy"], default="state", help="the fresh model's subgoal"
    )
    parser.add_argument("--save-into", type=Path, default=None)
    args = parser.parse_args()

    run, config = load_run(args.run_dir), read_config(args.run_dir)
    args.hidden = args.hidden or config.model.id_hidden
    args.layers = args.layers or config.model.id_layers
    task = run.task
    if task.domain not in ("antmaze", "kitchen", "locomotion"):
        raise SystemExit(f"{task.name}: give an AntMaze, Kitchen or locomotion run")
    if args.behaviour and task.domain == "kitchen":
        raise SystemExit("--behaviour is the collecting SAC policy: AntMaze and locomotion")
    if args.save_into is not None and not args.train_steps:
        raise SystemExit("--save-into writes a freshly trained model: give --train-steps too")
    if args.save_into is not None and RunPaths(args.save_into).checkpoints():
        raise SystemExit(f"--save-into {args.save_into} holds a run already; name a new folder")
    plan_episodes, episodes = training_episodes(task, config.data)  # h learns from `episodes`
    dataset = training_windows(
        task, config, plan_episodes, normalizer=run.normalizer, id_episodes=episodes
    )
    generator = torch.Generator().manual_seed(args.seed)

    models: dict[str, tuple[nn.Module, str]] = {
        f"run's inverse dynamics (step {run.step})": (run.networks.inverse_dynamics, "state")
    }
    fresh = None
    if args.train_steps:
        print(f"training a fresh inverse dynamics model, {args.train_steps} steps", flush=True)
        fresh = train_fresh(args, run, dataset, generator)
        name = f"fresh ({args.train_steps} x {args.batch_size}, lr {args.lr}, {args.target})"
        models[name] = (fresh, args.target)
        if args.save_into is not None:  # before the checks, so that it outlives them
            save_into(args.run_dir, args.save_into, fresh)
            print(f"saved a copy of the run with it into {args.save_into}", flush=True)
    actions = episodes.actions.astype(np.float64)
    policies: dict[str, Policy] = {
        "zero actions": lambda s, g, k: np.zeros(actions.shape[1]),
        "data's own actions": lambda s, g, k: actions[k],
    }
    if args.behaviour and task.domain == "antmaze":
        policies["behaviour ant"] = behaviour_policy(args.ant_seed)
    policies.update({name: model_policy(m, run, target) for name, (m, target) in models.items()})
    began = time.perf_counter()
    report: dict = {"run": str(args.run_dir), "starts": args.starts}
    if task.domain == "kitchen":
        followed = follow_kitchen_episodes(policies, episodes, args.starts, run.stride, task)
        report["targets_completed"] = {n: f["targets_completed"] for n, f in followed.items()}
        report["subgoal_reach"] = {
            n: {k: f[k] for k in ("reach_error", "executed_move")} for n, f in followed.items()
        }
    elif task.domain == "locomotion":
        starts = moving_starts(episodes, args.follow, run.stride, 0.0, args.starts, args.seed)
        std = run.normalizer.std.astype(np.float64)
        followed = follow_locomotion_data(
            policies, episodes, starts, run.stride, args.follow, task, std
        )
        segments = starts[:, None] + np.arange(args.follow)
        report.update(
            follow=args.follow,
            data_reward_per_step=float(episodes.rewards[segments].mean()),
            followed=followed,
        )
        if args.behaviour:
            sac = load_behaviour_policy(
                behaviour_policy_path(task, args.ant_seed, resolve_data_dir(None))
            )
            sampled = mean_episode_score(
                task, args.episodes, lambda _, obs: sac.predict(obs, deterministic=False)[0]
            )  # played once, beside every model
            report["behaviour_subgoals"] = {
                name: {
                    "behaviour policy": sampled,
                    "h to the behaviour's next state": mean_episode_score(
                        task, args.episodes, h_to_behaviour_subgoals(m, run, sac)
                    ),
                }
                for name, (m, target) in models.items()
                if target == "state"
            }
    else:
        starts = moving_starts(
            episodes, args.follow, run.stride, args.min_move, args.starts, args.seed
        )
        errors = follow_data(policies, episodes, starts, run.stride, args.follow, task.maze or "")
        xy = episodes.observations[:, :2]
        moved = np.linalg.norm(xy[starts + args.follow] - xy[starts], axis=-1).mean()
        report.update(follow=args.follow, data_move=float(moved), xy_error_after_follow=errors)
    report.update(
        open_loop_mse={
            name: open_loop_mse(m, dataset, generator, target)
            for name, (m, target) in models.items()
        },
        seconds=round(time.perf_counter() - began, 1),
    )
    if fresh is not None and args.save_into is not None:
        report["saved_into"] = str(args.save_into)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
