"""Orthonormal frames defined for every direction, vertical ones included."""

from __future__ import annotations

import torch
from torch import Tensor


def orthonormal_basis(n: Tensor) -> tuple[Tensor, Tensor]:
    """Two unit vectors ``(e1, e2)`` with ``(e1, e2, n)`` a right-handed orthonormal frame.

    n: ``(..., 3)`` unit vectors. Returns two ``(..., 3)`` tensors. Branchless and continuous except across
    the plane z = 0 (Duff et al. 2017, "Building an Orthonormal Basis, Revisited"); unlike "the
    perpendicular with the highest z" it is defined for n = +-z.
    """
    x, y, z = n.unbind(-1)
    sign = torch.where(z >= 0, torch.ones_like(z), -torch.ones_like(z))
    a = -1.0 / (sign + z)
    b = x * y * a
    e1 = torch.stack([1.0 + sign * x * x * a, sign * b, -sign * x], dim=-1)
    e2 = torch.stack([b, sign + y * y * a, -y], dim=-1)
    return e1, e2
