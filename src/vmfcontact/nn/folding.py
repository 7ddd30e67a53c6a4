"""FoldingNet head (Yang et al. 2018): fold a small 2-D grid into the local surface patch at each contact."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["FoldingHead"]


def _mlp(channels: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(channels) - 1):
        layers.append(nn.Linear(channels[i], channels[i + 1]))
        if i < len(channels) - 2:
            layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class FoldingHead(nn.Module):
    """Shared two-stage folding decoder.

    A ``grid_size x grid_size`` grid on ``[-1, 1]^2`` is concatenated with each contact's feature and
    folded twice into 3-D offsets, scaled by ``radius`` (metres) and added to the contact position.

    Args: in_dim (C), grid_size (patch points P = grid_size^2), hidden_dim, radius (metres, the patch extent).
    """

    def __init__(
        self, in_dim: int = 240, grid_size: int = 6, hidden_dim: int = 128, radius: float = 0.02
    ) -> None:
        super().__init__()
        g = torch.linspace(-1.0, 1.0, grid_size)
        self.register_buffer("grid", torch.stack(torch.meshgrid(g, g, indexing="ij"), dim=-1).reshape(-1, 2))
        self.radius = radius
        self.fold1 = _mlp([in_dim + 2, hidden_dim, hidden_dim, 3])
        self.fold2 = _mlp([in_dim + 3, hidden_dim, hidden_dim, 3])

    @property
    def num_points(self) -> int:
        return self.grid.shape[0]

    def forward(self, features: Tensor, contacts: Tensor) -> Tensor:
        """features ``(B, N', C)``, contacts ``(B, N', 3)`` m -> patches ``(B, N', P, 3)`` m (world frame).

        Each fold's first layer on ``[feature, grid or fold]`` is split into its per-contact part (once per
        contact, not per patch point) and its per-point part, broadcast together: the result of
        :meth:`forward_reference` within float rounding, without the ``(B, N', P, C)`` concatenation.
        """
        grid = self.grid.to(features.dtype)
        x = _split_first_layer(self.fold1, features, grid)
        x = _split_first_layer(self.fold2, features, x)
        return contacts.unsqueeze(2) + self.radius * x

    def forward_reference(self, features: Tensor, contacts: Tensor) -> Tensor:
        """:meth:`forward` as written in FoldingNet: features repeated per patch point and concatenated."""
        b, n, c = features.shape
        p = self.num_points
        f = features.unsqueeze(2).expand(b, n, p, c)
        grid = self.grid.to(features.dtype).expand(b, n, p, 2)
        x = self.fold1(torch.cat([f, grid], dim=-1))
        x = self.fold2(torch.cat([f, x], dim=-1))
        return contacts.unsqueeze(2) + self.radius * x


def _split_first_layer(mlp: nn.Sequential, features: Tensor, extra: Tensor) -> Tensor:
    """``mlp(cat([features expanded per point, extra], -1))`` for features ``(B, N, C)`` and extra
    ``(P, E)`` or ``(B, N, P, E)``, with the first linear layer applied to each part separately ->
    ``(B, N, P, out)``."""
    first = mlp[0]
    c = features.shape[-1]
    h = F.linear(features, first.weight[:, :c]).unsqueeze(2) + F.linear(
        extra, first.weight[:, c:], first.bias
    )
    return mlp[1:](h)
