"""Contact grasps: approach bins about the baseline, and contact grasp <-> 6-DoF pose.

A contact grasp is ``(c, b, a, w)``: contact point c (metres), unit baseline b from c towards the opposite
contact, unit approach a perpendicular to b (from the hand towards the object), and width w (metres).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor

FRANKA_DEPTH = 0.1034  # metres, hand frame to the fingers' baseline (Contact-GraspNet convention)


def bin_reference(baseline: Tensor, vertical_threshold: float = 0.99) -> Tensor:
    """The reference approach (bin 0) for each baseline: the "up" direction perpendicular to it.

    baseline: ``(..., 3)`` unit. Returns ``(..., 3)`` unit, perpendicular to the baseline: world +z
    projected onto the plane perpendicular to b, or world +x projected where ``|b_z| > vertical_threshold``
    (the authors' "highest-z perpendicular" is undefined there). Even in b (``ref(-b) = ref(b)``), so the
    0–180° bins of the two contacts of a pair (baselines b and -b) sweep opposite half-turns and together
    cover every approach.
    """
    up = torch.zeros_like(baseline)
    vertical = baseline[..., 2].abs() > vertical_threshold
    up[..., 2] = torch.where(vertical, 0.0, 1.0).to(baseline.dtype)
    up[..., 0] = torch.where(vertical, 1.0, 0.0).to(baseline.dtype)
    ref = up - (up * baseline).sum(-1, keepdim=True) * baseline
    return F.normalize(ref, dim=-1)


def approach_bins(baseline: Tensor, num_bins: int = 19, max_angle: float = math.pi) -> Tensor:
    """Candidate approach directions: ``num_bins`` rotations of :func:`bin_reference` about the baseline.

    baseline: ``(..., 3)`` unit. Angles ``linspace(0, max_angle, num_bins)`` (0, 10, ..., 180 degrees by
    default), right-handed about b. Returns ``(..., T, 3)`` unit vectors, each perpendicular to b.
    """
    ref = bin_reference(baseline)
    side = torch.linalg.cross(baseline, ref, dim=-1)
    theta = torch.linspace(0.0, max_angle, num_bins, dtype=baseline.dtype, device=baseline.device)
    return torch.cos(theta)[:, None] * ref.unsqueeze(-2) + torch.sin(theta)[:, None] * side.unsqueeze(-2)


def contact_grasp_to_pose(
    contact: Tensor, baseline: Tensor, approach: Tensor, width: Tensor, depth: float = FRANKA_DEPTH
) -> Tensor:
    """6-DoF gripper poses ``(..., 4, 4)`` (gripper to world) from contact grasps.

    contact ``(..., 3)`` m; baseline, approach ``(..., 3)`` (approach is re-orthogonalised to the baseline);
    width ``(...)`` m. Rotation columns ``[b, a x b, a]``; translation ``c + (w/2) b - depth a``.
    """
    b = F.normalize(baseline, dim=-1)
    a = F.normalize(approach - (approach * b).sum(-1, keepdim=True) * b, dim=-1)
    rot = torch.stack([b, torch.linalg.cross(a, b, dim=-1), a], dim=-1)
    t = contact + 0.5 * width.unsqueeze(-1) * b - depth * a
    pose = torch.zeros(contact.shape[:-1] + (4, 4), dtype=contact.dtype, device=contact.device)
    pose[..., :3, :3] = rot
    pose[..., :3, 3] = t
    pose[..., 3, 3] = 1.0
    return pose


def pose_to_contact_grasp(pose: Tensor, width: Tensor, depth: float = FRANKA_DEPTH) -> tuple[Tensor, Tensor, Tensor]:
    """Inverse of :func:`contact_grasp_to_pose`: ``(contact, baseline, approach)``, each ``(..., 3)``."""
    b, a = pose[..., :3, 0], pose[..., :3, 2]
    c = pose[..., :3, 3] - 0.5 * width.unsqueeze(-1) * b + depth * a
    return c, b, a
