"""Shared pieces of the point encoders: the output record, the base class, channels-last blocks, and the
stage runner and feature-propagation decoder PointNeXt and SPoTr share.

All tensors are channels-last: points ``(B, N, 3)`` in metres, features ``(B, N, C)``, grouped features
``(B, M, k, C)``. Shared MLPs are ``Linear -> BatchNorm -> ReLU`` applied to the flattened leading dims
(the same as PointNet++'s 1x1 convolutions with batch norm).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from vmfcontact.ops import ball_query, gather_points, three_nn_interpolate
from vmfcontact.ops._checks import check_points, trusted_inputs

__all__ = [
    "EncoderOutput",
    "PointEncoder",
    "LinearBNAct",
    "SharedMLP",
    "FeaturePropagation",
    "scale_width",
    "PointNeXtDecoder",
    "stage_sizes",
    "run_stages",
]


@dataclass
class EncoderOutput:
    """What every encoder returns.

    xyz: ``(B, N', 3)`` contact-candidate positions (metres), equal to ``gather_points(input, index)``;
    features: ``(B, N', C)``; index: ``(B, N')`` int64 into the input points;
    coarse_xyz / coarse_features: ``(B, M, 3)`` / ``(B, M, Cc)``, the coarsest level (for cross-attention).
    levels: every downsampling level's ``(positions (B, M_l, 3), features (B, M_l, C_l))``, finest first
    (level 0: the contact level, before the decoder), e.g. for a density of an intermediate stage.
    """

    xyz: Tensor
    features: Tensor
    index: Tensor
    coarse_xyz: Tensor
    coarse_features: Tensor
    levels: list[tuple[Tensor, Tensor]] = field(default_factory=list)


def scale_width(c: int, multiplier: float) -> int:
    """Scale a channel count by ``multiplier`` (at least 4 channels)."""
    return max(4, int(round(c * multiplier)))


class LinearBNAct(nn.Module):
    """``Linear -> BatchNorm1d -> ReLU`` on the last dim of ``(..., C_in)`` -> ``(..., C_out)``."""

    def __init__(self, c_in: int, c_out: int, norm: bool = True, act: bool = True) -> None:
        super().__init__()
        self.linear = nn.Linear(c_in, c_out, bias=not norm)
        self.norm = nn.BatchNorm1d(c_out) if norm else None
        self.act = nn.ReLU(inplace=True) if act else None

    def forward(self, x: Tensor) -> Tensor:
        shape = x.shape
        w, b, fold = self._weights()
        y = F.linear(x.reshape(-1, shape[-1]), w, b)
        return self._norm_act(y, fold).reshape(*shape[:-1], self.linear.out_features)

    def forward_grouped(self, dp: Tensor, features: Tensor, index: Tensor) -> Tensor:
        """``self(cat([dp, group_points(features, index)], -1))`` with the linear layer split in two: its
        feature part applied at the N points before the gather (not at every one of the ``M * k`` grouped
        copies), its offset part to ``dp``. Same result within float rounding.

        dp ``(B, M, k, 3)`` (normalised offsets), features ``(B, N, C)``, index ``(B, M, k)`` ->
        ``(B, M, k, C_out)``.
        """
        w, b, fold = self._weights()
        y = gather_points(F.linear(features, w[:, 3:]), index) + F.linear(dp, w[:, :3], b)
        shape = y.shape
        return self._norm_act(y.reshape(-1, shape[-1]), fold).reshape(shape)

    def _weights(self) -> tuple[Tensor, Tensor | None, bool]:
        """The linear layer's weight and bias, with an eval-mode batch norm folded in: ``BN(W x + b) =
        (s W) x + s (b - mean) + beta`` with ``s = gamma / sqrt(var + eps)`` (running statistics). Returns
        (weight, bias, folded); same result within float rounding, without a pass over the activations."""
        w, b, bn = self.linear.weight, self.linear.bias, self.norm
        if bn is None or self.training or bn.running_mean is None or not bn.affine:
            return w, b, False
        s = bn.weight * torch.rsqrt(bn.running_var + bn.eps)
        b = (b if b is not None else torch.zeros_like(bn.running_mean)) - bn.running_mean
        return w * s[:, None], b * s + bn.bias, True

    def _norm_act(self, y: Tensor, folded: bool = False) -> Tensor:
        if self.norm is not None and not folded:
            y = self.norm(y)
        if self.act is not None:
            y = self.act(y)
        return y


class SharedMLP(nn.Sequential):
    """A stack of :class:`LinearBNAct` over ``channels = [c_in, c_1, ..., c_out]``."""

    def __init__(self, channels: Sequence[int], last_act: bool = True, norm: bool = True) -> None:
        if len(channels) < 2:
            raise ValueError(f"channels must list at least an input and an output size, got {channels}")
        layers = [
            LinearBNAct(channels[i], channels[i + 1], norm=norm, act=last_act or i < len(channels) - 2)
            for i in range(len(channels) - 1)
        ]
        super().__init__(*layers)


class FeaturePropagation(nn.Module):
    """PointNet++ feature propagation: interpolate coarse features (3-NN, inverse distance) onto the finer
    level, concatenate the finer level's own features, apply a shared MLP.

    forward(xyz ``(B, N, 3)``, features ``(B, N, C1)``, coarse_xyz ``(B, M, 3)``, coarse_features
    ``(B, M, C2)``) -> ``(B, N, mlp[-1])``. With ``M == 1`` the single coarse feature is broadcast.
    """

    def __init__(self, c_fine: int, c_coarse: int, mlp: Sequence[int]) -> None:
        super().__init__()
        self.mlp = SharedMLP([c_fine + c_coarse, *mlp])

    def forward(
        self, xyz: Tensor, features: Tensor | None, coarse_xyz: Tensor, coarse_features: Tensor
    ) -> Tensor:
        m = coarse_xyz.shape[1]
        if m == 1:
            up = coarse_features.expand(-1, xyz.shape[1], -1)
        else:
            up = three_nn_interpolate(xyz, coarse_xyz, coarse_features, k=min(3, m))
        x = up if features is None else torch.cat([features, up], dim=-1)
        return self.mlp(x)


class PointEncoder(nn.Module):
    """Base class: validates the input, runs :meth:`encode`, projects to ``out_dim``, applies the optional
    geometric self-attention, and returns an :class:`EncoderOutput`.

    Subclasses implement ``encode(xyz) -> (xyz', features, index, coarse_xyz, coarse_features, levels)`` with
    ``xyz' == gather_points(xyz, index)`` of ``num_contacts`` points, and set ``self.backbone_dim`` and
    ``self.coarse_dim`` before calling :meth:`_build_head`.
    """

    def __init__(self, num_contacts: int, out_dim: int) -> None:
        super().__init__()
        if isinstance(num_contacts, bool) or not isinstance(num_contacts, int) or num_contacts < 1:
            raise ValueError(f"num_contacts must be a positive integer, got {num_contacts!r}")
        if isinstance(out_dim, bool) or not isinstance(out_dim, int) or out_dim < 1:
            raise ValueError(f"out_dim must be a positive integer, got {out_dim!r}")
        self.num_contacts = num_contacts
        self.out_dim = out_dim

    def _build_head(
        self, backbone_dim: int, coarse_dim: int, attention: bool, attention_args: dict[str, Any] | None
    ) -> None:
        """Projection ``backbone_dim -> out_dim`` and, if ``attention``, the geometric self-attention
        (:class:`~vmfcontact.nn.attention.GeometricSelfAttention`, built with ``attention_args``)."""
        from vmfcontact.nn.attention import GeometricSelfAttention

        self.proj = nn.Linear(backbone_dim, self.out_dim)
        self.attention = (
            GeometricSelfAttention(dim=self.out_dim, coarse_dim=coarse_dim, **dict(attention_args or {}))
            if attention
            else None
        )

    def encode(self, xyz: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor, list]:  # pragma: no cover
        raise NotImplementedError

    def forward(self, xyz: Tensor) -> EncoderOutput:
        """``xyz (B, N, 3)`` in metres, ``N >= num_contacts`` -> :class:`EncoderOutput`."""
        check_points(xyz, "xyz")
        if xyz.shape[1] < self.num_contacts:
            raise ValueError(
                f"xyz has N = {xyz.shape[1]} points, fewer than num_contacts = {self.num_contacts}"
            )
        with trusted_inputs():  # xyz checked above; the operations see tensors computed from it
            pts, feats, index, cxyz, cfeats, levels = self.encode(xyz)
            feats = self.proj(feats)
            if self.attention is not None:
                feats = self.attention(pts, feats, cxyz, cfeats)
        return EncoderOutput(
            xyz=pts, features=feats, index=index, coarse_xyz=cxyz, coarse_features=cfeats, levels=levels
        )


class PointNeXtDecoder(nn.Module):
    """Feature propagation from the coarsest level back to level 0 of ``channels``: at each step
    ``MLP([C_fine + C_coarse, C_fine x layers])``."""

    def __init__(self, channels: Sequence[int], layers: int = 2) -> None:
        super().__init__()
        self.fp = nn.ModuleList()
        c_coarse = channels[-1]
        for c_fine in reversed(channels[:-1]):
            self.fp.append(FeaturePropagation(c_fine, c_coarse, [c_fine] * layers))
            c_coarse = c_fine

    def forward(self, xyz: list[Tensor], features: list[Tensor]) -> Tensor:
        up = features[-1]
        for j, fp in enumerate(self.fp):
            lvl = len(xyz) - 2 - j
            up = fp(xyz[lvl], features[lvl], xyz[lvl + 1], up)
        return up


def stage_sizes(num_contacts: int, strides: Sequence[int]) -> list[int]:
    """Points per stage: ``num_contacts`` at the contact level, then divided by each stride (at least 1)."""
    n = [num_contacts]
    for s in strides:
        n.append(max(1, n[-1] // s))
    return n


def run_stages(
    stages: nn.ModuleList, xyz: Tensor, features: Tensor, sizes: Sequence[int]
) -> tuple[list[Tensor], list[Tensor], Tensor]:
    """Run ``[set abstraction, block, block, ...]`` stages (PointNeXt, SPoTr) from the input cloud down.

    xyz ``(B, N, 3)``, features ``(B, N, C)``; ``sizes[i]`` points at stage i. Returns the positions and
    features of every stage and the input indices ``(B, sizes[0])`` of the first (contact) level.
    """
    p, f = xyz, features
    pts, feats, index = [], [], None
    for stage, npoint in zip(stages, sizes):
        p, f, sub = stage[0](p, f, npoint)
        index = sub if index is None else index
        if len(stage) > 1:  # the blocks of a stage share radius and nsample: one ball query
            nbr = ball_query(p, p, stage[1].radius, stage[1].nsample)
            for block in stage[1:]:
                f = block(p, f, nbr)
        pts.append(p)
        feats.append(f)
    return pts, feats, index
