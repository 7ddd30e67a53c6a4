"""The LightningModule: the paper's schedule, parameter groups, logging of errors and uncertainty."""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any

import lightning as L
import torch
from torch import Tensor
from torchmetrics import MeanMetric
from torchmetrics.classification import BinaryAveragePrecision

from vmfcontact.checkpoint import rng_state, set_rng_state
from vmfcontact.distributions.posterior import SHORT_NAMES
from vmfcontact.distributions.posterior import UNCERTAINTIES as POSTERIOR_UNCERTAINTIES
from vmfcontact.metrics import Sparsification, angular_error_deg, plot_sparsification
from vmfcontact.nn.model import GraspOutput, VmfContact
from vmfcontact.nn.precision import float32_region
from vmfcontact.objective import GraspObjective
from vmfcontact.ops._checks import trusted_inputs

__all__ = ["VmfContactModule", "EvalMetrics", "all_ranks_any"]


def all_ranks_any(flag: Tensor) -> bool:
    """``flag`` (a 0-d bool tensor) OR-ed over the DDP ranks (a collective: every rank must call it);
    the flag itself without a process group. So an error seen on one rank is raised on all of them,
    instead of leaving the others waiting in the next collective."""
    if (
        torch.distributed.is_available()
        and torch.distributed.is_initialized()
        and torch.distributed.get_world_size() > 1
    ):
        t = flag.detach().to(torch.int32).reshape(1)
        if torch.distributed.get_backend() == "gloo":
            t = t.cpu()
        torch.distributed.all_reduce(t, op=torch.distributed.ReduceOp.MAX)
        return bool(t.item())
    return bool(flag)


# uncertainty scores for sparsification (higher = less trustworthy), by the metric keys' short names
UNCERTAINTIES = {SHORT_NAMES[name]: score for name, score in POSTERIOR_UNCERTAINTIES.items()}


class EvalMetrics(torch.nn.Module):
    """Metrics of one evaluation set (validation during training; the test and OOD sets in
    :func:`vmfcontact.evaluate.evaluate_split`).

    ``sync``: pool the states over DDP ranks in ``compute()`` (a collective); False for a single process's
    evaluation while a process group exists (e.g. rank zero's ``evaluate`` after a DDP run).
    ``log_evidence_max``: the upper end of the flow's ``log m`` clamp (nats); with it, ``log_evidence_at_max``
    is the fraction of contacts at that end. Contacts there are tied and rank nothing: a fraction near 1
    is the runaway of the paper configuration (``DensityFlow`` ``detach_loss_input``), where the typical
    contact's log-density rose by 50-120 nats."""

    def __init__(
        self,
        with_flow: bool,
        fractions: list[float] | None,
        sync: bool = True,
        log_evidence_max: float | None = None,
    ) -> None:
        super().__init__()
        kw = {"sync_on_compute": sync}
        self.one_minus_cos = MeanMetric(**kw)
        self.angle_deg = MeanMetric(**kw)
        self.width_mae = MeanMetric(**kw)
        self.score_ap = BinaryAveragePrecision(**kw)
        self.kinds = ["al", "ep", "total"] if with_flow else ["al"]
        self.sparsification = torch.nn.ModuleDict({k: Sparsification(fractions, **kw) for k in self.kinds})
        self.log_evidence = MeanMetric(**kw) if with_flow else None
        self.log_evidence_max = log_evidence_max if with_flow else None
        self.at_max = MeanMetric(**kw) if self.log_evidence_max is not None else None

    @classmethod
    def for_model(cls, model: Any, fractions: list[float] | None, sync: bool = True) -> EvalMetrics:
        """The metrics of ``model``'s (``VmfContactNet``) outputs: with the evidence's, and the upper end of
        its flow's current ``log m`` clamp, where it has a flow."""
        flow = model.flow
        hi = None if flow is None else flow.log_evidence_range[1]
        return cls(flow is not None, fractions, sync, log_evidence_max=hi)

    def update(self, out: GraspOutput, targets: Any, positives: Tensor | None = None) -> None:
        """positives ``(B, N')``: the grasp score's targets (``GraspObjective.score_target``; default:
        matched)."""
        m = targets.matched
        pos = m if positives is None else positives
        self.score_ap.update(out.score.flatten(), pos.flatten().long())
        if m.any():
            direction = out.direction
            cos = (direction * targets.baseline).sum(-1)[m]
            self.one_minus_cos.update(1 - cos)
            err = angular_error_deg(direction[m], targets.baseline[m])
            self.angle_deg.update(err)
            self.width_mae.update((out.width - targets.width).abs()[m])
            for k in self.kinds:
                self.sparsification[k].update(err, UNCERTAINTIES[k](out)[m])
        if self.log_evidence is not None:
            self.log_evidence.update(out.log_evidence.flatten())
        if self.at_max is not None:
            self.at_max.update((out.log_evidence >= self.log_evidence_max).float().flatten())

    def compute(self) -> tuple[dict[str, float], dict[str, dict[str, Tensor]]]:
        """The set's metrics, pooled over DDP ranks. Every metric is computed on every rank, in a fixed order
        (each ``compute()`` is a collective under DDP), whatever the rank's own shard held: the decision
        whether a value is defined is taken on the pooled states, so a rank without a matched contact stays
        in step with the others."""
        vals: dict[str, float] = {}
        curves: dict[str, dict[str, Tensor]] = {}
        with warnings.catch_warnings():  # compute() before update() on a rank with an empty shard: expected
            warnings.filterwarnings("ignore", message=".*compute.*before.*update.*")
            warnings.filterwarnings("ignore", message=".*No positive samples.*")
            for name, metric in (
                ("one_minus_cos", self.one_minus_cos),
                ("angle_deg", self.angle_deg),
                ("width_mae", self.width_mae),
            ):
                vals[name] = float(metric.compute())  # NaN (0 / 0) when no rank had a matched contact
            # AP is undefined without a positive (matched) contact; one_minus_cos is updated exactly when
            # there is one
            ap = float(self.score_ap.compute())
            vals["score_ap"] = math.nan if math.isnan(vals["one_minus_cos"]) else ap
            if self.log_evidence is not None:
                vals["log_evidence"] = float(self.log_evidence.compute())
            if self.at_max is not None:
                vals["log_evidence_at_max"] = float(self.at_max.compute())
            for k in self.kinds:
                r = self.sparsification[k].compute()
                vals[f"ausc_{k}"], vals[f"ause_{k}"] = float(r["ausc"]), float(r["ause"])
                # the part of the random-to-oracle gap the ranking closes
                vals[f"gap_{k}"] = float(r["gap_closed"])
                curves[k] = r
        return vals, curves

    def reset(self) -> None:
        for m in self.modules():
            if hasattr(m, "reset") and m is not self:
                m.reset()


class VmfContactModule(L.LightningModule):
    """Trains :class:`VmfContact` with :class:`GraspObjective`.

    Args:
        model, objective: the network and the loss.
        lr: backbone, heads and reconstruction (paper 1e-4); flow_lr: the flow (paper 3e-4); weight_decay.
        scheduler: ``cosine`` (over ``max_steps``), ``plateau`` (on ``val/loss``) or ``none``.
        max_steps: for the cosine schedule. lipschitz_iterations: power iterations after each step.
        fractions: sparsification fraction grid (None: the authors' 0, 0.05, ..., 0.95).
        plot_dir: where validation sparsification plots (PNG) go (None: the logger's directory).
        num_logged_clouds: predicted-grasp point clouds sent to wandb each validation epoch.
    """

    def __init__(
        self,
        model: VmfContact,
        objective: GraspObjective,
        lr: float = 1e-4,
        flow_lr: float = 3e-4,
        weight_decay: float = 0.0,
        scheduler: str = "cosine",
        max_steps: int = 100_000,
        lipschitz_iterations: int = 5,
        fractions: list[float] | None = None,
        plot_dir: str | None = None,
        num_logged_clouds: int = 2,
    ) -> None:
        super().__init__()
        if scheduler not in ("cosine", "plateau", "none"):
            raise ValueError(f"scheduler must be cosine, plateau or none, got {scheduler!r}")
        if objective.uses_flow and model.flow is None:
            raise ValueError("loss 'bayes' needs a flow in the model (model.flow is None)")
        self.model, self.objective = model, objective
        self.lr, self.flow_lr, self.weight_decay = lr, flow_lr, weight_decay
        self.scheduler_name, self.max_steps = scheduler, max_steps
        self.lipschitz_iterations = lipschitz_iterations
        self.plot_dir, self.num_logged_clouds = plot_dir, num_logged_clouds
        # validation only: the test and OOD sets are evaluated after training by vmfcontact.evaluate (one
        # loop, on rank zero), which also scores OOD detection per object and per scene
        self.eval_metrics = torch.nn.ModuleDict({"val": EvalMetrics.for_model(model, fractions)})
        self.final_metrics: dict[str, dict[str, float]] = {}
        self.run_config: dict | None = None  # the composed Hydra config, stored in checkpoints
        self.start_step = 0  # the step training (re)started from
        self._eval_rng: dict[str, Any] | None = None  # training's RNG states while evaluating
        # RNG states of a loaded checkpoint, applied at train start
        self._resume_rng: dict[str, Any] | None = None
        self._pending_plots: list[tuple[dict, Path, str]] = []  # validation PNGs, written at the end of fit
        self._scaler_skips = 0  # consecutive GradScaler overflow steps (16-mixed)
        # training with a density fit of its own (DensityFlow.fits_separately): the flow's first pass runs on
        # the matched contacts only (~a quarter of them), the only ones whose evidence enters a loss. The
        # loss and its gradients are those of a pass over every contact (tests/test_train.py), at the cost of
        # one host sync per step (the number of matched contacts); False: every contact (e.g. to compare)
        self.evidence_on_matched = True
        self.save_hyperparameters(ignore=["model", "objective"])

    # ------------------------------------------------------------------------------------ forward
    def forward(self, batch: dict[str, Tensor]) -> GraspOutput:
        return self.model(batch["points"], batch["normals"])

    def step_loss(
        self, batch: dict[str, Tensor], step: int | None = None
    ) -> tuple[Tensor, dict[str, Tensor], GraspOutput, Any]:
        """The one step of training and evaluation: the forward pass and the objective on ``batch``.

        step: the global step that decides which parts are active (the flow and the reconstruction after
        pre-training); default the trainer's ``global_step`` (a loop outside a Trainer passes its own).
        Returns ``(loss, parts, out, targets)``: the total loss, its unweighted parts, the model's
        ``GraspOutput`` (float32) and the matched ``GraspTargets``.
        """
        step = self.global_step if step is None else int(step)
        use_flow = self.model.flow is not None and (not self.training or self.objective.flow_active(step))
        use_rec = self.model.folding is not None and self.objective.reconstruction_active(step)
        found: list[Any] = []  # the targets, when the evidence is computed at the matched contacts only

        def matched(o: GraspOutput) -> Tensor:
            found.append(self.objective.targets(o, batch))
            return found[-1].matched

        sparse = (
            use_flow
            and self.training
            and self.evidence_on_matched
            and self.model.stage_flow is None
            and self.model.flow.fits_separately
        )
        out = self.model(
            batch["points"],
            batch["normals"],
            use_flow=use_flow,
            use_folding=use_rec,
            evidence_rows=matched if sparse else None,
        )
        # the losses (vMF log-normalisers, Chamfer) in float32 under autocast; their value checks skipped: the
        # inputs are the model's outputs and scene files checked when loaded (training_step tests the loss)
        with float32_region(batch["points"]), trusted_inputs():
            out = out.float32()
            flow_loss = None
            if use_flow and self.training:  # the flow's KL term (its input detached unless configured)
                flow_loss = self.model.flow.density_loss(out.features, out.log_density)
            if flow_loss is not None and out.stage_log_density is not None:  # the stage density's own NLL
                flow_loss = flow_loss - out.stage_log_density.mean()
            loss, parts, targets = self.objective(out, batch, step, flow_loss, found[0] if found else None)
        return loss, parts, out, targets

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        if self.run_config is not None:
            checkpoint["vmfcontact_config"] = self.run_config
        # the global RNG states as training left them (evaluation runs on a fork, see _fork_rng)
        checkpoint["vmfcontact_rng"] = rng_state() if self._eval_rng is None else self._eval_rng

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        self._resume_rng = checkpoint.get("vmfcontact_rng")

    # validation (and its sanity check) draws from a fixed seed and leaves training's RNG
    # untouched, so evaluating does not change the training that follows and a resumed run matches an
    # uninterrupted one
    EVAL_SEED = 12345

    def _fork_rng(self) -> None:
        if self._eval_rng is None:
            self._eval_rng = rng_state()
            torch.manual_seed(self.EVAL_SEED)

    def _join_rng(self) -> None:
        if self._eval_rng is not None:
            set_rng_state(self._eval_rng)
            self._eval_rng = None

    def on_validation_start(self) -> None:
        self._fork_rng()

    def on_validation_end(self) -> None:
        self._join_rng()

    # ----------------------------------------------------------------------------------- training
    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        loss, parts, _, _ = self.step_loss(batch)
        # every rank raises together (none waits in backward's all-reduce)
        if all_ranks_any(~torch.isfinite(loss)):
            bad = [k for k, v in parts.items() if not torch.isfinite(v)]
            where = f" on this rank ({bad})" if bad else " on another DDP rank"
            raise FloatingPointError(
                f"non-finite training loss at step {self.global_step} (batch {batch_idx}){where}. "
                "Check the input clouds for NaN/inf and lower the learning rate; nothing was applied from "
                "this batch."
            )
        bs = batch["points"].shape[0]
        self.log("train/loss", loss, prog_bar=True, batch_size=bs)
        for k, v in parts.items():
            self.log(f"train/{k}", v, batch_size=bs)
        return loss

    # consecutive steps GradScaler (16-mixed) may skip for non-finite gradients before the run is declared
    # diverged: each skip halves the loss scale, so 30 skips take the default 2**16 to 2**-14 (an overflow is
    # then not the cause)
    MAX_SCALER_SKIPS = 30

    def _grad_scaler(self) -> Any:
        """The precision plugin's GradScaler (``16-mixed``), or None."""
        trainer = self._trainer
        plugin = (
            getattr(getattr(trainer, "strategy", None), "precision_plugin", None)
            if trainer is not None
            else None
        )
        return getattr(plugin, "scaler", None)

    def on_before_optimizer_step(self, optimizer: torch.optim.Optimizer) -> None:
        """Refuse to apply non-finite gradients (clipping would spread them into every weight).

        With a GradScaler (``16-mixed``) the gradients here are unscaled; non-finite ones are the overflow
        steps the scaler expects: it skips that update and lowers its scale, so they are let through, unless
        :attr:`MAX_SCALER_SKIPS` steps in a row overflow."""
        grads = [p.grad for p in self.parameters() if p.grad is not None]
        if not grads or bool(torch.isfinite(torch.stack(torch._foreach_norm(grads, 1.0))).all()):
            self._scaler_skips = 0
            # one fused test; an L1 norm overflowing on finite entries falls through to the exact test below
            return
        bad = [
            n for n, p in self.named_parameters() if p.grad is not None and not torch.isfinite(p.grad).all()
        ]
        if not bad:
            self._scaler_skips = 0
            return
        scaler = self._grad_scaler()
        if scaler is not None:
            self._scaler_skips += 1
            if self._scaler_skips <= self.MAX_SCALER_SKIPS:
                return  # GradScaler.step skips this update (its found-inf check) and lowers the scale
            raise FloatingPointError(
                f"non-finite gradients in {self._scaler_skips} consecutive steps up to step "
                f"{self.global_step} under 16-mixed (loss scale now {scaler.get_scale():.3g}), e.g. in "
                f"{bad[:3]}; lower the learning rate or use trainer.precision=bf16-mixed or 32-true."
            )
        raise FloatingPointError(
            f"non-finite gradients at step {self.global_step} in {len(bad)} parameter(s), e.g. {bad[:3]}; "
            "the update was not applied. Lower the learning rate (optim.lr / optim.flow_lr) or check the "
            "inputs."
        )

    def on_train_start(self) -> None:
        self.start_step = int(self.global_step)
        if self._resume_rng is not None:  # resumed: continue the RNG streams where the checkpoint left them
            set_rng_state(self._resume_rng)
            self._resume_rng = None

    def optimizer_step(self, *args: Any, **kwargs: Any) -> None:
        """The optimiser step, then the flow's Lipschitz power iterations (before any checkpoint of this
        step)."""
        super().optimizer_step(*args, **kwargs)
        if self.model.flow is not None:
            self.model.flow.update_lipschitz(self.lipschitz_iterations)
            if self.model.stage_flow is not None:
                self.model.stage_flow.flow.update_lipschitz(self.lipschitz_iterations)

    def configure_optimizers(self):
        g = self.model.parameter_groups()
        groups = [{"params": g["backbone"] + g["reconstruction"], "lr": self.lr, "name": "backbone"}]
        if g["flow"]:
            groups.append({"params": g["flow"], "lr": self.flow_lr, "name": "flow"})
        opt = torch.optim.AdamW(groups, weight_decay=self.weight_decay, foreach=True)
        if self.scheduler_name == "cosine":
            sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, self.max_steps), eta_min=0.0)
            return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}
        if self.scheduler_name == "plateau":
            sched = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, factor=0.5, patience=3)
            return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "monitor": "val/loss"}}
        return opt

    # --------------------------------------------------------------------------------- evaluation
    def _eval_step(self, split: str, batch: dict[str, Tensor]) -> GraspOutput:
        loss, _, out, targets = self.step_loss(batch)
        # synchronised: the plateau scheduler monitors val/loss, and every rank must step its learning rate
        # alike
        self.log(
            f"{split}/loss",
            loss,
            batch_size=batch["points"].shape[0],
            add_dataloader_idx=False,
            sync_dist=True,
        )
        self.eval_metrics[split].update(out, targets, self.objective.score_target(targets))
        return out

    def validation_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        out = self._eval_step("val", batch)
        if batch_idx == 0:
            self._last_val = (batch, out)

    def _finish(self, split: str) -> dict[str, dict[str, Tensor]]:
        vals, curves = self.eval_metrics[split].compute()
        for k, v in vals.items():
            self.log(f"{split}/{k}", v, sync_dist=False)  # already pooled over the ranks by compute()
        self.final_metrics[split] = vals
        self.eval_metrics[split].reset()
        return curves

    def on_validation_epoch_end(self) -> None:
        curves = self._finish("val")
        if self.trainer.sanity_checking:
            return
        self._log_pictures(curves)

    def on_fit_end(self) -> None:
        self.write_pending_plots()

    def on_exception(self, exception: BaseException) -> None:
        self.write_pending_plots()

    def write_pending_plots(self) -> None:
        """Write the validation sparsification PNGs deferred by training (``plots/`` of the run directory)."""
        if self._trainer is not None and not self.trainer.is_global_zero:
            self._pending_plots.clear()  # rank zero draws them (the curves are pooled over ranks: the same)
            return
        while self._pending_plots:
            _plot_file(*self._pending_plots.pop(0))

    def _log_pictures(self, curves: dict[str, dict[str, Tensor]]) -> None:
        if not curves or not len(curves["al"]["curve"]) or torch.isnan(curves["al"]["curve"]).all():
            return
        if not self.trainer.is_global_zero:  # one writer per file; the pooled curves are alike on every rank
            return
        out_dir = Path(self.plot_dir or (self.trainer.log_dir or "."))
        path = out_dir / "plots" / f"sparsification_step{self.global_step:07d}.png"
        title = f"val sparsification (step {self.global_step})"
        wandb_run = _wandb_run(self.logger)
        if wandb_run is None:  # a file only: drawn after training, off the training loop (~0.1 s each)
            self._pending_plots.append(
                ({k: {n: v.detach().cpu() for n, v in r.items()} for k, r in curves.items()}, path, title)
            )
            return
        _plot_file(curves, path, title)
        import wandb

        logs: dict[str, Any] = {"val/sparsification": wandb.Image(str(path))}
        batch, out = getattr(self, "_last_val", (None, None))
        if out is not None:
            for i in range(min(self.num_logged_clouds, out.contacts.shape[0])):
                logs[f"val/grasps_{i}"] = wandb.Object3D(_grasp_cloud(batch["points"][i], out, i))
        wandb_run.log(logs, step=self.global_step)


def _plot_file(curves: dict[str, dict[str, Tensor]], path: Path, title: str) -> None:
    import matplotlib.pyplot as plt

    plt.close(plot_sparsification(curves, path, title=title, ylabel="angular error (deg)"))


def _wandb_run(logger: Any):
    from lightning.pytorch.loggers import WandbLogger

    loggers = logger if isinstance(logger, list) else [logger]
    for lg in loggers:
        if isinstance(lg, WandbLogger):
            return lg.experiment
    return None


def _grasp_cloud(points: Tensor, out: GraspOutput, i: int, max_points: int = 4000):
    """(K, 6) xyz + rgb: the scene in grey, contacts coloured by score (red low, green high)."""
    import numpy as np

    p = points[:max_points].detach().cpu().numpy()
    scene = np.c_[p, np.full((len(p), 3), 128.0)]
    c = out.contacts[i].detach().cpu().numpy()
    s = out.score[i].detach().cpu().numpy()[:, None]
    cols = np.c_[255 * (1 - s), 255 * s, np.zeros_like(s)]
    return np.r_[scene, np.c_[c, cols]].astype(np.float32)
