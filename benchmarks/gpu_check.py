"""GPU checks that are not training runs (called by benchmarks/gpu_check.sh; one printed line per check).

    python benchmarks/gpu_check.py latency   # inference at B = 1, N = 20000 (PointNeXt-B, Bayesian, paper
    scale), FPS alone
    python benchmarks/gpu_check.py memory    # train step (fwd + loss + bwd + AdamW) time and peak memory per
    encoder at B = 8
    python benchmarks/gpu_check.py fps       # the CUDA FPS equals the reference on a random cloud

Times: median of 10 after 3 warm-ups, with ``torch.cuda.synchronize``. Untested until a GPU is lent.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from vmfcontact.checkpoint import build_model
from vmfcontact.train import compose_config


def _time(fn, repeats: int = 10, warmup: int = 3) -> float:
    for _ in range(warmup):
        fn()
    torch.cuda.synchronize()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        torch.cuda.synchronize()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def _model(encoder: str, tmp: Path):
    cfg = compose_config(
        [f"encoder={encoder}", "loss=bayes", "recon=true", "logger=none", "pretrain_steps=0"], tmp
    )
    return build_model(cfg)


def _batch(b: int, n: int, g: int = 300) -> dict[str, torch.Tensor]:
    dev = "cuda"
    gen = torch.Generator(device=dev).manual_seed(0)
    pts = torch.rand(b, n, 3, device=dev, generator=gen) * 0.3
    nrm = torch.nn.functional.normalize(torch.randn(b, n, 3, device=dev, generator=gen), dim=-1)
    base = torch.nn.functional.normalize(torch.randn(b, g, 3, device=dev, generator=gen), dim=-1)
    appr = torch.nn.functional.normalize(
        torch.cross(base, torch.randn(b, g, 3, device=dev, generator=gen), dim=-1), dim=-1
    )
    return {
        "points": pts,
        "normals": nrm,
        "point_object_ids": torch.zeros(b, n, dtype=torch.long, device=dev),
        "gt_points": pts[:, :8192],
        "center": torch.zeros(b, 3, device=dev),
        "rotation": torch.eye(3, device=dev).expand(b, 3, 3),
        "scene_index": torch.arange(b, device=dev),
        "grasp_mask": torch.ones(b, g, dtype=torch.bool, device=dev),
        "grasp_contacts": pts[:, :g],
        "grasp_baselines": base,
        "grasp_approaches": appr,
        "grasp_widths": torch.full((b, g), 0.04, device=dev),
    }


def latency(tmp: Path) -> None:
    from vmfcontact.ops import farthest_point_sample

    model, _ = _model("pointnext", tmp)
    model = model.cuda().eval()
    batch = _batch(1, 20000)
    with torch.no_grad():
        t = _time(lambda: model(batch["points"], batch["normals"]))
    f = _time(lambda: farthest_point_sample(batch["points"], 2000))
    print(
        f"latency  pointnext-b bayes B=1 N=20000: forward {1000 * t:.1f} ms, FPS 20000->2000 alone "
        f"{1000 * f:.1f} ms "
        "(anchor: Contact-GraspNet ~200 ms)",
        flush=True,
    )


def memory(tmp: Path) -> None:
    from vmfcontact.lit import VmfContactModule

    for encoder in ("pointnext", "pointnet2", "spotr"):
        try:
            module = VmfContactModule(*_model(encoder, tmp)).cuda().train()
            opt = torch.optim.AdamW(module.parameters(), lr=1e-4)
            batch = _batch(8, 20000)

            def step():
                opt.zero_grad(set_to_none=True)
                loss, _, _, _ = module.step_loss(batch)
                loss.backward()
                opt.step()

            torch.cuda.reset_peak_memory_stats()
            t = _time(step, repeats=3, warmup=1)
            peak = torch.cuda.max_memory_allocated() / 2**30
            print(
                f"memory   {encoder:9s} B=8 N=20000 train step {1000 * t:.0f} ms, peak {peak:.1f} GiB",
                flush=True,
            )
        except torch.OutOfMemoryError:
            print(
                f"memory   {encoder:9s} B=8 N=20000 out of memory "
                f"({torch.cuda.get_device_properties(0).total_memory / 2**30:.0f} GiB card)",
                flush=True,
            )
        finally:
            module = opt = batch = None
            torch.cuda.empty_cache()


def fps() -> None:
    from vmfcontact.ops import farthest_point_sample, farthest_point_sample_reference

    gen = torch.Generator().manual_seed(0)
    same = []
    for _ in range(2):  # the second call replays the captured graph on a new cloud
        xyz = torch.rand(2, 4000, 3, generator=gen)
        same.append(
            bool(
                torch.equal(
                    farthest_point_sample_reference(xyz, 300), farthest_point_sample(xyz.cuda(), 300).cpu()
                )
            )
        )
    big = torch.rand(8, 20000, 3, device="cuda")
    loop = _time(lambda: farthest_point_sample(big, 2000, backend="torch"))
    graph = _time(lambda: farthest_point_sample(big, 2000, backend="cuda_graph"))
    print(
        f"fps      cuda graph == reference (2 clouds): {same}; B=8 20000->2000: loop {1000 * loop:.1f} ms, "
        f"graph {1000 * graph:.1f} ms",
        flush=True,
    )


if __name__ == "__main__":
    import tempfile

    what = sys.argv[1] if len(sys.argv) > 1 else "latency"
    with tempfile.TemporaryDirectory() as d:
        {"latency": lambda: latency(Path(d)), "memory": lambda: memory(Path(d)), "fps": fps}[what]()
