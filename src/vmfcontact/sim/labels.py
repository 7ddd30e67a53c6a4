"""Antipodal grasp labels (the MetaGraspNet sampler) with the gripper's collision check in the scene.

Per object: uniform surface samples; a ray through each, tilted up to ``max_tilt`` off the inward
normal; the contacts are where the ray first enters and last leaves the object (where two closing
fingers would touch it), found by exact ray casts against the object's convex pieces (the geometry
pybullet collides with). A pair is kept when its width is in (``min_width``, ``max_width``] (default: the
gripper's opening) and both
surface normals lie within the friction cone (half-angle ``friction_angle``) of the baseline. Each pair
gets ``num_approaches`` approach directions at rotations about the baseline spanning 0-180 degrees in
the project's one approach convention (``vmfcontact.grasp.approach_frame``: from horizontal through
straight down, the half-turn the model's approach bins cover), and every one is checked for collisions
of the hand, opened to the grasp's width plus ``pregrasp_clearance`` (or fully, None), against
the whole scene (pybullet ``getClosestPoints`` after an AABB broad phase), with a safety margin and along
the way in (``collision_margin``,
``approach_clearance``): a grasp executed a few millimetres off its label, as a learner predicts it at a
nearby observed point, must not touch the floor or a neighbour either. Both contacts of a collision-free
grasp are stored, the second with the baseline flipped. Pairs are checked in random order until
``pairs_per_object`` of them have at least one collision-free approach: the cut comes after the check,
so the labels stay dense where the hand fits (most hand poses hit the floor or a neighbour).

Scores: the friction-cone margin ``(min(cos1, cos2) - cos(friction_angle)) / (1 - cos(friction_angle))``
in [0, 1] (1: both normals along the baseline, 0: on the cone's edge).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..geometry.frames import helper_axis_basis
from ..grasp import Grasps, approach_frame, hand_pose
from ..gripper import FRANKA, Gripper, GripperError
from .gripper import SimHand
from .mesh import ray_cast, sample_surface
from .scene import SimScene


@dataclass
class LabelConfig:
    """Grasp sampler options (lengths in metres, angles in radians)."""

    # antipodal pairs kept per object with >= 1 collision-free approach (after the check)
    pairs_per_object: int = 32
    candidates_per_object: int = 256  # surface samples tried per object
    num_approaches: int = 12  # rotations about the baseline over 0-180 deg
    max_tilt: float = float(np.pi / 16)
    friction_angle: float = float(np.pi / 8)  # friction cone half-angle (mu ~ 0.4)
    min_width: float = 0.002
    max_width: float | None = None  # widest pair kept; None: the gripper's opening (never wider)
    # the opening the hand is checked at: min(width + clearance, full opening), or fully open (None; the
    # clearing oracle checks its grasps so, as the protocol executes them). Training labels: width + 2 cm;
    # experiment=cpu trained on fully open labels (two seeds) succeeded less on household piles (59.4 vs
    # 69.2%), erred ~1 deg more on the same test labels and flagged household objects less (0.37-0.41 vs
    # 0.62-0.68 AUROC; results/cpu/README.md, "Stop 36")
    pregrasp_clearance: float | None = 0.02
    # the open hand keeps this far from everything (robust to a few mm of error)
    collision_margin: float = 0.004
    # the way in is checked too: the hand from this far back along the approach
    approach_clearance: float = 0.05
    gt_points: int = 20000  # ground-truth surface samples per scene (area-weighted over objects)


def label_max_width(cfg: LabelConfig, gripper: Gripper) -> float:
    """The widest pair kept (m): ``cfg.max_width``, or the gripper's opening when None; never wider."""
    if cfg.max_width is None:
        return gripper.max_width
    if cfg.max_width > gripper.max_width + 1e-9:
        raise GripperError(
            f"labels.max_width={cfg.max_width} m is wider than gripper {gripper.name}'s opening "
            f"({gripper.max_width} m)"
        )
    return float(cfg.max_width)


def antipodal_pairs(
    scene: SimScene, k: int, cfg: LabelConfig, rng: np.random.Generator, max_width: float = FRANKA.max_width
) -> dict[str, np.ndarray]:
    """Antipodal contact pairs on object k, world frame: ``c1, c2, b (n,3)`` (b from c1 to c2),
    ``w, score (n,)``: every pair of width in (``cfg.min_width``, ``max_width``] m found among
    ``cfg.candidates_per_object`` surface samples, in random order."""
    mesh = scene.mesh(k)
    pts, nrm = sample_surface(mesh, cfg.candidates_per_object, rng)
    m = len(pts)
    # Direction into the object: -n tilted by up to max_tilt, uniform over the cone's solid angle.
    cos_t = 1 - rng.random(m) * (1 - np.cos(cfg.max_tilt))
    sin_t = np.sqrt(1 - cos_t**2)
    phi = rng.uniform(0, 2 * np.pi, m)
    d0 = -nrm
    e1, e2 = helper_axis_basis(d0)
    d = cos_t[:, None] * d0 + sin_t[:, None] * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    reach = float(np.linalg.norm(mesh.extent)) + 0.01
    o = pts - reach * d
    hit = ray_cast(mesh, o, d)
    w = hit["t_out"] - hit["t_in"]
    cos1 = -np.einsum("ij,ij->i", hit["n_in"], d)
    cos2 = np.einsum("ij,ij->i", hit["n_out"], d)
    cone = np.cos(cfg.friction_angle)
    ok = hit["hit"] & (w > cfg.min_width) & (w <= max_width) & (cos1 >= cone) & (cos2 >= cone)
    idx = rng.permutation(np.flatnonzero(ok))
    R, t = scene.pose(k)
    c1 = (o[idx] + hit["t_in"][idx, None] * d[idx]) @ R.T + t
    c2 = (o[idx] + hit["t_out"][idx, None] * d[idx]) @ R.T + t
    score = (np.minimum(cos1[idx], cos2[idx]) - cone) / (1 - cone)
    return {"c1": c1, "c2": c2, "b": d[idx] @ R.T, "w": w[idx], "score": np.clip(score, 0, 1)}


def label_grasps(
    scene: SimScene,
    cfg: LabelConfig,
    rng: np.random.Generator,
    hand: SimHand | None = None,
    gripper: Gripper = FRANKA,
) -> tuple[Grasps, Grasps]:
    """Sample and collision-check grasps for ``gripper`` (or ``hand``'s, when given) on every object of a
    settled scene.

    Returns ``(accepted, rejected)``: accepted holds both contacts of every collision-free grasp (the
    second with the baseline flipped); rejected holds the first contact of every colliding one.
    """
    hand = hand or SimHand(scene.client, gripper=gripper)
    gripper = hand.gripper
    max_width = label_max_width(cfg, gripper)
    everything = set(scene.bodies) | set(scene.statics)
    acc, rej = [], []
    for k in range(len(scene.bodies)):
        pairs = antipodal_pairs(scene, k, cfg, rng, max_width)
        if len(pairs["w"]) == 0:
            continue
        side, down = (x.numpy() for x in approach_frame(torch.as_tensor(pairs["b"])))
        kept = 0
        for i, (c1, c2, b, w, s) in enumerate(
            zip(pairs["c1"], pairs["c2"], pairs["b"], pairs["w"], pairs["score"])
        ):
            if kept >= cfg.pairs_per_object:
                break
            pre = float(gripper.pregrasp_opening(w, cfg.pregrasp_clearance))
            free = False
            for th in (np.arange(cfg.num_approaches) + rng.random()) * np.pi / cfg.num_approaches:
                a = np.cos(th) * side[i] + np.sin(th) * down[i]
                R, t = hand_pose(c1, b, a, w, gripper.depth)
                if _hand_collides(hand, R, t, pre, everything, cfg):
                    rej.append((c1, b, a, w, s, k))
                else:
                    free = True
                    acc.append((c1, b, a, w, s, k))
                    acc.append((c2, -b, a, w, s, k))
            kept += free
    hand.set_pose(np.eye(3), np.array([0.0, 0.0, 10.0]), gripper.max_width)  # park it out of the way
    return Grasps.stack(acc, gripper.depth), Grasps.stack(rej, gripper.depth)


def _hand_collides(
    hand: SimHand, R: np.ndarray, t: np.ndarray, opening: float, others: set[int], cfg: LabelConfig
) -> bool:
    """Whether the open hand at (R, t), or on its way in along the approach (checked at the final pose first,
    then at 1 cm steps back to ``cfg.approach_clearance``, as the clearing benchmark executes it), comes
    within ``cfg.collision_margin`` of any body in ``others``."""
    steps = max(1, int(round(cfg.approach_clearance / 0.01)))
    for back in np.linspace(0.0, cfg.approach_clearance, steps + 1):
        hand.set_pose(R, t - back * R[:, 2], opening)
        if hand.collides(hand.overlapping(others, cfg.collision_margin), cfg.collision_margin):
            return True
    return False


def ground_truth_points(
    scene: SimScene, n: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Uniform surface samples of all objects at their poses: points ``(Q,3)`` m, outward normals
    ``(Q,3)``, object ids ``(Q,)``; per-object counts are proportional to surface area."""
    if not scene.bodies:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
    areas = np.array([scene.mesh(k).area() for k in range(len(scene.bodies))])
    counts = rng.multinomial(n, areas / areas.sum())
    P, N, ids = [], [], []
    for k, c in enumerate(counts):
        pts, nrm = sample_surface(scene.mesh(k), int(c), rng)
        R, t = scene.pose(k)
        P.append(pts @ R.T + t)
        N.append(nrm @ R.T)
        ids.append(np.full(len(pts), k, dtype=np.int64))
    return np.concatenate(P), np.concatenate(N), np.concatenate(ids)
