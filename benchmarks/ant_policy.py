"""How well the AntMaze collector's low-level ant follows BFS waypoints.

Loads the saved direction-following SAC ant (`stp data generate antmaze-*` trains it)
and runs D4RL's evaluation task with the waypoint navigator in place of a planner:
start cell (1, 1), evaluation goal, episode ending on arrival within 0.5 or after 1000
steps. Without action noise this is the behaviour policy's ceiling; with D4RL's
N(0, 0.2^2) noise it is how the data were collected.

    python benchmarks/ant_policy.py --episodes 20
"""

from __future__ import annotations

import argparse
import json

from _common import save, table

from stp.data.generate.ant_policy import ant_policy_path, load_ant_policy
from stp.data.generate.antmaze import ACTION_NOISE, waypoint_following_success
from stp.data.paths import resolve_data_dir


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0, help="the ant policy's seed")
    args = parser.parse_args()
    path = ant_policy_path(args.seed, resolve_data_dir(None))
    policy = load_ant_policy(path)
    record = json.loads(path.with_suffix(".json").read_text())
    rows = []
    for maze in ("medium", "large"):
        for noise in (0.0, ACTION_NOISE):
            success, steps = waypoint_following_success(policy, maze, args.episodes, 0, noise)
            rows.append(
                {
                    "maze": maze,
                    "action_noise": noise,
                    "episodes": args.episodes,
                    "success_rate": success,
                    "mean_steps_to_goal": steps,
                }
            )
            print(rows[-1], flush=True)
    print(f"policy {path.name}: {record['sac_steps']} SAC steps; speed along the command "
          f"(m/s) by step: {record['evaluations']}")  # fmt: skip
    print(table(rows))
    print(f"saved {save('ant_policy', rows, sac=record)}")


if __name__ == "__main__":
    main()
