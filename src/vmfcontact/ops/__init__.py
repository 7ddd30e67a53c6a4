"""Point operations in plain PyTorch (CPU and GPU), each with a reference and a fast implementation.

* :func:`farthest_point_sample` -- FPS indices; uses ``fpsample`` (exact) on CPU when installed.
* :func:`ball_query`, :func:`knn` -- neighbour indices (PointNet++ ball-query semantics), chunked
  (~16 MB of temporaries by default); on CPU the ball query only compares centres with the points in
  their x-window (same result, several times faster).
* :func:`gather_points`, :func:`group_points` -- differentiable gathers.
* :func:`three_nn_interpolate` -- inverse-distance feature propagation.

The ``*_reference`` functions are slow, loop-based and obviously correct; tests check that the fast ones
return the same indices.
"""

from vmfcontact.ops.grouping import (
    DEFAULT_CHUNK_ELEMS,
    ball_query,
    ball_query_reference,
    gather_points,
    group_points,
    knn,
    knn_reference,
    square_distance,
)
from vmfcontact.ops.interpolate import three_nn_interpolate, three_nn_interpolate_reference
from vmfcontact.ops.sampling import farthest_point_sample, farthest_point_sample_reference, fpsample_available

__all__ = [
    "DEFAULT_CHUNK_ELEMS",
    "ball_query",
    "ball_query_reference",
    "farthest_point_sample",
    "farthest_point_sample_reference",
    "fpsample_available",
    "gather_points",
    "group_points",
    "knn",
    "knn_reference",
    "square_distance",
    "three_nn_interpolate",
    "three_nn_interpolate_reference",
]
