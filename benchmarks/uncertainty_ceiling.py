"""What could this model's uncertainty achieve? Ceilings of a trained checkpoint, side by side.

    python benchmarks/uncertainty_ceiling.py --ckpt results/cpu_runs/cpu/checkpoints/last.ckpt \
        --ood data/cache/cpu_blobs data/cache/cpu_egad

**Sparsification.** On the test split's matched contacts: the gap fraction (``metrics.sparsification``'s
``gap_closed``) of the aleatoric, epistemic and total rankings, and the same for a *calibrated* model with the
same concentrations: errors drawn from ``vMF(mu, kappa)`` with this model's kappa, ranked by that kappa (mean
of 5 draws). A perfectly calibrated likelihood with this spread of kappa closes that much of the gap and no
more; a higher fraction needs a more discriminative kappa, not a better ranking rule.

The ``local labels`` rows measure what the labels allow. A contact's target is its nearest consistent
ground-truth contact within the match radius (``objective.targets``), and which of the grasps the labeller
sampled around it is nearest is chance, not geometry. A learner that knows every local label (the mean
direction of the consistent ground-truth baselines within the radius, each counted once) and ranks by their
mean angle to that direction (its expected error) closes ``local labels: learner`` of its own gap: a ceiling
for a ranking of what can be learnt, against an oracle that also knows the chance part. ``local labels:
spread, model's errors``: the model's errors ranked by that spread (how much of the model's gap the label
ambiguity alone explains).

The ``epistemic ceiling: kNN <layer>`` rows rank the same contacts by the kNN distance of a layer (below): how
much of the gap *any* density of that layer closes in distribution, where novelty and error need not meet.

**OOD detection.** The flow's evidence can only separate unfamiliar objects if the features it models do. This
prints, for the
held-out test scenes of the checkpoint's ``data_dir`` against each OOD folder, the AUROC (OOD positive) per
contact and per scene (mean over the scene's object contacts) of:

* ``flow -log m``: the model's own evidence (what ``vmfcontact.evaluate`` reports);
* ``kNN <layer>``: the mean distance to the 10 nearest training contacts (standardised features, ``--train``
  training scenes), a non-parametric density estimate (a flow on the same features is not expected to do
  better: it sees the same information through a smoother model). Layers: ``features`` (the
  contact features the heads and the flow see), ``stage<i>`` (the encoder's set-abstraction stages, taken at
  each contact's nearest stage point), ``surface``
  (:func:`vmfcontact.geometry.descriptors.local_shape_descriptor`
  of the input cloud: a parameter-free description of the local geometry);
* ``-log kappa`` (the likelihood's aleatoric concentration) and ``error`` (the true angular error of matched
  contacts: the oracle of "the model finds these objects harder").

Read it as a ceiling: if no kNN row separates, a density model on those features is unlikely to, whatever
the flow.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import torch
from torch import Tensor

from vmfcontact.checkpoint import load_checkpoint
from vmfcontact.data.datamodule import SceneDataModule
from vmfcontact.distributions import vmf
from vmfcontact.evaluate import evaluation_loader
from vmfcontact.geometry.descriptors import local_shape_descriptor
from vmfcontact.grasp import consistent_candidates
from vmfcontact.metrics import angular_error_deg, sparsification
from vmfcontact.metrics.ood import ContactScores, detect
from vmfcontact.ops import gather_points, knn

torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))


@torch.no_grad()
def collect(
    model, objective, files: list[Path], data_cfg: dict, seed: int = 0
) -> tuple[dict[str, Tensor], ContactScores]:
    """Per-contact layers ``{name: (M, C)}`` of object contacts and the model's own scores."""
    enc, stages = model.encoder, {}
    hooks = []
    for i, stage in enumerate(getattr(enc, "stages", [])):
        hooks.append(stage[0].register_forward_hook(lambda m, a, o, i=i: stages.__setitem__(f"p{i}", o[0])))
        hooks.append(
            stage[-1].register_forward_hook(
                lambda m, a, o, i=i: stages.__setitem__(f"f{i}", o[1] if isinstance(o, tuple) else o)
            )
        )
    torch.manual_seed(seed)
    layers: dict[str, list[Tensor]] = {}
    scores = ContactScores()
    for batch in evaluation_loader(files, data_cfg, 8):
        out = model(batch["points"], batch["normals"], use_folding=False)
        t = objective.targets(out, batch)
        ids = torch.gather(batch["point_object_ids"], 1, out.index)
        err = torch.where(t.matched, angular_error_deg(out.direction, t.baseline), torch.nan)
        label_err, label_spread = local_label_learner(out, batch, t, objective)
        own = {
            "-log kappa": -out.kappa.log(),
            "error": err,
            "label error": label_err,
            "label spread": label_spread,
            "kappa": out.kappa,
            "total": out.total_uncertainty,
        }
        if out.log_evidence is not None:
            own["flow -log m"] = -out.log_evidence
        scores.add(own, ids)
        on = ids >= 0
        feats = {
            "features": out.features,
            "surface": local_shape_descriptor(
                batch["points"], batch["normals"], out.index, (0.005, 0.01, 0.02)
            ),
        }
        for i in range(len(stages) // 2):
            _, nearest = knn(stages[f"p{i}"], out.contacts, 1)
            feats[f"stage{i}"] = gather_points(stages[f"f{i}"], nearest[..., 0])
        for k, v in feats.items():
            layers.setdefault(k, []).append(v[on])
    for h in hooks:
        h.remove()
    return {k: torch.cat(v) for k, v in layers.items()}, scores


def local_label_learner(out, batch: dict[str, Tensor], t, objective) -> tuple[Tensor, Tensor]:
    """The local-label learner at each contact ``(B, M)``: its error against the contact's target (degrees;
    NaN where unmatched) and its expected error (the mean angle of the consistent ground-truth baselines
    within the match radius to their normalised mean direction; NaN where none)."""
    gt = batch["grasp_contacts"]
    if gt.shape[1] == 0:
        nan = torch.full(out.contacts.shape[:2], torch.nan)
        return nan, nan
    _, _, nb, ok = consistent_candidates(  # the entries match_grasps would accept, up to 32 per contact
        out.contacts, gt, batch["grasp_baselines"], batch["grasp_mask"], objective.match_radius,
        out.prior_direction, objective.match_max_angle_deg,
    )  # fmt: skip
    mean = torch.nn.functional.normalize((nb * ok[..., None]).sum(2), dim=-1)
    angle = angular_error_deg(mean.unsqueeze(2).expand_as(nb), nb)  # (B, M, k)
    spread = (angle * ok).sum(-1) / ok.sum(-1).clamp(min=1)
    spread = torch.where(ok.any(-1), spread, torch.nan)
    err = torch.where(t.matched, angular_error_deg(mean, t.baseline), torch.nan)
    return err, spread


def sparsification_ceiling(
    scores: ContactScores, densities: dict[str, Tensor] | None = None, draws: int = 5, seed: int = 0
) -> None:
    """Print the gap fractions of the model's rankings, of a calibrated model with the same kappa, and of
    ranking by each ``densities`` entry (a kNN distance ``(M,)`` per object contact, in ``scores``' order):
    what an epistemic score computed from that layer could close."""
    cat = lambda name: torch.cat(scores.scores[name]).double()  # noqa: E731
    err, kappa = cat("error"), cat("kappa")
    ok = torch.isfinite(err)
    err, kappa = err[ok], kappa[ok]
    rows = [("aleatoric (-kappa)", -kappa), ("total", cat("total")[ok])]
    if "flow -log m" in scores.scores:
        rows.insert(1, ("epistemic (-log m)", cat("flow -log m")[ok]))
    rows += [(f"epistemic ceiling: kNN {n}", d.double()[ok]) for n, d in (densities or {}).items()]
    print(
        f"\n### Sparsification, test split ({len(err)} matched object contacts, mean error "
        f"{float(err.mean()):.1f} deg)\n"
    )
    print("| ranking | AUSC | AUSE | gap closed |\n|---|---|---|---|")
    for name, u in rows:
        r = sparsification(err, u)
        print(f"| {name} | {float(r['ausc']):.2f} | {float(r['ause']):.2f} | {float(r['gap_closed']):.3f} |")
    g = torch.Generator().manual_seed(seed)
    pole = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand(len(kappa), 3).contiguous()
    sims = [angular_error_deg(vmf.sample(pole, kappa, 1, generator=g)[0], pole) for _ in range(draws)]
    gaps = [float(sparsification(e, -kappa)["gap_closed"]) for e in sims]
    mean_sim = float(torch.stack(sims).mean())
    print(
        f"| calibrated kappa (errors ~ vMF(kappa), mean {mean_sim:.1f} deg) | | | "
        f"{sum(gaps) / len(gaps):.3f} |"
    )
    if "label error" in scores.scores:
        lerr, spread = cat("label error")[ok], cat("label spread")[ok]
        r = sparsification(lerr, spread)
        print(
            f"| local labels: learner (mean error {float(lerr.mean()):.1f} deg), ranked by the spread | "
            f"{float(r['ausc']):.2f} | {float(r['ause']):.2f} | {float(r['gap_closed']):.3f} |"
        )
        r = sparsification(err, spread)
        print(
            f"| local labels: spread, model's errors | {float(r['ausc']):.2f} | {float(r['ause']):.2f} | "
            f"{float(r['gap_closed']):.3f} |"
        )


def knn_distance(train: Tensor, query: Tensor, k: int = 10, chunk: int = 2048, skip: int = 0) -> Tensor:
    """Mean Euclidean distance ``(Q,)`` from each query row to its k nearest training rows (standardised),
    after the ``skip`` nearest (1: the query rows are the training rows, each its own nearest)."""
    mu, sd = train.mean(0), train.std(0) + 1e-6
    a, q = (train - mu) / sd, (query - mu) / sd
    return torch.cat(
        [
            torch.cdist(q[i : i + chunk], a).topk(k + skip, largest=False).values[:, skip:].mean(1)
            for i in range(0, len(q), chunk)
        ]
    )


def typical_knn_distance(train: Tensor, k: int = 10) -> float:
    """The mean kNN distance of the training rows among themselves (each row's own zero left out): the scale
    that makes the kNN distances of different layers comparable."""
    return float(knn_distance(train, train, k, skip=1).mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", required=True)
    ap.add_argument("--ood", nargs="+", required=True, help="OOD scene folders")
    ap.add_argument("--data-dir", default=None, help="default: the checkpoint's data.data_dir")
    ap.add_argument("--train", type=int, default=160, help="training scene files for the kNN reference")
    ap.add_argument(
        "--combine",
        nargs="*",
        default=[],
        help="layer groups scored together: features+stage2 sums their kNN distances, max:features+stage2 "
        "takes the largest, each distance over its layer's typical one (see --scale)",
    )
    ap.add_argument(
        "--scale",
        choices=("train", "val"),
        default="train",
        help="a layer's typical kNN distance: among the training rows (each own nearest left out), or the "
        "median distance of the validation split's contacts (held-out scenes, like the test split)",
    )
    ap.add_argument(
        "--dump",
        default=None,
        help="a .pt file: every score of every object contact and its scene, {set: {score: (M,), 'scene': "
        "(M,)}}, for combinations offline",
    )
    args = ap.parse_args()
    dumped: dict[str, dict[str, Tensor]] = {}
    model, objective, cfg, step = load_checkpoint(args.ckpt)
    dc = dict(cfg["data"])
    dm = SceneDataModule.of_run(dc, args.data_dir)
    dm.setup("fit")
    dm.setup("test")
    ref, _ = collect(model, objective, dm.splits["train"][: args.train], dc)
    test_layers, test_scores = collect(model, objective, dm.splits["test"], dc)
    print(
        f"checkpoint {args.ckpt} (step {step}); kNN reference: {args.train} training scene files, "
        f"{len(ref['features'])} object contacts; test: {len(dm.splits['test'])} files"
    )
    test_dists = {n: knn_distance(ref[n], test_layers[n]) for n in ref}  # also the ID side of every OOD set
    sparsification_ceiling(test_scores, test_dists)
    groups = {g: g.removeprefix("max:").split("+") for g in args.combine}
    used = {n for names in groups.values() for n in names}
    unknown = sorted(used - set(ref))
    if unknown:
        ap.error(f"--combine: unknown layer(s) {unknown}; known: {sorted(ref)}")
    if (args.scale == "val" and used) or args.dump:
        val_layers, val_scores = collect(model, objective, dm.splits["val"], dc)
    if args.dump:  # the validation split's contacts: held-out scenes to standardise scores on
        dumped["val"] = {
            "scene": torch.cat(val_scores.scene),
            **{n: torch.cat(v) for n, v in val_scores.scores.items()},
            **{f"kNN {n} ({ref[n].shape[1]}-d)": knn_distance(ref[n], val_layers[n]) for n in ref},
        }
    if args.scale == "val" and used:
        scale = {n: float(knn_distance(ref[n], val_layers[n]).median()) for n in used}
    else:
        scale = {n: typical_knn_distance(ref[n]) for n in used}
    if scale:
        print(
            "typical kNN distances of the training rows: "
            + ", ".join(f"{n} {v:.3f}" for n, v in scale.items())
        )
    for s in (test_scores,):
        for name in ("kappa", "total", "label error", "label spread"):
            del s.scores[name]
    for d in args.ood:
        files = sorted(Path(d).glob("scene_*.npz"))
        ood_layers, ood_scores = collect(model, objective, files, dc)
        for name in ("kappa", "total", "label error", "label spread"):
            del ood_scores.scores[name]
        for scores, layers in ((test_scores, test_layers), (ood_scores, ood_layers)):
            dists = test_dists if scores is test_scores else {n: knn_distance(ref[n], layers[n]) for n in ref}
            for name, dist in dists.items():
                scores.scores.setdefault(f"kNN {name} ({ref[name].shape[1]}-d)", []).append(dist)
            for group, names in groups.items():
                ratios = torch.stack([dists[n] / scale[n] for n in names])
                how = "max" if group.startswith("max:") else "sum"
                dist = ratios.amax(0) if how == "max" else ratios.sum(0)
                scores.scores.setdefault(f"kNN {group} ({how} over typical, {args.scale})", []).append(dist)
        # the kNN scores were added as one block each, in the order the contacts were collected
        print(
            f"\n### {Path(d).name} ({len(files)} files) vs test\n\n| score | AUROC per contact | AUROC per "
            "scene |\n|---|---|---|"
        )
        for name in ood_scores.scores:
            det = detect(test_scores, ood_scores, name)
            print(f"| {name} | {det['per_contact']['auroc']:.3f} | {det['per_scene']['auroc']:.3f} |")
            for set_name, s in (("test", test_scores), (Path(d).name, ood_scores)):
                dumped.setdefault(set_name, {"scene": torch.cat(s.scene)})[name] = torch.cat(s.scores[name])
        for s in (test_scores, ood_scores):  # drop this set's kNN scores before the next OOD folder
            for name in [n for n in s.scores if n.startswith("kNN")]:
                del s.scores[name]
    if args.dump:
        torch.save(dumped, args.dump)


if __name__ == "__main__":
    main()
