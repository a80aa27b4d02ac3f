"""1-D Diffusion Transformer with adaLN-Zero conditioning (Peebles & Xie, 2023).

One token per planned state. The conditioning vector is the sum of embeddings of the
noise level t, the shortcut step size d and the current state s_k; every block turns it
into shift/scale/gate for its two sub-layers, with the gates zero-initialised so each
block starts as the identity.
"""

from __future__ import annotations

import math

import torch
from torch import nn


def sinusoidal_embedding(values: torch.Tensor, dim: int, scale: float = 1000.0) -> torch.Tensor:
    """(B,) values in [0, 1] -> (B, dim) sin/cos features at log-spaced frequencies."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=values.device) / half)
    args = scale * values.float()[:, None] * freqs[None]
    return torch.cat([torch.cos(args), torch.sin(args)], dim=-1)


class ScalarEmbedder(nn.Module):
    """Embeds a scalar in [0, 1] (t or d) as sinusoidal features followed by an MLP."""

    def __init__(self, hidden: int, frequency_dim: int = 128):
        super().__init__()
        self.frequency_dim = frequency_dim
        self.mlp = nn.Sequential(
            nn.Linear(frequency_dim, hidden), nn.SiLU(), nn.Linear(hidden, hidden)
        )

    def forward(self, values: torch.Tensor) -> torch.Tensor:
        return self.mlp(sinusoidal_embedding(values, self.frequency_dim))


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x * (1 + scale[:, None]) + shift[:, None]


class DiTBlock(nn.Module):
    """Self-attention and MLP sub-layers, each modulated and gated by the conditioning."""

    def __init__(self, hidden: int, heads: int, mlp_ratio: float = 4.0):
        super().__init__()
        self.norm1 = nn.LayerNorm(hidden, elementwise_affine=False, eps=1e-6)
        self.attn = nn.MultiheadAttention(hidden, heads, batch_first=True)
        self.norm2 = nn.LayerNorm(hidden, elementwise_affine=False, eps=1e-6)
        inner = int(hidden * mlp_ratio)
        # Exact GELU rather than DiT's tanh approximation: far cheaper on CPU, same role.
        self.mlp = nn.Sequential(nn.Linear(hidden, inner), nn.GELU(), nn.Linear(inner, hidden))
        self.adaLN_modulation = nn.Sequential(nn.SiLU(), nn.Linear(hidden, 6 * hidden))
        nn.init.zeros_(self.adaLN_modulation[-1].weight)
        nn.init.zeros_(self.adaLN_modulation[-1].bias)

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        shift1, scale1, gate1, shift2, scale2, gate2 = self.adaLN_modulation(c).chunk(6, dim=-1)
        h = modulate(self.norm1(x), shift1, scale1)
        x = x + gate1[:, None] * self.attn(h, h, h, need_weights=False)[0]
        h = modulate(self.norm2(x), shift2, scale2)
        return x + gate2[:, None] * self.mlp(h)


class FinalLayer(nn.Module):
    """adaLN-modulated projection back to state space, zero-initialised."""

    def __init__(self, hidden: int, out_dim: int):
        super().__init__()
        self.norm = nn.LayerNorm(hidden, elementwise_affine=False, eps=1e-6)
        self.adaLN_modulation = nn.Sequential(nn.SiLU(), nn.Linear(hidden, 2 * hidden))
        self.linear = nn.Linear(hidden, out_dim)
        for layer in (self.adaLN_modulation[-1], self.linear):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        shift, scale = self.adaLN_modulation(c).chunk(2, dim=-1)
        return self.linear(modulate(self.norm(x), shift, scale))


class ShortcutDiT(nn.Module):
    """S_theta(x_t, t, d | s_k): the shortcut velocity for every planned state."""

    def __init__(
        self,
        obs_dim: int,
        horizon: int,
        hidden: int = 64,
        depth: int = 2,
        heads: int = 4,
        mlp_ratio: float = 4.0,
    ):
        super().__init__()
        self.obs_dim, self.horizon = obs_dim, horizon
        self.input = nn.Linear(obs_dim, hidden)
        position = sinusoidal_embedding(torch.arange(horizon) / horizon, hidden, scale=horizon)
        self.register_buffer("position", position[None], persistent=False)  # (1, H, hidden)
        self.t_embedder = ScalarEmbedder(hidden)
        self.d_embedder = ScalarEmbedder(hidden)
        self.state_embedder = nn.Sequential(
            nn.Linear(obs_dim, hidden), nn.SiLU(), nn.Linear(hidden, hidden)
        )
        self.blocks = nn.ModuleList(DiTBlock(hidden, heads, mlp_ratio) for _ in range(depth))
        self.final = FinalLayer(hidden, obs_dim)

    def forward(
        self, x_t: torch.Tensor, t: torch.Tensor, d: torch.Tensor, state: torch.Tensor
    ) -> torch.Tensor:
        """x_t (B, H, obs_dim), t (B,), d (B,), state (B, obs_dim) -> (B, H, obs_dim)."""
        c = self.t_embedder(t) + self.d_embedder(d) + self.state_embedder(state)
        h = self.input(x_t) + self.position
        for block in self.blocks:
            h = block(h, c)
        return self.final(h, c)
