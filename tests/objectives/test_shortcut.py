"""Shortcut targets, step sampling, the loss, and one-step sampling on a toy distribution."""

import numpy as np
import pytest
import torch
from torch import nn

from stp.objectives.shortcut import (
    ShortcutObjectiveConfig,
    plan_weights,
    sample_half_steps,
    shortcut_loss,
    shortcut_targets,
    state_weights,
)
from stp.planning.sampler import sample_plans

B, H, D = 64, 4, 3


def toy_fn(x, t, d, s):
    """A deterministic stand-in for the (EMA) shortcut network."""
    return x * (1 + t[:, None, None]) + d[:, None, None] + s[:, None, :] * 0.1


def make_batch(seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    x_1 = torch.randn(B, H, D, generator=g)
    return x_1, x_1[:, 0].clone()


def test_bootstrap_target_is_two_half_step_composite():
    x_1, state = make_batch()
    config = ShortcutObjectiveConfig(lambda_sc=1.0, bootstrap_fraction=0.5, target_clip=2.0)
    out = shortcut_targets(x_1, state, toy_fn, config, torch.Generator().manual_seed(1))
    n_boot = B // 2
    assert out.bootstrap.tolist() == [True] * n_boot + [False] * (B - n_boot)
    assert torch.equal(out.x_t[:, 0], x_1[:, 0])

    boot = out.bootstrap
    x_t, t, d, s = out.x_t[boot], out.t[boot], out.d[boot], state[boot]
    half = d / 2
    assert (d > 0).all()
    assert (t >= 0).all() and (t + d <= 1 + 1e-6).all()
    # The teacher is asked for d = 0 below the smallest trained step (anchoring).
    teacher_d = torch.where(half < 2 * config.min_step, torch.zeros_like(half), half)
    assert (teacher_d == 0).any() and (teacher_d > 0).any()
    v1 = toy_fn(x_t, t, teacher_d, s)
    x_mid = x_t + half[:, None, None] * v1
    x_mid[:, 0] = x_1[boot, 0]
    v2 = toy_fn(x_mid, t + half, teacher_d, s)
    raw = (v1 + v2) / 2
    torch.testing.assert_close(out.target[boot], raw.clamp(-2.0, 2.0))
    assert (raw.abs() > 2.0).any(), "the clip should be exercised by this batch"
    assert out.target[boot].abs().max() <= 2.0

    fm = ~boot
    assert (out.d[fm] == 0).all()
    t_fm = out.t[fm]
    keep = t_fm < 0.99
    assert keep.sum() > 10
    x_t_fm, x_1_fm, tt = out.x_t[fm][keep], x_1[fm][keep], t_fm[keep][:, None, None]
    x_0 = (x_t_fm - tt * x_1_fm) / (1 - tt)
    torch.testing.assert_close(
        out.target[fm][keep][:, 1:], (x_1_fm - x_0)[:, 1:], atol=1e-3, rtol=1e-3
    )


def test_no_bootstrap_rows_without_self_consistency():
    x_1, state = make_batch()
    config = ShortcutObjectiveConfig(lambda_sc=0.0)
    calls = []

    def recording(*args):
        calls.append(args)
        return toy_fn(*args)

    out = shortcut_targets(x_1, state, recording, config, torch.Generator().manual_seed(1))
    assert not out.bootstrap.any()
    assert (out.d == 0).all()
    assert not calls
    assert torch.equal(out.x_t[:, 0], x_1[:, 0])


@pytest.mark.parametrize("mode", ["loguniform", "dyadic", "dyadic+thirds"])
def test_half_steps_stay_inside_the_unit_interval(mode):
    config = ShortcutObjectiveConfig(step_sampling=mode)
    half, t = sample_half_steps(5000, config, torch.Generator().manual_seed(0))
    assert half.shape == t.shape == (5000,)
    # The thirds family is the dyadic grid divided by 3, so it reaches min_step / 3.
    smallest = config.min_step / 3 if mode == "dyadic+thirds" else config.min_step
    assert (half >= smallest * (1 - 1e-6)).all() and (half <= 0.5 + 1e-6).all()
    assert (t >= 0).all()
    assert (t + 2 * half <= 1 + 1e-6).all()
    step = 2 * half
    third = torch.isclose(step, torch.tensor(1.0 / 3.0), rtol=0, atol=1e-7)
    if mode == "dyadic+thirds":
        assert third.any()
        assert (step == torch.tensor(1.0 / 3.0)).any()  # exactly, in float32
    else:
        assert not third.any()
    if mode == "loguniform":
        lo = 2 * config.min_step
        assert step.min() < lo * 1.1 and step.max() > 0.9
        # Every octave of [2 min_step, 1] (six for 1/128) is sampled about equally often.
        octaves = round(np.log2(1 / lo))
        octave = torch.floor(torch.log2(step / lo)).clamp(0, octaves - 1).long()
        counts = torch.bincount(octave, minlength=octaves)
        assert len(counts) == octaves == 6
        assert (counts > 5000 / octaves * 0.8).all(), counts
    if mode == "dyadic":
        log2 = torch.log2(step)
        assert torch.equal(log2, torch.round(log2))


def test_loss_ignores_token_zero_and_combines_terms():
    x_1, state = make_batch()
    config = ShortcutObjectiveConfig(lambda_sc=1.0, bootstrap_fraction=0.25)
    out = shortcut_targets(x_1, state, toy_fn, config, torch.Generator().manual_seed(1))
    prediction = torch.randn(B, H, D, generator=torch.Generator().manual_seed(2))
    lam = 0.7
    loss, logs = shortcut_loss(prediction, out, lam)
    moved = prediction.clone()
    moved[:, 0] += 100.0
    torch.testing.assert_close(shortcut_loss(moved, out, lam)[0], loss)

    error = ((prediction - out.target)[:, 1:] ** 2).mean(dim=(1, 2))
    fm = error[~out.bootstrap].mean()
    sc = error[out.bootstrap].mean()
    torch.testing.assert_close(loss, fm + lam * sc)
    assert logs["loss_fm"] == pytest.approx(float(fm))
    assert logs["loss_sc"] == pytest.approx(float(sc))


def test_position_weight_scales_the_xy_error_and_keeps_the_mean_weight():
    assert state_weights(D, 1.0) is None  # the paper's plain MSE: no weights at all
    weights = state_weights(D, 4.0)
    assert weights is not None
    torch.testing.assert_close(weights.mean(), torch.tensor(1.0))
    torch.testing.assert_close(weights[0] / weights[2], torch.tensor(4.0))
    x_1, state = make_batch()
    config = ShortcutObjectiveConfig(lambda_sc=1.0, bootstrap_fraction=0.25)
    out = shortcut_targets(x_1, state, toy_fn, config, torch.Generator().manual_seed(1))
    # An error in x alone costs 4x what the same error in the third dim does.
    off_x, off_z = out.target.clone(), out.target.clone()
    off_x[:, 1:, 0] += 1.0
    off_z[:, 1:, 2] += 1.0
    loss_x = shortcut_loss(off_x, out, 1.0, weights)[0]
    loss_z = shortcut_loss(off_z, out, 1.0, weights)[0]
    torch.testing.assert_close(loss_x, 4.0 * loss_z)


def test_return_weight_leans_the_loss_to_high_return_plans():
    returns = torch.linspace(-1.0, 1.0, B)
    assert plan_weights(returns, 0.0) is None  # the paper's loss: every plan counts alike
    weights = plan_weights(returns, 2.0)
    assert weights is not None
    torch.testing.assert_close(weights[-1], torch.tensor(1.0))  # the best plan: full weight
    torch.testing.assert_close(weights[0], torch.exp(torch.tensor(-4.0)))
    x_1, state = make_batch()
    config = ShortcutObjectiveConfig(lambda_sc=1.0, bootstrap_fraction=0.25)
    out = shortcut_targets(x_1, state, toy_fn, config, torch.Generator().manual_seed(1))
    prediction = torch.randn(B, H, D, generator=torch.Generator().manual_seed(2))
    loss = shortcut_loss(prediction, out, 0.5, row_weights=weights)[0]
    error = ((prediction - out.target)[:, 1:] ** 2).mean(dim=(1, 2)) * weights
    expected = error[~out.bootstrap].mean() + 0.5 * error[out.bootstrap].mean()
    torch.testing.assert_close(loss, expected)
    # The same error costs less on a low-return plan than on a high-return one.
    low, high = out.target.clone(), out.target.clone()
    low[B // 2 - 1, 1:] += 1.0  # a flow-matching row of return below 0
    high[B - 1, 1:] += 1.0
    assert (
        shortcut_loss(low, out, 0.5, row_weights=weights)[0]
        < (shortcut_loss(high, out, 0.5, row_weights=weights)[0])
    )


# --- one-step generation on a toy 2-D distribution --------------------------------------

MODES = 8
_angles = 2 * np.pi * np.arange(MODES) / MODES
MEANS = np.stack([2 * np.cos(_angles), 2 * np.sin(_angles)], axis=1).astype(np.float32)


class ToyVelocity(nn.Module):
    """Velocity net for 'plans' of H = 2 tokens: a constant dummy state and a 2-D point."""

    def __init__(self, hidden: int = 64):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(4, hidden),
            nn.SiLU(),
            nn.Linear(hidden, hidden),
            nn.SiLU(),
            nn.Linear(hidden, hidden),
            nn.SiLU(),
            nn.Linear(hidden, 2),
        )

    def forward(self, x, t, d, state):
        v = self.net(torch.cat([x[:, 1], t[:, None], d[:, None]], dim=-1))
        return torch.stack([torch.zeros_like(v), v], dim=1)


def toy_plans(n: int, g: torch.Generator) -> torch.Tensor:
    k = torch.randint(MODES, (n,), generator=g)
    points = torch.from_numpy(MEANS)[k] + 0.1 * torch.randn(n, 2, generator=g)
    return torch.stack([torch.zeros(n, 2), points], dim=1)


def train_toy(lambda_sc: float, seed: int, steps: int = 500, batch: int = 128) -> ToyVelocity:
    torch.manual_seed(seed)
    net = ToyVelocity()
    opt = torch.optim.Adam(net.parameters(), lr=2e-3)
    config = ShortcutObjectiveConfig(lambda_sc=lambda_sc)  # the project's defaults otherwise
    g = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        x_1 = toy_plans(batch, g)
        state = x_1[:, 0]
        targets = shortcut_targets(x_1, state, net, config, g)
        prediction = net(targets.x_t, targets.t, targets.d, state)
        loss, _ = shortcut_loss(prediction, targets, lambda_sc)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return net


def nearest_mode(net: nn.Module, steps: int, condition_on_step: bool, seed: int):
    """Mean distance of samples to their nearest mixture mean, and how many modes are hit."""
    n = 1000
    x_0 = torch.randn(n, 2, 2, generator=torch.Generator().manual_seed(seed + 100))
    plans = sample_plans(net, torch.zeros(n, 2), x_0, steps, 0.0, condition_on_step)
    assert (plans[:, 0] == 0).all()
    dist = np.linalg.norm(plans[:, 1].numpy()[:, None] - MEANS[None], axis=-1)
    nearest = dist.min(axis=1)
    modes_hit = len(np.unique(dist.argmin(axis=1)[nearest < 0.5]))
    return float(nearest.mean()), modes_hit


def test_shortcut_samples_the_data_in_one_step_where_flow_matching_cannot():
    # Seeds 0, 1, 2 measured: shortcut 0.58 / 0.56 / 0.53, FM-only 1.74 / 1.77 / 1.74
    # (ratio 3.0-3.3, 8/8 modes hit); FM-only with 16 Euler steps 0.41 for all three.
    torch.set_num_threads(1)
    seed = 0
    shortcut = train_toy(1.0, seed)
    flow = train_toy(0.0, seed)
    sc_dist, sc_modes = nearest_mode(shortcut, 1, True, seed)
    fm_dist, _ = nearest_mode(flow, 1, False, seed)
    assert sc_dist * 2.0 < fm_dist, (sc_dist, fm_dist)
    assert sc_modes >= 6, sc_modes
    # The FM-only model is not broken: with many Euler steps it does reach the data.
    fm_many, _ = nearest_mode(flow, 16, False, seed)
    assert fm_many * 1.5 < fm_dist, (fm_many, fm_dist)


@pytest.mark.parametrize("mode", ["loguniform", "dyadic", "dyadic+thirds"])
def test_every_draw_comes_from_the_generator(mode):
    """Not from torch's global stream: a resumed run replays its batches exactly."""
    config = ShortcutObjectiveConfig(step_sampling=mode)
    x_1, state = make_batch()
    drawn = []
    for global_seed in (1, 2):
        torch.manual_seed(global_seed)
        out = shortcut_targets(x_1, state, toy_fn, config, torch.Generator().manual_seed(5))
        torch.manual_seed(global_seed + 10)
        half, t = sample_half_steps(200, config, torch.Generator().manual_seed(6))
        drawn.append((out.x_t, out.t, out.d, out.target, half, t))
    for first, second in zip(*drawn, strict=True):
        assert torch.equal(first, second)


def test_loguniform_half_steps_are_continuous():
    """Log-uniform d takes a new value at every draw, unlike the dyadic grids."""
    config = ShortcutObjectiveConfig(step_sampling="loguniform")
    half, _ = sample_half_steps(2000, config, torch.Generator().manual_seed(0))
    assert len(torch.unique(half)) > 1900
    # P(d < 0.01) = log(0.01 / min_step) / log(0.5 / min_step) = 0.059 for min_step 1/128
    share = (half < 0.01).float().mean().item()
    assert abs(share - 0.0594) < 0.015, share


@pytest.mark.parametrize("mode", ["dyadic", "dyadic+thirds"])
def test_grid_half_steps_cover_every_level_and_every_slot(mode):
    config = ShortcutObjectiveConfig(step_sampling=mode)
    half, t = sample_half_steps(40_000, config, torch.Generator().manual_seed(0))
    dyadic = {2.0**-j for j in range(1, 8)}  # min_step 1/128: d = 1/2 .. 1/128
    expected = dyadic | ({d / 3 for d in dyadic} if mode == "dyadic+thirds" else set())
    values = {round(v, 6) for v in half.tolist()}  # float32 thirds
    assert values == {round(v, 6) for v in expected}
    for d in (0.25, 0.125, 1 / 12):
        if mode == "dyadic" and d == 1 / 12:
            continue
        rows = torch.isclose(half, torch.tensor(d, dtype=torch.float32))
        slots = torch.round(t[rows] / d)
        assert torch.allclose(t[rows], slots * d, atol=1e-6)  # t is a multiple of d
        # every multiple of d with t + 2d <= 1 appears, the last one t = 1 - 2d included
        assert set(slots.long().tolist()) == set(range(round((1 - 2 * d) / d) + 1))


def test_the_teacher_is_told_d_from_twice_the_smallest_step():
    """Half steps below 2 min_step are asked of the teacher as d = 0 (flow matching); 2
    min_step itself is a trained step."""
    config = ShortcutObjectiveConfig(step_sampling="dyadic", bootstrap_fraction=1.0)
    asked = []

    def teacher(x, t, d, s):
        asked.append(d.clone())
        return toy_fn(x, t, d, s)

    x_1, state = make_batch()
    out = shortcut_targets(x_1, state, teacher, config, torch.Generator().manual_seed(0))
    half = out.d / 2
    for value, told in ((config.min_step, 0.0), (2 * config.min_step, 2 * config.min_step)):
        rows = torch.isclose(half, torch.tensor(value))
        assert rows.any()
        assert torch.all(asked[0][rows] == told)


def test_a_batch_without_bootstrap_rows_has_a_zero_consistency_term():
    x_1, state = make_batch()
    config = ShortcutObjectiveConfig(lambda_sc=0.0)
    out = shortcut_targets(x_1, state, toy_fn, config, torch.Generator().manual_seed(0))
    total, terms = shortcut_loss(torch.zeros_like(out.target), out, lambda_sc=1.0)
    assert terms["loss_sc"] == 0.0 and torch.isclose(total, torch.tensor(terms["loss_fm"]))
