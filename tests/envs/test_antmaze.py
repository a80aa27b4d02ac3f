"""D4RL's AntMaze: D4RL's ant model, maze blocks, frame, actions, resets, goals and end."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from stp.envs.antmaze import (
    ANTMAZE_LAYOUTS,
    PLAY_GOAL_CELLS,
    AntMazeEnv,
    make_antmaze_env,
    maze_xml,
)
from stp.envs.d4rl_ant import ANT_XML, make_d4rl_ant
from stp.envs.layouts import task_layout
from stp.planning.feasibility import feasibility_penalty
from stp.tasks import get_task

REFERENCE = Path(__file__).parent / "data" / "d4rl_ant_reference.npz"
# D4RL's actuator order (d4rl/locomotion/assets/ant.xml).
MOTOR_ORDER = ["hip_4", "ankle_4", "hip_1", "ankle_1", "hip_2", "ankle_2", "hip_3", "ankle_3"]
HINGE_RANGES_DEG = {
    "hip_1": (-30, 30), "ankle_1": (30, 70), "hip_2": (-30, 30), "ankle_2": (-70, -30),
    "hip_3": (-30, 30), "ankle_3": (-70, -30), "hip_4": (-30, 30), "ankle_4": (30, 70),
}  # fmt: skip


def test_the_ant_model_has_d4rl_values():
    model = mujoco.MjModel.from_xml_path(str(ANT_XML))
    assert model.opt.timestep == 0.02
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert (model.nq, model.nv, model.nu, model.nbody) == (15, 14, 8, 14)
    assert model.body("torso").pos.tolist() == [0.0, 0.0, 0.75]
    assert model.qpos0[2] == 0.75  # the start pose is the model's own
    hinges = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    assert len(hinges) == 8
    for j in hinges:
        name = model.joint(j).name
        np.testing.assert_allclose(np.degrees(model.jnt_range[j]), HINGE_RANGES_DEG[name])
        assert model.dof_armature[model.jnt_dofadr[j]] == 1.0
        assert model.dof_damping[model.jnt_dofadr[j]] == 1.0
    root = model.joint("root")
    assert model.dof_armature[root.dofadr[0]] == 0.0 and model.dof_damping[root.dofadr[0]] == 0.0
    for g in range(model.ngeom):
        if model.geom(g).name == "floor":
            continue
        assert model.geom_margin[g] == 0.01
        np.testing.assert_allclose(model.geom_solimp[g][:3], [0.8, 0.8, 0.01])
        np.testing.assert_allclose(model.geom_solref[g], [0.02, 1.0])
        np.testing.assert_allclose(model.geom_friction[g], [1.0, 0.5, 0.5])
        assert model.geom_condim[g] == 3 and model.geom_conaffinity[g] == 0
    # Density 5 over D4RL's capsules and sphere: 0.911 kg in all.
    assert model.body_mass.sum() == pytest.approx(0.91088, abs=1e-4)
    assert [model.joint(model.actuator_trnid[a][0]).name for a in range(8)] == MOTOR_ORDER
    np.testing.assert_array_equal(model.actuator_gear[:, 0], np.ones(8))
    np.testing.assert_array_equal(model.actuator_ctrlrange, np.tile([-30.0, 30.0], (8, 1)))
    assert model.actuator_ctrllimited.all()


def test_ant_v5_hosts_it_at_d4rl_rate_and_observation():
    env = make_d4rl_ant()
    assert env.unwrapped.dt == pytest.approx(0.1)  # 0.02 x frame skip 5
    obs, _ = env.reset(seed=0)
    data = env.unwrapped.data
    assert obs.shape == (29,)
    np.testing.assert_array_equal(obs, np.concatenate([data.qpos[:15], data.qvel[:14]]))


def test_actions_map_to_torques_as_d4rl_in_float64():
    env = make_d4rl_ant()
    env.reset(seed=0)
    assert env.action_space.low.tolist() == [-1.0] * 8
    action = np.array([-1.0, -0.5, 0.0, 0.123456789, 0.5, 1.0, 2.0, -3.0], dtype=np.float32)
    expected = np.clip(-30.0 + (action.astype(np.float64) + 1.0) * 30.0, -30.0, 30.0)
    np.testing.assert_array_equal(env.action(action), expected)
    env.step(action)
    np.testing.assert_array_equal(env.unwrapped.data.ctrl, expected)


@pytest.mark.parametrize("maze", ["medium", "large"])
def test_maze_blocks_sit_on_wall_cells_in_d4rl_frame(maze: str):
    layout = ANTMAZE_LAYOUTS[maze]
    model = mujoco.MjModel.from_xml_path(str(maze_xml(layout)))
    blocks = {model.geom(g).name: g for g in range(model.ngeom) if "block" in model.geom(g).name}
    walls = np.argwhere(layout.walls)
    assert len(blocks) == len(walls)
    for i, j in walls:
        g = blocks[f"block_{i}_{j}"]
        np.testing.assert_allclose(model.geom_pos[g], [4 * j - 4, 4 * i - 4, 1.0])
        np.testing.assert_allclose(model.geom_size[g], [2.0, 2.0, 1.0])
        assert model.geom_contype[g] == 1 and model.geom_conaffinity[g] == 1


def test_cell_to_xy_is_d4rl_formula():
    for layout in ANTMAZE_LAYOUTS.values():
        cells = np.argwhere(np.ones_like(layout.walls))
        xy = layout.cell_center(cells)
        np.testing.assert_array_equal(xy, np.stack([4 * cells[:, 1] - 4, 4 * cells[:, 0] - 4], 1))
        for offset in ((1.9, 1.9), (-1.9, -1.9), (1.9, -1.9)):
            np.testing.assert_array_equal(layout.xy_to_cell(xy + np.array(offset)), cells)
    np.testing.assert_array_equal(ANTMAZE_LAYOUTS["medium"].goal_xy, [20.0, 20.0])
    np.testing.assert_array_equal(ANTMAZE_LAYOUTS["large"].goal_xy, [32.0, 24.0])


@pytest.mark.parametrize("maze", ["medium", "large"])
def test_evaluation_reset_and_goal_statistics_are_d4rl(maze: str):
    env = make_antmaze_env(maze, 1000)
    layout = ANTMAZE_LAYOUTS[maze]
    starts, velocities, goals = [], [], []
    for seed in range(300):
        obs, info = env.reset(seed=seed)
        starts.append(obs[:15] - env.unwrapped.ant.unwrapped.init_qpos)
        velocities.append(obs[15:])
        goals.append(info["goal"])
    starts, velocities, goals = np.array(starts), np.array(velocities), np.array(goals)
    # qpos + U(-0.1, 0.1) on all 15 entries: bounded, mean 0, std 0.1 / sqrt(3).
    assert np.abs(starts).max() <= 0.1
    assert np.abs(starts.std(0) - 0.1 / np.sqrt(3)).max() < 0.012
    # qvel + 0.1 N(0, 1).
    assert np.abs(velocities.std(0) - 0.1).max() < 0.02
    assert np.abs(velocities.mean(0)).max() < 0.02
    # Goal: cell centre + U(0, 1) + U(0, 0.5) per axis, towards +x, +y; a new one each reset.
    offset = goals - layout.goal_xy
    assert offset.min() >= 0.0 and offset.max() <= 1.5
    np.testing.assert_allclose(offset.mean(0), [0.75, 0.75], atol=0.05)
    np.testing.assert_allclose(offset.var(0), [1 / 12 + 0.25 / 12] * 2, rtol=0.2)
    assert len({tuple(g) for g in goals}) == 300


def test_same_seed_same_episode_start():
    env = make_antmaze_env("medium", 1000)
    first, info = env.reset(seed=7)
    again, info_again = env.reset(seed=7)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(info["goal"], info_again["goal"])


def test_collection_start_cell_and_goal_cell_are_honoured():
    layout = ANTMAZE_LAYOUTS["large"]
    env = AntMazeEnv(layout, terminate_on_success=False)
    offsets = []
    for seed in range(50):
        obs, info = env.reset(seed=seed, options={"reset_cell": (7, 4), "goal_cell": (3, 10)})
        assert tuple(layout.xy_to_cell(obs[:2])) == (7, 4)
        assert tuple(layout.xy_to_cell(info["goal"])) == (3, 10)
        offsets.append(obs[:2] - layout.cell_center(np.array((7, 4))))
    offsets = np.array(offsets)  # D4RL's non_zero_reset: cell centre + U(0, 1) per axis
    assert offsets.min() >= 0.0 and offsets.max() <= 1.0
    assert (7, 4) not in PLAY_GOAL_CELLS["medium"]


def test_reward_and_end_within_half_a_metre_and_no_unhealthy_end():
    env = make_antmaze_env("medium", 1000)
    _, info = env.reset(seed=0)
    maze = env.unwrapped
    _, reward, terminated, truncated, step_info = env.step(np.zeros(8))
    assert reward == 0.0 and not terminated and not truncated and not step_info["success"]
    qpos, qvel = maze.data.qpos.copy(), maze.data.qvel.copy()
    qpos[:2] = info["goal"] + np.array([0.45, 0.0])
    maze.set_state(qpos, 0 * qvel)
    _, reward, terminated, _, step_info = env.step(np.zeros(8))
    assert reward == 1.0 and terminated and step_info["success"]
    # Flipped over or in the air: D4RL's AntMaze ignores the ant's "unhealthy" rule.
    env.reset(seed=1)
    qpos = maze.data.qpos.copy()
    qpos[2] = 1.5
    maze.set_state(qpos, 0 * maze.data.qvel)
    _, _, terminated, truncated, _ = env.step(np.zeros(8))
    assert not terminated and not truncated


def test_time_limits_are_d4rl():
    assert get_task("antmaze-medium-play").episode_length == 1000
    env = make_antmaze_env("large", 5)
    env.reset(seed=0)
    ends = [env.step(np.zeros(8))[3] for _ in range(5)]
    assert ends == [False] * 4 + [True]


def test_ant_cannot_walk_through_a_wall():
    """Pushed into the wall east of the start corridor's end, the torso stays out of it."""
    env = make_antmaze_env("medium", 1000)
    layout = ANTMAZE_LAYOUTS["medium"]
    env.reset(seed=0)
    maze = env.unwrapped
    qpos = maze.data.qpos.copy()
    qpos[:2] = layout.cell_center(np.array((1, 2))) + np.array([1.0, 0.0])  # (1, 3) is a wall
    qvel = np.zeros(14)
    qvel[0] = 5.0  # 5 m/s towards +x
    maze.set_state(qpos, qvel)
    for _ in range(20):
        obs, *_ = env.step(np.zeros(8))
        assert obs[0] < 6.0 - 0.25 + 0.05  # the wall face is at x = 6; the torso's radius 0.25
        assert obs[2] < 1.5


def test_a_trajectory_replays_from_its_float32_observations():
    """D4RL's files store float32 states: setting each one and stepping its action gives
    the next stored state, so a dataset can be checked against this environment."""
    env = AntMazeEnv(ANTMAZE_LAYOUTS["medium"], terminate_on_success=False)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    states, actions = [obs.astype(np.float32)], []
    for _ in range(50):
        action = rng.uniform(-1, 1, 8).astype(np.float32)
        obs, *_ = env.step(action)
        states.append(obs.astype(np.float32))
        actions.append(action)
    worst = 0.0
    for t in range(50):
        state = states[t].astype(np.float64)
        env.set_state(state[:15], state[15:])
        obs, *_ = env.step(actions[t])
        worst = max(worst, float(np.abs(obs - states[t + 1]).max()))
    assert worst < 1e-5


def test_a_committed_reference_trajectory_still_comes_out():
    """20 steps from the model's own pose under fixed actions, recorded with mujoco 4.1:
    a MuJoCo release that changes the ant's dynamics fails here."""
    reference = np.load(REFERENCE)
    env = AntMazeEnv(ANTMAZE_LAYOUTS["medium"], terminate_on_success=False)
    env.reset(seed=0)
    model = env.ant.unwrapped.model
    env.set_state(model.qpos0.copy(), np.zeros(14))
    observations = [env.step(action)[0] for action in reference["actions"]]
    np.testing.assert_allclose(np.array(observations), reference["observations"], atol=1e-5)


def test_feasibility_uses_antmaze_cells_of_size_4():
    layout = task_layout(get_task("antmaze-medium-play"))
    assert layout is ANTMAZE_LAYOUTS["medium"]
    corridor = layout.cell_center(np.array([(1, 1), (1, 2)]))  # two free cells in a row
    through_wall = layout.cell_center(np.array([(1, 2), (1, 3), (1, 4)]))  # (1, 3) is a wall
    assert feasibility_penalty(layout, corridor[None]).item() == 0.0
    assert feasibility_penalty(layout, through_wall[None]).item() == 1.0
