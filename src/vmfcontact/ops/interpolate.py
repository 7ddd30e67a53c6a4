"""Feature propagation by inverse-distance interpolation from the k = 3 nearest source points (PointNet++)."""

from __future__ import annotations

from torch import Tensor

from vmfcontact.ops._checks import check_points, check_positive_int, check_same_batch
from vmfcontact.ops.grouping import gather_points, knn, knn_reference

__all__ = ["three_nn_interpolate", "three_nn_interpolate_reference"]

_EPS = 1e-8


def _check(xyz: Tensor, source_xyz: Tensor, source_features: Tensor, k: int) -> int:
    check_points(xyz, "xyz")
    check_points(source_xyz, "source_xyz")
    check_points(source_features, "source_features", dim=None)
    check_same_batch(xyz, source_xyz, "xyz", "source_xyz")
    if source_features.shape[:2] != source_xyz.shape[:2]:
        raise ValueError(
            f"source_features {tuple(source_features.shape)} must match source_xyz {tuple(source_xyz.shape)} "
            "in (B, M)"
        )
    k = check_positive_int(k, "k")
    if k > source_xyz.shape[1]:
        raise ValueError(f"k ({k}) must not exceed the number of source points ({source_xyz.shape[1]})")
    return k


def _weights(sq_dist: Tensor) -> Tensor:
    w = 1.0 / (sq_dist.clamp_min(0).sqrt() + _EPS)
    return w / w.sum(dim=-1, keepdim=True)


def three_nn_interpolate(
    xyz: Tensor,
    source_xyz: Tensor,
    source_features: Tensor,
    k: int = 3,
    chunk_elems: int | None = None,
) -> Tensor:
    """Interpolate ``source_features (B, M, C)`` at ``source_xyz (B, M, 3)`` onto ``xyz (B, N, 3)``.

    Returns ``(B, N, C)``.

    Weights are ``1 / (d + 1e-8)`` over the ``k`` nearest source points (Euclidean ``d``, metres),
    normalised to sum to one. Differentiable in ``source_features`` (positions only pick neighbours).
    """
    k = _check(xyz, source_xyz, source_features, k)
    sq, idx = knn(source_xyz, xyz, k, chunk_elems=chunk_elems)
    w = _weights(sq).to(source_features.dtype)
    return (gather_points(source_features, idx) * w.unsqueeze(-1)).sum(dim=2)


def three_nn_interpolate_reference(
    xyz: Tensor, source_xyz: Tensor, source_features: Tensor, k: int = 3
) -> Tensor:
    """Reference version of :func:`three_nn_interpolate` (loop-based neighbour search, explicit sums)."""
    k = _check(xyz, source_xyz, source_features, k)
    sq, idx = knn_reference(source_xyz, xyz, k)
    w = _weights(sq).to(source_features.dtype)
    bsz, n = xyz.shape[:2]
    out = source_features.new_zeros(bsz, n, source_features.shape[-1])
    for b in range(bsz):
        for j in range(k):
            out[b] = out[b] + w[b, :, j : j + 1] * source_features[b, idx[b, :, j]]
    return out
