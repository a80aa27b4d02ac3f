"""ShortcutDiT (adaLN-Zero), the plan critic and the inverse dynamics model."""

import pytest
import torch
from torch import nn

from stp.models.critic import PlanCritic
from stp.models.dit import DiTBlock, ShortcutDiT
from stp.models.inverse_dynamics import InverseDynamics

B, H, D = 3, 5, 4


def make_model(seed: int = 0) -> ShortcutDiT:
    torch.manual_seed(seed)
    return ShortcutDiT(obs_dim=D, horizon=H, hidden=16, depth=2, heads=2)


def perturb_zero_inits(model: ShortcutDiT, std: float = 0.5) -> None:
    """Randomise every adaLN-Zero layer (block and final modulation, final projection)."""
    layers = [block.adaLN_modulation[-1] for block in model.blocks]
    layers += [model.final.adaLN_modulation[-1], model.final.linear]
    with torch.no_grad():
        for layer in layers:
            nn.init.normal_(layer.weight, std=std)
            nn.init.normal_(layer.bias, std=std)


def random_inputs(seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(B, H, D, generator=g)
    t = torch.rand(B, generator=g)
    d = torch.rand(B, generator=g)
    s = torch.randn(B, D, generator=g)
    return x, t, d, s


def test_output_shape():
    model = make_model()
    assert model(*random_inputs()).shape == (B, H, D)


def test_blocks_are_identity_and_output_is_zero_at_init():
    model = make_model()
    g = torch.Generator().manual_seed(2)
    for block in model.blocks:
        x = torch.randn(B, H, 16, generator=g)
        c = torch.randn(B, 16, generator=g)
        assert torch.equal(block(x, c), x)
    standalone = DiTBlock(16, 2)
    x, c = torch.randn(B, H, 16, generator=g), torch.randn(B, 16, generator=g)
    assert torch.equal(standalone(x, c), x)
    assert torch.equal(model(*random_inputs()), torch.zeros(B, H, D))


@pytest.mark.parametrize("which", ["x_t", "t", "d", "state"])
def test_output_depends_on_every_input_after_perturbation(which):
    model = make_model()
    perturb_zero_inits(model)
    inputs = dict(zip(["x_t", "t", "d", "state"], random_inputs(), strict=True))
    base = model(**inputs)
    changed = dict(inputs)
    if which in ("t", "d"):
        changed[which] = (inputs[which] + 0.3) % 1.0
    else:
        changed[which] = inputs[which] + torch.randn(inputs[which].shape)
    out = model(**changed)
    # Every row of the batch changes, not just the output as a whole.
    assert ((out - base).abs().amax(dim=(1, 2)) > 1e-4).all()


def test_gradient_reaches_every_parameter():
    model = make_model()
    perturb_zero_inits(model)
    x, t, d, s = random_inputs()
    target = torch.randn(B, H, D, generator=torch.Generator().manual_seed(3))
    ((model(x, t, d, s) - target) ** 2).mean().backward()
    for name, param in model.named_parameters():
        assert param.grad is not None, name
        assert torch.isfinite(param.grad).all(), name
        assert param.grad.abs().sum() > 0, name


def test_critic_shapes():
    torch.manual_seed(0)
    critic = PlanCritic(D, H, hidden=16, layers=2)
    assert critic(torch.randn(B, H, D)).shape == (B,)
    assert critic(torch.randn(2, 7, H, D)).shape == (2, 7)


@pytest.mark.parametrize("relative_xy", [True, False])
def test_inverse_dynamics_xy_shift_invariance(relative_xy):
    torch.manual_seed(0)
    model = InverseDynamics(D, 2, hidden=16, layers=2, relative_xy=relative_xy)
    g = torch.Generator().manual_seed(4)
    s, s_next = torch.randn(B, D, generator=g), torch.randn(B, D, generator=g)
    shift = torch.zeros(B, D)
    shift[:, :2] = torch.tensor([1.7, -2.3])
    a = model(s, s_next)
    a_shifted = model(s + shift, s_next + shift)
    assert a.shape == (B, 2)
    if relative_xy:
        torch.testing.assert_close(a_shifted, a)
    else:
        assert not torch.allclose(a_shifted, a, atol=1e-4)
    # Velocities (dims 2:) are seen in both modes.
    vel = torch.zeros(B, D)
    vel[:, 2:] = 1.0
    assert not torch.allclose(model(s + vel, s_next + vel), a, atol=1e-4)


def test_self_attention_matches_torch_multihead_attention():
    """SDPA attention computes nn.MultiheadAttention's function on the same weights."""
    from stp.models.dit import SelfAttention

    torch.manual_seed(0)
    ours, reference = SelfAttention(16, 4), torch.nn.MultiheadAttention(16, 4, batch_first=True)
    reference.load_state_dict(ours.state_dict())  # same parameter names and layout
    x = torch.randn(3, 7, 16)
    expected = reference(x, x, x, need_weights=False)[0]
    torch.testing.assert_close(ours(x), expected, atol=1e-6, rtol=1e-5)
    x.requires_grad_(True)
    ours(x).sum().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all()


def test_grouped_velocity_equals_per_plan_forward():
    from stp.models.dit import ShortcutDiT

    torch.manual_seed(0)
    dit = ShortcutDiT(obs_dim=3, horizon=5, hidden=16, depth=2, heads=2)
    for parameter in dit.parameters():
        torch.nn.init.normal_(parameter, std=0.3)
    t, d, state = torch.rand(2), torch.rand(2), torch.randn(2, 3)
    x = torch.randn(6, 5, 3)  # 2 groups of 3 plans
    grouped = dit.velocity(x, dit.condition(t, d, state))
    plain = dit(x, t.repeat_interleave(3), d.repeat_interleave(3), state.repeat_interleave(3, 0))
    torch.testing.assert_close(grouped, plain, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="do not split"):
        dit.velocity(torch.randn(5, 5, 3), dit.condition(t, d, state))
