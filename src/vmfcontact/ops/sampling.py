"""Farthest point sampling (FPS): the classic greedy max-min rule, deterministic from a start index.

Three implementations return the same indices:

* :func:`farthest_point_sample_reference` -- a plain loop per cloud, obviously correct (the reference);
* the plain-PyTorch fast path -- one loop over the ``m`` picks, vectorised over the batch, coordinates kept
  as separate contiguous rows (CPU and GPU alike);
* ``fpsample.fps_sampling`` (exact FPS in C++, not its approximate bucket modes) -- used on CPU tensors
  when the ``fpsample`` package is installed, because it is faster there;
* on CUDA, the plain-PyTorch loop captured once per input shape as a CUDA graph and replayed: one launch per
  call instead of ~15 per pick (~30,000 at 2000 picks), the forward's launch overhead at paper scale.
  ``VMFCONTACT_FPS_CUDA_GRAPH=0`` turns it off; a capture that fails warns once and falls back to the loop.

Ties (equal distances, e.g. duplicate points) go to the lowest index in all three: ``torch.argmax`` returns
the first maximum, and ``fpsample`` (which keeps the last maximum) is given the cloud in reverse order.
Distances are squared Euclidean, computed as ``dx*dx + dy*dy + dz*dz`` in the input dtype.
"""

from __future__ import annotations

import os
import warnings
from collections import OrderedDict
from typing import Literal

import numpy as np
import torch
from torch import Tensor

from vmfcontact.ops._checks import check_points, check_positive_int

try:  # optional fast CPU path
    import fpsample as _fpsample
except ImportError:  # pragma: no cover - exercised only without the package
    _fpsample = None

Backend = Literal["auto", "torch", "fpsample", "cuda_graph"]

__all__ = [
    "farthest_point_sample",
    "farthest_point_sample_reference",
    "fpsample_available",
]


def fpsample_available() -> bool:
    """Whether the optional ``fpsample`` package is importable."""
    return _fpsample is not None


def _check_fps_args(xyz: Tensor, m: int, start: int) -> tuple[int, int]:
    check_points(xyz, "xyz")
    m = check_positive_int(m, "m")
    n = xyz.shape[1]
    if m > n:
        raise ValueError(f"m ({m}) must not exceed the number of points N ({n}) in xyz")
    if isinstance(start, bool) or not isinstance(start, int) or not 0 <= start < n:
        raise ValueError(f"start must be an integer in [0, {n}), got {start!r}")
    return m, n


def farthest_point_sample_reference(xyz: Tensor, m: int, start: int = 0) -> Tensor:
    """Reference FPS: ``xyz (B, N, 3)`` -> indices ``(B, m)`` int64, one Python loop per cloud.

    The first pick is ``start``; each next pick is the point whose distance to the picked set is largest
    (lowest index on ties). Slow; for tests and as documentation of the rule.
    """
    m, n = _check_fps_args(xyz, m, start)
    out = torch.empty(xyz.shape[0], m, dtype=torch.long, device=xyz.device)
    for b in range(xyz.shape[0]):
        p = xyz[b]
        min_d = torch.full((n,), float("inf"), dtype=xyz.dtype, device=xyz.device)
        cur = start
        for i in range(m):
            out[b, i] = cur
            c = p[cur]
            d = (p[:, 0] - c[0]) * (p[:, 0] - c[0]) + (p[:, 1] - c[1]) * (p[:, 1] - c[1])
            d = d + (p[:, 2] - c[2]) * (p[:, 2] - c[2])
            min_d = torch.minimum(min_d, d)
            cur = int(torch.argmax(min_d))
    return out


def _fps_torch(xyz: Tensor, m: int, start: int) -> Tensor:
    """Batch-vectorised plain-PyTorch FPS (the fallback, and the path for GPU tensors)."""
    bsz, n, _ = xyz.shape
    cols = xyz.detach().permute(2, 0, 1).contiguous()  # (3, B, N): contiguous x, y, z rows
    x, y, z = cols[0], cols[1], cols[2]
    min_d = torch.full((bsz, n), float("inf"), dtype=xyz.dtype, device=xyz.device)
    out = torch.empty(bsz, m, dtype=torch.long, device=xyz.device)
    cur = torch.full((bsz, 1), start, dtype=torch.long, device=xyz.device)
    for i in range(m):
        out[:, i : i + 1] = cur
        cx, cy, cz = x.gather(1, cur), y.gather(1, cur), z.gather(1, cur)
        dx, dy, dz = x - cx, y - cy, z - cz
        d = dx * dx + dy * dy
        d = d + dz * dz
        torch.minimum(min_d, d, out=min_d)
        cur = min_d.argmax(dim=1, keepdim=True)
    return out


#: captured FPS graphs by (shape, dtype, device, m, start): (graph, static input, static output); LRU
_GRAPHS: OrderedDict[tuple, tuple] = OrderedDict()
_MAX_GRAPHS = 16
_graphs_failed = False


def _fps_cuda_graph(xyz: Tensor, m: int, start: int) -> Tensor:
    """:func:`_fps_torch` on a CUDA tensor through a CUDA graph captured on the first call of each shape."""
    key = (tuple(xyz.shape), xyz.dtype, xyz.device, m, start)
    entry = _GRAPHS.get(key)
    if entry is None:
        static = xyz.detach().clone()
        side = torch.cuda.Stream(xyz.device)
        side.wait_stream(torch.cuda.current_stream(xyz.device))
        with torch.cuda.stream(side):  # warm-up off the capture, as torch.cuda.graph requires
            _fps_torch(static, m, start)
        torch.cuda.current_stream(xyz.device).wait_stream(side)
        graph = torch.cuda.CUDAGraph()
        # thread_local: CUDA calls of other threads (a data loader pinning memory) do not void the capture
        with torch.cuda.graph(graph, capture_error_mode="thread_local"):
            out = _fps_torch(static, m, start)
        entry = _GRAPHS[key] = (graph, static, out)
        while len(_GRAPHS) > _MAX_GRAPHS:
            _GRAPHS.popitem(last=False)
    else:
        _GRAPHS.move_to_end(key)
    graph, static, out = entry
    static.copy_(xyz.detach())
    graph.replay()
    return out.clone()


def _fps_cuda(xyz: Tensor, m: int, start: int) -> Tensor:
    """CUDA FPS: the graph-captured loop, or the plain loop when graphs are off or a capture failed."""
    global _graphs_failed
    if (
        _graphs_failed
        or os.environ.get("VMFCONTACT_FPS_CUDA_GRAPH", "1") == "0"
        or torch.cuda.is_current_stream_capturing()
    ):
        return _fps_torch(xyz, m, start)
    try:
        return _fps_cuda_graph(xyz, m, start)
    except RuntimeError as e:  # e.g. a driver without graph support
        _graphs_failed = True
        warnings.warn(
            f"FPS CUDA graph capture failed ({str(e).splitlines()[0]}); using the plain loop", stacklevel=3
        )
        return _fps_torch(xyz, m, start)


def _fps_fpsample(xyz: Tensor, m: int, start: int) -> Tensor:
    """FPS through ``fpsample.fps_sampling`` (exact), one cloud at a time, ties to the lowest index."""
    pts = xyz.detach().cpu().numpy()
    n = pts.shape[1]
    out = np.empty((pts.shape[0], m), dtype=np.int64)
    for b in range(pts.shape[0]):
        rev = np.ascontiguousarray(pts[b, ::-1])  # fpsample keeps the last max: reverse -> lowest index
        idx = _fpsample.fps_sampling(rev, m, start_idx=n - 1 - start)
        out[b] = (n - 1) - idx.astype(np.int64)
    return torch.from_numpy(out).to(xyz.device)


def farthest_point_sample(xyz: Tensor, m: int, start: int = 0, backend: Backend = "auto") -> Tensor:
    """Farthest point sampling: ``xyz (B, N, 3)`` (metres) -> indices ``(B, m)`` int64.

    Deterministic from ``start`` (the first pick, same for every cloud); greedy max-min rule, ties to the
    lowest index. ``backend``: ``"auto"`` uses ``fpsample`` (exact mode, faster on CPU) for CPU tensors when
    it is installed, the CUDA-graph loop for CUDA tensors, and plain PyTorch otherwise; ``"torch"`` /
    ``"fpsample"`` / ``"cuda_graph"`` force one.
    All paths return the same indices as :func:`farthest_point_sample_reference`. Not differentiable
    (indices only). Raises ``ValueError`` for bad shapes, NaN/inf, ``m > N`` or a bad ``start``.
    """
    m, _ = _check_fps_args(xyz, m, start)
    if backend not in ("auto", "torch", "fpsample", "cuda_graph"):
        raise ValueError(f"backend must be 'auto', 'torch', 'fpsample' or 'cuda_graph', got {backend!r}")
    if backend == "cuda_graph" and xyz.device.type != "cuda":
        raise ValueError(f"backend='cuda_graph' needs a CUDA tensor, got one on {xyz.device}")
    if xyz.device.type == "cuda" and backend in ("auto", "cuda_graph"):
        return _fps_cuda(xyz, m, start)
    use_lib = backend == "fpsample" or (
        backend == "auto" and _fpsample is not None and xyz.device.type == "cpu"
    )
    if use_lib:
        if _fpsample is None:
            raise ValueError("backend='fpsample' needs the fpsample package (pip install fpsample)")
        if xyz.dtype not in (torch.float32, torch.float64):
            return _fps_fpsample(xyz.float(), m, start)
        return _fps_fpsample(xyz, m, start)
    return _fps_torch(xyz, m, start)
