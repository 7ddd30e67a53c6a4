"""Fit a stage density to a trained checkpoint, network frozen: a new checkpoint with ``model.stage_flow``.

    python -m vmfcontact.fit_density ckpt=RUN/checkpoints/last.ckpt [out=RUN/checkpoints/stage2.ckpt]
        [stage=2] [steps=3000] [train_files=160] [rows=2048] [lr=1e-3] [seed=0]
        [normalization=whiten] [latent_noise=0.1] [latent_dim=null] [combine=min|mean] [quantile=0.05|none]
    python -m vmfcontact.evaluate ckpt=RUN/checkpoints/stage2.ckpt out=RUN/stage2/eval.json

A contact's evidence is then the less familiar of the flow's and the density of encoder stage ``stage`` at
that contact (:mod:`vmfcontact.nn.stage_density`, the ``stage_flow=stage2`` option of training). The stage
density's input is detached in training too, so it never shapes the network: fitting it afterwards, to the
final encoder's features, is the same model fitted to the features it is evaluated on, in minutes instead of a
training run. Why a second layer: the contact features the flow models flag some unfamiliar object sets and
miss others, where an earlier encoder stage does the opposite (``benchmarks/uncertainty_ceiling.py``).

What it does: the contacts of ``train_files`` training scenes of the checkpoint's data (its split, the
evaluation loader's point sampling), every contact's stage features and the flow's ``log m`` (eval mode);
``steps`` Adam steps of the stage flow's negative log-likelihood on ``rows`` random contacts each; then the
statistics that map its log-density onto the flow's ``log m`` scale, from the contacts of the validation
split's scenes (held out, as the test split is: a stage density fitted to some scenes gives held-out scenes of
the same objects a much lower density, e.g. a median of -190 against -114 nats on the training scenes, and
statistics of the training contacts would call every held-out contact unfamiliar); last, the certainty
budget: a constant added to ``log m`` so that a fraction ``quantile`` of those validation contacts have less
evidence than their likelihood's concentration (:func:`evidence_offset`; ``quantile=none``: no shift).
The input checkpoint is left as it is; ``out`` (default ``<ckpt folder>/stage<k>.ckpt``) is written
atomically.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from vmfcontact.checkpoint import load_checkpoint, read_checkpoint
from vmfcontact.cli import check_output_path, parse_float, parse_int, parse_key_values
from vmfcontact.data.datamodule import SceneDataModule
from vmfcontact.evaluate import evaluation_loader
from vmfcontact.io import atomic_open
from vmfcontact.nn.flow import NORMALIZATIONS
from vmfcontact.nn.model import VmfContact
from vmfcontact.nn.stage_density import COMBINES, StageDensity

__all__ = ["stage_rows", "fit_stage_density", "evidence_offset", "fit_density", "main"]

TARGET = "vmfcontact.nn.stage_density.StageDensity"
DEFAULTS: dict[str, Any] = dict(
    stage=2, latent_dim=None, num_blocks=4, hidden_dim=64, n_modes=20, family="autoregressive",
    normalization="whiten", latent_noise=0.1, combine="min",
)  # fmt: skip


@torch.no_grad()
def stage_rows(
    model: VmfContact, density: StageDensity, files: list[Path], data_cfg: dict[str, Any], batch_size: int = 8
) -> tuple[Tensor, Tensor, Tensor]:
    """Every contact of ``files``: the stage's features ``(R, C)``, the flow's ``log m`` ``(R,)`` and the
    likelihood's ``log kappa`` ``(R,)`` (eval mode; the point subsets drawn from torch's global RNG, as in
    evaluation)."""
    captured: dict[str, Any] = {}
    hook = model.encoder.register_forward_hook(lambda m, a, o: captured.__setitem__("enc", o))
    feats, log_m, log_kappa = [], [], []
    try:
        for batch in evaluation_loader(files, data_cfg, batch_size):
            out = model(batch["points"], batch["normals"], use_folding=False)
            feats.append(density.features(captured["enc"].levels, out.contacts).flatten(0, 1))
            log_m.append(out.log_evidence.flatten())
            log_kappa.append(out.kappa.log().flatten())
    finally:
        hook.remove()
    return torch.cat(feats), torch.cat(log_m), torch.cat(log_kappa)


def evidence_offset(log_m: Tensor, log_kappa: Tensor, quantile: float) -> float:
    """The shift of ``log m`` (nats) after which a fraction ``quantile`` of the rows ``(R,)`` have less
    evidence than their likelihood's concentration (``m < kappa``).

    Why: the total uncertainty is about ``1/kappa + 1/m`` (:attr:`GraspOutput.total_uncertainty`), so the
    evidence counts in it (and in the posterior) only where ``m`` is comparable to ``kappa``. A density's
    scale is arbitrary (NatPN's certainty budget ``log N``); this sets it on familiar, held-out contacts, as
    an OOD threshold is set at a true-positive rate on in-distribution data: 95% of them (``quantile`` 0.05)
    keep more evidence than concentration, an unfamiliar contact whose evidence falls below that is ruled by
    the prior."""
    _check_quantile(quantile)
    _check_rows(log_m[:, None], log_kappa)
    return -float(torch.quantile((log_m - log_kappa).double(), quantile))


def _log_prob(flow: Any, features: Tensor, chunk: int = 8192) -> Tensor:
    """The flow's log-density of ``features (R, C)``, ``(R,)`` nats, ``chunk`` rows at a time."""
    return torch.cat([flow.log_prob(c) for c in features.split(chunk)])


def _check_quantile(quantile: float) -> None:
    if not 0.0 < quantile < 1.0:
        raise ValueError(f"quantile must be in (0, 1), got {quantile}")


def _check_rows(features: Tensor, log_m: Tensor) -> None:
    if features.ndim != 2 or log_m.shape != features.shape[:1] or len(features) < 2:
        raise ValueError(
            f"features must be (R, C) with R >= 2 and log_m (R,), got {tuple(features.shape)}, "
            f"{tuple(log_m.shape)}"
        )
    if not (torch.isfinite(features).all() and torch.isfinite(log_m).all()):
        raise ValueError("features and log_m must be finite")


def fit_stage_density(
    density: StageDensity,
    features: Tensor,
    log_m: Tensor,
    steps: int = 3000,
    rows: int = 2048,
    lr: float = 1e-3,
    seed: int = 0,
    progress: bool = False,
    held_out: tuple[Tensor, Tensor] | None = None,
) -> list[float]:
    """Fit ``density``'s flow to ``features (R, C)`` (``steps`` Adam steps on ``rows`` random rows each), then
    set its mapping statistics from ``log_m (R,)`` and the fitted log-densities of ``features``, or of
    ``held_out``'s ``(features (R', C), log_m (R',))`` when given. Returns the loss every 100 steps (nats per
    row). Leaves the density in eval mode."""
    _check_rows(features, log_m)
    if held_out is not None:
        _check_rows(*held_out)
    flow = density.flow
    g = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)  # the flow's training noise
    opt = torch.optim.Adam(flow.parameters(), lr=lr)
    flow.train()
    history, start = [], time.monotonic()
    for step in range(steps):
        pick = torch.randint(0, len(features), (min(rows, len(features)),), generator=g)
        loss = flow.loss(features[pick])
        opt.zero_grad()
        loss.backward()
        opt.step()
        flow.update_lipschitz()
        if step % 100 == 0 or step == steps - 1:
            history.append(float(loss.detach()))
            if progress:
                print(f"[vmfcontact.fit_density] step {step}/{steps}: NLL {history[-1]:.2f} nats, "
                      f"{time.monotonic() - start:.0f} s", flush=True)  # fmt: skip
    flow.eval()
    if held_out is not None:
        features, log_m = held_out
    with torch.no_grad():
        log_p = _log_prob(flow, features)
        stats = torch.stack([log_m.mean(), log_m.var(correction=0), log_p.mean(), log_p.var(correction=0)])
    density.stats.copy_(stats)
    density.eval()
    return history


def fit_density(
    ckpt: str | Path,
    out: str | Path | None = None,
    steps: int = 3000,
    train_files: int = 160,
    rows: int = 2048,
    lr: float = 1e-3,
    seed: int = 0,
    progress: bool = False,
    quantile: float | None = 0.05,
    **density_args: Any,
) -> Path:
    """Fit a stage density to ``ckpt`` and write ``out`` (see the module docstring); returns ``out``.

    quantile: the certainty budget (:func:`evidence_offset` on the validation contacts' combined evidence);
    None leaves the evidence on the flow's scale. density_args: :class:`StageDensity`'s (``stage``,
    ``latent_dim``, ``normalization``, ...; defaults :data:`DEFAULTS`). A checkpoint without a flow (cosine /
    NLL loss) is refused, and so is ``out == ckpt``.
    """
    if quantile is not None:
        _check_quantile(quantile)  # before the slow part
    ckpt = Path(ckpt)
    out = Path(out) if out is not None else ckpt.with_name(f"stage{density_args.get('stage', 2)}.ckpt")
    if out.resolve() == ckpt.resolve():
        raise ValueError(f"out={out} is the input checkpoint: write the fitted one beside it")
    model, _, cfg, _ = load_checkpoint(ckpt)
    if model.flow is None:
        raise ValueError(
            f"checkpoint {ckpt} has no flow (loss={cfg['loss'].get('baseline')}): nothing to combine"
        )
    args = {**DEFAULTS, **density_args}
    unknown = sorted(set(args) - set(DEFAULTS))
    if unknown:
        raise ValueError(f"unknown stage density argument(s) {unknown}; known: {sorted(DEFAULTS)}")
    dims = getattr(model.encoder, "level_dims", None)
    if dims is None or not 0 <= int(args["stage"]) < len(dims):
        raise ValueError(f"stage={args['stage']}: the encoder has stages 0..{len(dims or []) - 1}")
    model.stage_flow = None  # the flow's own evidence, also for a checkpoint that has a stage density
    density = StageDensity(in_dim=int(dims[args["stage"]]), **args)
    data_cfg = dict(cfg["data"])
    dm = SceneDataModule.of_run(data_cfg)
    dm.setup("fit")
    files, val = dm.splits["train"][:train_files], dm.splits["val"]
    if not files or not val:
        raise ValueError(f"checkpoint {ckpt}: its data needs training and validation scenes")
    torch.manual_seed(seed)
    features, log_m, _ = stage_rows(model, density, files, data_cfg)
    val_features, val_log_m, val_log_kappa = stage_rows(model, density, val, data_cfg)
    if progress:
        print(f"[vmfcontact.fit_density] {len(files)} training scenes, {len(features)} contacts, "
              f"{features.shape[1]} channels at stage {args['stage']}", flush=True)  # fmt: skip
    fit_stage_density(density, features, log_m, steps, rows, lr, seed, progress, (val_features, val_log_m))
    offset = 0.0
    if quantile is not None:  # the certainty budget, on the validation contacts' combined evidence
        with torch.no_grad():
            val_log_p = _log_prob(density.flow, val_features)
            combined = density.combine(val_log_m, val_log_p, *model.flow.log_evidence_range)
        offset = evidence_offset(combined, val_log_kappa, quantile)
        density.evidence_offset = offset
    if progress:
        print(
            f"[vmfcontact.fit_density] evidence offset {offset:+.2f} nats (quantile {quantile})", flush=True
        )
    raw = read_checkpoint(ckpt)
    state = {k: v for k, v in raw["state_dict"].items() if not k.startswith("model.stage_flow.")}
    state.update({f"model.stage_flow.{k}": v for k, v in density.state_dict().items()})
    raw["state_dict"] = state
    config = dict(raw["vmfcontact_config"])
    stage_cfg = {"_target_": TARGET, "in_dim": None, **args, "evidence_offset": offset}
    config["model"] = {**config["model"], "stage_flow": stage_cfg}
    raw["vmfcontact_config"] = config
    raw["vmfcontact_stage_fit"] = dict(
        source=str(ckpt),
        steps=steps,
        train_files=len(files),
        contacts=len(features),
        rows=rows,
        lr=lr,
        seed=seed,
        statistics_files=len(val),
        quantile=quantile,
        evidence_offset=offset,
    )
    with atomic_open(out, "wb") as f:
        torch.save(raw, f)
    return out


def _value(key: str, text: str) -> Any:
    """A stage density argument from the command line."""
    if key in ("stage", "num_blocks", "hidden_dim", "n_modes"):
        return parse_int(text, key, minimum=0 if key == "stage" else 1)
    if key == "latent_dim":
        return None if text.lower() in ("null", "none") else parse_int(text, key, minimum=1)
    if key == "latent_noise":
        return parse_float(text, key)
    if key == "combine" and text not in COMBINES:
        raise ValueError(f"combine must be one of {list(COMBINES)}, got {text!r}")
    if key == "normalization" and text not in NORMALIZATIONS:
        raise ValueError(f"normalization must be one of {list(NORMALIZATIONS)}, got {text!r}")
    return text


def main(argv: list[str] | None = None) -> Path:
    run_keys = ("ckpt", "out", "steps", "train_files", "rows", "lr", "seed", "quantile")
    a = parse_key_values(
        sys.argv[1:] if argv is None else argv,
        (*run_keys, *(k for k in DEFAULTS)),
        required=("ckpt",),
        usage="python -m vmfcontact.fit_density ckpt=PATH [out=PATH] [steps=3000] [stage=2] ...",
    )
    try:
        out = a.get("out")
        if out is not None:
            out = check_output_path(out, "out", (".ckpt",))
        path = fit_density(
            a["ckpt"],
            out,
            steps=parse_int(a.get("steps", "3000"), "steps", minimum=0),
            train_files=parse_int(a.get("train_files", "160"), "train_files", minimum=1),
            rows=parse_int(a.get("rows", "2048"), "rows", minimum=2),
            lr=parse_float(a.get("lr", "1e-3"), "lr"),
            seed=parse_int(a.get("seed", "0"), "seed"),
            progress=True,
            quantile=None
            if a.get("quantile", "").lower() in ("null", "none")
            else parse_float(a.get("quantile", "0.05"), "quantile"),
            **{k: _value(k, v) for k, v in a.items() if k in DEFAULTS},
        )
    except (OSError, ValueError) as e:
        raise SystemExit(f"[vmfcontact.fit_density] error: {e}") from e
    print(f"[vmfcontact.fit_density] wrote {path}")
    return path


if __name__ == "__main__":
    main()
