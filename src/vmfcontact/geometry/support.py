"""The support plane (the table) of a cloud: a RANSAC fit, heights above it, and a depth-scale correction.

Single-view depth is often off by one scale factor per image (GIGA's "dex" noise multiplies the whole depth
image by a Gamma(1000, 0.001) draw, ~3% std: at 0.6 m a median 14 mm and up to ~35 mm). Scaling depth by s
moves every point along its camera ray, ``x_obs = eye + s (x - eye)``, and maps planes to planes with the
same normal, so where the table's true height is known (a calibrated table, or the simulator's z = 0) the
fitted plane gives s directly: ``s = (n.eye - d_obs) / (n.eye - d_true)``. The same fit, without the known
height, serves real clouds for cropping table points (:func:`height_above`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Plane", "fit_support_plane", "height_above", "correct_depth_scale"]


@dataclass(frozen=True)
class Plane:
    """A plane ``normal . x = offset``: unit ``normal (3,)`` (pointing up, away from the support), offset m;
    ``inliers`` the number of points within the RANSAC threshold."""

    normal: np.ndarray
    offset: float
    inliers: int = 0


def fit_support_plane(
    points: np.ndarray,
    up: np.ndarray | None = None,
    threshold: float = 0.004,
    max_points: int = 20000,
    iterations: int = 256,
    seed: int = 0,
    max_tilt_deg: float = 30.0,
) -> Plane | None:
    """The dominant plane of a cloud ``(P, 3)`` m (RANSAC, then a least-squares refit on its inliers) as the
    support plane, or None.

    up: ``(3,)`` the direction the normal is oriented towards (default world +z); hypotheses tilted more than
    ``max_tilt_deg`` from it are not considered (None: no table in view). threshold: inlier distance, m. At
    most ``max_points`` random points are used. Deterministic for a given cloud and seed (open3d's
    ``segment_plane`` is not, even with its seed set: it runs its hypotheses in parallel), which keeps
    ``GraspPredictor.predict`` reproducible.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must be (P, 3), got {pts.shape}")
    pts = pts[np.isfinite(pts).all(1)]
    if len(pts) < 3:
        return None
    rng = np.random.default_rng(seed)
    if len(pts) > max_points:
        pts = pts[rng.choice(len(pts), max_points, replace=False)]
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    tri = pts[rng.integers(0, len(pts), (iterations, 3))]  # (I, 3 points, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(n, axis=1)
    ok = length > 1e-12
    n = n[ok] / length[ok, None]
    n *= np.where(n @ up < 0, -1.0, 1.0)[:, None]
    level = n @ up >= np.cos(np.radians(max_tilt_deg))
    if not level.any():
        return None
    n, d = n[level], np.einsum("ij,ij->i", n[level], tri[ok][level, 0])
    counts = np.stack([(np.abs(pts @ ni - di) <= threshold).sum() for ni, di in zip(n, d)])
    best = int(np.argmax(counts))
    inliers = pts[np.abs(pts @ n[best] - d[best]) <= threshold]
    centre = inliers.mean(0)
    normal = np.linalg.svd(inliers - centre, full_matrices=False)[2][-1]  # least-squares plane
    normal *= 1.0 if normal @ up >= 0 else -1.0
    if normal @ up < np.cos(np.radians(max_tilt_deg)):
        return None
    return Plane(normal, float(normal @ centre), len(inliers))


def height_above(points: np.ndarray, plane: Plane) -> np.ndarray:
    """Signed height ``(P,)`` m of each point ``(P, 3)`` above the plane (negative below)."""
    return np.asarray(points, dtype=np.float64) @ plane.normal - plane.offset


def correct_depth_scale(
    points: np.ndarray, eye: np.ndarray, observed: Plane, true_offset: float = 0.0, max_error: float = 0.15
) -> tuple[np.ndarray, float]:
    """Undo a global depth scale: ``(corrected points (P, 3), s)`` with the observed plane moved to its true
    height (``normal . x = true_offset``, same normal). eye: ``(3,)`` the camera centre, same frame.

    s is the estimated scale (1: none); a scale further than ``max_error`` from 1 is treated as a failed fit
    and nothing is corrected (s = 1 returned).
    """
    pts = np.asarray(points, dtype=np.float64)
    eye = np.asarray(eye, dtype=np.float64)
    h_true = float(observed.normal @ eye - true_offset)
    h_obs = float(observed.normal @ eye - observed.offset)
    if h_true <= 0 or h_obs <= 0:
        raise ValueError("the camera must be above the support plane to correct the depth scale")
    s = h_obs / h_true
    if abs(s - 1) > max_error:
        return pts.copy(), 1.0
    return eye + (pts - eye) / s, s
