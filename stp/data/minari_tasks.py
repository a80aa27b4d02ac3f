"""Any local Minari dataset as a task: `minari:<dataset-id>`, e.g. `minari:mujoco/hopper/medium-v0`.

The task is read from the dataset itself: the environment from its recorded `env_spec`
(its `eval_env_spec` when the creator gave one), the episode length from that spec, and
the normalised score from its `ref_min_score` / `ref_max_score` when it has them (else
scores are raw returns, and say so). Planning defaults are the paper's locomotion
settings, for dense-reward control: H = 4, M = 1, K = 3, C = 30, gamma 0.99, the warm
start shifted one step; change them with `--horizon`, `--stride`, `--discount` (training)
and `--sampling-steps`, `--candidates`, `--warm-start-shift` (evaluation). The episodes
are used as they are: no maze path cutting, no wall penalty.
"""

from __future__ import annotations

import json
from pathlib import Path

from stp.data.episodes import DatasetError
from stp.data.minari import load_minari_metadata
from stp.tasks import TaskSpec, get_task

PREFIX = "minari:"
DEFAULT_EPISODE_LENGTH = 1000  # when the recorded spec sets no max_episode_steps


def task_named(name: str) -> TaskSpec:
    """A registered task (`stp tasks`), or a local Minari dataset's for `minari:<id>`."""
    if name.startswith(PREFIX):
        return minari_task(name.removeprefix(PREFIX))
    return get_task(name)


def minari_task(dataset_id: str, root: Path | str | None = None) -> TaskSpec:
    """The task of the local Minari dataset `dataset_id` (under `root` or Minari's root)."""
    metadata = load_minari_metadata(dataset_id, root)
    spec = metadata.get("eval_env_spec") or metadata.get("env_spec")
    if not isinstance(spec, str):
        raise DatasetError(
            f"minari:{dataset_id}: the dataset records no environment (no env_spec in its "
            "metadata), so it cannot be evaluated; re-create it with Minari's DataCollector "
            "or create_dataset_from_buffers(env=...)"
        )
    try:
        recorded = json.loads(spec)
    except json.JSONDecodeError as error:
        raise DatasetError(
            f"minari:{dataset_id}: its env_spec is not JSON ({error.msg}); re-create the dataset"
        ) from None
    low, high = metadata.get("ref_min_score"), metadata.get("ref_max_score")
    if not (isinstance(low, int | float) and isinstance(high, int | float) and high != low):
        low = high = None  # no reference scores: raw returns are reported
    return TaskSpec(
        name=f"{PREFIX}{dataset_id}",
        domain="minari",
        env_id=str(recorded.get("id", "unknown")),
        horizon=4,
        stride=1,
        sampling_steps=3,
        candidates=30,
        episode_length=int(recorded.get("max_episode_steps") or DEFAULT_EPISODE_LENGTH),
        ref_min_score=None if low is None else float(low),
        ref_max_score=None if high is None else float(high),
        d4rl_name=dataset_id,
        minari_id=dataset_id,
        collector=None,  # read from the dataset, never generated
        reports_success=False,
        train_steps=24_000,
        warm_start_shift=True,  # exact at M = 1, as for the locomotion tasks
        env_spec=spec,
        requirements=tuple(str(r) for r in metadata.get("requirements") or ()),
    )
