"""Surface normals of a point cloud, oriented towards the viewpoint that saw the points.

:func:`estimate_normals` fits a plane to each point's ``knn`` nearest neighbours (local PCA): for every
point with open3d, or for the points ``at`` given indices only (scipy ``cKDTree`` and a batched 3x3
eigen-decomposition, the same estimate within float rounding; the model needs normals at its contact
candidates only).
"""

from __future__ import annotations

import numpy as np

__all__ = ["estimate_normals"]


def _orient(n: np.ndarray, points: np.ndarray, eye: np.ndarray) -> np.ndarray:
    flip = np.einsum("ij,ij->i", n, np.asarray(eye, dtype=np.float64)[None] - points) < 0
    n[flip] *= -1
    return n


def _pca_normals(points: np.ndarray, at: np.ndarray, knn: int) -> np.ndarray:
    """Unit normals ``(len(at), 3)``: the least-variance direction of each point's ``knn`` neighbours
    (itself included) in ``points (N, 3)``."""
    from scipy.spatial import cKDTree

    _, nb = cKDTree(points).query(points[at], knn)
    nb = np.asarray(nb).reshape(len(at), knn)
    p = points[nb]  # (M, k, 3)
    p = p - p.mean(1, keepdims=True)
    cov = np.einsum("mki,mkj->mij", p, p) / knn
    _, vec = np.linalg.eigh(cov)  # eigenvalues ascending
    n = vec[:, :, 0]
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def estimate_normals(
    points: np.ndarray, eye: np.ndarray, knn: int = 30, at: np.ndarray | None = None
) -> np.ndarray:
    """Unit normals of a cloud ``(N, 3)`` (metres) by local PCA over ``knn`` neighbours, flipped to point
    towards the viewpoint ``eye (3,)`` (the camera centre, same frame as the points).

    Returns ``(N, 3)`` (open3d), or ``(len(at), 3)`` for the points of index ``at`` only (the
    neighbourhoods are still searched in the whole cloud).
    """
    points = np.asarray(points, dtype=np.float64)
    if at is not None:
        at = np.asarray(at, dtype=np.int64).reshape(-1)
        return _orient(_pca_normals(points, at, min(int(knn), len(points))), points[at], eye)
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn))
    return _orient(np.asarray(pc.normals).copy(), points, eye)
