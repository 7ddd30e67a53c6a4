"""Training-step time, inference latency, and the cost of uncertainty, side by side, at paper scale.

    python benchmarks/train.py                          # PointNeXt-B, PointNet++, SPoTr; batch 1; CPU
    python benchmarks/train.py --encoders pointnext --batch 8 --device cuda

For each encoder (paper-scale config: N = 20000 -> N' = 2000, C = 240, attention, loss=bayes, recon=true):
  * train step: forward + losses + backward + AdamW step (flow and reconstruction active), train mode;
  * inference, eval mode, no optimiser:
      - deterministic: encoder + heads only (no flow, no posterior);
      - vMF-Contact: + flow evidence (the configured conf/flow option; benchmarks/evidence.py compares them) +
      posterior update;
      - 5-member ensemble of the deterministic model (the alternative the paper argues against).
Ratios are against the deterministic forward of the same encoder. The input is a real generated scene
(``--scene``, resampled to N points) when one is given or found under data/cache, else a synthetic cloud.
"""

from __future__ import annotations

import argparse
import glob
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from omegaconf import open_dict

ROOT = Path(__file__).resolve().parents[1]


def _cfg(encoder: str, batch: int):
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(
            "train",
            overrides=[
                f"encoder={encoder}",
                "loss=bayes",
                "recon=true",
                "pretrain_steps=0",
                f"data.batch_size={batch}",
                "logger=none",
            ],
            return_hydra_config=True,
        )
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = "/tmp/vmfcontact-bench"
    HydraConfig.instance().set_config(cfg)
    return cfg


def _batch(scene: str | None, n: int, b: int, device: str) -> dict[str, torch.Tensor]:
    from vmfcontact.data.datamodule import SceneDataset, collate_scenes

    found = sorted(glob.glob(str(ROOT / "data/cache/*everyday*/scene_*.npz"))) or sorted(
        glob.glob(str(ROOT / "data/cache/*/scene_*.npz"))
    )
    files = [scene] if scene else found[:1]
    if files:
        ds = SceneDataset(files, num_points=n, num_gt_points=8192)
        batch = collate_scenes([ds[0] for _ in range(b)])
        source = files[0]
    else:  # synthetic: a box-shaped clutter surface with upward normals, no grasps
        g = torch.Generator().manual_seed(0)
        pts = torch.rand(b, n, 3, generator=g) * torch.tensor([0.3, 0.3, 0.1])
        batch = {
            "points": pts,
            "normals": torch.tensor([0.0, 0.0, 1.0]).expand(b, n, 3).contiguous(),
            "gt_points": pts[:, :8192].clone(),
            "grasp_contacts": pts[:, :16].clone(),
            "grasp_baselines": torch.tensor([1.0, 0, 0]).expand(b, 16, 3).contiguous(),
            "grasp_approaches": torch.tensor([0, 0, -1.0]).expand(b, 16, 3).contiguous(),
            "grasp_widths": torch.full((b, 16), 0.04),
            "grasp_mask": torch.ones(b, 16, dtype=torch.bool),
        }
        source = "synthetic"
    return {k: v.to(device) for k, v in batch.items()}, source


def _best(fn, repeats: int, device: str) -> float:
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    fn()
    sync()
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        sync()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--encoders", nargs="+", default=["pointnext", "pointnet2", "spotr"])
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--points", type=int, default=20000)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--scene", default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from vmfcontact.checkpoint import build_model
    from vmfcontact.lit import VmfContactModule

    rows = []
    for enc in args.encoders:
        cfg = _cfg(enc, args.batch)
        torch.manual_seed(0)
        model, objective = build_model(cfg)
        module = VmfContactModule(model, objective).to(args.device)
        batch, source = _batch(args.scene, args.points, args.batch, args.device)
        opt = torch.optim.AdamW(module.parameters(), lr=1e-4)

        def train_step():
            module.train()
            loss = module.step_loss(batch)[0]
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            model.flow.update_lipschitz(5)

        t_train = _best(train_step, args.repeats, args.device)
        module.eval()
        members = [model] * 5  # same weights: the cost of 5 forwards is what matters

        with torch.no_grad():
            t_det = _best(
                lambda: model(batch["points"], batch["normals"], use_flow=False, use_folding=False),
                args.repeats,
                args.device,
            )
            t_full = _best(
                lambda: model(batch["points"], batch["normals"], use_folding=False), args.repeats, args.device
            )
            t_ens = _best(
                lambda: [
                    m(batch["points"], batch["normals"], use_flow=False, use_folding=False) for m in members
                ],
                1,
                args.device,
            )
        params = sum(p.numel() for p in model.parameters()) / 1e6
        rows.append((enc, params, t_train, t_det, t_full, t_ens))
        print(f"[{enc}] done ({source})", flush=True)

    print(
        f"\nN = {args.points} -> N' = 2000, C = 240, batch {args.batch}, {args.device}, {args.threads} "
        f"threads, best of {args.repeats}"
    )
    print(
        "| encoder | params (M) | train step s | infer: deterministic s | infer: vMF-Contact s (ratio) | "
        "5-ensemble s (ratio) |"
    )
    print("|---|---|---|---|---|---|")
    for enc, params, tt, td, tf, te in rows:
        print(
            f"| {enc} | {params:.2f} | {tt:.2f} | {td:.3f} | {tf:.3f} ({tf / td:.2f}x) | {te:.3f} "
            f"({te / td:.2f}x) |"
        )


if __name__ == "__main__":
    main()
