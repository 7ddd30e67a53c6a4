"""Surface normals of a point cloud (open3d), oriented towards the viewpoint that saw the points."""

from __future__ import annotations

import numpy as np

__all__ = ["estimate_normals"]


def estimate_normals(points: np.ndarray, eye: np.ndarray, knn: int = 30) -> np.ndarray:
    """Unit normals ``(N, 3)`` of a cloud ``(N, 3)`` (metres) by local PCA over ``knn`` neighbours (open3d),
    flipped to point towards the viewpoint ``eye (3,)`` (the camera centre, same frame as the points)."""
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn))
    n = np.asarray(pc.normals).copy()
    flip = np.einsum("ij,ij->i", n, np.asarray(eye, dtype=np.float64)[None] - points) < 0
    n[flip] *= -1
    return n
