"""Training targets: match predicted contacts to ground-truth grasps (:func:`vmfcontact.grasp.match_grasps`,
the one matcher), and cut ground-truth surface patches."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from vmfcontact.grasp import GraspTargets, match_grasps
from vmfcontact.ops import knn

__all__ = ["GraspTargets", "match_grasps", "surface_patches", "surface_patches_reference"]


def surface_patches_reference(
    contacts: Tensor, gt_points: Tensor, k: int = 32, radius: float = 0.02
) -> tuple[Tensor, Tensor]:
    """Reference for :func:`surface_patches`: the k nearest surface points of every contact (all
    ``M x Q`` distances), masked beyond ``radius``."""
    k = min(k, gt_points.shape[1])
    d2, idx = knn(gt_points, contacts, k)
    b, m = contacts.shape[:2]
    pts = torch.gather(gt_points, 1, idx.reshape(b, m * k, 1).expand(b, m * k, 3)).reshape(b, m, k, 3)
    return pts, d2 <= radius**2


def surface_patches(
    contacts: Tensor, gt_points: Tensor, k: int = 32, radius: float = 0.02, method: str = "auto"
) -> tuple[Tensor, Tensor]:
    """Ground-truth surface patch around each contact: its k nearest surface points within ``radius``.

    contacts ``(B, M, 3)``; gt_points ``(B, Q, 3)`` (uniform samples of the complete object surfaces), metres.
    Returns ``(points (B, M, k, 3), mask (B, M, k))``, nearest first; mask is False for neighbours beyond
    the radius, whose points are unspecified (here: the contact's nearest surface point, or any point).
    ``method``: ``"kdtree"`` (scipy ``cKDTree`` with the radius as distance bound; the CPU default) or
    ``"knn"`` (:func:`surface_patches_reference`, all distances; the GPU default). The masked-in neighbour
    sets are the same (the mask is recomputed in the input dtype as the reference does it; only an exact
    tie at the k-th place may be broken differently).
    """
    if method not in ("auto", "kdtree", "knn"):
        raise ValueError(f"method must be 'auto', 'kdtree' or 'knn', got {method!r}")
    if method == "knn" or (method == "auto" and contacts.device.type != "cpu") or gt_points.shape[1] == 0:
        return surface_patches_reference(contacts, gt_points, k, radius)
    from scipy.spatial import cKDTree

    q = gt_points.shape[1]
    k = min(k, q)
    b, m = contacts.shape[:2]
    bound = radius * (1 + 1e-4) + 1e-7  # a little wider than the radius: the float32 test below decides
    idx = np.empty((b, m, k), dtype=np.int64)
    gt_np, c_np = gt_points.detach().numpy(), contacts.detach().numpy()
    for i in range(b):
        _, nb = cKDTree(gt_np[i]).query(c_np[i], k, distance_upper_bound=bound)
        idx[i] = np.asarray(nb).reshape(m, k)
    missing = idx >= q
    idx = np.where(missing, np.where(missing[..., :1], 0, idx[..., :1]), idx)  # park on the nearest (or 0)
    index = torch.from_numpy(idx).reshape(b, m * k, 1).expand(b, m * k, 3)
    pts = torch.gather(gt_points, 1, index).reshape(b, m, k, 3)
    diff = pts - contacts.unsqueeze(2)
    d2 = diff[..., 0] * diff[..., 0] + diff[..., 1] * diff[..., 1]
    d2 = d2 + diff[..., 2] * diff[..., 2]  # summed as ops.knn sums
    return pts, (d2 <= radius**2) & torch.from_numpy(~missing)
