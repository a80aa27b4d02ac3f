"""The settings each d3rlpy baseline trains with, as plain data.

`d3rlpy_train.py` builds its d3rlpy config from this dict and stores it beside the exported
policy (recipe.json); the sweep compares the stored dict with this one before it reuses a
cached policy or its evaluation, so a change here retrains instead of reporting a policy
trained under other settings. Plain Python, so both venvs import it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

RECIPE_FILE = "recipe.json"

# IQL's per-domain (expectile, temperature, actor dropout), from its paper's appendix;
# every other domain takes its locomotion settings.
IQL_LOCOMOTION: tuple[float, float, float | None] = (0.7, 3.0, None)
IQL_SETTINGS: dict[str, tuple[float, float, float | None]] = {
    "antmaze": (0.9, 10.0, None),
    "kitchen": (0.7, 0.5, 0.1),
    "adroit": (0.7, 0.5, 0.1),
}


def baseline_recipe(algo: str, domain: str, steps: int) -> dict[str, Any]:
    """`algo`'s settings on a file of `domain` trained for `steps` (JSON-ready).

    Every algorithm standardises observations. BC: d3rlpy's defaults but batch 256.
    TD3+BC: its paper's (alpha 2.5, batch 256, lr 3e-4, policy noise 0.2 clipped at 0.5,
    actor every 2nd step), which are d3rlpy's defaults. IQL: its paper's per domain; on
    locomotion, as IQL's code does for hopper, walker2d and halfcheetah, rewards scaled by
    1000 / the file's range of episode returns (temperature 3 assumes it) and the actor's
    rate cosine-decayed to 0 over the run. AntMaze's rewards are shifted by -1 (IQL's rule).
    """
    if algo == "bc":
        return {"algo": "bc", "batch_size": 256}
    reward_shift = -1.0 if domain == "antmaze" else 0.0
    if algo == "td3bc":
        return {
            "algo": "td3bc",
            "batch_size": 256,
            "actor_learning_rate": 3e-4,
            "critic_learning_rate": 3e-4,
            "alpha": 2.5,
            "target_smoothing_sigma": 0.2,
            "target_smoothing_clip": 0.5,
            "update_actor_interval": 2,
            "reward_shift": reward_shift,
        }
    if algo == "iql":
        expectile, weight_temp, actor_dropout = IQL_SETTINGS.get(domain, IQL_LOCOMOTION)
        locomotion = domain == "locomotion"
        return {
            "algo": "iql",
            "batch_size": 256,
            "actor_learning_rate": 3e-4,
            "critic_learning_rate": 3e-4,
            "expectile": expectile,
            "weight_temp": weight_temp,
            "actor_dropout": actor_dropout,
            "reward_shift": reward_shift,
            "return_scale": 1000.0 if locomotion else None,
            "actor_cosine_steps": steps if locomotion else None,
        }
    raise ValueError(f"unknown baseline {algo!r}; choose bc, iql or td3bc")


class StaleBaselineError(RuntimeError):
    """A cached baseline was trained under other settings than the current recipe's."""


def check_recipe(out: Path, recipe: dict[str, Any]) -> None:
    """Refuse the cached baseline in `out` unless it was trained with `recipe`."""
    stored = out / RECIPE_FILE
    if not stored.is_file():
        raise StaleBaselineError(
            f"{out} has no {RECIPE_FILE}, so its settings are unknown; delete the folder to "
            "retrain it, or pass another --root"
        )
    found = json.loads(stored.read_text())
    if found != recipe:
        changed = sorted(k for k in found.keys() | recipe.keys() if found.get(k) != recipe.get(k))
        raise StaleBaselineError(
            f"{out} was trained with other settings ({', '.join(changed)} differ from "
            "benchmarks/_d3rlpy_recipe.py's); delete the folder to retrain it, or pass another "
            "--root"
        )
