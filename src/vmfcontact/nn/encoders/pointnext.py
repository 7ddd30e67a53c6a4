"""PointNeXt (Qian et al. 2022): PointNet++ set abstraction with normalised relative positions, residual
InvResMLP blocks, and a feature-propagation decoder.

Layout as in openpoints' ``PointNextEncoder``/``PointNextDecoder``: a stem (linear embedding of xyz, no
norm/act) at the input resolution, then stages each opening with a set abstraction (FPS by the stage's
stride, ball query, ``[dp / r, f_j]``, shared MLP, max-pool; channels double per stage) followed by
``blocks[i] - 1`` InvResMLP blocks (local aggregation at the same level, then a pointwise ``C -> 4C -> C``
MLP, residual). The radius doubles from stage to stage (and within a stage after its set abstraction).
Variants (PointNeXt paper, Table 5): S = width 32, no InvResMLP (blocks ``[1, 1, 1, 1]``), two-layer
residual set abstractions; B = width 32, blocks ``[2, 3, 2, 2]`` (InvResMLP ``(1, 2, 1, 1)``).

Adaptation for contact grasps: the first stage samples exactly ``num_contacts`` points (the contact
candidates, stride N / N'), the later stages use ``strides`` (default 4, 4, 4), and the decoder stops at
the contact level (Contact-GraspNet style) instead of returning to all N points.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

from torch import Tensor, nn

from vmfcontact.nn.encoders.base import (
    LinearBNAct,
    PointEncoder,
    PointNeXtDecoder,
    SharedMLP,
    run_stages,
    stage_sizes,
)
from vmfcontact.ops import ball_query, farthest_point_sample, gather_points

__all__ = ["PointNeXtSetAbstraction", "InvResMLP", "PointNeXtEncoder", "PointNeXtDecoder", "VARIANTS"]

#: Published configurations: blocks per downsampling stage (the set abstraction counts as one block).
VARIANTS: dict[str, dict[str, Any]] = {
    "s": {"width": 32, "blocks": [1, 1, 1, 1], "sa_layers": 2, "sa_use_res": True},
    "b": {"width": 32, "blocks": [2, 3, 2, 2], "sa_layers": 1, "sa_use_res": False},
}


class PointNeXtSetAbstraction(nn.Module):
    """Set abstraction: FPS ``npoint`` centres, ball query, ``[dp / radius, f_j]``, MLP, max-pool.

    ``layers`` MLP layers (hidden width ``c_out // 2``); with ``use_res`` the last layer has no activation
    and the centre's own feature (projected) is added before the ReLU.
    forward(xyz ``(B, N, 3)``, features ``(B, N, C_in)``, npoint) -> (``(B, npoint, 3)``,
    ``(B, npoint, C_out)``, fps_index ``(B, npoint)``).
    """

    def __init__(
        self, c_in: int, c_out: int, radius: float, nsample: int, layers: int = 1, use_res: bool = False
    ) -> None:
        super().__init__()
        self.radius, self.nsample, self.use_res = float(radius), int(nsample), use_res
        channels = [c_in + 3] + [c_out // 2] * (layers - 1) + [c_out]
        self.mlp = SharedMLP(channels, last_act=not use_res)
        if use_res:
            self.skip = nn.Linear(c_in, c_out) if c_in != c_out else nn.Identity()
            self.act = nn.ReLU(inplace=True)

    def forward(self, xyz: Tensor, features: Tensor, npoint: int) -> tuple[Tensor, Tensor, Tensor]:
        fps_index = farthest_point_sample(xyz, npoint)
        new_xyz = gather_points(xyz, fps_index)
        idx = ball_query(xyz, new_xyz, self.radius, self.nsample)
        dp = (gather_points(xyz, idx) - new_xyz.unsqueeze(2)) / self.radius
        f = self.mlp[0].forward_grouped(dp, features, idx)  # = mlp[0](cat([dp, f_j])), without the copies
        for layer in list(self.mlp)[1:]:
            f = layer(f)
        f = f.amax(dim=2)
        if self.use_res:
            f = self.act(f + self.skip(gather_points(features, fps_index)))
        return new_xyz, f, fps_index


class InvResMLP(nn.Module):
    """Inverted residual MLP block: local aggregation (ball query at the same level, ``[dp / r, f_j]``,
    one ``Linear-BN-ReLU``, max-pool), pointwise ``C -> expansion*C -> C``, residual, ReLU.

    forward(xyz ``(B, N, 3)``, features ``(B, N, C)``, neighbours ``(B, N, k)`` or None) -> ``(B, N, C)``;
    ``neighbours`` (the ball query of ``xyz`` on itself) can be shared by the blocks of a stage.
    """

    def __init__(self, channels: int, radius: float, nsample: int, expansion: int = 4) -> None:
        super().__init__()
        self.radius, self.nsample = float(radius), int(nsample)
        self.local = LinearBNAct(channels + 3, channels)
        self.pw = nn.Sequential(
            LinearBNAct(channels, channels * expansion),
            LinearBNAct(channels * expansion, channels, act=False),
        )
        self.act = nn.ReLU(inplace=True)

    def forward(self, xyz: Tensor, features: Tensor, neighbours: Tensor | None = None) -> Tensor:
        idx = ball_query(xyz, xyz, self.radius, self.nsample) if neighbours is None else neighbours
        dp = (gather_points(xyz, idx) - xyz.unsqueeze(2)) / self.radius
        f = self.local.forward_grouped(dp, features, idx).amax(dim=2)  # = local(cat([dp, f_j]))
        return self.act(self.pw(f) + features)


class PointNeXtEncoder(PointEncoder):
    """PointNeXt encoder + decoder to the contact level; see the module docstring.

    Args:
        num_contacts: N' (the first stage's FPS centres).
        out_dim: C of the output features.
        variant: ``"s"`` or ``"b"`` (sets width, blocks, sa_layers, sa_use_res unless given explicitly).
        strides: downsampling of the stages after the contact level.
        radius: ball-query radius of the first set abstraction (metres), times ``radius_scaling`` per step.
        nsample: neighbours per ball query. expansion: InvResMLP expansion. decoder_layers: MLP layers per FP.
        attention, attention_args: the geometric self-attention on the output.

    The coarse level handed to the attention is the last stage's output (before decoding).
    """

    def __init__(
        self,
        num_contacts: int = 2000,
        out_dim: int = 240,
        variant: Literal["s", "b"] = "b",
        width: int | None = None,
        blocks: Sequence[int] | None = None,
        strides: Sequence[int] = (4, 4, 4),
        radius: float = 0.04,
        radius_scaling: float = 2.0,
        nsample: int = 32,
        expansion: int = 4,
        sa_layers: int | None = None,
        sa_use_res: bool | None = None,
        decoder_layers: int = 2,
        attention: bool = True,
        attention_args: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(num_contacts, out_dim)
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {sorted(VARIANTS)}, got {variant!r}")
        v = VARIANTS[variant]
        width = v["width"] if width is None else int(width)
        blocks = list(v["blocks"] if blocks is None else blocks)
        sa_layers = v["sa_layers"] if sa_layers is None else int(sa_layers)
        sa_use_res = v["sa_use_res"] if sa_use_res is None else bool(sa_use_res)
        strides = [int(s) for s in strides]
        if len(blocks) != len(strides) + 1:
            raise ValueError(f"blocks needs len(strides) + 1 = {len(strides) + 1} entries, got {blocks}")
        if any(s < 1 for s in strides) or any(b < 1 for b in blocks):
            raise ValueError("strides and blocks must be positive")
        self.variant = variant
        self.strides = strides
        self.stem = nn.Linear(3, width)
        self.stages = nn.ModuleList()
        channels = [width]
        r = float(radius)
        c = width
        for nb in blocks:
            c_out = c * 2
            stage = nn.ModuleList(
                [PointNeXtSetAbstraction(c, c_out, r, nsample, layers=sa_layers, use_res=sa_use_res)]
            )
            r_blocks = r * radius_scaling
            stage.extend(InvResMLP(c_out, r_blocks, nsample, expansion) for _ in range(nb - 1))
            self.stages.append(stage)
            r = r_blocks
            c = c_out
            channels.append(c)
        self.channels = channels  # stem, contact level, then coarser
        self.level_dims = channels[1:]  # channels of EncoderOutput.levels, finest first
        self.decoder = PointNeXtDecoder(channels[1:], layers=decoder_layers)
        self._build_head(channels[1], channels[-1], attention, attention_args)

    def encode(self, xyz: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor, list]:
        pts, feats, index = run_stages(
            self.stages, xyz, self.stem(xyz), stage_sizes(self.num_contacts, self.strides)
        )
        return pts[0], self.decoder(pts, feats), index, pts[-1], feats[-1], list(zip(pts, feats))
