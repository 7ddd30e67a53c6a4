"""Sparsification gaps on the test split pooled with an unfamiliar set: does a ranking find the OOD errors?

    python benchmarks/pooled_sparsification.py --ckpt results/cpu_runs/cpu/checkpoints/last.ckpt \
        --ood data/cache/cpu_blobs data/cache/cpu_egad

On the test split alone (``vmfcontact.evaluate``'s ``gap_<kind>``) an epistemic ranking has little to find:
every contact is of a familiar object. Pooled with an OOD set's matched contacts (larger errors on blobs), a
ranking that knows novelty should close more of the gap. Prints, per OOD set, the gap each uncertainty
closes on the pooled contacts with its 95% scene-bootstrap interval (``metrics.gap_interval``; a scene of
either set is drawn whole), side by side with the test split alone and the set alone. A fresh folder of
training objects (``vmfcontact.generate`` with the training set's objects and another seed) in place of an
OOD set gives the in-distribution gaps on more scenes than the test split holds.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import torch

from vmfcontact.checkpoint import load_checkpoint
from vmfcontact.data.datamodule import SceneDataModule, scene_files
from vmfcontact.distributions.posterior import UNCERTAINTIES
from vmfcontact.evaluate import evaluation_loader, matched_pairs, scene_ids, uncertainty_scores
from vmfcontact.metrics import gap_interval, sparsification

torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))


@torch.no_grad()
def matched(
    model, objective, files: list[Path], data_cfg: dict, scene_offset: int
) -> dict[str, torch.Tensor]:
    """Matched contacts' error (degrees), scene id (+ ``scene_offset``) and every uncertainty score."""
    rows: dict[str, list[torch.Tensor]] = {}
    torch.manual_seed(0)
    for batch in evaluation_loader(files, data_cfg, 8):
        out = model(batch["points"], batch["normals"], use_folding=False)
        unc = uncertainty_scores(out, model.flow is not None)
        pairs = matched_pairs(out, objective.targets(out, batch), unc, scene_offset + scene_ids(batch))
        for k, v in pairs.items():
            rows.setdefault(k, []).append(v)
    return {k: torch.cat(v) for k, v in rows.items()}


def row(name: str, pairs: dict[str, torch.Tensor], kinds: list[str]) -> str:
    cells = []
    for k in kinds:
        gap = float(sparsification(pairs["error"], pairs[k])["gap_closed"])
        lo, hi = gap_interval(pairs["error"], pairs[k], pairs["scene"])
        cells.append(f"{gap:.2f} ({lo:.2f} to {hi:.2f})")
    err = float(pairs["error"].mean())
    return f"| {name} | {len(pairs['error'])} | {err:.1f} | " + " | ".join(cells) + " |"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", required=True)
    ap.add_argument("--ood", nargs="+", required=True, help="OOD scene folders")
    args = ap.parse_args()
    model, objective, cfg, step = load_checkpoint(args.ckpt)
    dc = dict(cfg["data"])
    dm = SceneDataModule.of_run(dc, None)
    dm.setup("test")
    test = matched(model, objective, dm.splits["test"], dc, 0)
    kinds = [k for k in UNCERTAINTIES if k in test]
    offset = int(test["scene"].max()) + 1 if len(test["scene"]) else 0
    print(f"checkpoint {args.ckpt} (step {step}); gap closed, 95% scene-bootstrap interval\n")
    print("| contacts | matched | mean error (deg) | " + " | ".join(kinds) + " |")
    print("|---|---|---|" + "---|" * len(kinds))
    print(row("test split", test, kinds))
    for d in args.ood:
        ood = matched(model, objective, scene_files(d), dc, offset)
        pooled = {k: torch.cat([test[k], ood[k]]) for k in test}
        print(row(f"test + {Path(d).name}", pooled, kinds))
        print(row(f"{Path(d).name} alone", ood, kinds))


if __name__ == "__main__":
    main()
