"""K-step sampling, warm starts and the batched planning step (selection and actions)."""

import dataclasses

import numpy as np
import pytest
import torch
from torch import nn

import stp.planning.planner as planner_module
from stp.data.windows import Normalizer, PlanCoordinates
from stp.models.networks import STPNetworks
from stp.planning.config import PlannerConfig
from stp.planning.planner import STPPlanner, shift_one_step
from stp.planning.sampler import sample_plans, warm_start
from stp.runs.config import ModelConfig
from stp.runs.run_dir import TrainedRun
from stp.tasks import TASKS, get_task

OBS, ACT, HORIZON = 4, 2, 4


# --- sampler ---------------------------------------------------------------------------


def test_warm_start_mixes_noise_and_previous_plan():
    g = torch.Generator().manual_seed(0)
    prev, noise = torch.randn(3, 5, 2, generator=g), torch.randn(3, 5, 2, generator=g)
    torch.testing.assert_close(warm_start(prev, noise, 0.3), 0.7 * noise + 0.3 * prev)


class RecordingModel:
    """A fake shortcut model: constant velocity 1, recording every call's t and d."""

    def __init__(self):
        self.calls: list[tuple[torch.Tensor, torch.Tensor]] = []

    def __call__(self, x, t, d, state):
        self.calls.append((t.clone(), d.clone()))
        return torch.ones_like(x)


@pytest.mark.parametrize("steps,t_start", [(1, 0.0), (3, 0.0), (3, 0.3), (2, 0.5)])
@pytest.mark.parametrize("condition_on_step", [True, False])
def test_sample_plans_steps(steps, t_start, condition_on_step):
    g = torch.Generator().manual_seed(1)
    state, x_start = torch.randn(6, 3, generator=g), torch.randn(6, 5, 3, generator=g)
    model = RecordingModel()
    plans = sample_plans(model, state, x_start, steps, t_start, condition_on_step)
    assert torch.equal(plans[:, 0], state)
    # Constant velocity 1 over a total time 1 - t_start.
    torch.testing.assert_close(plans[:, 1:], x_start[:, 1:] + (1 - t_start))
    assert len(model.calls) == steps
    d = (1 - t_start) / steps
    for i, (t, d_cond) in enumerate(model.calls):
        torch.testing.assert_close(t, torch.full((6,), t_start + i * d))
        torch.testing.assert_close(d_cond, torch.full((6,), d if condition_on_step else 0.0))


def test_sample_plans_rejects_zero_steps():
    with pytest.raises(ValueError):
        sample_plans(RecordingModel(), torch.zeros(1, 2), torch.zeros(1, 3, 2), 0)


# --- planner ---------------------------------------------------------------------------


def make_run(seed: int = 0, normalizer: Normalizer | None = None) -> TrainedRun:
    torch.manual_seed(seed)
    model = ModelConfig(hidden=16, depth=1, heads=2, critic_hidden=16, id_hidden=16)
    networks = STPNetworks(OBS, ACT, HORIZON, model, relative_xy=True).eval()
    return TrainedRun(
        task=get_task("maze2d-umaze"),
        networks=networks,
        normalizer=normalizer or Normalizer(np.zeros(OBS, np.float32), np.ones(OBS, np.float32)),
        horizon=HORIZON,
        stride=15,
        step=0,
        step_conditioned=True,
        min_trained_step=2 / 128,
    )


def umaze_xy(row: int, col: int) -> list[float]:
    return [col + 0.5 - 2.5, 2.5 - 0.5 - row]


def obs_at(row: int, col: int, vx: float = 0.0, vy: float = 0.0) -> list[float]:
    """An observation (x, y, vx, vy) at the centre of umaze cell (row, col)."""
    return [*umaze_xy(row, col), vx, vy]


# From (3, 1) towards the goal (1, 1): around the U, or straight through the wall row 2.
AROUND = [(3, 1), (3, 2), (3, 3), (2, 3)]  # all free
THROUGH = [(3, 1), (2, 1), (2, 2), (1, 1)]  # (2, 1) and (2, 2) are walls: penalty 2


def hand_plan(cells, value: float) -> list[list[float]]:
    """A plan over cell centres; its last token's vy carries the fake critic's score."""
    plan = [obs_at(r, c) for r, c in cells]
    plan[-1][3] = value
    return plan


class LastVyCritic(nn.Module):
    def forward(self, plans):
        return plans[..., -1, 3]


class ScaledDisplacement(nn.Module):
    """Fake inverse dynamics: 10 x the planned xy displacement, recording its inputs."""

    def __init__(self):
        super().__init__()
        self.inputs: list[tuple[torch.Tensor, torch.Tensor]] = []

    def forward(self, state, next_state):
        self.inputs.append((state.clone(), next_state.clone()))
        return 10.0 * (next_state - state)[:, :2]


class FakeSampler:
    """Stands in for `sample_plans` in the planner: returns fixed plans, records calls."""

    def __init__(self, plans: torch.Tensor):
        self.plans = plans
        self.calls: list[dict] = []

    def __call__(
        self, model, state, x_start, steps, t_start=0.0, condition_on_step=True, **options
    ):
        self.calls.append(
            dict(state=state.clone(), x_start=x_start.clone(), steps=steps, t_start=t_start)
        )
        self.calls[-1]["condition_on_step"] = condition_on_step
        self.calls[-1].update(options)
        plans = self.plans.clone()
        plans[:, 0] = state.repeat_interleave(len(plans) // len(state), dim=0)
        return plans


START = np.array([obs_at(3, 1)], dtype=np.float32)


def wall_case_planner(monkeypatch, feasibility: bool, **config):
    """N = 2 environments at (3, 1), C = 2: env 0 sees [through, around], env 1 the reverse.

    The critic prefers the plan through the wall (1.0 against 0.5)."""
    run = make_run()
    run.networks.critic = LastVyCritic()
    run.networks.inverse_dynamics = ScaledDisplacement()
    through, around = hand_plan(THROUGH, 1.0), hand_plan(AROUND, 0.5)
    plans = torch.tensor([through, around, around, through], dtype=torch.float32)
    sampler = FakeSampler(plans)
    monkeypatch.setattr(planner_module, "sample_plans", sampler)
    cfg = PlannerConfig(candidates=2, feasibility=feasibility, **config)
    planner = STPPlanner(run, cfg, -np.ones(ACT), np.ones(ACT))
    return planner, sampler, run


@pytest.mark.parametrize("feasibility", [True, False])
def test_feasibility_penalty_flips_the_choice(monkeypatch, feasibility):
    planner, _, run = wall_case_planner(monkeypatch, feasibility)
    step = planner.act(np.repeat(START, 2, axis=0))
    assert step.candidates.shape == (2, 2, HORIZON, OBS)
    if feasibility:
        # critic - 5 * Psi, Psi = 1 for a plan touching a wall: through = 1 - 5 = -4.
        np.testing.assert_allclose(step.scores, [[-4.0, 0.5], [0.5, -4.0]])
        assert step.feasible.tolist() == [[False, True], [True, False]]
        assert planner.decisions == 2 and planner.decisions_without_feasible == 0
        assert step.best.tolist() == [1, 0]  # around the U
    else:
        np.testing.assert_allclose(step.scores, [[1.0, 0.5], [0.5, 1.0]])
        assert step.best.tolist() == [0, 1]  # through the wall
    chosen = step.candidates[np.arange(2), step.best]
    expected_cells = AROUND if feasibility else THROUGH
    for plan in chosen:
        np.testing.assert_allclose(plan[:, :2], [umaze_xy(r, c) for r, c in expected_cells])

    # Actions: inverse dynamics on (best[:, 0], best[:, 1]), clipped to [-1, 1].
    ((state, next_state),) = run.networks.inverse_dynamics.inputs
    np.testing.assert_allclose(state.numpy(), chosen[:, 0])
    np.testing.assert_allclose(next_state.numpy(), chosen[:, 1])
    raw = 10.0 * (chosen[:, 1, :2] - chosen[:, 0, :2])
    assert np.abs(raw).max() > 1.0  # the clip matters here
    np.testing.assert_allclose(step.actions, np.clip(raw, -1.0, 1.0))
    assert step.actions.dtype == np.float64


# Scaled by 10, every U-Maze plan lands near (0, 0), inside the wall cell (2, 2): a wall
# check on normalised plans would call both candidates infeasible.
WIDE = Normalizer(np.array([0.3, -0.2, 0.1, 0.0], np.float32), np.full(OBS, 10.0, np.float32))


def test_walls_are_checked_in_raw_xy_and_warm_starts_in_normalised_space(monkeypatch):
    run = make_run(normalizer=WIDE)
    run.networks.critic = LastVyCritic()
    run.networks.inverse_dynamics = ScaledDisplacement()
    raw = torch.tensor([hand_plan(THROUGH, 1.0), hand_plan(AROUND, 0.5)])
    sampler = FakeSampler(WIDE.normalize(raw))  # the model works in normalised space
    monkeypatch.setattr(planner_module, "sample_plans", sampler)
    planner = STPPlanner(run, PlannerConfig(candidates=2), -np.ones(ACT), np.ones(ACT))
    first = planner.act(START)
    assert first.feasible.tolist() == [[False, True]]
    assert first.best.tolist() == [1]  # around the U, although the critic prefers through
    np.testing.assert_allclose(first.candidates[0, 1, 1:], raw[1, 1:], atol=1e-5)  # raw out
    ((state, next_state),) = run.networks.inverse_dynamics.inputs  # normalised in
    torch.testing.assert_close(state, WIDE.normalize(torch.as_tensor(START))[0:1])
    torch.testing.assert_close(next_state, WIDE.normalize(raw[1:2, 1]))

    planner.act(START)
    (noise,) = twin_noise(0, 1, (2, HORIZON, OBS), 2)[1:]
    previous = WIDE.normalize(torch.as_tensor(first.candidates[0, 1]))
    torch.testing.assert_close(
        sampler.calls[1]["x_start"], 0.7 * noise + 0.3 * previous, atol=1e-5, rtol=1e-5
    )


def test_relative_coordinates_are_sampled_in_moves_and_planned_in_states(monkeypatch):
    """The sampler works in the flow's coordinates (each token's scaled move from s_k); the
    critic, h, the walls and the warm start's plan are states."""
    scale = np.full((HORIZON, OBS), 2.0, np.float32)
    run = dataclasses.replace(make_run(normalizer=WIDE), plan_coordinates=PlanCoordinates(scale))
    run.networks.critic = LastVyCritic()
    run.networks.inverse_dynamics = ScaledDisplacement()
    raw = torch.tensor([hand_plan(THROUGH, 1.0), hand_plan(AROUND, 0.5)])
    sampler = FakeSampler(run.plan_coordinates.to_flow(WIDE.normalize(raw)))
    monkeypatch.setattr(planner_module, "sample_plans", sampler)
    planner = STPPlanner(run, PlannerConfig(candidates=2), -np.ones(ACT), np.ones(ACT))
    first = planner.act(START)
    np.testing.assert_allclose(first.candidates[0], raw, atol=1e-5)  # states out
    assert first.best.tolist() == [1]
    ((_, next_state),) = run.networks.inverse_dynamics.inputs
    torch.testing.assert_close(next_state, WIDE.normalize(raw[1:2, 1]))

    moved = START + np.array([[0.5, 0.0, 0.0, 0.0]], np.float32)  # s_k has changed
    planner.act(moved)
    (noise,) = twin_noise(0, 1, (2, HORIZON, OBS), 2)[1:]
    previous = WIDE.normalize(torch.as_tensor(first.candidates[0, 1]))[None]
    previous[:, 0] = WIDE.normalize(torch.as_tensor(moved))
    expected = 0.7 * noise + 0.3 * run.plan_coordinates.to_flow(previous)  # moves from today's
    torch.testing.assert_close(sampler.calls[1]["x_start"], expected, atol=1e-5, rtol=1e-5)


class AffineVelocity(nn.Module):
    """A shortcut model whose velocity depends on x, t, d and the state (never zero)."""

    def forward(self, x, t, d, state):
        return 0.5 * x + t[:, None, None] - d[:, None, None] + state[:, None, :]


def test_real_velocity_plans_are_unnormalised_once_with_the_state_as_token_zero():
    run = make_run(normalizer=WIDE)
    planner = STPPlanner(
        run, PlannerConfig(candidates=3, sampling_steps=2), -np.ones(ACT), np.ones(ACT)
    )
    planner.model = AffineVelocity()
    obs = np.array([obs_at(1, 1, 0.2, -0.1)], dtype=np.float32)
    step = planner.act(obs)
    (noise,) = twin_noise(0, 1, (3, HORIZON, OBS), 1)
    state = WIDE.normalize(torch.as_tensor(obs))
    x = noise.clone()
    for i in range(2):  # K = 2 Euler steps of d = 1/2 from t = 0, token 0 held at the state
        x[:, 0] = state
        t, d = torch.full((3,), i / 2), torch.full((3,), 0.5)
        x = x + 0.5 * AffineVelocity()(x, t, d, state.expand(3, -1))
    x[:, 0] = state
    np.testing.assert_allclose(step.candidates[0], WIDE.unnormalize(x).numpy(), atol=1e-4)
    assert np.abs(step.candidates[0, :, 1:] - step.candidates[0, :, :1]).max() > 1.0  # it moved


# Both touch a wall: THROUGH at once (critic 1.0), LATE only on its last segment (0.5).
LATE = [(3, 1), (3, 2), (3, 3), (2, 2)]


@pytest.mark.parametrize(
    "task_mode,option,chosen", [("any", None, 0), ("prefix", None, 1), ("prefix", "any", 0)]
)
def test_psi_rule_defaults_to_the_tasks_and_an_option_overrides_it(
    monkeypatch, task_mode, option, chosen
):
    run = make_run()
    run.task = dataclasses.replace(run.task, feasibility_mode=task_mode)
    run.networks.critic = LastVyCritic()
    run.networks.inverse_dynamics = ScaledDisplacement()
    plans = torch.tensor([hand_plan(THROUGH, 1.0), hand_plan(LATE, 0.5)], dtype=torch.float32)
    monkeypatch.setattr(planner_module, "sample_plans", FakeSampler(plans))
    config = PlannerConfig(candidates=2, feasibility_mode=option)
    planner = STPPlanner(run, config, -np.ones(ACT), np.ones(ACT))
    step = planner.act(START)
    assert planner.config.feasibility_mode == (option or task_mode)
    assert step.feasible.tolist() == [[False, False]]
    assert step.best.tolist() == [chosen]  # prefix: the plan clear for longer wins
    assert planner.config.label().endswith("fea5" if chosen == 0 else "fea5prefix")


def test_no_penalty_outside_maze2d(monkeypatch):
    planner, _, _ = wall_case_planner(monkeypatch, True)
    assert planner.layout is not None
    planner.run.task = get_task("hopper-medium")
    assert STPPlanner(planner.run, PlannerConfig(), -np.ones(ACT), np.ones(ACT)).layout is None


def test_batched_shapes_with_real_networks():
    run = make_run()
    n, c = 3, 5
    planner = STPPlanner(
        run, PlannerConfig(candidates=c, sampling_steps=2), -np.ones(ACT), np.ones(ACT)
    )
    obs = np.array([obs_at(1, 1), obs_at(3, 3, 0.1), obs_at(2, 3)])
    step = planner.act(obs)
    assert step.actions.shape == (n, ACT)
    assert step.candidates.shape == (n, c, HORIZON, OBS)
    assert step.scores.shape == (n, c)
    assert step.best.shape == (n,)
    assert ((step.best >= 0) & (step.best < c)).all()
    assert np.isfinite(step.actions).all() and (np.abs(step.actions) <= 1).all()
    # Every candidate starts at its environment's observation.
    np.testing.assert_allclose(step.candidates[:, :, 0], np.repeat(obs[:, None], c, 1), atol=1e-6)
    np.testing.assert_array_equal(step.best, step.scores.argmax(axis=1))
    assert planner.previous.shape == (n, HORIZON, OBS)


def twin_noise(seed: int, n_env: int, shape, draws: int) -> list[torch.Tensor]:
    """The planner's noise: per act(), one randn of `shape` (C, H, D) from each
    environment's own Generator(seed + j), concatenated over environments."""
    gens = [torch.Generator().manual_seed(seed + j) for j in range(n_env)]
    return [torch.cat([torch.randn(shape, generator=g) for g in gens]) for _ in range(draws)]


@pytest.mark.parametrize("use_warm_start", [True, False])
def test_second_act_warm_starts_from_the_selected_plan(monkeypatch, use_warm_start):
    planner, sampler, _ = wall_case_planner(monkeypatch, True, warm_start=use_warm_start)
    obs = np.repeat(START, 2, axis=0)
    first = planner.act(obs)
    second_obs = obs + np.array([0.05, 0.02, 0.0, 0.0], dtype=np.float32)
    planner.act(second_obs)
    planner.reset()
    planner.act(obs)

    noise = twin_noise(0, 2, (2, HORIZON, OBS), 3)
    c0, c1, c2 = sampler.calls
    assert c0["t_start"] == 0.0 and c2["t_start"] == 0.0  # from noise; reset() forgets
    torch.testing.assert_close(c0["x_start"], noise[0])
    torch.testing.assert_close(c2["x_start"], noise[2])
    assert all(c["steps"] == 3 and c["condition_on_step"] for c in sampler.calls)
    torch.testing.assert_close(c1["state"], torch.as_tensor(second_obs))  # one row per env
    if use_warm_start:
        assert c1["t_start"] == pytest.approx(0.3)
        chosen = torch.as_tensor(first.candidates[np.arange(2), first.best])
        expected = 0.7 * noise[1] + 0.3 * chosen.repeat_interleave(2, dim=0)
        torch.testing.assert_close(c1["x_start"], expected)
    else:
        assert c1["t_start"] == 0.0
        torch.testing.assert_close(c1["x_start"], noise[1])


def test_shift_one_step_is_a_whole_token_for_stride_one_and_a_fraction_otherwise():
    plans = torch.arange(2 * 4 * 3, dtype=torch.float32).view(2, 4, 3) ** 2
    following = torch.cat([plans[:, 1:], plans[:, -1:]], dim=1)
    torch.testing.assert_close(shift_one_step(plans, 1), following)
    torch.testing.assert_close(shift_one_step(plans, 4), 0.75 * plans + 0.25 * following)
    torch.testing.assert_close(shift_one_step(plans, 4)[:, -1], plans[:, -1])


def test_shifted_warm_start_moves_the_previous_plan_one_step_on(monkeypatch):
    planner, sampler, run = wall_case_planner(monkeypatch, True, warm_start_shift=True)
    obs = np.repeat(START, 2, axis=0)
    first = planner.act(obs)
    planner.act(obs)
    chosen = torch.as_tensor(first.candidates[np.arange(2), first.best])  # (N, H, D)
    following = torch.cat([chosen[:, 1:], chosen[:, -1:]], dim=1)  # last token held
    shifted = chosen + (following - chosen) / run.stride  # stride 15: 1/15 of a token
    noise = twin_noise(0, 2, (2, HORIZON, OBS), 2)
    expected = 0.7 * noise[1] + 0.3 * shifted.repeat_interleave(2, dim=0)
    torch.testing.assert_close(sampler.calls[1]["x_start"], expected)


@pytest.mark.parametrize("task_shift,option", [(True, None), (False, None), (True, False)])
def test_warm_start_shift_defaults_to_the_tasks_and_an_option_overrides_it(
    monkeypatch, task_shift, option
):
    planner, sampler, run = wall_case_planner(monkeypatch, True)
    run.task = dataclasses.replace(run.task, warm_start_shift=task_shift)
    config = PlannerConfig(candidates=2, warm_start_shift=option)
    planner = STPPlanner(run, config, -np.ones(ACT), np.ones(ACT))
    obs = np.repeat(START, 2, axis=0)
    first = planner.act(obs)
    planner.act(obs)
    chosen = torch.as_tensor(first.candidates[np.arange(2), first.best])
    following = torch.cat([chosen[:, 1:], chosen[:, -1:]], dim=1)
    shifted = option if option is not None else task_shift
    previous = chosen + (following - chosen) / run.stride if shifted else chosen
    noise = twin_noise(0, 2, (2, HORIZON, OBS), 2)
    expected = 0.7 * noise[1] + 0.3 * previous.repeat_interleave(2, dim=0)
    torch.testing.assert_close(sampler.calls[-1]["x_start"], expected)
    assert planner.config.label().startswith("K3-C2-warm-shift" if shifted else "K3-C2-warm-fea")


def test_locomotion_tasks_shift_the_warm_start_and_the_others_do_not():
    shifting = {name for name, task in TASKS.items() if task.warm_start_shift}
    assert shifting == {name for name, task in TASKS.items() if task.domain == "locomotion"}


def test_flow_matching_run_samples_without_step_conditioning(monkeypatch):
    _, sampler, run = wall_case_planner(monkeypatch, True)
    run.step_conditioned = False
    fm_planner = STPPlanner(run, PlannerConfig(candidates=2), -np.ones(ACT), np.ones(ACT))
    fm_planner.act(np.repeat(START, 2, axis=0))
    assert sampler.calls[-1]["condition_on_step"] is False


def test_same_noise_seed_gives_identical_actions():
    run = make_run()
    obs = np.array([obs_at(1, 2), obs_at(3, 2)], dtype=np.float32)

    def rollout(seed: int) -> list[np.ndarray]:
        planner = STPPlanner(
            run, PlannerConfig(candidates=4, noise_seed=seed), -np.ones(ACT), np.ones(ACT)
        )
        return [planner.act(obs).actions for _ in range(2)]

    a, b, other = rollout(7), rollout(7), rollout(8)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.allclose(a[0], other[0])


def test_steps_below_the_smallest_trained_one_are_asked_as_d_zero():
    model = RecordingModel()
    sample_plans(model, torch.zeros(2, 3), torch.zeros(2, 5, 3), 100, min_trained_step=1 / 64)
    assert all(float(d[0]) == 0.0 for _, d in model.calls)
    model = RecordingModel()
    sample_plans(model, torch.zeros(2, 3), torch.zeros(2, 5, 3), 3, min_trained_step=1 / 64)
    assert all(float(d[0]) == pytest.approx(1 / 3) for _, d in model.calls)


def test_an_episode_does_not_depend_on_its_batch_neighbours():
    run = make_run()
    alone = STPPlanner(run, PlannerConfig(candidates=3), -np.ones(ACT), np.ones(ACT))
    paired = STPPlanner(run, PlannerConfig(candidates=3), -np.ones(ACT), np.ones(ACT))
    a = alone.act(np.array([obs_at(1, 2)], dtype=np.float32))
    b = paired.act(np.array([obs_at(1, 2), obs_at(3, 2)], dtype=np.float32))
    np.testing.assert_allclose(a.candidates[0], b.candidates[0], atol=1e-6)


def test_grouped_sampling_matches_sampling_every_plan_on_its_own():
    """The DiT's shared conditioning per environment is only a saving: same plans."""
    torch.manual_seed(0)
    model = STPNetworks(OBS, ACT, HORIZON, ModelConfig(hidden=16, depth=2, heads=2)).eval()
    dit = model.shortcut_model
    for parameter in dit.parameters():  # zero-initialised gates would hide any mistake
        torch.nn.init.normal_(parameter, std=0.3)
    g = torch.Generator().manual_seed(2)
    state = torch.randn(3, OBS, generator=g)  # 3 environments, 5 candidates each
    x_start = torch.randn(15, HORIZON, OBS, generator=g)

    def per_plan(x, t, d, s):  # a plain callable: gets the state repeated per plan
        return dit(x, t, d, s)

    for t_start, chunk in ((0.0, 512), (0.3, 512), (0.3, 10)):
        grouped = sample_plans(dit, state, x_start, 3, t_start, chunk_size=chunk)
        plain = sample_plans(per_plan, state, x_start, 3, t_start, chunk_size=chunk)
        torch.testing.assert_close(grouped, plain, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(grouped[:, 0], state.repeat_interleave(5, dim=0))
    assert not torch.allclose(grouped, x_start)


def test_compiled_planner_matches_the_eager_one(capsys):
    """--compile is a speed option only: the same actions and plans within rounding."""
    pytest.importorskip("torch._inductor")
    run = make_run()
    for parameter in run.networks.sampling_model.parameters():
        torch.nn.init.normal_(parameter, std=0.3)
    obs = np.array([[0.1, 0.2, 0.0, 0.0], [0.3, -0.1, 0.1, 0.0]], dtype=np.float32)
    steps = {}
    for compiled in (False, True):
        planner = STPPlanner(
            run, PlannerConfig(candidates=3, compile=compiled), -np.ones(ACT), np.ones(ACT)
        )
        steps[compiled] = [planner.act(obs), planner.act(obs)]  # from noise, then warm
    for eager, fast in zip(steps[False], steps[True], strict=True):
        np.testing.assert_allclose(fast.candidates, eager.candidates, atol=1e-4, rtol=1e-4)
        np.testing.assert_allclose(fast.actions, eager.actions, atol=1e-4, rtol=1e-4)
    assert "--compile failed" not in capsys.readouterr().err  # it did compile


def test_compile_failure_falls_back_to_eager(monkeypatch, capsys):
    import stp.planning.compiled as compiled_module

    def broken_compile(function, **_):
        def fails(*args):
            raise RuntimeError("no C++ compiler found\nmore detail")

        return fails

    monkeypatch.setattr(compiled_module.torch, "compile", broken_compile)
    run = make_run()
    obs = np.zeros((1, OBS), dtype=np.float32)
    eager = STPPlanner(run, PlannerConfig(candidates=2), -np.ones(ACT), np.ones(ACT))
    fallback = STPPlanner(
        run, PlannerConfig(candidates=2, compile=True), -np.ones(ACT), np.ones(ACT)
    )
    np.testing.assert_allclose(fallback.act(obs).actions, eager.act(obs).actions, atol=1e-6)
    err = capsys.readouterr().err
    assert "--compile failed (RuntimeError: no C++ compiler found)" in err and "eagerly" in err


@pytest.mark.parametrize("use_warm_start", [True, False])
def test_planning_a_subset_of_rows_matches_planning_them_all(use_warm_start):
    """Rows left out (finished episodes) change nothing for the others' plans or noise."""
    run = make_run()
    obs = np.array([obs_at(1, 2), obs_at(3, 2), obs_at(3, 3)], dtype=np.float32)
    config = PlannerConfig(candidates=3, warm_start=use_warm_start)
    everyone = STPPlanner(run, config, -np.ones(ACT), np.ones(ACT))
    some = STPPlanner(run, config, -np.ones(ACT), np.ones(ACT))
    for step in range(3):
        full = everyone.act(obs)
        if step == 0:
            part = some.act(obs)
            np.testing.assert_array_equal(part.actions, full.actions)
            continue
        part = some.act(obs[[0, 2]], np.array([0, 2]))
        np.testing.assert_allclose(part.actions, full.actions[[0, 2]], atol=1e-6)
        np.testing.assert_allclose(part.candidates, full.candidates[[0, 2]], atol=1e-6)
    with pytest.raises(ValueError, match="first act"):
        STPPlanner(run, config, -np.ones(ACT), np.ones(ACT)).act(obs[:1], np.array([1]))


@pytest.mark.parametrize(
    "steps,warm_start,conditioned,note",
    [
        (50, True, True, "K=50 takes steps of d=0.014"),  # 0.7 / 50 < 1 / 64
        (100, False, True, "K=100 takes steps of d=0.01"),  # 1 / 100 < 1 / 64
        (50, False, True, None),  # d = 1 / 50 = 0.02: trained
        (64, False, True, None),  # d = 1 / 64, the smallest trained step itself
        (50, True, False, None),  # flow matching: every step is d = 0 anyway
    ],
)
def test_steps_below_the_trained_ones_are_noted_once(
    capsys, steps: int, warm_start: bool, conditioned: bool, note: str | None
):
    run = dataclasses.replace(make_run(), step_conditioned=conditioned, min_trained_step=1 / 64)
    config = PlannerConfig(sampling_steps=steps, candidates=2, warm_start=warm_start)
    STPPlanner(run, config, -np.ones(ACT), np.ones(ACT))
    err = capsys.readouterr().err
    if note is None:
        assert err == ""
    else:
        assert err == (
            f"note: {note}, below the smallest step size this run was trained on "
            "(0.01562); those steps are taken as flow-matching (d = 0) Euler steps\n"
        )


# --- sampler: messages, chunks, step sizes ---------------------------------------------


def test_sample_plans_refusals_are_exact():
    with pytest.raises(ValueError) as error:
        sample_plans(RecordingModel(), torch.zeros(1, 2), torch.zeros(1, 3, 2), 0)
    assert str(error.value) == "sampling steps K must be >= 1, got 0"
    with pytest.raises(ValueError) as error:
        sample_plans(RecordingModel(), torch.zeros(2, 2), torch.zeros(5, 3, 2), 1)
    assert str(error.value) == "5 plans do not split into 2 states"


@pytest.mark.parametrize(
    "groups,per_group,chunk_size,calls_per_step",
    [
        (2, 300, 512, 2),  # 600 plans: one environment's 300 per call
        (3, 171, None, 2),  # 513 plans, just over the default 512: 2 + 1 environments
        (3, 170, None, 1),  # 510 plans: one call
        (1, 600, 512, 1),  # one environment's candidates are never split
    ],
)
def test_large_batches_are_sampled_in_chunks_of_whole_environments(
    groups, per_group, chunk_size, calls_per_step
):
    model = RecordingModel()
    options = {} if chunk_size is None else {"chunk_size": chunk_size}
    state = torch.arange(groups * 2.0).view(groups, 2)
    plans = sample_plans(model, state, torch.zeros(groups * per_group, 3, 2), 2, **options)
    assert len(model.calls) == 2 * calls_per_step
    torch.testing.assert_close(plans[:, 0], state.repeat_interleave(per_group, dim=0))


def test_chunks_keep_the_smallest_trained_step():
    model = RecordingModel()
    state, x_start = torch.zeros(2, 2), torch.zeros(600, 3, 2)
    sample_plans(model, state, x_start, 100, chunk_size=512, min_trained_step=1 / 64)
    assert len(model.calls) == 200 and all(float(d.max()) == 0.0 for _, d in model.calls)


def test_a_step_of_exactly_the_smallest_trained_size_is_asked_as_itself():
    model = RecordingModel()
    sample_plans(model, torch.zeros(2, 3), torch.zeros(2, 5, 3), 64, min_trained_step=1 / 64)
    assert all(float(d[0]) == 1 / 64 for _, d in model.calls)


class VelocityOnly(RecordingModel):
    """A plain callable that happens to have a `velocity` attribute but no `condition`."""

    velocity = "not the DiT's"


def test_only_a_model_with_both_condition_and_velocity_is_called_grouped():
    model = VelocityOnly()
    sample_plans(model, torch.zeros(2, 3), torch.zeros(4, 5, 3), 2)
    assert len(model.calls) == 2 and model.calls[0][0].shape == (4,)  # one t per plan


def test_warm_start_defaults_to_the_papers_signal_level():
    g = torch.Generator().manual_seed(0)
    prev, noise = torch.randn(3, 5, 2, generator=g), torch.randn(3, 5, 2, generator=g)
    torch.testing.assert_close(warm_start(prev, noise), 0.7 * noise + 0.3 * prev)


# --- planner: bookkeeping, bounds, the options it passes on ------------------------------


def test_the_first_partial_act_after_a_reset_is_refused():
    planner = STPPlanner(make_run(), PlannerConfig(candidates=2), -np.ones(ACT), np.ones(ACT))
    with pytest.raises(ValueError) as error:
        planner.act(np.zeros((1, OBS), np.float32), rows=np.array([0]))
    assert str(error.value) == "the first act() after a reset must plan every environment"


def test_warm_start_level_and_smallest_step_are_passed_on(monkeypatch):
    levels = []

    def recording_warm_start(previous, noise, t_start=0.3):
        levels.append(t_start)
        return warm_start(previous, noise, t_start)

    monkeypatch.setattr(planner_module, "warm_start", recording_warm_start)
    planner, sampler, run = wall_case_planner(monkeypatch, True, warm_start_t=0.5)
    run.min_trained_step = 0.2
    planner.act(np.repeat(START, 2, axis=0))
    planner.act(np.repeat(START, 2, axis=0))
    first, second = sampler.calls
    assert first["min_trained_step"] == second["min_trained_step"] == 0.2
    assert (first["t_start"], second["t_start"]) == (0.0, 0.5)
    assert levels == [0.5]


def test_counts_of_decisions_without_a_feasible_candidate(monkeypatch):
    planner, _, _ = wall_case_planner(monkeypatch, True)
    step = planner.act(np.repeat(START, 2, axis=0))  # each env has one feasible plan
    assert (planner.decisions, planner.decisions_without_feasible) == (2, 0)
    assert step.feasible.tolist() == [[False, True], [True, False]]
    assert step.candidate_scores.dtype == torch.float32  # the penalty keeps the critic's dtype
    monkeypatch.setattr(planner_module, "feasibility_penalty", lambda *a: np.ones((2, 2)))
    planner.act(np.repeat(START, 2, axis=0))  # now none is
    assert (planner.decisions, planner.decisions_without_feasible) == (4, 2)
    planner.act(np.repeat(START, 2, axis=0))
    assert (planner.decisions, planner.decisions_without_feasible) == (6, 4)


def test_without_the_wall_penalty_no_feasibility_is_reported(monkeypatch):
    planner, _, _ = wall_case_planner(monkeypatch, False)
    step = planner.act(np.repeat(START, 2, axis=0))
    assert step.feasible is None and planner.decisions == 0
    assert step.candidate_scores.dtype == torch.float32


class FixedActions(nn.Module):
    def __init__(self, actions: torch.Tensor):
        super().__init__()
        self.actions = actions

    def forward(self, state, next_state):
        return self.actions


def test_actions_are_clamped_to_both_bounds(monkeypatch):
    planner, _, run = wall_case_planner(monkeypatch, False)
    planner = STPPlanner(run, planner.config, np.full(ACT, -0.5), np.full(ACT, 0.5))
    run.networks.inverse_dynamics = FixedActions(torch.tensor([[-9.0, 9.0], [9.0, -9.0]]))
    actions = planner.act(np.repeat(START, 2, axis=0)).actions
    np.testing.assert_array_equal(actions, [[-0.5, 0.5], [0.5, -0.5]])
    assert actions.dtype == np.float64


def test_noise_scale_scales_the_fresh_and_the_warm_start_noise(monkeypatch):
    planner, sampler, _ = wall_case_planner(monkeypatch, True, noise_scale=0.5)
    obs = np.repeat(START, 2, axis=0)
    first = planner.act(obs)
    planner.act(obs)
    noise = twin_noise(0, 2, (2, HORIZON, OBS), 2)
    torch.testing.assert_close(sampler.calls[0]["x_start"], 0.5 * noise[0])
    chosen = torch.as_tensor(first.candidates[np.arange(2), first.best])
    expected = 0.7 * 0.5 * noise[1] + 0.3 * chosen.repeat_interleave(2, dim=0)
    torch.testing.assert_close(sampler.calls[1]["x_start"], expected)


@pytest.mark.parametrize("top", [2, 5])
def test_top_actions_average_the_best_candidates_and_keep_the_best_plan(monkeypatch, top):
    planner, _, run = wall_case_planner(monkeypatch, False)
    config = dataclasses.replace(planner.config, top_actions=top)
    planner = STPPlanner(run, config, np.full(ACT, -100.0), np.full(ACT, 100.0))
    step = planner.act(np.repeat(START, 2, axis=0))
    # Both candidates (C = 2, so also for top = 5): 10 x the first move, through the
    # wall (0, +1 cell) and around it (+1 cell, 0), averaged.
    np.testing.assert_allclose(step.actions, [[5.0, 5.0], [5.0, 5.0]], atol=1e-5)
    best = torch.as_tensor(step.candidates[np.arange(2), step.best])
    torch.testing.assert_close(planner.previous, best)  # the critic's choice still warm-starts


def test_the_default_planner_executes_the_best_plans_action(monkeypatch):
    planner, _, run = wall_case_planner(monkeypatch, False)
    planner = STPPlanner(run, planner.config, np.full(ACT, -100.0), np.full(ACT, 100.0))
    step = planner.act(np.repeat(START, 2, axis=0))
    np.testing.assert_allclose(step.actions, [[0.0, 10.0], [0.0, 10.0]], atol=1e-5)  # through


@pytest.mark.parametrize("option", [{"noise_scale": 0.0}, {"top_actions": 0}])
def test_sampling_options_out_of_range_are_refused(option):
    with pytest.raises(ValueError, match="invalid option"):
        PlannerConfig(**option)


def test_sampling_options_name_the_evaluation():
    hopper, umaze = get_task("hopper-medium"), get_task("maze2d-umaze")
    assert PlannerConfig().resolve(hopper).label() == "K3-C30-warm-shift-top10-fea5"
    assert PlannerConfig(top_actions=1).resolve(hopper).label() == "K3-C30-warm-shift-fea5"
    assert PlannerConfig().resolve(umaze).label() == "K3-C30-warm-fea5"
    scaled = PlannerConfig(noise_scale=0.5, top_actions=3).resolve(umaze)
    assert scaled.label() == "K3-C30-warm-scale0.5-top3-fea5"


@pytest.mark.parametrize("task_top", [1, 10])
@pytest.mark.parametrize("option", [None, 1, 4])
def test_top_actions_default_to_the_tasks_and_an_option_overrides_it(task_top, option):
    run = make_run()
    run.task = dataclasses.replace(run.task, top_actions=task_top)
    planner = STPPlanner(run, PlannerConfig(top_actions=option), -np.ones(ACT), np.ones(ACT))
    assert planner.top_actions == (task_top if option is None else option)


def test_locomotion_tasks_average_ten_actions_and_the_others_take_the_best():
    averaging = {name for name, task in TASKS.items() if task.top_actions != 1}
    assert averaging == {name for name, task in TASKS.items() if task.domain == "locomotion"}
    assert all(TASKS[name].top_actions == 10 for name in averaging)
