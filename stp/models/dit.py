"""1-D Diffusion Transformer with adaLN-Zero conditioning (Peebles & Xie, 2023).

One token per planned state. The conditioning vector is the sum of embeddings of the
noise level t, the shortcut step size d and the current state s_k; every block turns it
into shift/scale/gate for its two sub-layers, with the gates zero-initialised so each
block starts as the identity.

Plans can share one conditioning row: the planner's C candidates of an environment
have the same s_k, t and d, so `velocity` takes G conditioning rows for B = G x R plans
(consecutive groups of R) and computes the embeddings and every block's modulation G
times instead of B times. `forward` is the ungrouped case (G = B).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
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


def grouped(x: torch.Tensor, groups: int) -> torch.Tensor:
    """(G*R, H, C) -> (G, R, H, C): plans next to the conditioning row they share."""
    return x.view(groups, -1, *x.shape[1:])


def modulations(c: torch.Tensor, chunks: int) -> list[torch.Tensor]:
    """(G, chunks*C) adaLN output -> `chunks` tensors of (G, 1, 1, C), broadcast per group."""
    return list(c[:, None, None].chunk(chunks, dim=-1))


class SelfAttention(nn.Module):
    """Multi-head self-attention on `scaled_dot_product_attention` (fused on CPU and GPU).

    Its parameters are named and laid out as `nn.MultiheadAttention`'s (packed in_proj,
    out_proj), so checkpoints of either load into the other.
    """

    def __init__(self, hidden: int, heads: int):
        super().__init__()
        if hidden % heads:
            raise ValueError(f"hidden width {hidden} is not divisible by {heads} heads")
        self.heads = heads
        self.in_proj_weight = nn.Parameter(torch.empty(3 * hidden, hidden))
        self.in_proj_bias = nn.Parameter(torch.zeros(3 * hidden))
        self.out_proj = nn.Linear(hidden, hidden)
        nn.init.xavier_uniform_(self.in_proj_weight)  # nn.MultiheadAttention's init
        nn.init.zeros_(self.out_proj.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        batch, tokens, width = x.shape
        qkv = F.linear(x, self.in_proj_weight, self.in_proj_bias)
        qkv = qkv.view(batch, tokens, 3, self.heads, width // self.heads).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(qkv[0], qkv[1], qkv[2])  # (B, heads, H, C/heads)
        return self.out_proj(out.transpose(1, 2).reshape(batch, tokens, width))


class DiTBlock(nn.Module):
    """Self-attention and MLP sub-layers, each modulated and gated by the conditioning."""

    def __init__(self, hidden: int, heads: int, mlp_ratio: float = 4.0):
        super().__init__()
        self.norm1 = nn.LayerNorm(hidden, elementwise_affine=False, eps=1e-6)
        self.attn = SelfAttention(hidden, heads)
        self.norm2 = nn.LayerNorm(hidden, elementwise_affine=False, eps=1e-6)
        inner = int(hidden * mlp_ratio)
        # Exact GELU rather than DiT's tanh approximation: far cheaper on CPU, same role.
        self.mlp = nn.Sequential(nn.Linear(hidden, inner), nn.GELU(), nn.Linear(inner, hidden))
        modulation = nn.Linear(hidden, 6 * hidden)
        nn.init.zeros_(modulation.weight)
        nn.init.zeros_(modulation.bias)
        self.adaLN_modulation = nn.Sequential(nn.SiLU(), modulation)

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """x (G*R, H, C), c (G, C) -> (G*R, H, C)."""
        groups = c.shape[0]
        shift1, scale1, gate1, shift2, scale2, gate2 = modulations(self.adaLN_modulation(c), 6)
        h = grouped(self.norm1(x), groups) * (1 + scale1) + shift1
        x = x + (gate1 * grouped(self.attn(h.view_as(x)), groups)).view_as(x)
        h = grouped(self.norm2(x), groups) * (1 + scale2) + shift2
        return x + (gate2 * self.mlp(h)).view_as(x)


class FinalLayer(nn.Module):
    """adaLN-modulated projection back to state space, zero-initialised."""

    def __init__(self, hidden: int, out_dim: int):
        super().__init__()
        self.norm = nn.LayerNorm(hidden, elementwise_affine=False, eps=1e-6)
        modulation = nn.Linear(hidden, 2 * hidden)
        self.adaLN_modulation = nn.Sequential(nn.SiLU(), modulation)
        self.linear = nn.Linear(hidden, out_dim)
        for layer in (modulation, self.linear):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """x (G*R, H, C), c (G, C) -> (G*R, H, out_dim)."""
        shift, scale = modulations(self.adaLN_modulation(c), 2)
        h = grouped(self.norm(x), c.shape[0]) * (1 + scale) + shift
        return self.linear(h.view_as(x))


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

    def condition(self, t: torch.Tensor, d: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """t (G,), d (G,), state (G, obs_dim) -> conditioning vectors (G, hidden)."""
        return self.t_embedder(t) + self.d_embedder(d) + self.state_embedder(state)

    def velocity(self, x_t: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """x_t (G*R, H, obs_dim) under conditioning c (G, hidden) -> (G*R, H, obs_dim)."""
        if x_t.shape[0] % c.shape[0]:
            raise ValueError(f"{x_t.shape[0]} plans do not split into {c.shape[0]} groups")
        h = self.input(x_t) + self.position
        for block in self.blocks:
            h = block(h, c)
        return self.final(h, c)

    def forward(
        self, x_t: torch.Tensor, t: torch.Tensor, d: torch.Tensor, state: torch.Tensor
    ) -> torch.Tensor:
        """x_t (B, H, obs_dim), t (B,), d (B,), state (B, obs_dim) -> (B, H, obs_dim)."""
        return self.velocity(x_t, self.condition(t, d, state))
