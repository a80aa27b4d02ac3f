"""The environment a Minari dataset was recorded in, rebuilt from its saved `EnvSpec`.

Minari saves the recording environment's spec as JSON in the dataset's metadata (and,
when its creator named one, an evaluation environment's). Gymnasium rebuilds it with
`gym.make(EnvSpec.from_json(...))`, importing the entry point's package, so the
`minari` package itself is not needed. Dict observations are flattened the way
`stp.data.minari` reads them: a goal-conditioned observation keeps its `observation`
entry (the agent's state), any other dict is concatenated in natural key order.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec

# The agent's own state in a goal-conditioned (gymnasium-robotics) dict observation.
AGENT_STATE_KEY = "observation"


def natural_key(name: str) -> tuple:
    """Sort `_index_2` before `_index_10` (Minari names tuple entries `_index_<k>`)."""
    return tuple(int(tok) if tok.isdigit() else tok for tok in re.split(r"(\d+)", name))


def flat_observation(observation: Any) -> np.ndarray:
    """One observation as the flat float32 vector the loaders make of a dataset's rows."""
    if isinstance(observation, Mapping) and AGENT_STATE_KEY in observation:
        return _flat(observation[AGENT_STATE_KEY])  # goal-conditioned: the agent's state
    return _flat(observation)


def _flat(node: Any) -> np.ndarray:
    if isinstance(node, Mapping):
        return np.concatenate([_flat(node[k]) for k in sorted(node, key=natural_key)])
    if isinstance(node, tuple):
        return np.concatenate([_flat(part) for part in node])
    return np.asarray(node, dtype=np.float32).reshape(-1)


class FlatObservation(gym.ObservationWrapper):
    """Dict and tuple observations as the flat vectors a dataset of them trains on."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        dim = len(flat_observation(env.observation_space.sample()))
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)

    def observation(self, observation: Any) -> np.ndarray:
        return flat_observation(observation)


class RecordedEnvError(ValueError):
    """A dataset's recorded environment cannot be built here."""


def make_recorded_env(
    spec_json: str, episode_length: int, dataset_id: str, requirements: list[str]
) -> gym.Env:
    """The environment `spec_json` describes, truncated at `episode_length` steps.

    A missing package is one line naming the dataset and what to install (the dataset's
    own `requirements` where Minari recorded them).
    """
    try:
        spec = EnvSpec.from_json(spec_json.replace('"order_enforce": true,', ""))
    except Exception as error:  # gymnasium raises several types for a bad spec
        raise RecordedEnvError(
            f"minari:{dataset_id}: its recorded environment spec cannot be read ({error}); "
            "re-create the dataset with Minari"
        ) from None
    try:
        env = gym.make(spec, max_episode_steps=episode_length, disable_env_checker=True)
    except (ImportError, gym.error.Error, AttributeError) as error:
        install = (
            f"`pip install {' '.join(repr(r) for r in requirements)}`"
            if requirements
            else "the package that provides it"
        )
        raise RecordedEnvError(
            f"minari:{dataset_id}: its environment {spec.id} cannot be built here "
            f"({type(error).__name__}: {error}); install {install}"
        ) from None
    if isinstance(env.observation_space, gym.spaces.Box):
        return env
    return FlatObservation(env)
