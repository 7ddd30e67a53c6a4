"""SPoTr (Park et al. 2023): self-positioning point-based transformer.

Each downsampling stage opens with a set abstraction that mixes two attentions:

* local point attention (LPA): over the ball-query neighbours of each centre, features
  ``g = [dp / r, f_j - f_i]`` go through an MLP and a channel-wise attention (``softmax_k(a(g) / tau)``,
  one weight per neighbour and channel) that replaces max-pooling;
* self-positioning point attention (SPA): ``num_gp`` learned latent vectors ``z_s`` place "self-positioning"
  points at ``sum_n softmax_n(z_s . f_n) p_n``; each gathers features with weights
  ``softmax_n(z_s . f_n) * exp(-gamma ||p_sp - p_n||^2)`` (semantic x spatial), and every centre then attends
  channel-wise over the SP points with ``[p_sp - p_i, f_sp - f_i]``.

The two are blended with a learned ``sigmoid(alpha)`` (alpha = 0 at start), plus a residual projection
of the centre's own feature. The remaining blocks of a
stage are LPA + MLP blocks (LPA at the same level, residual, then ``C -> 4C -> C``, residual). Decoder: the
PointNet++ / PointNeXt feature propagation. Defaults follow the vMF-Contact authors' SPoTr configuration
(width 64, blocks ``[4, 4, 4, 4]``, gamma 16, 16 SP points, first stage 20000 -> 2000, then
strides 4, 2, 2; radius 0.1 m for the first set abstraction, doubling after each), except ``nsample``
(authors: 128; 32 here by default for memory on CPU -- override ``nsample: 128`` to match). Their config
says ``tau: 0.5``, but their code reads ``tau_delta`` / ``tau_local`` (default 1), so the effective
temperature is 1: the default here.

Deviation noted: the official code detaches the semantic weights of the SP feature aggregation; here they
are not detached (so every parameter gets gradients through both paths).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor, nn

from vmfcontact.nn.encoders.base import (
    LinearBNAct,
    PointEncoder,
    PointNeXtDecoder,
    SharedMLP,
    run_stages,
    stage_sizes,
)
from vmfcontact.nn.precision import float32_region, to_float32
from vmfcontact.ops import ball_query, farthest_point_sample, gather_points

__all__ = ["SPoTrSetAbstraction", "LPAMLP", "SPoTrEncoder"]


def _channel_attention(values: Tensor, logits: Tensor, tau: float) -> Tensor:
    """``sum_k softmax_k(logits / tau) * values`` over dim 2 of ``(B, M, k, C)`` -> ``(B, M, C)``."""
    return (torch.softmax(logits / tau, dim=2) * values).sum(dim=2)


class SPoTrSetAbstraction(nn.Module):
    """Downsampling stage opener: FPS, then LPA (local) and SPA (self-positioning points) blended.

    forward(xyz ``(B, N, 3)``, features ``(B, N, C_in)``, npoint) -> (``(B, npoint, 3)``,
    ``(B, npoint, C_out)``, fps_index ``(B, npoint)``).
    """

    def __init__(
        self,
        c_in: int,
        c_out: int,
        radius: float,
        nsample: int,
        num_gp: int = 16,
        gamma: float = 16.0,
        tau: float = 1.0,
        use_res: bool = True,
    ) -> None:
        super().__init__()
        self.radius, self.nsample = float(radius), int(nsample)
        self.gamma, self.tau, self.use_res = float(gamma), float(tau), use_res
        self.local_mlp = SharedMLP([c_in + 3, c_out], last_act=not use_res)
        self.local_attn = LinearBNAct(c_in + 3, c_out, act=False)
        self.global_mlp = SharedMLP([c_in + 3, c_out], last_act=not use_res)
        self.global_attn = LinearBNAct(c_in + 3, c_out, act=False)
        self.z = nn.Parameter(torch.randn(num_gp, c_in) / c_in**0.5)
        self.alpha = nn.Parameter(torch.zeros(1))
        if use_res:  # the centre's own feature, projected, added before the ReLU
            self.skip = nn.Linear(c_in, c_out) if c_in != c_out else nn.Identity()
            self.act = nn.ReLU()

    def forward(self, xyz: Tensor, features: Tensor, npoint: int) -> tuple[Tensor, Tensor, Tensor]:
        fps_index = farthest_point_sample(xyz, npoint)
        p = gather_points(xyz, fps_index)  # (B, M, 3)
        fi = gather_points(features, fps_index)  # (B, M, C)
        # local point attention
        idx = ball_query(xyz, p, self.radius, self.nsample)
        dp = (gather_points(xyz, idx) - p.unsqueeze(2)) / self.radius
        g = torch.cat([dp, gather_points(features, idx) - fi.unsqueeze(2)], dim=-1)  # (B, M, k, C+3)
        f_local = _channel_attention(self.local_mlp(g), self.local_attn(g), self.tau)
        # self-positioning points
        # in float32 under autocast: the self-positioning points are coordinates (bf16: ~mm at 0.5 m)
        with float32_region(p):
            sem = torch.softmax(
                torch.einsum("bmc,sc->bsm", to_float32(fi), to_float32(self.z)), dim=-1
            )  # (B, S, M)
            p_sp = sem @ p  # (B, S, 3)
            d2 = (p_sp.unsqueeze(2) - p.unsqueeze(1)).pow(2).sum(-1)  # (B, S, M)
            w = sem * torch.exp(-self.gamma * d2)
        f_sp = w @ fi  # (B, S, C)
        g2 = torch.cat([p_sp.unsqueeze(1) - p.unsqueeze(2), f_sp.unsqueeze(1) - fi.unsqueeze(2)], dim=-1)
        f_global = _channel_attention(self.global_mlp(g2), self.global_attn(g2), self.tau)  # (B, M, C_out)
        a = torch.sigmoid(self.alpha)
        f = (1 - a) * f_local + a * f_global
        if self.use_res:
            f = self.act(f + self.skip(fi))
        return p, f, fps_index


class LPAMLP(nn.Module):
    """Local point attention at the same level (residual), then a pointwise ``C -> e*C -> C`` MLP (residual).

    forward(xyz ``(B, N, 3)``, features ``(B, N, C)``, neighbours ``(B, N, k)`` or None) -> ``(B, N, C)``;
    ``neighbours`` (the ball query of ``xyz`` on itself) can be shared by the blocks of a stage.
    """

    def __init__(
        self, channels: int, radius: float, nsample: int, expansion: int = 4, tau: float = 1.0
    ) -> None:
        super().__init__()
        self.radius, self.nsample, self.tau = float(radius), int(nsample), float(tau)
        self.mlp = SharedMLP([channels + 3, channels, channels], last_act=False)
        self.attn = LinearBNAct(channels + 3, channels, act=False)
        self.ffn = nn.Sequential(
            LinearBNAct(channels, channels * expansion),
            LinearBNAct(channels * expansion, channels, act=False),
        )
        self.act = nn.ReLU()

    def forward(self, xyz: Tensor, features: Tensor, neighbours: Tensor | None = None) -> Tensor:
        idx = ball_query(xyz, xyz, self.radius, self.nsample) if neighbours is None else neighbours
        dp = (gather_points(xyz, idx) - xyz.unsqueeze(2)) / self.radius
        g = torch.cat([dp, gather_points(features, idx) - features.unsqueeze(2)], dim=-1)
        f = self.act(_channel_attention(self.mlp(g), self.attn(g), self.tau) + features)
        return self.act(self.ffn(f) + f)


class SPoTrEncoder(PointEncoder):
    """SPoTr encoder + feature-propagation decoder to the contact level; see the module docstring.

    Args:
        num_contacts: N' (the first stage's FPS centres). out_dim: C of the output features.
        width: stem width (channels double per stage). blocks: blocks per stage (SA counts as one).
        strides: downsampling of the stages after the contact level.
        radius, radius_scaling, nsample: ball query (metres). num_gp, gamma, tau: SPA / LPA settings.
        expansion: MLP expansion. decoder_layers: MLP layers per FP step.
        attention, attention_args: the geometric self-attention on the output.
    """

    def __init__(
        self,
        num_contacts: int = 2000,
        out_dim: int = 240,
        width: int = 64,
        blocks: Sequence[int] = (4, 4, 4, 4),
        strides: Sequence[int] = (4, 2, 2),
        radius: float = 0.1,
        radius_scaling: float = 2.0,
        nsample: int = 32,
        num_gp: int = 16,
        gamma: float = 16.0,
        tau: float = 1.0,
        expansion: int = 4,
        decoder_layers: int = 2,
        attention: bool = True,
        attention_args: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(num_contacts, out_dim)
        blocks = [int(b) for b in blocks]
        strides = [int(s) for s in strides]
        if len(blocks) != len(strides) + 1:
            raise ValueError(f"blocks needs len(strides) + 1 = {len(strides) + 1} entries, got {blocks}")
        if any(s < 1 for s in strides) or any(b < 1 for b in blocks):
            raise ValueError("strides and blocks must be positive")
        self.strides = strides
        self.stem = nn.Linear(3, width)
        self.stages = nn.ModuleList()
        channels = [width]
        c, r = int(width), float(radius)
        for nb in blocks:
            stage = nn.ModuleList([SPoTrSetAbstraction(c, 2 * c, r, nsample, num_gp, gamma, tau)])
            c = 2 * c
            r *= radius_scaling  # as openpoints: the blocks after a set abstraction use the next radius
            stage.extend(LPAMLP(c, r, nsample, expansion) for _ in range(nb - 1))
            self.stages.append(stage)
            channels.append(c)
        self.channels = channels
        self.level_dims = channels[1:]  # channels of EncoderOutput.levels, finest first
        self.decoder = PointNeXtDecoder(channels[1:], layers=decoder_layers)
        self._build_head(channels[1], channels[-1], attention, attention_args)

    def encode(self, xyz: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor, list]:
        pts, feats, index = run_stages(
            self.stages, xyz, self.stem(xyz), stage_sizes(self.num_contacts, self.strides)
        )
        return pts[0], self.decoder(pts, feats), index, pts[-1], feats[-1], list(zip(pts, feats))
