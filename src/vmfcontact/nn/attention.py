"""Geometric-aware self-attention (paper Fig. 3 (I)): attention among the N' contact features with a 3-D
rotary position encoding (RoPE), plus cross-attention from the contacts to the encoder's coarsest level.

RoPE in 3-D: each head's channels are split into three equal parts, one per axis; within a part, channel
pairs are rotated by ``angle = position_axis * 2 pi / wavelength`` with wavelengths log-spaced between
``min_wavelength`` and ``max_wavelength`` (metres). Queries and keys are rotated by their own positions,
so the attention logits depend on positions only through differences: the module is invariant to a
translation of the whole scene. Pre-norm residual layers; ``F.scaled_dot_product_attention`` (memory-
efficient on CPU and GPU).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["RotaryPositionEncoding3D", "RoPEAttention", "GeometricAttentionLayer", "GeometricSelfAttention"]


class RotaryPositionEncoding3D(nn.Module):
    """3-D rotary position encoding for heads of size ``head_dim`` (a multiple of 6)."""

    def __init__(self, head_dim: int, min_wavelength: float = 0.01, max_wavelength: float = 2.0) -> None:
        super().__init__()
        if head_dim % 6 != 0 or head_dim <= 0:
            raise ValueError(f"head_dim must be a positive multiple of 6 for 3-D RoPE, got {head_dim}")
        if not 0 < min_wavelength <= max_wavelength:
            raise ValueError(
                "min_wavelength/max_wavelength must satisfy 0 < min <= max, "
                f"got {min_wavelength}, {max_wavelength}"
            )
        n_freq = head_dim // 6
        wavelengths = torch.logspace(math.log10(min_wavelength), math.log10(max_wavelength), n_freq)
        self.head_dim = head_dim
        self.register_buffer("freqs", 2 * math.pi / wavelengths, persistent=False)  # (n_freq,)

    def angles(self, pos: Tensor) -> tuple[Tensor, Tensor]:
        """``pos (B, L, 3)`` metres -> ``(cos, sin)``, each ``(B, 1, L, head_dim // 2)``."""
        ang = (pos.unsqueeze(-1) * self.freqs.to(pos.dtype)).flatten(-2)  # (B, L, 3 * n_freq)
        return ang.cos().unsqueeze(1), ang.sin().unsqueeze(1)

    @staticmethod
    def rotate(x: Tensor, cos: Tensor, sin: Tensor) -> Tensor:
        """Rotate channel pairs of ``x (B, H, L, head_dim)`` by the angles from :meth:`angles`."""
        x1, x2 = x[..., 0::2], x[..., 1::2]
        return torch.stack([x1 * cos - x2 * sin, x1 * sin + x2 * cos], dim=-1).flatten(-2)


class RoPEAttention(nn.Module):
    """Multi-head attention whose queries and keys carry 3-D RoPE.

    forward(x ``(B, L, dim)``, pos ``(B, L, 3)``, memory ``(B, S, dim)``, memory_pos ``(B, S, 3)``) ->
    ``(B, L, dim)``; self-attention when ``memory is x``.
    """

    def __init__(
        self, dim: int, num_heads: int, rope: RotaryPositionEncoding3D, dropout: float = 0.0
    ) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.head_dim = dim // num_heads
        self.q = nn.Linear(dim, dim)
        self.k = nn.Linear(dim, dim)
        self.v = nn.Linear(dim, dim)
        self.out = nn.Linear(dim, dim)
        self.rope = rope
        self.dropout = dropout

    def _heads(self, t: Tensor) -> Tensor:
        b, n, _ = t.shape
        return t.reshape(b, n, self.num_heads, self.head_dim).transpose(1, 2)

    def forward(self, x: Tensor, pos: Tensor, memory: Tensor, memory_pos: Tensor) -> Tensor:
        cq, sq = self.rope.angles(pos)
        ck, sk = (cq, sq) if memory_pos is pos else self.rope.angles(memory_pos)
        q = self.rope.rotate(self._heads(self.q(x)), cq, sq)
        k = self.rope.rotate(self._heads(self.k(memory)), ck, sk)
        v = self._heads(self.v(memory))
        o = F.scaled_dot_product_attention(q, k, v, dropout_p=self.dropout if self.training else 0.0)
        return self.out(o.transpose(1, 2).reshape(x.shape))


class GeometricAttentionLayer(nn.Module):
    """Pre-norm layer: RoPE self-attention, RoPE cross-attention to the coarse level, feed-forward."""

    def __init__(
        self,
        dim: int,
        num_heads: int,
        rope: RotaryPositionEncoding3D,
        ffn_ratio: float = 2.0,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        self.norm_self = nn.LayerNorm(dim)
        self.self_attn = RoPEAttention(dim, num_heads, rope, dropout)
        self.norm_cross = nn.LayerNorm(dim)
        self.norm_memory = nn.LayerNorm(dim)
        self.cross_attn = RoPEAttention(dim, num_heads, rope, dropout)
        self.norm_ffn = nn.LayerNorm(dim)
        hidden = int(round(dim * ffn_ratio))
        self.ffn = nn.Sequential(
            nn.Linear(dim, hidden), nn.GELU(), nn.Dropout(dropout), nn.Linear(hidden, dim)
        )

    def forward(self, x: Tensor, pos: Tensor, memory: Tensor, memory_pos: Tensor) -> Tensor:
        h = self.norm_self(x)
        x = x + self.self_attn(h, pos, h, pos)
        x = x + self.cross_attn(self.norm_cross(x), pos, self.norm_memory(memory), memory_pos)
        return x + self.ffn(self.norm_ffn(x))


class GeometricSelfAttention(nn.Module):
    """Geometric-aware self-attention over contact features, cross-attending to the coarsest level.

    Args:
        dim: feature size C of the contact features (paper: 240); ``dim / num_heads`` must be a multiple of 6.
        coarse_dim: feature size of the coarse level (projected to ``dim``).
        num_layers, num_heads, ffn_ratio, dropout: transformer sizes.
        min_wavelength, max_wavelength: RoPE wavelength range in metres.

    forward(xyz ``(B, N', 3)``, features ``(B, N', dim)``, coarse_xyz ``(B, M, 3)``, coarse_features
    ``(B, M, coarse_dim)``) -> ``(B, N', dim)``.
    """

    def __init__(
        self,
        dim: int = 240,
        coarse_dim: int = 240,
        num_layers: int = 2,
        num_heads: int = 8,
        ffn_ratio: float = 2.0,
        dropout: float = 0.0,
        min_wavelength: float = 0.01,
        max_wavelength: float = 2.0,
    ) -> None:
        super().__init__()
        if dim % num_heads != 0:
            raise ValueError(f"dim ({dim}) must be divisible by num_heads ({num_heads})")
        if num_layers < 1:
            raise ValueError(f"num_layers must be >= 1, got {num_layers}")
        self.rope = RotaryPositionEncoding3D(dim // num_heads, min_wavelength, max_wavelength)
        self.memory_proj = nn.Linear(coarse_dim, dim)
        self.layers = nn.ModuleList(
            GeometricAttentionLayer(dim, num_heads, self.rope, ffn_ratio, dropout) for _ in range(num_layers)
        )
        self.norm_out = nn.LayerNorm(dim)

    def forward(self, xyz: Tensor, features: Tensor, coarse_xyz: Tensor, coarse_features: Tensor) -> Tensor:
        if features.dim() != 3 or xyz.shape[:2] != features.shape[:2] or xyz.shape[-1] != 3:
            raise ValueError(
                f"xyz {tuple(xyz.shape)} and features {tuple(features.shape)} must be (B, N, 3), (B, N, C)"
            )
        if coarse_features.dim() != 3 or coarse_xyz.shape[:2] != coarse_features.shape[:2]:
            raise ValueError(
                f"coarse_xyz {tuple(coarse_xyz.shape)} and coarse_features {tuple(coarse_features.shape)} "
                "must be (B, M, 3), (B, M, Cc)"
            )
        memory = self.memory_proj(coarse_features)
        x = features
        for layer in self.layers:
            x = layer(x, xyz, memory, coarse_xyz)
        return self.norm_out(x)
