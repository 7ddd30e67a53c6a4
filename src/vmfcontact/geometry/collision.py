"""Swept Franka hand vs the observed point cloud: which model grasps would hit the scene on the way in.

The hand is three axis-aligned boxes in the Contact-GraspNet gripper frame of
:func:`vmfcontact.grasp.contact_grasp_to_pose` (x = baseline / closing direction, y = a x b,
z = approach; origin ``depth`` = 0.1034 m behind the contact line, fingers centred on x = 0; the
dimensions are a :class:`vmfcontact.gripper.Gripper`'s, the Franka hand's by default):
two fingers with inner faces at x = +-opening/2, and the palm. The hand comes in along its +z from
``clearance`` m back to the final pose, so every box's z range is extended by ``clearance`` towards -z
(the swept volume of a box moving along one of its axes is a longer box). A grasp collides when at least
``min_points`` cloud points lie inside any box (each grown by ``margin`` on every side).

Two implementations, one result: :func:`swept_hand_collisions_reference`, a plain loop over grasps, and
:func:`swept_hand_collisions`, vectorised over grasps with an octree broad phase. Both compute a point's
gripper coordinates with the same float64 element-wise expression, so they agree exactly, boundary cases
included. Units: metres throughout.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from vmfcontact.gripper import FRANKA, Gripper

__all__ = ["swept_hand_collisions", "swept_hand_collisions_reference"]


def _gripper_coords(d: Any, R: Any) -> Any:
    """Gripper-frame coordinates ``R^T d (3, N)`` of world offsets ``d = p - t (3, N)``, numpy or torch.

    R: the rotation's rows, ``R[i] = (R_i0, R_i1, R_i2)`` each ``(3, 1)`` or ``(3, N)``. Written out
    element-wise, so that the reference and the fast filter round alike (bit-identical coordinates).
    """
    return d[0:1] * R[0] + d[1:2] * R[1] + d[2:3] * R[2]


def _check_inputs(
    points: Any, poses: Any, openings: Any, clearance: float, margin: float, min_points: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated float64 copies ``(P, 3)``, ``(G, 4, 4)``, ``(G,)``; ValueError naming the problem.
    Only the poses' rotation and translation are read (the bottom row is ignored)."""

    def as_array(x: Any, name: str) -> np.ndarray:
        a = np.asarray(x.detach().cpu() if isinstance(x, Tensor) else x)
        if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
            raise ValueError(f"{name} must be numeric, got dtype {a.dtype}")
        a = a.astype(np.float64)
        if not np.isfinite(a).all():
            raise ValueError(f"{name} contains NaN or inf")
        return a

    pts, T, w = as_array(points, "points"), as_array(poses, "poses"), as_array(openings, "openings")
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (P, 3), got {pts.shape}")
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"poses must have shape (G, 4, 4), got {T.shape}")
    if w.shape != (len(T),):
        raise ValueError(f"openings must have shape (G,) = ({len(T)},), got {w.shape}")
    if (w < 0).any():
        raise ValueError(f"openings must be >= 0 m, got min {w.min()}")
    R = T[:, :3, :3]
    err = np.abs(np.einsum("gji,gjk->gik", R, R) - np.eye(3)).max(initial=0.0)
    if err > 1e-5 or (np.linalg.det(R) < 0).any():
        raise ValueError(f"poses must hold rotations (orthonormal, det +1); worst |R^T R - I| = {err:.2g}")
    for name, v in (("clearance", clearance), ("margin", margin)):
        if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be a finite number >= 0 (m), got {v!r}")
    if isinstance(min_points, bool) or not isinstance(min_points, (int, np.integer)) or min_points < 1:
        raise ValueError(f"min_points must be a positive integer, got {min_points!r}")
    return pts, T, w


def swept_hand_collisions_reference(
    points: Any,
    poses: Any,
    openings: Any,
    clearance: float = 0.05,
    margin: float = 0.0,
    min_points: int = 1,
    hand: Gripper = FRANKA,
) -> np.ndarray:
    """Reference swept-hand collision test, one grasp at a time (numpy float64).

    points ``(P, 3)`` m, world frame; poses ``(G, 4, 4)`` gripper to world (Contact-GraspNet frame);
    openings ``(G,)`` m (pre-grasp finger opening, clipped to ``hand.max_width``); clearance: m of
    approach swept before the final pose; margin: m added to every side of every box; min_points: the
    fewest points inside the hand that count as a collision. Returns ``(G,)`` bool, True = collides.
    """
    pts, T, w = _check_inputs(points, poses, openings, clearance, margin, min_points)
    lo, hi = hand.boxes(w, clearance, margin)
    out = np.zeros(len(T), dtype=bool)
    for g in range(len(T)):
        x, y, z = _gripper_coords((pts - T[g, :3, 3]).T, T[g, :3, :3, None])  # each (P,)
        inside = np.zeros(len(pts), dtype=bool)
        for (x0, y0, z0), (x1, y1, z1) in zip(lo[g], hi[g]):  # the three boxes
            inside |= (x0 <= x) & (x <= x1) & (y0 <= y) & (y <= y1) & (z0 <= z) & (z <= z1)
        out[g] = inside.sum() >= min_points
    return out


# ----------------------------------------------------------------------------------------- fast version
#
# The points are sorted into an octree of cubes (sides ``finest_cell * 2**j``); every occupied cube keeps
# the bounding box of its points. Going down from the coarsest cubes, each (grasp, cube) pair is
#   outside the hand -> dropped, with all its points;
#   inside a box     -> all its points count, untested;
#   straddling       -> its child cubes (below the finest level: its points) are looked at next.
# These tests bound a cube's points by their box's extent along each gripper axis and run in float32,
# padded for rounding; only the points of straddling finest cubes are tested exactly, in float64 with
# the reference's expressions, so the result is the reference's. Work is done on (rows, pairs) tables,
# a few large torch operations per level: on a CPU the cost of an operation call is what dominates.
#
# Symmetry: the hand's boxes are unchanged by x -> -x (the fingers swap) and y -> -y, and negation is
# exact in floating point, so "in one of the three boxes" is exactly "(|x|, |y|, z) in the +x finger or
# the palm": only those two boxes are tested.


def _octree_order(q: np.ndarray, finest: float, num_levels: int) -> tuple[np.ndarray, np.ndarray]:
    """Sort points ``q (3, P)`` for an octree of cubes of side ``finest * 2**j`` m, ``j < num_levels``.

    A point's key is the index of its coarsest cube followed by one octant digit (0..7) per finer level
    (the interleaved low bits of its finest cube's coordinates), so after sorting by key every cube of
    every level is a contiguous run of points, and a cube's key one level up is ``key >> 3``. Returns
    the sort order ``(P,)`` and the sorted keys.
    """
    k = ((q - q.min(1, keepdims=True)) / finest).astype(np.int64)  # finest cube coordinates, >= 0
    low = num_levels - 1  # bits below the coarsest level
    top = k >> low
    if float(np.prod(top.max(1) + 1.0)) * 8.0**low >= 2.0**62:
        raise ValueError(f"the cloud spans too many {finest} m cubes for int64 keys: raise finest_cell")
    spread = np.zeros(1 << low, dtype=np.int64)  # spread[v]: the bits of v three apart, 0bABC -> 0bA00B00C
    for j in range(low):
        spread |= ((np.arange(1 << low) >> j) & 1) << (3 * j)
    digits = spread[k & ((1 << low) - 1)]
    key = ((top[0] * (top[1].max() + 1) + top[1]) * (top[2].max() + 1) + top[2]) << (3 * low)
    key |= (digits[0] << 2) | (digits[1] << 1) | digits[2]
    order = np.argsort(key)
    return order, key[order]


def _run_starts(key: np.ndarray) -> np.ndarray:
    """Indices where a new value starts in a sorted array."""
    return np.flatnonzero(np.r_[True, key[1:] != key[:-1]])


@dataclass
class _Level:
    """The ``K`` occupied cubes of one octree level: ``box (6, K)``, the bounding boxes of their points
    (rows: centre x y z, half extent x y z), point ``count (K,)``, and each cube's first child and number
    of children in the next finer level (below the finest level: its points, sorted)."""

    box: Tensor
    count: Tensor
    child_first: Tensor
    child_count: Tensor


def _build_levels(
    pts: np.ndarray, finest: float, num_levels: int, pad: float, dtype: torch.dtype, device: torch.device
) -> tuple[Tensor, list[_Level]]:
    """The octree of a cloud ``(P, 3)``: its points sorted, ``(3, P)`` float64, and the levels, coarsest
    first, each made from the one below it (the finest from the sorted points). The boxes' half extents
    are grown by a relative 1e-4 and by ``pad`` m, so that rounding in ``dtype`` cannot lose a point."""
    q = np.ascontiguousarray(pts.T)
    order, key = _octree_order(q, finest, num_levels)
    q = q[:, order]
    lo, hi, count = q, q, np.ones(len(key), dtype=np.int64)  # the points, as boxes of one point each
    levels = []
    for _ in range(num_levels):
        first = _run_starts(key)  # each cube's run of children (the boxes one level down)
        lo, hi = np.minimum.reduceat(lo, first, axis=1), np.maximum.reduceat(hi, first, axis=1)
        child_count = np.diff(np.r_[first, len(key)])
        count = child_count if len(levels) == 0 else np.add.reduceat(count, first)
        half = (hi - lo) / 2 * (1 + 1e-4) + pad
        box = torch.as_tensor(np.concatenate([(lo + hi) / 2, half]), dtype=dtype, device=device)
        levels.append(_Level(box, *torch.as_tensor(np.stack([count, first, child_count]), device=device)))
        key = key[first] >> 3
    return torch.as_tensor(q, device=device), levels[::-1]


def _nonzero(mask: Tensor) -> Tensor:
    """Indices ``(N,)`` of the True entries. On CPU through numpy, which is ~6x faster than torch there."""
    if mask.device.type == "cpu":
        return torch.from_numpy(np.flatnonzero(mask.numpy()))
    return mask.nonzero().squeeze(1)


def _runs(first: Tensor, count: Tensor) -> tuple[Tensor, Tensor]:
    """Unroll the runs ``[first[i], first[i] + count[i])`` (every count >= 1): for each element of their
    concatenation, its run ``i`` and its value, two tensors ``(count.sum(),)``."""
    end = torch.cumsum(count, 0)
    total = int(end[-1]) if len(end) else 0
    run = torch.zeros(total, dtype=torch.long, device=count.device)
    run[end[:-1]] = 1
    run = torch.cumsum(run, 0)
    return run, torch.arange(total, device=count.device) + (first - (end - count)).index_select(0, run)


def _classify(local: Tensor, extent: Tensor, finger: Tensor, palm: Tensor) -> tuple[Tensor, Tensor]:
    """``(inside, touches)`` ``(N,)``: whether boxes centred at gripper-frame ``local (3, N)`` with half
    extents ``extent (3, N)`` lie inside the hand, and whether they may meet it.

    finger ``(6, N)`` and palm ``(6, 1)``: each box's centre and half extent on ``(|x|, |y|, z)``.
    """
    folded = local.abs()
    folded[2] = local[2]
    gap_f = (folded - finger[:3]).abs() - finger[3:]  # > 0: outside the finger along that axis
    gap_p = (folded - palm[:3]).abs() - palm[3:]
    inside = torch.minimum((gap_f + extent).amax(0), (gap_p + extent).amax(0)) <= 0
    touches = torch.minimum((gap_f - extent).amax(0), (gap_p - extent).amax(0)) <= 0
    return inside, touches


def _in_hand_exact(local: Tensor, finger_x: Tensor, lo: np.ndarray, hi: np.ndarray) -> Tensor:
    """Whether gripper-frame points ``local (3, N)`` lie in the hand: the reference's comparisons on
    ``(|x|, |y|, z)`` with the +x finger (x range ``finger_x (2, N)``) and the palm (``lo, hi``:
    :meth:`vmfcontact.gripper.Gripper.boxes` of one grasp, ``(3, 3)``)."""
    ax, ay, z = local[0].abs(), local[1].abs(), local[2]
    in_finger = (finger_x[0] <= ax) & (ax <= finger_x[1]) & (ay <= hi[0, 1])
    in_finger &= (lo[0, 2] <= z) & (z <= hi[0, 2])
    in_palm = (ax <= hi[2, 0]) & (ay <= hi[2, 1]) & (lo[2, 2] <= z) & (z <= hi[2, 2])
    return in_finger | in_palm


def swept_hand_collisions(
    points: Any,
    poses: Any,
    openings: Any,
    clearance: float = 0.05,
    margin: float = 0.0,
    min_points: int = 1,
    hand: Gripper = FRANKA,
    *,
    finest_cell: float = 0.005,
    num_levels: int = 5,
    chunk: int | None = None,
    dtype: torch.dtype = torch.float32,
    device: str | torch.device = "cpu",
) -> np.ndarray:
    """Swept-hand collision test, vectorised (torch); same arguments and result as
    :func:`swept_hand_collisions_reference`: ``(G,)`` bool numpy, True = collides.

    An octree broad phase (cubes of ``finest_cell * 2**j`` m, ``j < num_levels``, tested in ``dtype``,
    float32 or float64) settles whole cubes of points as outside or inside the hand; the rest get the
    reference's exact float64 test (see the comment above). Grasps that already have ``min_points``
    stop early. ``chunk``: grasps at a time (memory; default: as many as make 2^18 pairs with the coarsest
    cubes, some 100 MB at most); ``device``: CPU or GPU.
    """
    pts, T, w = _check_inputs(points, poses, openings, clearance, margin, min_points)
    if dtype not in (torch.float32, torch.float64):
        raise ValueError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
    if not (isinstance(finest_cell, (int, float)) and np.isfinite(finest_cell) and finest_cell > 0):
        raise ValueError(f"finest_cell must be a positive number of metres, got {finest_cell!r}")
    if int(num_levels) < 1 or (chunk is not None and int(chunk) < 1):
        raise ValueError(f"num_levels and chunk must be positive, got {num_levels!r} and {chunk!r}")
    num_grasps = len(T)
    if num_grasps == 0 or len(pts) == 0:
        return np.zeros(num_grasps, dtype=bool)
    dev = torch.device(device)
    lo, hi = hand.boxes(w, clearance, margin)  # (G, 3, 3); box 0: the +x finger, box 2: the palm
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    # Per-grasp tables, one row per quantity: the broad phase's (rotation row-major, translation, finger
    # box centre and half extent) and the exact test's (rotation, translation, finger x range).
    rot, trans = T[:, :3, :3].reshape(-1, 9), T[:, :3, 3]
    broad = np.ascontiguousarray(np.concatenate([rot, trans, centre[:, 0], half[:, 0]], 1).T)  # (18, G)
    exact = np.ascontiguousarray(np.concatenate([rot, trans, lo[:, 0, :1], hi[:, 0, :1]], 1).T)  # (14, G)
    broad, exact = torch.as_tensor(broad, dtype=dtype, device=dev), torch.as_tensor(exact, device=dev)
    palm = torch.as_tensor(np.r_[centre[0, 2], half[0, 2]][:, None], dtype=dtype, device=dev)  # (6, 1)
    # Broad-phase padding of the cubes' boxes: many ulps of the largest coordinate (the rounding of the
    # gripper coordinates and of the boxes in dtype), twice over since a box's extent along a gripper axis
    # is sum_i |R_ij| half_i and a unit column has sum_i |R_ij| >= 1 - 1e-5.
    pad = 128 * torch.finfo(dtype).eps * (max(np.abs(pts).max(), np.abs(trans).max()) + 1.0)
    sorted_pts, levels = _build_levels(pts, float(finest_cell), int(num_levels), pad, dtype, dev)
    found = torch.zeros(num_grasps, dtype=torch.long, device=dev)  # points known to be in the hand

    k0 = len(levels[0].count)
    step = int(chunk) if chunk is not None else max(1, (1 << 18) // k0)
    for s in range(0, num_grasps, step):  # start: every (grasp, coarsest cube) pair of this chunk
        g = torch.arange(s, min(s + step, num_grasps), device=dev).repeat_interleave(k0)
        cell = torch.arange(k0, device=dev).repeat(len(g) // k0)
        for level in levels:
            grasp, box = broad.index_select(1, g), level.box.index_select(1, cell)  # (18, M), (6, M)
            R = grasp[:9].view(3, 3, -1)
            local = _gripper_coords(box[:3] - grasp[9:12], R)
            extent = _gripper_coords(box[3:], R.abs())  # the cube's box: its half extent along gripper axes
            inside, touches = _classify(local, extent, grasp[12:], palm)
            i = _nonzero(inside)
            found.index_add_(0, g.index_select(0, i), level.count.index_select(0, cell.index_select(0, i)))
            undecided = found.index_select(0, g) < min_points  # decided grasps stop here
            go_on = _nonzero(touches & ~inside & undecided)
            g, cell = g.index_select(0, go_on), cell.index_select(0, go_on)
            first, count = level.child_first.index_select(0, cell), level.child_count.index_select(0, cell)
            run, cell = _runs(first, count)
            g = g.index_select(0, run)  # the children's grasps
        # the points of the straddling finest cubes: the exact test, as in the reference
        grasp = exact.index_select(1, g)
        local = _gripper_coords(sorted_pts.index_select(1, cell) - grasp[9:12], grasp[:9].view(3, 3, -1))
        found.index_add_(0, g, _in_hand_exact(local, grasp[12:14], lo[0], hi[0]).long())
    return (found >= min_points).cpu().numpy()
