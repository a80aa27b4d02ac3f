"""Jump-step windows, returns-to-go, scaling and sampling on hand-built episodes."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from stp.data.episodes import DatasetError, Episodes
from stp.data.windows import (
    Normalizer,
    PlanCoordinates,
    ReturnScaler,
    WindowDataset,
    returns_to_go,
)

# Three episodes: steps 0..3 (ends terminal), 4..9 (ends on a timeout), 10..12 (trailing,
# no flag). Observation i is (i, 10 * episode + i^2 / 10), so every row is unique.
LENGTHS = [4, 6, 3]
N = sum(LENGTHS)
EPISODE = np.repeat(np.arange(3), LENGTHS)
REWARDS = np.array([1, 2, 3, 4, 0, 1, 0, 2, 0, 1, 3, 0, 5], dtype=np.float32)
SOURCE = "hand-built.hdf5"


def _episodes() -> Episodes:
    steps = np.arange(N, dtype=np.float64)
    observations = np.stack([steps, 10.0 * EPISODE + steps**2 / 10], axis=1)
    actions = np.stack([np.sin(steps), np.cos(steps), steps / N], axis=1)
    terminals = np.zeros(N, bool)
    terminals[3] = True
    ends = np.zeros(N, bool)
    ends[9] = True
    return Episodes.from_flat(observations, actions, REWARDS, terminals, ends, source=SOURCE)


@pytest.fixture
def episodes() -> Episodes:
    return _episodes()


def test_from_flat_boundaries(episodes: Episodes) -> None:
    np.testing.assert_array_equal(episodes.starts, [0, 4, 10])
    np.testing.assert_array_equal(episodes.lengths, LENGTHS)


def test_window_indices_pad_with_last_state(episodes: Episodes) -> None:
    ds = WindowDataset(episodes, horizon=3, stride=2, discount=0.5)
    idx = ds.window_indices(torch.arange(N))
    assert idx.shape == (N, 3)
    expected = {
        0: [0, 2, 3],
        1: [1, 3, 3],
        2: [2, 3, 3],
        3: [3, 3, 3],
        4: [4, 6, 8],
        5: [5, 7, 9],
        8: [8, 9, 9],
        9: [9, 9, 9],
        10: [10, 12, 12],
        12: [12, 12, 12],
    }
    for k, row in expected.items():
        assert idx[k].tolist() == row, k
    # Never leaves the start's episode, never goes backwards.
    idx_np = idx.numpy()
    assert np.all(EPISODE[idx_np] == EPISODE[:, None])
    assert np.all(np.diff(idx_np, axis=1) >= 0)


def test_window_indices_long_horizon(episodes: Episodes) -> None:
    ds = WindowDataset(episodes, horizon=8, stride=3, discount=0.5)
    idx = ds.window_indices(torch.tensor([4, 11]))
    assert idx.tolist() == [[4, 7, 9, 9, 9, 9, 9, 9], [11, 12, 12, 12, 12, 12, 12, 12]]


# Hand computation with gamma = 0.5, backwards within each episode.
RTG = np.array([3.25, 4.5, 5.0, 4.0, 0.78125, 1.5625, 1.125, 2.25, 0.5, 1.0, 4.25, 2.5, 5.0])
# Absorbing end: the last state's reward repeats forever, so the last step is worth
# r_last / (1 - gamma) = r_last + gamma * r_last / (1 - gamma); here the tail equals r_last.
# Episode 0 ends in a terminal state and gets no tail.
RTG_ABSORBING = np.array([3.25, 4.5, 5.0, 4.0, 0.8125, 1.625, 1.25, 2.5, 1.0, 2.0, 5.5, 5.0, 10.0])


def test_returns_to_go_hand_computed(episodes: Episodes) -> None:
    np.testing.assert_allclose(returns_to_go(episodes, 0.5), RTG)
    direct = np.zeros(N)
    for k in range(N):
        end = episodes.starts[EPISODE[k]] + episodes.lengths[EPISODE[k]]
        direct[k] = sum(0.5**h * REWARDS[k + h] for h in range(end - k))
    np.testing.assert_allclose(RTG, direct)


def test_returns_to_go_absorbing_end(episodes: Episodes) -> None:
    gamma = 0.5
    absorbing = returns_to_go(episodes, gamma, absorbing_end=True)
    np.testing.assert_allclose(absorbing, RTG_ABSORBING)
    plain = returns_to_go(episodes, gamma)
    for e, (start, length) in enumerate(zip(episodes.starts, episodes.lengths, strict=True)):
        last = start + length - 1
        steps = np.arange(start, last + 1)
        tail = 0.0 if e == 0 else gamma * REWARDS[last] / (1 - gamma)
        np.testing.assert_allclose(absorbing[steps] - plain[steps], gamma ** (last - steps) * tail)
        if e > 0:  # repeating r_last forever
            np.testing.assert_allclose(absorbing[last], REWARDS[last] / (1 - gamma))


def test_returns_to_go_other_discount(episodes: Episodes) -> None:
    gamma = 0.9
    absorbing = returns_to_go(episodes, gamma, absorbing_end=True)
    # Trailing episode r = (3, 0, 5), then 5 forever.
    np.testing.assert_allclose(absorbing[12], 5 / (1 - gamma))
    np.testing.assert_allclose(absorbing[10], 3 + gamma**2 * 5 / (1 - gamma))
    # gamma = 1 has no finite tail: plain returns.
    np.testing.assert_allclose(
        returns_to_go(episodes, 1.0, absorbing_end=True), returns_to_go(episodes, 1.0)
    )


def test_timeout_tail_continues_a_timed_out_episode_at_its_mean_reward(
    episodes: Episodes,
) -> None:
    """Episode 0 ends on a terminal and keeps its plain return; the others timed out and
    gain gamma^(steps to the end) * their mean reward / (1 - gamma)."""
    gamma = 0.9
    tailed = returns_to_go(episodes, gamma, terminal_penalty=-10.0, timeout_tail="mean")
    plain = returns_to_go(episodes, gamma, terminal_penalty=-10.0)
    for e, (start, length) in enumerate(zip(episodes.starts, episodes.lengths, strict=True)):
        steps = np.arange(start, start + length)
        last = start + length - 1
        tail = 0.0 if e == 0 else gamma * REWARDS[steps].mean() / (1 - gamma)
        np.testing.assert_allclose(tailed[steps] - plain[steps], gamma ** (last - steps) * tail)
    with pytest.raises(ValueError, match="timeout_tail"):
        returns_to_go(episodes, gamma, timeout_tail="last")  # type: ignore[arg-type]


def test_returns_to_go_terminal_penalty(episodes: Episodes) -> None:
    """Only the terminal episode (steps 0..3) is penalised, discounted back from step 3."""
    gamma = 0.5
    penalised = returns_to_go(episodes, gamma, terminal_penalty=-100.0)
    difference = penalised - returns_to_go(episodes, gamma)
    np.testing.assert_allclose(difference[:4], -100.0 * gamma ** (3 - np.arange(4)))
    np.testing.assert_allclose(difference[4:], 0.0)
    np.testing.assert_array_equal(episodes.rewards, REWARDS)  # the data are not changed


def test_return_scaler_maps_min_max(episodes: Episodes) -> None:
    ds = WindowDataset(episodes, horizon=3, stride=2, discount=0.5, absorbing_end=True)
    assert ds.return_scaler.low == pytest.approx(RTG_ABSORBING.min())
    assert ds.return_scaler.high == pytest.approx(RTG_ABSORBING.max())
    scaled = ds.return_scaler.scale(torch.tensor([RTG_ABSORBING.min(), RTG_ABSORBING.max()]))
    np.testing.assert_allclose(scaled.numpy(), [-1.0, 1.0], atol=1e-7)
    scaler = ReturnScaler(2.0, 6.0)
    np.testing.assert_allclose(scaler.scale(torch.tensor([2.0, 4.0, 6.0])).numpy(), [-1, 0, 1])
    assert ReturnScaler.from_state_dict(json.loads(json.dumps(scaler.state_dict()))) == scaler


def _rows(ds: WindowDataset, states: torch.Tensor, raw: np.ndarray) -> np.ndarray:
    """Which raw observation each normalised state is (they are all distinct)."""
    unnorm = ds.normalizer.unnormalize(states).numpy().reshape(-1, raw.shape[1])
    dist = np.linalg.norm(unnorm[:, None, :] - raw[None, :, :], axis=-1)
    rows = dist.argmin(axis=1)
    assert np.all(dist[np.arange(len(rows)), rows] < 1e-4)
    return rows.reshape(states.shape[:-1])


def test_sample_shapes_and_consistency(episodes: Episodes) -> None:
    horizon, stride, batch = 3, 2, 64
    ds = WindowDataset(episodes, horizon=horizon, stride=stride, discount=0.5, absorbing_end=True)
    assert len(ds) == N
    b = ds.sample(batch, torch.Generator().manual_seed(0))
    assert b.windows.shape == (batch, horizon, 2)
    assert b.returns.shape == (batch,)
    assert b.id_states.shape == (batch, 2)
    assert b.id_next_states.shape == (batch, 2)
    assert b.id_actions.shape == (batch, 3)
    for t in (b.windows, b.returns, b.id_states, b.id_next_states, b.id_actions):
        assert t.dtype == torch.float32
    assert b.returns.min() >= -1 - 1e-6 and b.returns.max() <= 1 + 1e-6

    raw = episodes.observations
    # Plans are windows of the normalised states, starting anywhere.
    plan_rows = _rows(ds, b.windows, raw)
    np.testing.assert_array_equal(plan_rows, ds.window_indices(torch.from_numpy(plan_rows[:, 0])))
    expected_returns = ds.return_scaler.scale(torch.from_numpy(RTG_ABSORBING[plan_rows[:, 0]]))
    np.testing.assert_allclose(b.returns.numpy(), expected_returns.numpy(), atol=1e-6)
    # Inverse-dynamics tuples: s_k, s_{k+M} in the same episode, a_k raw.
    k = _rows(ds, b.id_states, raw)
    nxt = _rows(ds, b.id_next_states, raw)
    np.testing.assert_array_equal(nxt, k + stride)
    np.testing.assert_array_equal(EPISODE[nxt], EPISODE[k])
    np.testing.assert_allclose(b.id_actions.numpy(), episodes.actions[k])
    # Every valid k (k + M inside its episode) is reachable, no others.
    valid = {i for i in range(N) if i + stride < N and EPISODE[i + stride] == EPISODE[i]}
    many = ds.sample(2000, torch.Generator().manual_seed(1))
    assert set(_rows(ds, many.id_states, raw).tolist()) == valid


def test_inverse_dynamics_tuples_have_their_own_batch_size(episodes: Episodes) -> None:
    ds = WindowDataset(episodes, horizon=3, stride=2, discount=0.5)
    b = ds.sample(8, torch.Generator().manual_seed(0), id_batch_size=40)
    assert b.windows.shape[0] == b.returns.shape[0] == 8
    assert b.id_states.shape[0] == b.id_next_states.shape[0] == b.id_actions.shape[0] == 40
    # Unset, it is the window batch's, drawn exactly as before the option existed.
    same = ds.sample(8, torch.Generator().manual_seed(0), id_batch_size=None)
    plain = ds.sample(8, torch.Generator().manual_seed(0))
    assert torch.equal(same.id_states, plain.id_states) and same.id_states.shape[0] == 8
    assert torch.equal(b.windows, plain.windows)  # the windows are drawn first


def test_sample_repeatable_with_generator(episodes: Episodes) -> None:
    ds = WindowDataset(episodes, horizon=4, stride=1, discount=0.5)
    a = ds.sample(32, torch.Generator().manual_seed(7))
    b = ds.sample(32, torch.Generator().manual_seed(7))
    c = ds.sample(32, torch.Generator().manual_seed(8))
    for name in ("windows", "returns", "id_states", "id_next_states", "id_actions"):
        assert torch.equal(getattr(a, name), getattr(b, name)), name
    assert not torch.equal(a.windows, c.windows)


def test_stride_that_fits_no_episode(episodes: Episodes) -> None:
    # Longest episode has 6 steps: M = 5 fits exactly once (k = 4), M = 6 fits none.
    ds = WindowDataset(episodes, horizon=2, stride=5, discount=0.5)
    b = ds.sample(16, torch.Generator().manual_seed(0))
    assert set(_rows(ds, b.id_states, episodes.observations).tolist()) == {4}
    for stride in (6, 50):
        with pytest.raises(DatasetError) as info:
            WindowDataset(episodes, horizon=4, stride=stride, discount=0.5)
        message = str(info.value)
        assert SOURCE in message
        assert "lower --stride" in message
        assert f"M={stride}" in message and "\n" not in message


def test_bad_horizon_or_stride(episodes: Episodes) -> None:
    with pytest.raises(ValueError, match="H=1"):
        WindowDataset(episodes, horizon=1, stride=1, discount=0.5)
    with pytest.raises(ValueError, match="M=0"):
        WindowDataset(episodes, horizon=4, stride=0, discount=0.5)


def test_normalizer_fit_and_state_dict_roundtrip(episodes: Episodes) -> None:
    norm = Normalizer.fit(episodes.observations)
    x = torch.from_numpy(episodes.observations)
    z = norm.normalize(x)
    np.testing.assert_allclose(z.mean(0).numpy(), 0.0, atol=1e-5)
    np.testing.assert_allclose(z.std(0, unbiased=False).numpy(), 1.0, atol=1e-5)
    np.testing.assert_allclose(norm.unnormalize(z).numpy(), episodes.observations, atol=1e-4)

    state = json.loads(json.dumps(norm.state_dict()))
    back = Normalizer.from_state_dict(state)
    assert back.mean.dtype == np.float32 and back.std.dtype == np.float32
    np.testing.assert_array_equal(back.mean, norm.mean)
    np.testing.assert_array_equal(back.std, norm.std)
    assert torch.equal(back.normalize(x), z)
    # A constant dimension gets a floor on its std instead of dividing by zero.
    constant = Normalizer.fit(np.ones((5, 2), np.float32))
    assert np.all(constant.std > 0)
    assert torch.isfinite(constant.normalize(torch.ones(3, 2))).all()


def test_relative_plan_coordinates_give_each_tokens_move_unit_scale(episodes: Episodes) -> None:
    ds = WindowDataset(episodes, horizon=3, stride=2, discount=0.5)
    coordinates = PlanCoordinates.fit(ds)
    windows = ds.windows_at(torch.arange(len(ds))).double()  # every window: N < the cap
    flow = coordinates.to_flow(windows.float()).double()
    torch.testing.assert_close(flow[:, 0], windows[:, 0])  # token 0 stays s_k
    moves = windows[:, 1:] - windows[:, :1]
    torch.testing.assert_close(flow[:, 1:].std(dim=0), torch.ones(2, 2, dtype=torch.float64))
    torch.testing.assert_close(flow[:, 1:] * moves.std(dim=0), moves, atol=1e-5, rtol=1e-5)
    back = coordinates.from_flow(flow.float()).double()
    torch.testing.assert_close(back, windows, atol=1e-5, rtol=1e-5)
    origin = torch.zeros(len(ds), 2)  # moves measured from another state: the warm start's
    torch.testing.assert_close(coordinates.to_flow(windows.float(), origin)[:, 0], origin)

    state = json.loads(json.dumps(coordinates.state_dict()))
    np.testing.assert_array_equal(PlanCoordinates.from_state_dict(state).scale, coordinates.scale)
    for absolute in (PlanCoordinates(), PlanCoordinates.from_state_dict(None)):
        assert absolute.to_flow(windows) is windows and absolute.from_flow(windows) is windows
    # A dim whose moves are constant is left unscaled instead of dividing by zero.
    still = PlanCoordinates.fit(WindowDataset(_still_second_dim(), 3, 2, 0.5))
    assert still.scale is not None and np.all(still.scale[1:, 1] == 1.0)


def _still_second_dim() -> Episodes:
    episodes = _episodes()
    episodes.observations[:, 1] = 3.0
    return episodes


def test_dataset_uses_given_normalizer_and_scaler(episodes: Episodes) -> None:
    norm = Normalizer(np.zeros(2, np.float32), np.full(2, 2.0, np.float32))
    scaler = ReturnScaler(0.0, 10.0)
    ds = WindowDataset(episodes, 3, 2, 0.5, normalizer=norm, return_scaler=scaler)
    assert ds.normalizer is norm and ds.return_scaler is scaler
    b = ds.sample(8, torch.Generator().manual_seed(0))
    rows = _rows(ds, b.windows[:, 0], episodes.observations)
    np.testing.assert_allclose(b.windows[:, 0].numpy(), episodes.observations[rows] / 2.0)


def test_the_dataset_says_its_shape(episodes: Episodes) -> None:
    ds = WindowDataset(episodes, horizon=3, stride=2, discount=0.5)
    assert (ds.horizon, ds.stride, ds.obs_dim, ds.action_dim) == (3, 2, 2, 3)


def test_stride_refusal_is_one_exact_line(episodes: Episodes) -> None:
    with pytest.raises(DatasetError) as info:
        WindowDataset(episodes, horizon=4, stride=6, discount=0.5)
    assert str(info.value) == (
        f"{SOURCE}: H=4, M=6 fit no episode: the longest has 6 steps but stride M needs at "
        "least 7; lower --stride"
    )


@pytest.mark.parametrize("absorbing_end", [None, True])
def test_critic_targets_follow_the_datasets_reward_options(
    episodes: Episodes, absorbing_end: bool | None
) -> None:
    """The scaler's range is the returns-to-go's, with every reward option passed on (and
    no absorbing tail unless asked for)."""
    options = dict(terminal_penalty=-5.0, reward_shift=-1.0)
    absorbing = {} if absorbing_end is None else {"absorbing_end": absorbing_end}
    ds = WindowDataset(episodes, horizon=3, stride=2, discount=0.9, **absorbing, **options)
    rtg = returns_to_go(episodes, 0.9, bool(absorbing_end), **options)
    assert (ds.return_scaler.low, ds.return_scaler.high) == (rtg.min(), rtg.max())
    batch = ds.sample(64, torch.Generator().manual_seed(0))
    starts = _rows(ds, batch.windows[:, 0], episodes.observations)
    expected = ds.return_scaler.scale(torch.from_numpy(rtg[starts])).float()
    torch.testing.assert_close(batch.returns, expected)


def test_each_episode_pads_with_its_own_last_state_at_rest(episodes: Episodes) -> None:
    ds = WindowDataset(episodes, horizon=3, stride=2, discount=0.5, rest_dims=(1,))
    windows = ds.normalizer.unnormalize(ds._states[ds.window_indices(torch.arange(N))])
    for k, last in ((3, 3), (8, 9), (12, 12)):  # each episode's last step
        np.testing.assert_allclose(windows[k, -1].numpy(), [last, 0.0], atol=1e-5)


def test_normalizer_floors_only_near_constant_dimensions() -> None:
    rng = np.random.default_rng(0)
    z = rng.standard_normal((1000, 1))
    z = (z - z.mean()) / z.std()  # exactly mean 0, std 1
    observations = np.concatenate([5e-4 * z, 2e-3 * z, 0.5 * z], axis=1).astype(np.float32)
    np.testing.assert_allclose(Normalizer.fit(observations).std, [1.0, 2e-3, 0.5], rtol=1e-4)


def test_return_scaler_divides_by_the_range_however_small() -> None:
    scaler = ReturnScaler(1.0, 1.5)
    np.testing.assert_allclose(scaler.scale(torch.tensor([1.0, 1.25, 1.5])).numpy(), [-1, 0, 1])
    assert ReturnScaler(2.0, 2.0).scale(torch.tensor([2.0])).item() == -1.0  # no division by 0


def test_inverse_dynamics_episodes_of_exactly_m_plus_one_steps_give_one_tuple_each(
    episodes: Episodes,
) -> None:
    short = Episodes.from_flat(
        observations=np.arange(12, dtype=np.float64).reshape(6, 2),
        actions=np.zeros((6, 3)),
        rewards=np.zeros(6),
        terminals=np.zeros(6, bool),
        episode_ends=np.array([0, 0, 1, 0, 0, 1], bool),  # two episodes of 3 steps
    )
    ds = WindowDataset(episodes, horizon=3, stride=2, discount=0.5, id_episodes=short)
    batch = ds.sample(200, torch.Generator().manual_seed(0))
    s = ds.normalizer.unnormalize(batch.id_states)[:, 0].round().numpy()
    s_next = ds.normalizer.unnormalize(batch.id_next_states)[:, 0].round().numpy()
    assert set(zip(s.tolist(), s_next.tolist(), strict=True)) == {(0.0, 4.0), (6.0, 10.0)}


@pytest.mark.parametrize("separate_id_episodes", [False, True])
def test_a_moved_dataset_samples_the_same_batches(
    episodes: Episodes, separate_id_episodes: bool
) -> None:
    id_episodes = _episodes() if separate_id_episodes else None
    ds = WindowDataset(episodes, horizon=3, stride=2, discount=0.5, id_episodes=id_episodes)
    before = ds.sample(32, torch.Generator().manual_seed(3))
    assert ds.to("cpu") is ds
    after = ds.sample(32, torch.Generator().manual_seed(3))
    for name in ("windows", "returns", "id_states", "id_next_states", "id_actions"):
        assert torch.equal(getattr(before, name), getattr(after, name)), name
    # The plans' own states double as the inverse-dynamics ones: one copy on the device.
    assert (ds._id_states is ds._states) == (not separate_id_episodes)
