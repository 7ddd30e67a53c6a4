"""Benchmark the point ops side by side: one run, one table per op, ratios against ours.

    python benchmarks/ops.py                 # N = 20000 -> 2000, batch 1 and 8, CPU (and CUDA if present)
    python benchmarks/ops.py --quick         # batch 1 only, fewer repeats
    python benchmarks/ops.py --threads 2 --device cpu

FPS variants: ours (``farthest_point_sample``, auto backend = fpsample on CPU), our plain-PyTorch path,
the plain loop FPS that the Contact-GraspNet PyTorch ports use (written out below), fpsample's exact
``fps_sampling``, open3d's legacy ``farthest_point_down_sample`` and fpsample's approximate
``bucket_fps_kdline_sampling``. "same" compares indices with our reference (the loop per cloud);
open3d returns the sampled points in input order (not pick order), compared as a set of coordinates --
which is why it cannot stand behind ``farthest_point_sample``. Ball query / knn: the loop reference vs
the fast one, with peak memory of one call in a fresh subprocess (CPU: RSS sampled every 0.5 ms, above
the RSS before the call; CUDA: max allocated). Timings are in-process, best of the repeats, the variants
taken in turn so that a fluctuating machine load hits them alike; the load average is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np
import torch

from vmfcontact import ops

try:
    import fpsample
except ImportError:  # pragma: no cover
    fpsample = None
try:
    import open3d as o3d
except Exception:  # pragma: no cover - open3d may fail to import (libusb)
    o3d = None


def scene(b: int, n: int, seed: int = 0) -> torch.Tensor:
    """A random tabletop-sized cloud (metres): 0.8 x 0.8 x 0.3 m."""
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, n, 3, generator=g) * torch.tensor([0.8, 0.8, 0.3])


def fps_cgn_loop(xyz: torch.Tensor, m: int, start: int = 0) -> torch.Tensor:
    """The FPS loop of the Contact-GraspNet / PointNet++ PyTorch ports: (B, N, 3) layout, summed squared
    difference, masked update, max. Same rule (and indices) as ours; shown for speed."""
    b, n, _ = xyz.shape
    out = torch.zeros(b, m, dtype=torch.long, device=xyz.device)
    dist = torch.full((b, n), 1e10, device=xyz.device, dtype=xyz.dtype)
    far = torch.full((b,), start, dtype=torch.long, device=xyz.device)
    rows = torch.arange(b, device=xyz.device)
    for i in range(m):
        out[:, i] = far
        c = xyz[rows, far, :].view(b, 1, 3)
        d = torch.sum((xyz - c) ** 2, -1)
        mask = d < dist
        dist[mask] = d[mask]
        far = torch.max(dist, -1)[1]
    return out


def table(title: str, header: list[str], rows: list[list[str]]) -> None:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    print(f"\n{title}")
    print("  ".join(h.ljust(w) for h, w in zip(header, widths)))
    print("  ".join("-" * w for w in widths))
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)))


def round_robin(fns: dict[str, Callable[[], object]], repeats: int, sync: bool) -> tuple[dict, dict]:
    """Outputs (from a warm-up call) and best-of-``repeats`` seconds of each function, timed round-robin so
    that a fluctuating machine load hits all alike; functions slower than 1 s are timed once."""
    outs = {k: fn() for k, fn in fns.items()}
    times = dict.fromkeys(fns, float("inf"))
    for r in range(repeats):
        for k, fn in fns.items():
            if r >= 1 and times[k] > 1.0:
                continue
            if sync:
                torch.cuda.synchronize()
            t0 = time.perf_counter()
            fn()
            if sync:
                torch.cuda.synchronize()
            times[k] = min(times[k], time.perf_counter() - t0)
    return outs, times


def bench_fps(b: int, n: int, m: int, device: str, repeats: int) -> None:
    xyz = scene(b, n).to(device)
    sync = device == "cuda"
    ref = ops.farthest_point_sample(xyz.cpu(), m, backend="torch")  # == reference (tests); the loop is slow
    variants: list[tuple[str, Callable[[], object], str]] = [
        ("ours (auto)", lambda: ops.farthest_point_sample(xyz, m), "idx"),
        ("ours, plain torch path", lambda: ops.farthest_point_sample(xyz, m, backend="torch"), "idx"),
        ("plain loop FPS (CGN PyTorch ports)", lambda: fps_cgn_loop(xyz, m), "idx"),
    ]
    if device == "cpu" and fpsample is not None:
        pts = [np.ascontiguousarray(xyz[i].numpy()) for i in range(b)]
        variants.append(
            (
                "fpsample.fps_sampling (exact)",
                lambda: np.stack([fpsample.fps_sampling(p, m, start_idx=0) for p in pts]),
                "np",
            )
        )
        variants.append(
            (
                "fpsample bucket_fps_kdline (approx.)",
                lambda: np.stack([fpsample.bucket_fps_kdline_sampling(p, m, h=7, start_idx=0) for p in pts]),
                "np",
            )
        )
    if device == "cpu" and o3d is not None:
        clouds = [
            o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz[i].double().numpy())) for i in range(b)
        ]
        variants.append(
            (
                "open3d farthest_point_down_sample",
                lambda: [np.asarray(c.farthest_point_down_sample(m, 0).points) for c in clouds],
                "o3d",
            )
        )
    outs_by_name, times_by_name = round_robin({name: fn for name, fn, _ in variants}, repeats, sync)
    outs = [outs_by_name[name] for name, _, _ in variants]
    times = [times_by_name[name] for name, _, _ in variants]
    results = []
    for (name, _, kind), t, out in zip(variants, times, outs):
        if kind == "idx":
            same = "yes" if torch.equal(out.cpu(), ref) else "NO"
        elif kind == "np":
            got = torch.from_numpy(np.asarray(out).astype(np.int64))
            if torch.equal(got, ref):
                same = "yes"
            else:
                ov = np.mean([len(set(got[i].tolist()) & set(ref[i].tolist())) / m for i in range(b)])
                same = f"no ({100 * ov:.0f}% overlap)"
        else:
            want = [set(map(tuple, xyz[i].double().numpy()[ref[i].numpy()].round(7))) for i in range(b)]
            ov = np.mean([len(set(map(tuple, out[i].round(7))) & want[i]) / m for i in range(b)])
            same = "same point set, not pick order" if ov == 1.0 else f"no ({100 * ov:.0f}% overlap)"
        results.append((name, t, same))
    ours = results[0][1]
    rows = [[nm, f"{1e3 * t:.1f}", f"{t / ours:.2f}x", same] for nm, t, same in results]
    table(f"FPS  N={n} -> m={m}, batch {b}, {device}", ["variant", "ms", "time / ours", "same indices"], rows)


def query_fns(xyz: torch.Tensor, centers: torch.Tensor) -> dict[str, Callable[[], object]]:
    """The neighbour queries compared (ball: r = 0.04 m, k = 64; knn: k = 16)."""
    return {
        "ball_query (auto)": lambda: ops.ball_query(xyz, centers, 0.04, 64),
        "ball_query dense": lambda: ops.ball_query(xyz, centers, 0.04, 64, method="dense"),
        "ball_query dense, unchunked": lambda: ops.ball_query(
            xyz, centers, 0.04, 64, method="dense", chunk_elems=1 << 40
        ),
        "ball_query_reference (loop)": lambda: ops.ball_query_reference(xyz, centers, 0.04, 64),
        "knn": lambda: ops.knn(xyz, centers, 16),
        "knn_reference (loop)": lambda: ops.knn_reference(xyz, centers, 16),
    }


_MEM_CHILD = r"""
import json, os, sys, threading, time, torch
sys.path.insert(0, os.path.dirname(sys.argv[7]))
from ops import query_fns, scene
from vmfcontact import ops
torch.set_num_threads(int(sys.argv[6]))
name, b, n, m, device = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
xyz = scene(b, n).to(device)
centers = ops.gather_points(xyz, ops.farthest_point_sample(xyz, m))
fn = query_fns(xyz, centers)[name]
if device == "cuda":
    torch.cuda.synchronize(); torch.cuda.reset_peak_memory_stats(); base = torch.cuda.memory_allocated()
    fn(); torch.cuda.synchronize(); peak = torch.cuda.max_memory_allocated() - base
else:
    page = os.sysconf("SC_PAGE_SIZE")
    rss = lambda: int(open("/proc/self/statm").read().split()[1]) * page
    base, top, done = rss(), [0], [False]
    def poll():
        while not done[0]:
            top[0] = max(top[0], rss()); time.sleep(0.0005)
    th = threading.Thread(target=poll); th.start()
    fn(); done[0] = True; th.join()
    peak = max(top[0], rss()) - base
print(json.dumps({"peak": peak}))
"""


def child_peak(name: str, b: int, n: int, m: int, device: str, threads: int) -> float:
    """Peak memory (bytes) of one call in a fresh process: CPU RSS sampled every 0.5 ms above the RSS
    before the call; CUDA max allocated."""
    cmd = [sys.executable, "-c", _MEM_CHILD, name, str(b), str(n), str(m), device, str(threads), __file__]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        return float("nan")
    return json.loads(res.stdout.strip().splitlines()[-1])["peak"]


def bench_queries(
    b: int, n: int, m: int, device: str, threads: int, with_reference: bool, repeats: int
) -> None:
    xyz = scene(b, n).to(device)
    centers = ops.gather_points(xyz, ops.farthest_point_sample(xyz, m))
    fns = query_fns(xyz, centers)
    if not with_reference:
        fns = {k: v for k, v in fns.items() if "reference" not in k}
    sync = device == "cuda"
    outs, times = round_robin(fns, repeats, sync)
    ref_ball = outs["ball_query (auto)"]
    ref_knn = outs["knn"][1].sort(-1).values
    rows = []
    for k in fns:
        base = times["knn" if k.startswith("knn") else "ball_query (auto)"]
        if k.startswith("knn"):
            same = torch.equal(outs[k][1].sort(-1).values, ref_knn)
        else:
            same = torch.equal(outs[k], ref_ball)
        pk = child_peak(k, b, n, m, device, threads)
        rows.append([k, f"{1e3 * times[k]:.0f}", f"{times[k] / base:.2f}x", f"{pk / 2**20:.0f}", str(same)])
    table(
        f"Neighbour queries  N={n}, {m} centres, batch {b}, {device} (ball: r=0.04 m, k=64; knn: k=16; "
        "ball_query auto = x-sorted windows on CPU, dense on GPU)",
        ["op", "ms", "time / fast", "peak MB (1 call)", "same result"],
        rows,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--m", type=int, default=2000)
    ap.add_argument("--quick", action="store_true", help="batch 1 only, 3 repeats (else 5)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", choices=["cpu", "cuda", "all"], default="all")
    ap.add_argument("--no-reference", action="store_true", help="skip the slow loop references")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    devices = ["cpu", "cuda"] if args.device == "all" else [args.device]
    devices = [d for d in devices if d == "cpu" or torch.cuda.is_available()]
    sys.stdout.reconfigure(line_buffering=True)
    batches = [1] if args.quick else [1, 8]
    repeats = 3 if args.quick else 5
    print(
        f"torch {torch.__version__}, threads {args.threads}, fpsample {'yes' if fpsample else 'no'}, "
        f"open3d {'yes' if o3d else 'no'}, devices {devices}; "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )
    for device in devices:
        for b in batches:
            bench_fps(b, args.n, args.m, device, repeats)
        for b in batches:
            bench_queries(b, args.n, args.m, device, args.threads, not args.no_reference and b == 1, repeats)


if __name__ == "__main__":
    main()
