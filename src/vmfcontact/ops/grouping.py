"""Neighbour queries and grouping: ball query (PointNet++ semantics), k nearest neighbours, gathers.

Each query has a plain reference implementation (a loop over centres, obviously correct) and a fast one
(vectorised over a chunk of centres, at most ``chunk_elems`` = 2^20 distances at a time by default, i.e.
~16 MB of temporaries for 20000 points x 2000 centres; 2^24 on CUDA). The fast ball query on CPU also
sorts points and centres by x and compares each chunk of centres only with the points in its x-window.
Squared distances are computed as ``dx*dx + dy*dy + dz*dz`` in the input dtype in every implementation, so
reference and fast agree exactly, boundary cases included. Units: those of the coordinates (metres in this
project).
No compiled ops: CPU and GPU alike.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import Tensor

from vmfcontact.ops._checks import check_points, check_positive_int, check_same_batch, chunk_size

__all__ = [
    "DEFAULT_CHUNK_ELEMS",
    "DEFAULT_CHUNK_ELEMS_CUDA",
    "gather_points",
    "group_points",
    "square_distance",
    "ball_query",
    "ball_query_reference",
    "knn",
    "knn_reference",
]

#: Distances held at once by the fast queries (``B * chunk * N``); ~15 bytes each with temporaries,
#: so ~16 MB a chunk (small chunks also stay in cache, which is faster on CPU).
DEFAULT_CHUNK_ELEMS = 1 << 20

#: The same on CUDA (~250 MB of temporaries): 2^20 would mean chunks of 6 centres at B = 8, N = 20000, i.e.
#: ~330 chunks of ~10 kernel launches each per query; 2^24 gives ~20.
DEFAULT_CHUNK_ELEMS_CUDA = 1 << 24


def _chunk_budget(chunk_elems: int | None, device: torch.device) -> int:
    """``chunk_elems``, or the device's default (None)."""
    if chunk_elems is not None:
        return chunk_elems
    return DEFAULT_CHUNK_ELEMS_CUDA if device.type == "cuda" else DEFAULT_CHUNK_ELEMS


#: ``N * M`` up to which the CPU ball query computes all distances at once (no per-block overhead).
_SMALL_QUERY = 1 << 17

#: Points in the first block of the scanning ball query (the blocks double after it).
DEFAULT_FIRST_BLOCK = 256


def square_distance(a: Tensor, b: Tensor) -> Tensor:
    """Squared Euclidean distances ``a (B, M, 3)``, ``b (B, N, 3)`` -> ``(B, M, N)`` (difference form)."""
    dx = a[..., 0:1] - b[..., 0].unsqueeze(1)
    dy = a[..., 1:2] - b[..., 1].unsqueeze(1)
    dz = a[..., 2:3] - b[..., 2].unsqueeze(1)
    d = dx * dx + dy * dy
    return d + dz * dz


def _square_distance_inplace(a: Tensor, b: Tensor) -> Tensor:
    """:func:`square_distance` with in-place temporaries (no autograd); bit-identical results."""
    d = a[..., 0:1] - b[..., 0].unsqueeze(1)
    d.mul_(d)
    t = a[..., 1:2] - b[..., 1].unsqueeze(1)
    t.mul_(t)
    d.add_(t)
    torch.sub(a[..., 2:3], b[..., 2].unsqueeze(1), out=t)
    t.mul_(t)
    return d.add_(t)


def gather_points(x: Tensor, index: Tensor) -> Tensor:
    """Gather rows: ``x (B, N, C)``, ``index (B, *S)`` int -> ``(B, *S, C)``; differentiable in ``x``."""
    if not isinstance(x, Tensor) or x.dim() != 3:
        raise ValueError(f"x must have shape (B, N, C), got {tuple(getattr(x, 'shape', ()))}")
    if not isinstance(index, Tensor) or index.dim() < 1 or index.shape[0] != x.shape[0]:
        raise ValueError("index must have shape (B, ...) with the batch size of x")
    if index.dtype not in (torch.int64, torch.int32):
        raise ValueError(f"index must be an integer tensor, got {index.dtype}")
    bsz, n, c = x.shape
    flat = index.reshape(bsz, -1).long()
    offset = torch.arange(bsz, device=x.device).unsqueeze(1) * n
    out = x.reshape(bsz * n, c).index_select(0, (flat + offset).reshape(-1))
    return out.reshape(*index.shape, c)


def group_points(features: Tensor, index: Tensor) -> Tensor:
    """Group neighbour features: ``features (B, N, C)``, ``index (B, M, k)`` -> ``(B, M, k, C)``."""
    if index.dim() != 3:
        raise ValueError(f"index must have shape (B, M, k), got {tuple(index.shape)}")
    return gather_points(features, index)


def _check_query(xyz: Tensor, centers: Tensor, k: int) -> int:
    check_points(xyz, "xyz")
    check_points(centers, "centers")
    check_same_batch(xyz, centers, "xyz", "centers")
    if xyz.shape[1] == 0:
        raise ValueError("xyz must contain at least one point")
    return check_positive_int(k, "k")


def _check_radius(radius: float) -> float:
    r = float(radius)
    if not r > 0 or r != r or r == float("inf"):
        raise ValueError(f"radius must be a positive finite number, got {radius!r}")
    return r


def _point_sq_dist(p: Tensor, c: Tensor) -> Tensor:
    """Squared distances ``(N,)`` from points p ``(N, 3)`` to one centre c ``(3,)``, summed in the same order
    as :func:`square_distance` so that references and fast versions agree bit for bit."""
    dx, dy, dz = p[:, 0] - c[0], p[:, 1] - c[1], p[:, 2] - c[2]
    return (dx * dx + dy * dy) + dz * dz


def ball_query_reference(xyz: Tensor, centers: Tensor, radius: float, k: int) -> Tensor:
    """Reference ball query (a loop over centres); see :func:`ball_query` for the semantics."""
    k = _check_query(xyz, centers, k)
    r2 = _check_radius(radius) ** 2
    bsz, m = centers.shape[:2]
    out = torch.empty(bsz, m, k, dtype=torch.long, device=xyz.device)
    for b in range(bsz):
        p = xyz[b]
        for j in range(m):
            d = _point_sq_dist(p, centers[b, j])
            inside = torch.nonzero(d < r2).flatten()[:k]
            if inside.numel() == 0:
                inside = torch.argmin(d).reshape(1)
            row = inside[0].repeat(k)
            row[: inside.numel()] = inside
            out[b, j] = row
    return out


def _ball_query_dense(xyz: Tensor, centers: Tensor, r2: float, k: int, out: Tensor, chunk_elems: int) -> None:
    """All ``centres x points`` distances, a chunk of centres at a time (the GPU path)."""
    bsz, n = xyz.shape[:2]
    m = centers.shape[1]
    kk = min(k, n)
    ar = torch.arange(n, device=xyz.device, dtype=torch.int32 if n < 2**31 - 1 else torch.long)
    sentinel = torch.tensor(n, device=xyz.device, dtype=ar.dtype)
    step = chunk_size(bsz, m, n, chunk_elems)
    for s in range(0, m, step):
        d = _square_distance_inplace(centers[:, s : s + step], xyz)  # (B, c, N)
        key = torch.where(d < r2, ar, sentinel)
        first_k = key.topk(kk, dim=-1, largest=False, sorted=True).values.long()  # ascending index order
        first = first_k[..., :1]
        empty = first == n
        # no point within the radius: the nearest point. Unconditional off the CPU: testing empty.any() first
        # would be one host synchronisation per chunk
        if xyz.device.type != "cpu" or bool(empty.any()):
            first = torch.where(empty, d.argmin(dim=-1, keepdim=True), first)
        out[:, s : s + step, :kk] = torch.where(first_k == n, first, first_k)
        if kk < k:
            out[:, s : s + step, kk:] = first


def _ball_query_sorted(
    xyz: Tensor, centers: Tensor, radius: float, r2: float, k: int, out: Tensor, chunk_elems: int
) -> None:
    """Points and centres sorted by x; a chunk of consecutive centres only looks at the points whose x lies
    within the chunk's x-range widened by the radius (the CPU path: far fewer distances, same result).

    The window is widened by a relative margin, so no point within the radius is missed by rounding; the
    selected neighbours are the lowest *original* indices inside the radius, as in the dense path.
    """
    bsz, n = xyz.shape[:2]
    m = centers.shape[1]
    step = chunk_size(1, m, n, chunk_elems)
    idx_dtype = torch.int32 if n < 2**31 - 1 else torch.long
    scale = float(torch.maximum(xyz[..., 0].abs().max(), centers[..., 0].abs().max())) + radius
    margin = radius * (1 + 1e-4) + 1e-5 * scale
    for b in range(bsz):
        xs, order = torch.sort(xyz[b, :, 0])
        pts = xyz[b].index_select(0, order)
        orig = order.to(idx_dtype)
        cx, corder = torch.sort(centers[b, :, 0])
        cs = centers[b].index_select(0, corder)
        lo_all = torch.searchsorted(xs, cx - margin).tolist()
        hi_all = torch.searchsorted(xs, cx + margin, right=True).tolist()
        for s in range(0, m, step):
            e = min(m, s + step)
            lo, hi = lo_all[s], hi_all[e - 1]  # centres sorted by x: the window of the whole chunk
            cc = cs[s:e]
            rows = torch.empty(e - s, k, dtype=torch.long, device=xyz.device)
            if hi > lo:
                d = _square_distance_inplace(cc.unsqueeze(0), pts[lo:hi].unsqueeze(0))[0]  # (c, w)
                key = torch.where(d < r2, orig[lo:hi], torch.tensor(n, dtype=idx_dtype, device=xyz.device))
                kw = min(k, hi - lo)
                first_k = key.topk(kw, dim=-1, largest=False, sorted=True).values.long()
                first = first_k[:, :1]
            else:
                first_k = torch.full((e - s, 1), n, dtype=torch.long, device=xyz.device)
                kw, first = 1, first_k[:, :1]
            empty = (first == n).squeeze(1)
            if bool(empty.any()):  # no point within the radius: the nearest point of the whole cloud
                dfull = _square_distance_inplace(cc[empty].unsqueeze(0), xyz[b : b + 1])[0]
                first = first.clone()
                first[empty, 0] = dfull.argmin(dim=-1)
            rows[:, :kw] = torch.where(first_k == n, first, first_k)
            if kw < k:
                rows[:, kw:] = first
            out[b].index_copy_(0, corder[s:e], rows)


def _ball_query_scan(xyz: Tensor, centers: Tensor, r2: float, k: int, out: Tensor, first_block: int) -> None:
    """Points scanned in index order, in blocks that double in size; a centre retires once it has ``k``
    hits (the CPU path: on clouds in random or FPS order a centre finds its ``k`` hits in a small prefix).

    Hits are recorded in index order, so the result is the reference's: the first ``k`` indices inside the
    radius, padded with the first; a centre without any gets its nearest point (``argmin``, lowest index).
    """
    bsz, n = xyz.shape[:2]
    m = centers.shape[1]
    dev = xyz.device
    for b in range(bsz):
        p, c = xyz[b], centers[b]
        rows_out = torch.zeros(m, k, dtype=torch.long, device=dev)
        count = torch.zeros(m, dtype=torch.long, device=dev)
        active = torch.arange(m, device=dev)
        s, width = 0, max(1, int(first_block))
        while s < n and active.numel():
            e = min(n, s + width)
            d = _square_distance_inplace(c.index_select(0, active).unsqueeze(0), p[s:e].unsqueeze(0))[0]
            r, col = torch.nonzero(d < r2, as_tuple=True)  # row-major: each row's hits in index order
            if r.numel():
                hits = torch.bincount(r, minlength=active.numel())
                start = torch.cumsum(hits, 0) - hits
                cnt = count.index_select(0, active)
                rank = torch.arange(r.numel(), device=dev) - start[r] + cnt[r]
                keep = rank < k
                rows_out[active[r[keep]], rank[keep]] = col[keep] + s
                cnt = cnt + hits
                count[active] = cnt
                active = active[cnt < k]
            s, width = e, width * 2
        empty = count == 0
        if bool(empty.any()):  # no point within the radius: the nearest point of the whole cloud
            ce = c[empty]
            dfull = _square_distance_inplace(ce.unsqueeze(0), p.unsqueeze(0))[0]
            rows_out[empty, 0] = dfull.argmin(dim=-1)
            count[empty] = 1
        short = count < k
        if bool(short.any()):  # pad with the first hit
            slot = torch.arange(k, device=dev)
            rs = rows_out[short]
            rows_out[short] = torch.where(slot < count[short, None], rs, rs[:, :1])
        out[b] = rows_out


def ball_query(
    xyz: Tensor,
    centers: Tensor,
    radius: float,
    k: int,
    chunk_elems: int | None = None,
    method: Literal["auto", "dense", "sorted", "scan"] = "auto",
    first_block: int = DEFAULT_FIRST_BLOCK,
) -> Tensor:
    """Ball query: ``xyz (B, N, 3)``, ``centers (B, M, 3)`` -> indices ``(B, M, k)`` int64 into ``xyz``.

    For each centre: the first ``k`` points in index order with squared distance ``< radius**2``
    (metres), padded with the first one found (PointNet++ semantics); a centre with no point within the
    radius gets its nearest point (lowest index on ties) in all ``k`` slots. Same result as
    :func:`ball_query_reference` with either ``method``: ``"dense"`` computes all distances, a chunk of
    centres at a time (``chunk_elems`` distances); ``"sorted"`` sorts points and centres by x and only
    compares each chunk of centres with the points in its x-window; ``"scan"`` goes through the points in
    index order in blocks that double from ``first_block`` and retires each centre once it has ``k`` hits
    (fastest on CPU for clouds in random or FPS order, as the encoders feed it: 2-4x ``"sorted"``; about 2x
    slower than ``"sorted"`` on a spatially ordered cloud, e.g. pixels in scan order).
    ``"auto"``: dense on GPU and for small CPU queries (``N * M <= 2**17``), else scan.
    """
    k = _check_query(xyz, centers, k)
    radius = _check_radius(radius)
    if method not in ("auto", "dense", "sorted", "scan"):
        raise ValueError(f"method must be 'auto', 'dense', 'sorted' or 'scan', got {method!r}")
    if method == "auto":
        small = xyz.shape[1] * centers.shape[1] <= _SMALL_QUERY
        method = "scan" if xyz.device.type == "cpu" and not small else "dense"
    chunk_elems = _chunk_budget(chunk_elems, xyz.device)
    out = torch.empty(xyz.shape[0], centers.shape[1], k, dtype=torch.long, device=xyz.device)
    if centers.shape[1] == 0:
        return out
    xyz, centers = xyz.detach(), centers.detach()
    if method == "scan":
        _ball_query_scan(xyz, centers, radius**2, k, out, first_block)
    elif method == "sorted":
        _ball_query_sorted(xyz, centers, radius, radius**2, k, out, chunk_elems)
    else:
        _ball_query_dense(xyz, centers, radius**2, k, out, chunk_elems)
    return out


def knn_reference(xyz: Tensor, centers: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """Reference k nearest neighbours (a loop over centres); see :func:`knn`."""
    k = _check_query(xyz, centers, k)
    if k > xyz.shape[1]:
        raise ValueError(f"k ({k}) must not exceed the number of points N ({xyz.shape[1]}) in xyz")
    bsz, m = centers.shape[:2]
    dist = torch.empty(bsz, m, k, dtype=xyz.dtype, device=xyz.device)
    idx = torch.empty(bsz, m, k, dtype=torch.long, device=xyz.device)
    for b in range(bsz):
        p = xyz[b]
        for j in range(m):
            d = _point_sq_dist(p, centers[b, j])
            order = torch.sort(d, stable=True).indices[:k]
            idx[b, j] = order
            dist[b, j] = d[order]
    return dist, idx


def knn(xyz: Tensor, centers: Tensor, k: int, chunk_elems: int | None = None) -> tuple[Tensor, Tensor]:
    """k nearest neighbours: ``xyz (B, N, 3)``, ``centers (B, M, 3)`` -> ``(sq_dist, index)``, both (B, M, k).

    Squared distances (metres^2) ascending, indices int64 into ``xyz``. The order among exactly equal
    distances is unspecified (the neighbour set is the reference's unless a tie straddles the k-th place).
    Vectorised and chunked over centres. Not differentiable (use :func:`gather_points` on the indices).
    """
    k = _check_query(xyz, centers, k)
    bsz, n = xyz.shape[:2]
    if k > n:
        raise ValueError(f"k ({k}) must not exceed the number of points N ({n}) in xyz")
    m = centers.shape[1]
    chunk_elems = _chunk_budget(chunk_elems, xyz.device)
    xyz, centers = xyz.detach(), centers.detach()
    dist = torch.empty(bsz, m, k, dtype=xyz.dtype, device=xyz.device)
    idx = torch.empty(bsz, m, k, dtype=torch.long, device=xyz.device)
    step = chunk_size(bsz, m, n, chunk_elems)
    for s in range(0, m, step):
        d = _square_distance_inplace(centers[:, s : s + step], xyz)
        v, i = d.topk(k, dim=-1, largest=False, sorted=True)
        dist[:, s : s + step] = v
        idx[:, s : s + step] = i
    return dist, idx
