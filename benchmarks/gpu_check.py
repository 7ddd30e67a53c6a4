"""GPU checks that are not training runs (called by benchmarks/gpu_check.sh; one printed line per check).

    python benchmarks/gpu_check.py latency   # inference at B = 1, N = 20000 (PointNeXt-B, Bayesian, paper
                                             # scale), and the FPS 20000 -> 2000 alone
    python benchmarks/gpu_check.py memory    # train step (fwd + loss + bwd + AdamW) time and peak memory per
                                             # encoder at B = 8
    python benchmarks/gpu_check.py fps       # the CUDA FPS equals the reference; loop vs CUDA graph
    python benchmarks/gpu_check.py syncs     # host syncs of a forward and a train step, as CUDA counts them

Times: median of 10 after 3 warm-ups (train steps: 3 after 1), synchronised on CUDA.
``--device cpu --points 2048 --batch 2 --scale tiny`` runs the same code on a CPU at small sizes (the dry run
of ``GPU_CHECK_DEVICE=cpu bash benchmarks/gpu_check.sh``, and the tests); its figures are not GPU figures.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from vmfcontact.checkpoint import build_model
from vmfcontact.train import compose_config


def _sync(device: str) -> None:
    if device == "cuda":
        torch.cuda.synchronize()


def _time(fn, device: str, repeats: int = 10, warmup: int = 3) -> float:
    """Median wall time of ``fn()`` in seconds."""
    for _ in range(warmup):
        fn()
    _sync(device)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        _sync(device)
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def _model(encoder: str, scale: str, tmp: Path):
    cfg = compose_config(
        [f"encoder={encoder}", f"scale={scale}", "loss=bayes", "recon=true", "logger=none"]
        + ["pretrain_steps=0"],
        tmp,
    )
    return build_model(cfg)


def _batch(b: int, n: int, device: str, g: int = 300) -> dict[str, torch.Tensor]:
    """A random batch in the data module's layout: ``b`` clouds of ``n`` points (metres), ``g`` grasps."""
    gen = torch.Generator(device=device).manual_seed(0)
    pts = torch.rand(b, n, 3, device=device, generator=gen) * 0.3
    nrm = torch.nn.functional.normalize(torch.randn(b, n, 3, device=device, generator=gen), dim=-1)
    base = torch.nn.functional.normalize(torch.randn(b, g, 3, device=device, generator=gen), dim=-1)
    appr = torch.nn.functional.normalize(
        torch.cross(base, torch.randn(b, g, 3, device=device, generator=gen), dim=-1), dim=-1
    )
    return {
        "points": pts,
        "normals": nrm,
        "point_object_ids": torch.zeros(b, n, dtype=torch.long, device=device),
        "gt_points": pts[:, : min(n, 8192)],
        "center": torch.zeros(b, 3, device=device),
        "rotation": torch.eye(3, device=device).expand(b, 3, 3),
        "scene_index": torch.arange(b, device=device),
        "grasp_mask": torch.ones(b, g, dtype=torch.bool, device=device),
        "grasp_contacts": pts[:, :g],
        "grasp_baselines": base,
        "grasp_approaches": appr,
        "grasp_widths": torch.full((b, g), 0.04, device=device),
    }


def _peak_gib(device: str) -> tuple[str, float]:
    if device == "cuda":
        return "peak", torch.cuda.max_memory_allocated() / 2**30
    return "peak RSS", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB -> GiB, whole process


def latency(args: argparse.Namespace, tmp: Path) -> None:
    from vmfcontact.ops import farthest_point_sample

    model, _ = _model("pointnext", args.scale, tmp)
    model = model.to(args.device).eval()
    batch = _batch(1, args.points, args.device)
    m = min(2000, args.points // 2)
    with torch.no_grad():
        t = _time(lambda: model(batch["points"], batch["normals"]), args.device)
    f = _time(lambda: farthest_point_sample(batch["points"], m), args.device)
    print(
        f"latency  pointnext bayes scale={args.scale} B=1 N={args.points}: forward {1000 * t:.1f} ms, "
        f"FPS {args.points}->{m} alone {1000 * f:.1f} ms (anchor: Contact-GraspNet ~200 ms on a GPU)",
        flush=True,
    )


def memory(args: argparse.Namespace, tmp: Path) -> None:
    from vmfcontact.lit import VmfContactModule

    for encoder in ("pointnext", "pointnet2", "spotr"):
        module = opt = batch = None
        try:
            module = VmfContactModule(*_model(encoder, args.scale, tmp)).to(args.device).train()
            opt = torch.optim.AdamW(module.parameters(), lr=1e-4)
            batch = _batch(args.batch, args.points, args.device)

            def step():
                opt.zero_grad(set_to_none=True)
                loss, _, _, _ = module.step_loss(batch, step=0)
                loss.backward()
                opt.step()

            if args.device == "cuda":
                torch.cuda.reset_peak_memory_stats()
            t = _time(step, args.device, repeats=3, warmup=1)
            what, peak = _peak_gib(args.device)
            print(
                f"memory   {encoder:9s} B={args.batch} N={args.points} train step {1000 * t:.0f} ms, "
                f"{what} {peak:.1f} GiB",
                flush=True,
            )
        except torch.OutOfMemoryError:
            total = torch.cuda.get_device_properties(0).total_memory / 2**30
            print(f"memory   {encoder:9s} B={args.batch} N={args.points} out of memory ({total:.0f} GiB)")
        finally:
            module = opt = batch = None
            if args.device == "cuda":
                torch.cuda.empty_cache()


def fps(args: argparse.Namespace, tmp: Path) -> None:
    from vmfcontact.ops import farthest_point_sample, farthest_point_sample_reference

    backend = "cuda_graph" if args.device == "cuda" else "torch"
    gen = torch.Generator().manual_seed(0)
    same = []
    for _ in range(2):  # on CUDA the second call replays the captured graph on a new cloud
        xyz = torch.rand(2, 4000, 3, generator=gen)
        fast = farthest_point_sample(xyz.to(args.device), 300, backend=backend).cpu()
        same.append(bool(torch.equal(farthest_point_sample_reference(xyz, 300), fast)))
    big = torch.rand(args.batch, args.points, 3, device=args.device)
    m = min(2000, args.points // 2)
    loop = _time(lambda: farthest_point_sample(big, m, backend="torch"), args.device)
    line = f"fps      {backend} == reference (2 clouds): {same}; B={args.batch} {args.points}->{m}: "
    line += f"loop {1000 * loop:.1f} ms"
    if args.device == "cuda":
        graph = _time(lambda: farthest_point_sample(big, m, backend="cuda_graph"), args.device)
        line += f", graph {1000 * graph:.1f} ms"
    print(line, flush=True)


def syncs(args: argparse.Namespace, tmp: Path) -> None:
    """Host syncs of one PointNeXt forward and one train step as CUDA reports them
    (``torch.cuda.set_sync_debug_mode``), after a warm-up that captures the FPS graphs."""
    import warnings

    from vmfcontact.lit import VmfContactModule

    if args.device != "cuda":
        print("syncs    skipped on cpu (tests/test_syncs.py counts them on the meta device)", flush=True)
        return
    module = VmfContactModule(*_model("pointnext", args.scale, tmp)).cuda().train()
    batch = _batch(args.batch, args.points, "cuda")

    def step():
        loss, _, _, _ = module.step_loss(batch, step=0)
        loss.backward()

    def counted(fn) -> int:
        fn()  # warm-up
        torch.cuda.synchronize()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            torch.cuda.set_sync_debug_mode("warn")
            try:
                fn()
            finally:
                torch.cuda.set_sync_debug_mode(0)
        return sum("synchroniz" in str(w.message) for w in caught)

    with torch.no_grad():
        fwd = counted(lambda: module.model(batch["points"], batch["normals"]))
    train = counted(step)
    print(
        f"syncs    pointnext B={args.batch} N={args.points}: forward {fwd}, train step (fwd + loss + bwd) "
        f"{train} host syncs (meta-device counts: 1 and 1)",
        flush=True,
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=("latency", "memory", "fps", "syncs"))
    parser.add_argument("--device", default="cuda", choices=("cuda", "cpu"))
    parser.add_argument("--points", type=int, default=20000, help="points per cloud (N)")
    parser.add_argument("--batch", type=int, default=8, help="clouds per train step / FPS call (B)")
    parser.add_argument("--scale", default="paper", help="conf/scale option: paper | cpu | tiny")
    args = parser.parse_args(argv)
    if args.device == "cuda" and not torch.cuda.is_available():
        parser.error("--device cuda: torch sees no GPU (use --device cpu for a dry run)")
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        {"latency": latency, "memory": memory, "fps": fps, "syncs": syncs}[args.what](args, Path(d))


if __name__ == "__main__":
    main()
