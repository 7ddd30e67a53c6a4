"""Training targets: match predicted contacts to ground-truth grasps, and cut ground-truth surface patches."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from vmfcontact.ops import knn

__all__ = ["GraspTargets", "match_grasps", "surface_patches", "surface_patches_reference"]

_FAR = 1e6  # metres: where padded ground-truth entries are parked so that no query matches them


@dataclass
class GraspTargets:
    """Per predicted contact: matched ``(B, M)`` bool; gt_index ``(B, M)`` into the padded ground truth
    (0 where unmatched); baseline/approach ``(B, M, 3)`` unit; width ``(B, M)`` metres; distance ``(B, M)`` m."""

    matched: Tensor
    gt_index: Tensor
    baseline: Tensor
    approach: Tensor
    width: Tensor
    distance: Tensor


def match_grasps(
    contacts: Tensor,
    gt_contacts: Tensor,
    gt_baselines: Tensor,
    gt_approaches: Tensor,
    gt_widths: Tensor,
    gt_mask: Tensor,
    radius: float = 0.01,
    inward: Tensor | None = None,
    max_angle_deg: float | None = None,
    candidates: int = 32,
) -> GraspTargets:
    """Each predicted contact takes its nearest ground-truth contact within ``radius`` that is consistent.

    contacts ``(B, M, 3)``; gt_* ``(B, G, ...)`` padded, with gt_mask ``(B, G)`` True for real grasps
    (each stored contact of a pair is its own entry, baseline pointing away from it). Consistent: with
    ``inward (B, M, 3)`` (unit, the negated surface normal at each contact) and ``max_angle_deg``, only
    ground-truth baselines within that angle of the contact's inward normal count, so a contact is not
    given the grasp of another face of the object (a ground-truth baseline lies within the friction cone
    of its own contact's inward normal). Among the ``candidates`` nearest ground-truth entries the first
    consistent one is taken. Contacts with none are unmatched (negatives for the grasp score).

    The paper matches within 2 cm without a consistency test; ``benchmarks/label_ceiling.py`` measures
    what executing these targets achieves for each option (the ceiling of a perfect learner).
    """
    b, m = contacts.shape[:2]
    if gt_contacts.shape[1] == 0:
        z = contacts.new_zeros(b, m)
        return GraspTargets(
            z.bool(), z.long(), contacts.new_zeros(b, m, 3), contacts.new_zeros(b, m, 3), z, z + _FAR
        )
    parked = torch.where(gt_mask[..., None], gt_contacts, torch.full_like(gt_contacts, _FAR))
    k = 1 if max_angle_deg is None else min(candidates, gt_contacts.shape[1])
    d2, idx = knn(parked, contacts, k)  # (B, M, k), nearest first
    ok = d2 <= radius**2
    if max_angle_deg is not None:
        if inward is None:
            raise ValueError("max_angle_deg needs the contacts' inward normals (inward=)")
        nb = torch.gather(gt_baselines, 1, idx.reshape(b, m * k, 1).expand(-1, -1, 3)).reshape(b, m, k, 3)
        ok &= (nb * inward.unsqueeze(2)).sum(-1) >= math.cos(math.radians(max_angle_deg))
    first = torch.where(ok, torch.arange(k, device=ok.device), k).min(-1).values  # k where none is ok
    matched = first < k
    pick = first.clamp_max(k - 1).unsqueeze(-1)
    d2 = torch.gather(d2, 2, pick).squeeze(-1)
    idx = torch.where(
        matched, torch.gather(idx, 2, pick).squeeze(-1), torch.zeros_like(matched, dtype=idx.dtype)
    )

    def take(x: Tensor) -> Tensor:
        return torch.gather(x, 1, idx.view(b, m, *([1] * (x.ndim - 2))).expand(b, m, *x.shape[2:]))

    return GraspTargets(matched, idx, take(gt_baselines), take(gt_approaches), take(gt_widths), d2.sqrt())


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
