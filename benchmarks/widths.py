"""Grasp widths: what the labels hold, and how far a checkpoint's width head is off, by the label's width.

    python benchmarks/widths.py data/cache/cpu_everyday data/cache/cpu_egad6            # the labels alone
    python benchmarks/widths.py data/cache/cpu_everyday data/cache/cpu_egad6 \\
        --ckpt results/cpu_runs/cpu/checkpoints/last.ckpt                              # and the width head

Per scene folder: the labels' widths (every view's ``grasp_widths``; median, 99th percentile, the share
wider than 6 cm). With ``--ckpt``: the width head's error (predicted minus matched target, mm) by the
target's width, on every view of the folder, or on the checkpoint's test split of the folder it was trained
on (``--split test``), matched as training matches them (``GraspObjective.targets``). A width head that
never saw wide labels regresses towards the widths it saw: its far finger lands inside a wide object.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

EDGES_CM = (0, 2, 3, 4, 5, 6, 9)


def label_widths(folder: Path) -> tuple[np.ndarray, int, int]:
    """Every label width (m) of ``folder``'s views, the number of views and of views without a label."""
    files = sorted(folder.glob("scene_*.npz"))
    if not files:
        raise SystemExit(f"{folder}: no scene_*.npz files")
    widths = [np.load(f)["grasp_widths"] for f in files]
    return np.concatenate(widths), len(files), sum(len(w) == 0 for w in widths)


def matched_widths(loaded: tuple, folder: Path, split: str) -> tuple[np.ndarray, np.ndarray]:
    """Predicted and matched target widths (m) of every matched contact of ``folder`` (or its test split);
    ``loaded``: ``vmfcontact.checkpoint.load_checkpoint``'s model, objective, config and step."""
    from vmfcontact.data.datamodule import SceneDataModule
    from vmfcontact.evaluate import evaluation_loader
    from vmfcontact.gripper import gripper_from_config

    model, objective, cfg, _ = loaded
    model.eval()
    data_cfg = dict(cfg.get("data", {}))
    if split == "test":
        dm = SceneDataModule.of_run(
            data_cfg, folder, None, gripper=gripper_from_config(cfg.get("gripper"), "checkpoint: gripper")
        )
        dm.setup("test")
        files = dm.splits["test"]
    else:
        files = sorted(folder.glob("scene_*.npz"))
    torch.manual_seed(0)  # the point subsets, as vmfcontact.evaluate draws them
    pred, target = [], []
    with torch.no_grad():
        for batch in evaluation_loader(files, data_cfg, 8):
            out = model(batch["points"], batch["normals"], use_folding=False)
            t = objective.targets(out, batch)
            pred.append(out.width[t.matched].numpy())
            target.append(t.width[t.matched].numpy())
    return np.concatenate(pred), np.concatenate(target)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folders", nargs="+", type=Path, help="scene folders (python -m vmfcontact.generate)")
    ap.add_argument("--ckpt", type=Path, default=None, help="a checkpoint: its width head's error too")
    ap.add_argument("--split", choices=["all", "test"], default="all", help="every view, or the test split")
    args = ap.parse_args()
    torch.set_num_threads(1)

    print("| scenes | views | labels per view | views without | median width (cm) | 99th pct (cm) | > 6 cm |")
    print("|---|---|---|---|---|---|---|")
    for d in args.folders:
        w, n, empty = label_widths(d)
        print(
            f"| {d} | {n} | {len(w) / n:.0f} | {empty} | {100 * np.median(w):.1f} | "
            f"{100 * np.percentile(w, 99):.1f} | {100 * np.mean(w > 0.06):.1f}% |"
        )
    if args.ckpt is None:
        return
    from vmfcontact.checkpoint import load_checkpoint

    loaded = load_checkpoint(args.ckpt)
    for d in args.folders:
        p, t = matched_widths(loaded, d, args.split)
        err = 1000 * (p - t)
        print(
            f"\n{args.ckpt} on {d} ({args.split}): {len(p)} matched contacts, "
            f"MAE {np.abs(err).mean():.1f} mm, mean {err.mean():+.1f} mm\n"
        )
        print("| target width (cm) | contacts | median error (mm) | 10th / 90th pct (mm) | > 5 mm short |")
        print("|---|---|---|---|---|")
        for lo, hi in zip(EDGES_CM[:-1], EDGES_CM[1:]):
            s = (t >= lo / 100) & (t < hi / 100)
            if s.any():
                e = err[s]
                print(
                    f"| {lo}-{hi} | {s.sum()} | {np.median(e):+.1f} | {np.percentile(e, 10):+.1f} / "
                    f"{np.percentile(e, 90):+.1f} | {100 * np.mean(e < -5):.0f}% |"
                )


if __name__ == "__main__":
    main()
