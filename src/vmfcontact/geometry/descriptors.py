"""Local surface descriptors: what the surface looks like around each contact, independent of the task.

A description of the local geometry that no training has shaped, for asking what the input itself looks
like near a contact (``benchmarks/uncertainty_ceiling.py`` compares a k-NN density on it with one on the
network's features: on the ``experiment=cpu`` model and procedural blobs, per-scene OOD AUROC 0.71 against
0.33 for the contact features). Classical, cheap, parameter-free:

For each contact c and each radius r, over the contact's ``k`` nearest input points within r (c included):

* ``lambda_2 / sum(lambda)`` and ``lambda_3 / sum(lambda)``: the middle and smallest eigenvalues of the
  neighbours' covariance (0 and 0 on a line, 0.5 and 0 on a plane, 1/3 and 1/3 in a ball): how curved or
  rough the surface is at that scale;
* ``1 - mean_j |n_j . n_c|``: how much the normals turn within r (0 on a plane);
* ``log(1 + count)``: how many points fall within r (sampling density, thin parts, edges).

:func:`local_shape_descriptor` is the vectorised version; :func:`local_shape_descriptor_reference` is a
loop over contacts, and the tests check that they agree.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from vmfcontact.ops import gather_points, knn

__all__ = ["DESCRIPTOR_STATS", "descriptor_dim", "local_shape_descriptor", "local_shape_descriptor_reference"]

DESCRIPTOR_STATS = ("mid_eigen", "min_eigen", "normal_spread", "log_count")  # per radius, in this order
_EPS = 1e-12


def descriptor_dim(radii: Sequence[float]) -> int:
    """Size of the descriptor for these radii: ``len(DESCRIPTOR_STATS) * len(radii)``."""
    return len(DESCRIPTOR_STATS) * len(radii)


def _check(xyz: Tensor, normals: Tensor, index: Tensor, radii: Sequence[float], k: int) -> None:
    if xyz.ndim != 3 or xyz.shape[-1] != 3 or normals.shape != xyz.shape:
        raise ValueError(
            f"xyz and normals must both be (B, N, 3), got {tuple(xyz.shape)} and {tuple(normals.shape)}"
        )
    if index.ndim != 2 or index.shape[0] != xyz.shape[0]:
        raise ValueError(f"index must be (B, M) with B = {xyz.shape[0]}, got {tuple(index.shape)}")
    if not radii or any(float(r) <= 0 for r in radii):
        raise ValueError(f"radii must be positive (metres), got {list(radii)}")
    if k < 1 or k > xyz.shape[1]:
        raise ValueError(f"k must be in [1, N = {xyz.shape[1]}], got {k}")


def _stats(points: Tensor, normals: Tensor, centre_normal: Tensor, mask: Tensor) -> Tensor:
    """The four statistics of masked neighbours: points/normals ``(..., k, 3)``, centre_normal ``(..., 3)``,
    mask ``(..., k)`` bool -> ``(..., 4)``."""
    w = mask.to(points.dtype)
    count = w.sum(-1)
    n = count.clamp_min(1.0)[..., None]
    mean = (points * w[..., None]).sum(-2) / n
    d = (points - mean[..., None, :]) * w[..., None]
    cov = d.transpose(-1, -2) @ d / n[..., None]
    ev = torch.linalg.eigvalsh(cov).clamp_min(0.0)  # ascending
    total = ev.sum(-1).clamp_min(_EPS)
    cos = (normals * centre_normal[..., None, :]).sum(-1).abs()
    spread = 1.0 - (cos * w).sum(-1) / n[..., 0]
    return torch.stack([ev[..., 1] / total, ev[..., 0] / total, spread, torch.log1p(count)], dim=-1)


@torch.no_grad()
def local_shape_descriptor(
    xyz: Tensor, normals: Tensor, index: Tensor, radii: Sequence[float] = (0.01, 0.02, 0.04), k: int = 32
) -> Tensor:
    """Descriptor ``(B, M, 4 * len(radii))`` of the contacts ``xyz[b, index[b]]``.

    xyz ``(B, N, 3)`` metres; normals ``(B, N, 3)`` unit (their sign does not matter); index ``(B, M)`` int64
    into xyz; radii in metres; ``k`` nearest neighbours are considered (the radius masks them). Statistics in
    :data:`DESCRIPTOR_STATS` order, radius-major. No gradient (a fixed function of the input).
    """
    _check(xyz, normals, index, radii, k)
    xyz, normals = xyz.float(), normals.float()
    centres = gather_points(xyz, index)  # (B, M, 3)
    centre_n = gather_points(normals, index)
    sq, nbr = knn(xyz, centres, k)  # (B, M, k), ascending
    pts = gather_points(xyz, nbr.reshape(len(xyz), -1)).reshape(*nbr.shape, 3)
    nrm = gather_points(normals, nbr.reshape(len(xyz), -1)).reshape(*nbr.shape, 3)
    return torch.cat([_stats(pts, nrm, centre_n, sq < float(r) ** 2) for r in radii], dim=-1)


def local_shape_descriptor_reference(
    xyz: Tensor, normals: Tensor, index: Tensor, radii: Sequence[float] = (0.01, 0.02, 0.04), k: int = 32
) -> Tensor:
    """Loop-based reference of :func:`local_shape_descriptor` (float64, one contact at a time)."""
    _check(xyz, normals, index, radii, k)
    out = torch.zeros(*index.shape, descriptor_dim(radii), dtype=torch.float64)
    for b in range(xyz.shape[0]):
        p, nr = xyz[b].double(), normals[b].double()
        for j, i in enumerate(index[b].tolist()):
            d2 = ((p - p[i]) ** 2).sum(-1)
            near = torch.sort(d2, stable=True).indices[:k]
            row = []
            for r in radii:
                sel = near[d2[near] < float(r) ** 2]
                q = p[sel] - p[sel].mean(0)
                ev = torch.linalg.eigvalsh(q.T @ q / len(sel)).clamp_min(0.0)
                total = max(float(ev.sum()), _EPS)
                spread = 1.0 - float((nr[sel] @ nr[i]).abs().mean())
                row += [
                    float(ev[1]) / total,
                    float(ev[0]) / total,
                    spread,
                    float(torch.log1p(torch.tensor(len(sel)))),
                ]
            out[b, j] = torch.tensor(row, dtype=torch.float64)
    return out
