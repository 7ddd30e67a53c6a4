"""Orthonormal frames perpendicular to a direction: the one home of both conventions the package uses.

* :func:`orthonormal_basis` (torch): branchless, defined for every direction; the vMF sampler's frame.
* :func:`helper_axis_basis` (NumPy): the cross product with a helper axis; the grasp labels' cone sampler.
  It is kept as it is because the generated datasets depend on it bit for bit (replacing it by the other
  convention samples the same distribution but draws different labels from the same seed).

The approach frame of a grasp (gravity-aligned, a convention of the pose, not any perpendicular frame) is
:func:`vmfcontact.grasp.approach_frame`.
"""

from __future__ import annotations

import numpy as np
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


def helper_axis_basis(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors ``(e1, e2)`` perpendicular to each row of ``d`` and to each other, ``e2 = d x e1``.

    d: ``(M, 3)`` unit vectors. ``e1`` is ``d x z`` normalised, or ``d x x`` where ``|d_z| >= 0.9`` (within
    ~26 deg of vertical). Returns two ``(M, 3)`` arrays.
    """
    e1 = np.cross(d, np.where(np.abs(d[:, [2]]) < 0.9, [[0, 0, 1.0]], [[1.0, 0, 0]]))
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(d, e1)
