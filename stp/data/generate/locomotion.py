"""Locomotion data made the way D4RL made its "medium" and "medium-replay" datasets.

D4RL trained a SAC agent on each MuJoCo robot and stopped it at roughly a third of its
expert's return. "medium" is 1M transitions collected by that stopped (stochastic)
policy; "medium-replay" is the replay buffer of the training run up to the stop. Here
the agent is Stable-Baselines3's SAC (default hyper-parameters, 10k random warm-up steps
as in the RL Zoo) on the Gymnasium v5 environment. Its mean action is evaluated every
`eval_every` steps and it stops at the first evaluation whose normalised score reaches
`target_score`; the data are then collected with its sampled actions, as D4RL did, and
each file records the score its own episodes reach.

The stopped policy is saved beside the data (`behaviour/<robot>-sac-seed<S>.zip` with a
JSON record), so "medium" can be collected again without retraining; the replay buffer
is written as the medium-replay file at the moment of the stop.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from tqdm import tqdm

from stp.atomic import atomic_write
from stp.data.d4rl import write_d4rl
from stp.data.generate.behaviour_config import BehaviourConfig
from stp.data.generate.provenance import generated_attrs
from stp.data.generate.sac_runs import (
    has_partial,
    learn_resumably,
    load_partial,
    remove_partial,
    save_partial,
    write_record,
)
from stp.envs.rollout import rollout
from stp.tasks import TaskSpec

if TYPE_CHECKING:
    from stable_baselines3 import SAC


@dataclass
class BehaviourRecord:
    """What the training run of a behaviour policy produced; saved as JSON beside it."""

    task_env_id: str
    seed: int
    sac_steps: int  # environment steps SAC took before it stopped
    stop_score: float  # normalised score of the evaluation that stopped it
    reached_target: bool  # False when `max_sac_steps` ran out first
    evaluations: list[tuple[int, float]] = field(default_factory=list)  # (step, score)
    config: dict[str, Any] = field(default_factory=dict)


def robot_name(task: TaskSpec) -> str:
    """'hopper' for hopper-medium and hopper-medium-replay: both share one policy."""
    return task.name.split("-", 1)[0]


def behaviour_policy_path(task: TaskSpec, seed: int, data_dir: Path) -> Path:
    return data_dir / "behaviour" / f"{robot_name(task)}-sac-seed{seed}.zip"


@dataclass
class _SACStep:
    actions: np.ndarray  # (N, act_dim)


@dataclass
class _SACPolicy:
    """An SB3 model behind the `act` interface of the evaluation rollout loop."""

    model: SAC
    deterministic: bool

    def act(self, observations: np.ndarray, rows: np.ndarray | None = None) -> _SACStep:
        actions, _ = self.model.predict(observations, deterministic=self.deterministic)
        return _SACStep(actions)


def evaluate_policy_score(
    model: SAC, task: TaskSpec, episodes: int, seed: int, deterministic: bool = False
) -> float:
    """Mean normalised return of `model` over `episodes` episodes, all stepped together."""
    result = rollout(
        task.make_env,
        task.episode_length,
        lambda _first, _space: _SACPolicy(model, deterministic),
        episodes,
        seed=seed,
        parallel=episodes,
        progress=False,
    )
    return task.normalize_score(float(result.returns.mean()))


def replay_buffer_arrays(model: SAC) -> dict[str, np.ndarray]:
    """The replay buffer's transitions, in the order they were collected, D4RL layout."""
    buffer = model.replay_buffer
    assert buffer is not None and buffer.n_envs == 1
    n = buffer.buffer_size if buffer.full else buffer.pos
    dones = buffer.dones[:n, 0].astype(bool)
    timeouts = buffer.timeouts[:n, 0].astype(bool) & dones
    timeouts[-1] = True  # the run stopped mid-episode: that episode is cut, not ended
    actions = model.policy.unscale_action(buffer.actions[:n, 0])  # stored scaled to [-1, 1]
    return {
        "observations": buffer.observations[:n, 0].astype(np.float32),
        "next_observations": buffer.next_observations[:n, 0].astype(np.float32),
        "actions": np.asarray(actions, dtype=np.float32),
        "rewards": buffer.rewards[:n, 0].astype(np.float32),
        "terminals": dones & ~timeouts,
        "timeouts": timeouts,
    }


def train_behaviour_policy(
    task: TaskSpec,
    seed: int,
    policy_path: Path,
    replay_path: Path,
    config: BehaviourConfig | None = None,
    progress: bool = True,
) -> BehaviourRecord:
    """Train SAC until the stop rule fires; save the policy, its record and the replay file.

    Every `checkpoint_every` steps the model, its replay buffer and the record are saved
    beside the policy (`*.partial.*`); a run that was killed continues from there.
    """
    from stable_baselines3 import SAC

    config = config or BehaviourConfig()
    env = task.make_env()
    if has_partial(policy_path):
        model, saved = load_partial(policy_path, env)
        record = BehaviourRecord(**saved)
        if record.evaluations:  # the last evaluation the resumed model had seen
            record.sac_steps, record.stop_score = record.evaluations[-1]
        record.config = asdict(config)  # the options it continues under (--max-sac-steps may move)
    else:
        model = SAC(
            "MlpPolicy",
            env,
            learning_starts=config.learning_starts,
            buffer_size=max(config.max_sac_steps, 1),
            seed=seed,
            device="cpu",
            verbose=0,
        )
        record = BehaviourRecord(task.env_id, seed, 0, float("nan"), False, config=asdict(config))

    def checkpoint(step: int, bar: tqdm) -> None:
        save_partial(model, policy_path, record)

    def stop_at_target(step: int, bar: tqdm) -> bool:
        if step % config.eval_every != 0 and step < config.max_sac_steps:
            return True
        score = evaluate_policy_score(
            model,
            task,
            config.eval_episodes,
            seed=10_000 * (seed + 1) + step,
            deterministic=config.eval_deterministic,
        )
        record.evaluations.append((step, score))
        record.sac_steps, record.stop_score = step, score
        bar.set_postfix(score=f"{score:.1f}")
        if score >= config.target_score:
            record.reached_target = True
            return False
        return True

    if not record.reached_target:
        learn_resumably(
            model, config.max_sac_steps, config.checkpoint_every, checkpoint, stop_at_target,
            desc=f"SAC {task.env_id}", progress=progress,
        )  # fmt: skip
    env.close()
    if not record.evaluations:  # max_sac_steps smaller than one evaluation period
        record.sac_steps = model.num_timesteps
    replay = replay_buffer_arrays(model)
    write_d4rl(
        replay_path,
        replay,
        generated_attrs(
            f"{robot_name(task)}-medium-replay",
            seed,
            "stp SAC replay buffer (D4RL medium-replay)",
            sac_steps=record.sac_steps,
            behaviour_score=dataset_score(replay, task),
        ),
    )
    atomic_write(policy_path, model.save, ".zip")
    write_record(policy_path.with_suffix(".json"), record)
    remove_partial(policy_path)
    return record


def load_behaviour_policy(policy_path: Path) -> SAC:
    from stable_baselines3 import SAC

    return SAC.load(policy_path, device="cpu")


def collect_with_policy(
    model: SAC,
    task: TaskSpec,
    num_transitions: int,
    seed: int,
    num_envs: int = 8,
    progress: bool = True,
) -> dict[str, np.ndarray]:
    """`num_transitions` transitions of `model`'s stochastic policy, whole episodes in a row.

    `num_envs` environments step together so the policy runs on batches; each episode
    is kept contiguous. The last episodes are cut to fit `num_transitions` and marked as
    timeouts.
    """
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    envs = [task.make_env() for _ in range(num_envs)]
    keys = ("observations", "next_observations", "actions", "rewards", "qpos", "qvel")
    current: list[dict[str, list]] = [{k: [] for k in keys} for _ in envs]
    obs = np.stack([env.reset(seed=int(rng.integers(2**31)))[0] for env in envs])
    finished: list[tuple[dict[str, list], bool, bool]] = []  # (steps, terminal, timeout)
    done_steps = 0
    bar = tqdm(total=num_transitions, desc=f"collect {task.name}", disable=not progress)
    while done_steps + sum(len(c["rewards"]) for c in current) < num_transitions:
        actions, _ = model.predict(obs, deterministic=False)
        for i, env in enumerate(envs):
            data = env.unwrapped.data  # type: ignore[attr-defined]
            qpos, qvel = data.qpos.copy(), data.qvel.copy()
            next_obs, reward, terminated, truncated, _ = env.step(actions[i])
            steps = current[i]
            for key, value in zip(
                keys, (obs[i].copy(), next_obs, actions[i], reward, qpos, qvel), strict=True
            ):
                steps[key].append(value)
            if terminated or truncated:
                finished.append((steps, bool(terminated), not terminated))
                done_steps += len(steps["rewards"])
                current[i] = {k: [] for k in keys}
                next_obs, _ = env.reset(seed=int(rng.integers(2**31)))
            obs[i] = next_obs
        bar.update(num_envs)
    bar.close()
    for env in envs:
        env.close()
    finished += [(steps, False, True) for steps in current if steps["rewards"]]
    arrays: dict[str, list[np.ndarray]] = {k: [] for k in (*keys, "terminals", "timeouts")}
    for steps, terminal, timeout in finished:
        length = len(steps["rewards"])
        for key in keys:
            arrays[key].append(np.asarray(steps[key], dtype=np.float32).reshape(length, -1))
        ends = np.zeros(length, dtype=bool)
        ends[-1] = True
        arrays["terminals"].append(ends & terminal)
        arrays["timeouts"].append(ends & timeout)
    out = {k: np.concatenate(v)[:num_transitions] for k, v in arrays.items()}
    out["rewards"] = out["rewards"].reshape(-1)
    out["timeouts"][-1] = not out["terminals"][-1]  # a cut last episode still ends here
    for key in ("qpos", "qvel"):
        out[f"infos/{key}"] = out.pop(key)
    return out


def dataset_score(arrays: dict[str, np.ndarray], task: TaskSpec) -> float:
    """Mean normalised return of the complete episodes (fallen or at the time limit).

    Episodes cut short by the end of the data are left out; NaN if none is complete.
    """
    ends = np.flatnonzero(arrays["terminals"] | arrays["timeouts"])
    starts = np.r_[0, ends[:-1] + 1]
    returns = np.add.reduceat(arrays["rewards"].astype(np.float64), starts)
    lengths = ends - starts + 1
    complete = arrays["terminals"][ends] | (lengths == task.episode_length)
    if not complete.any():
        return float("nan")
    return task.normalize_score(float(returns[complete].mean()))
