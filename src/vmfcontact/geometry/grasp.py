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


def approach_frame(baseline: Tensor, vertical_threshold: float = 0.999) -> tuple[Tensor, Tensor]:
    """The frame in which approaches are swept about a baseline: ``(side, down)``, each ``(..., 3)`` unit.

    baseline: ``(..., 3)`` unit. ``down`` is world -z projected onto the plane perpendicular to b (the most
    downward approach); ``side = down x b`` is horizontal. Approaches ``cos(t) side + sin(t) down`` for
    t in [0, 180] degrees cover every approach that points down or sideways (from the hand above the
    table towards the object), the only ones a hand above a table can take. This is the one convention
    for approaches in the project: the label sampler draws its approaches from it and
    :func:`approach_bins` builds the bins from it, so every stored label lies within half a bin step of a
    bin of its own baseline. For b and -b the frame gives the same down and the opposite side (the bins
    of the two contacts of a pair are the same set in reverse order). Where ``|b_z| > vertical_threshold``
    every perpendicular is horizontal; ``down`` is then world +x projected (any fixed choice works).
    """
    b = F.normalize(baseline, dim=-1)
    ref = torch.zeros_like(b)
    vertical = b[..., 2].abs() > vertical_threshold
    ref[..., 2] = torch.where(vertical, 0.0, -1.0).to(b.dtype)
    ref[..., 0] = torch.where(vertical, 1.0, 0.0).to(b.dtype)
    down = F.normalize(ref - (ref * b).sum(-1, keepdim=True) * b, dim=-1)
    side = torch.linalg.cross(down, b, dim=-1)
    return side, down


def approach_bins(baseline: Tensor, num_bins: int = 19, max_angle: float = math.pi) -> Tensor:
    """Candidate approach directions ``(..., T, 3)``: ``cos(t) side + sin(t) down`` (:func:`approach_frame`)
    for ``t = linspace(0, max_angle, num_bins)`` (0, 10, ..., 180 degrees by default): from horizontal on
    one side, through straight down, to horizontal on the other. baseline: ``(..., 3)`` unit; every bin is
    a unit vector perpendicular to it."""
    side, down = approach_frame(baseline)
    theta = torch.linspace(0.0, max_angle, num_bins, dtype=baseline.dtype, device=baseline.device)
    return torch.cos(theta)[:, None] * side.unsqueeze(-2) + torch.sin(theta)[:, None] * down.unsqueeze(-2)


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


def pose_to_contact_grasp(
    pose: Tensor, width: Tensor, depth: float = FRANKA_DEPTH
) -> tuple[Tensor, Tensor, Tensor]:
    """Inverse of :func:`contact_grasp_to_pose`: ``(contact, baseline, approach)``, each ``(..., 3)``."""
    b, a = pose[..., :3, 0], pose[..., :3, 2]
    c = pose[..., :3, 3] - 0.5 * width.unsqueeze(-1) * b + depth * a
    return c, b, a
