"""Is the flow's input degenerate? The spectrum of each checkpoint's flow latent, side by side.

    python benchmarks/flow_input_spectrum.py --ckpt results/cpu_runs/cpu/checkpoints/last.ckpt \
        results/cpu_runs/paper29_n03_s1/checkpoints/last.ckpt --objects-only

For every checkpoint, on the contacts of its held-out test scenes (``--objects-only``: object
contacts only), in eval mode: the eigenvalues of the covariance of the flow's normalised latent ``u``
(the projection and BatchNorm with its running statistics, no training noise) at ranks 1, 2, 4, 8, ...
and the last; the participation ratio ``(sum l)^2 / sum l^2`` (how many directions carry the variance);
and the mean log-scale of the flow's ``AffineConstFlow`` layers summed over the latent (how much the flow
contracts; a large negative value is a flow chasing thin directions).

Why it matters: a flow's likelihood on data whose covariance has (near-)null directions has no maximum; the
density fit contracts those directions without bound and the evidence ``log m = log N_H + log f(u)`` follows
it up to its clamp. ``flow.latent_noise`` bounds the fit, at a price in separation (results/cpu/README.md,
"Stop 29").
"""

from __future__ import annotations

import argparse
import os

import normflows as nf
import torch
from torch import Tensor

from vmfcontact.checkpoint import load_checkpoint
from vmfcontact.data.datamodule import SceneDataModule
from vmfcontact.evaluate import evaluation_loader

torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))


@torch.no_grad()
def flow_latents(ckpt: str, split: str, objects_only: bool, max_files: int | None) -> tuple[Tensor, dict]:
    """The flow's eval-mode latents ``(M, H)`` at a checkpoint's contacts, and facts about its flow."""
    model, _, cfg, step = load_checkpoint(ckpt)
    if model.flow is None:
        raise SystemExit(f"{ckpt}: the model has no flow (trained with a cosine or NLL loss)")
    dc = dict(cfg["data"])
    dm = SceneDataModule.of_run(dc)
    dm.setup("test" if split == "test" else "fit")
    files = dm.splits[split][:max_files]
    torch.manual_seed(0)
    rows = []
    for batch in evaluation_loader(files, dc, 8):
        out = model(batch["points"], batch["normals"], use_folding=False)
        keep = torch.gather(batch["point_object_ids"], 1, out.index) >= 0 if objects_only else None
        feats = out.features[keep] if keep is not None else out.features.reshape(-1, out.features.shape[-1])
        rows.append(model.flow.latent(feats))
    scales = [layer.s.sum() for layer in model.flow.flow.flows if isinstance(layer, nf.flows.AffineConstFlow)]
    info = {
        "step": step,
        "files": len(files),
        "latent_noise": getattr(model.flow, "latent_noise", 0.0),
        "affine_log_scale": float(torch.stack(scales).mean()) if scales else float("nan"),
    }
    return torch.cat(rows), info


def spectrum(u: Tensor) -> Tensor:
    """Eigenvalues of the covariance of rows ``u (M, H)``, largest first, ``(H,)``."""
    if len(u) < 2:
        raise ValueError(f"need at least 2 rows for a covariance, got {len(u)}")
    return torch.linalg.eigvalsh(torch.cov(u.double().T).reshape(u.shape[1], u.shape[1])).flip(0).clamp(min=0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", nargs="+", required=True, help="checkpoints, one column each")
    ap.add_argument("--split", choices=("train", "val", "test"), default="test")
    ap.add_argument("--objects-only", action="store_true", help="only contacts on objects (not the table)")
    ap.add_argument("--max-files", type=int, default=None, help="at most this many scene files per split")
    args = ap.parse_args()
    cols = []
    for ckpt in args.ckpt:
        u, info = flow_latents(ckpt, args.split, args.objects_only, args.max_files)
        ev = spectrum(u)
        cols.append((ckpt, u, ev, info))
    ranks = sorted({r for r in (1, 2, 4, 8, 16, 24, 32, 40) if r <= max(len(c[2]) for c in cols)})
    print(
        f"| {args.split} split{' (object contacts)' if args.objects_only else ''} | "
        + " | ".join(f"col {i + 1}" for i in range(len(cols)))
        + " |"
    )
    print("|---" * (len(cols) + 1) + "|")

    def row(name: str, values: list[str]) -> None:
        print(f"| {name} | " + " | ".join(values) + " |")

    row("step / scene files / contacts", [f"{c[3]['step']} / {c[3]['files']} / {len(c[1])}" for c in cols])
    row("latent dim H / training noise σ", [f"{c[1].shape[1]} / {c[3]['latent_noise']:g}" for c in cols])
    for r in ranks:
        row(f"eigenvalue #{r}", [f"{float(c[2][r - 1]):.3g}" if r <= len(c[2]) else "" for c in cols])
    row("eigenvalue #H (smallest)", [f"{float(c[2][-1]):.2g}" for c in cols])
    row("participation ratio", [f"{float(c[2].sum() ** 2 / (c[2] ** 2).sum()):.1f}" for c in cols])
    row("AffineConstFlow log-scale sum (mean over layers)", [f"{c[3]['affine_log_scale']:.1f}" for c in cols])
    print()
    for i, c in enumerate(cols):
        print(f"col {i + 1}: {c[0]}")


if __name__ == "__main__":
    main()
