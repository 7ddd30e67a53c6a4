"""PointNet++ with multi-scale grouping (MSG), laid out as Contact-GraspNet configures it.

Contact-GraspNet (Sundermeyer et al. 2021, ``scene_test_2048_bs3_hor_sigma_001``): three MSG set-abstraction
levels (2048 / 512 / 128 centres; radii 0.02-0.08, 0.04-0.16, 0.08-0.32 m; 32-128 neighbours), a global
set abstraction ``[256, 512, 1024]``, and feature propagation back to the first level
(``[256, 256]``, ``[256, 128]``, ``[128, 128, 128]``). The first level's FPS centres are the contact
candidates; here that level has ``num_contacts`` centres (paper: 2000).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor, nn

from vmfcontact.nn.encoders.base import FeaturePropagation, PointEncoder, SharedMLP, scale_width
from vmfcontact.ops import ball_query, farthest_point_sample, gather_points

__all__ = ["SetAbstractionMSG", "PointNet2Encoder"]

_CGN_RADII = [[0.02, 0.04, 0.08], [0.04, 0.08, 0.16], [0.08, 0.16, 0.32]]
_CGN_NSAMPLES = [[32, 64, 128], [64, 64, 128], [64, 64, 128]]
_CGN_MLPS = [
    [[32, 32, 64], [64, 64, 128], [64, 96, 128]],
    [[64, 64, 128], [128, 128, 256], [128, 128, 256]],
    [[64, 64, 128], [128, 128, 256], [128, 128, 256]],
]
_CGN_GLOBAL_MLP = [256, 512, 1024]
_CGN_FP_MLPS = [[256, 256], [256, 128], [128, 128, 128]]


class SetAbstractionMSG(nn.Module):
    """MSG set abstraction: FPS ``npoint`` centres; per scale, ball query, relative xyz ++ features, shared
    MLP, max-pool; the scales' outputs are concatenated.

    forward(xyz ``(B, N, 3)``, features ``(B, N, C)`` or None) -> (new_xyz ``(B, npoint, 3)``,
    new_features ``(B, npoint, sum(mlp[-1]))``, fps_index ``(B, npoint)``).
    """

    def __init__(
        self,
        npoint: int,
        radii: Sequence[float],
        nsamples: Sequence[int],
        in_channels: int,
        mlps: Sequence[Sequence[int]],
    ) -> None:
        super().__init__()
        if not len(radii) == len(nsamples) == len(mlps):
            raise ValueError("radii, nsamples and mlps must have the same length (one per scale)")
        self.npoint = npoint
        self.radii = [float(r) for r in radii]
        self.nsamples = [int(k) for k in nsamples]
        self.mlps = nn.ModuleList(SharedMLP([in_channels + 3, *mlp]) for mlp in mlps)
        self.out_channels = sum(mlp[-1] for mlp in mlps)

    def forward(self, xyz: Tensor, features: Tensor | None) -> tuple[Tensor, Tensor, Tensor]:
        fps_index = farthest_point_sample(xyz, self.npoint)
        new_xyz = gather_points(xyz, fps_index)
        outs = []
        for radius, k, mlp in zip(self.radii, self.nsamples, self.mlps):
            idx = ball_query(xyz, new_xyz, radius, k)
            grouped = gather_points(xyz, idx) - new_xyz.unsqueeze(2)  # (B, M, k, 3), metres
            if features is not None:
                grouped = torch.cat([grouped, gather_points(features, idx)], dim=-1)
            outs.append(mlp(grouped).amax(dim=2))
        return new_xyz, torch.cat(outs, dim=-1), fps_index


class PointNet2Encoder(PointEncoder):
    """PointNet++ MSG encoder (Contact-GraspNet layout); see the module docstring.

    Args:
        num_contacts: N', centres of the first level (the contact candidates).
        out_dim: C of the output features.
        npoints: centres of levels 2 and 3 (Contact-GraspNet: 512, 128).
        radii, nsamples, mlps: per level and scale (Contact-GraspNet's by default); radii in metres.
        global_mlp, fp_mlps: global set abstraction and feature-propagation MLPs (coarse to fine).
        width_multiplier: scales every MLP width (1.0 = published; small values for tests).
        attention, attention_args: whether to apply :class:`GeometricSelfAttention` and its arguments.

    The coarse level handed to the attention is level 3 (``npoints[-1]`` points) after its feature
    propagation from the global feature (``fp_mlps[0][-1]`` channels).
    """

    def __init__(
        self,
        num_contacts: int = 2000,
        out_dim: int = 240,
        npoints: Sequence[int] = (512, 128),
        radii: Sequence[Sequence[float]] = tuple(map(tuple, _CGN_RADII)),
        nsamples: Sequence[Sequence[int]] = tuple(map(tuple, _CGN_NSAMPLES)),
        mlps: Sequence[Sequence[Sequence[int]]] | None = None,
        global_mlp: Sequence[int] = tuple(_CGN_GLOBAL_MLP),
        fp_mlps: Sequence[Sequence[int]] = tuple(map(tuple, _CGN_FP_MLPS)),
        width_multiplier: float = 1.0,
        attention: bool = True,
        attention_args: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(num_contacts, out_dim)
        mlps = _CGN_MLPS if mlps is None else mlps
        levels = [num_contacts, *[int(n) for n in npoints]]
        if len(radii) != len(levels) or len(nsamples) != len(levels) or len(mlps) != len(levels):
            raise ValueError(f"radii, nsamples and mlps need one entry per level ({len(levels)} levels)")
        if any(b > a for a, b in zip(levels, levels[1:])) or min(levels) < 1:
            raise ValueError(f"npoints must not increase from num_contacts, got {levels}")
        if len(fp_mlps) != len(levels):
            raise ValueError(f"fp_mlps needs {len(levels)} entries (one per level, coarse to fine)")
        w = width_multiplier

        def sc(ch: Sequence[int]) -> list[int]:
            return [scale_width(c, w) for c in ch]

        self.sa = nn.ModuleList()
        c_in = 0
        level_channels = []
        for npoint, r, k, mlp in zip(levels, radii, nsamples, mlps):
            sa = SetAbstractionMSG(npoint, r, k, c_in, [sc(m) for m in mlp])
            self.sa.append(sa)
            c_in = sa.out_channels
            level_channels.append(c_in)
        self.level_dims = list(level_channels)  # channels of EncoderOutput.levels, finest first
        self.global_sa = SharedMLP([c_in + 3, *sc(global_mlp)])
        c_coarse = sc(global_mlp)[-1]
        self.fp = nn.ModuleList()
        for c_fine, mlp in zip(reversed(level_channels), fp_mlps):
            self.fp.append(FeaturePropagation(c_fine, c_coarse, sc(mlp)))
            c_coarse = sc(mlp)[-1]
        self._build_head(c_coarse, sc(fp_mlps[0])[-1], attention, attention_args)

    def encode(self, xyz: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor, list]:
        pts, feats, idx = [], [], None
        p, f = xyz, None
        for i, sa in enumerate(self.sa):
            p, f, sub = sa(p, f)
            idx = sub if i == 0 else idx  # level-1 indices are into the input cloud
            pts.append(p)
            feats.append(f)
        g = self.global_sa(torch.cat([p, f], dim=-1)).amax(dim=1, keepdim=True)  # (B, 1, C): group all
        g_xyz = p.new_zeros(p.shape[0], 1, 3)
        up, up_xyz = g, g_xyz
        coarse = None
        for j, fp in enumerate(self.fp):
            lvl = len(pts) - 1 - j
            up = fp(pts[lvl], feats[lvl], up_xyz, up)
            up_xyz = pts[lvl]
            if j == 0:
                coarse = up
        return pts[0], up, idx, pts[-1], coarse, list(zip(pts, feats))
