"""Training entry: compose the model from the Hydra config, fit, evaluate (``vmfcontact.evaluate``), write
``metrics.json``.

``python -m vmfcontact.train <overrides>`` (or ``train.py`` at the repository root) runs :func:`main`, which
calls :func:`run`; ``vmfcontact/conf/train.yaml`` lists every option.
"""

from __future__ import annotations

import json
import logging
import math
import netrc
import os
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import hydra
import lightning as L
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.errors import InstantiationException
from lightning.pytorch.callbacks import ModelCheckpoint
from omegaconf import DictConfig, OmegaConf

from vmfcontact import CONF_DIR
from vmfcontact.checkpoint import (
    AtomicCheckpointIO,
    CheckpointError,
    build_model,
    read_checkpoint,
    remove_stale_temporaries,
)
from vmfcontact.cli import check_writable_dir
from vmfcontact.io import atomic_write_json, atomic_write_text
from vmfcontact.lit import VmfContactModule
from vmfcontact.nn.model import VmfContact

__all__ = [
    "run",
    "compose_config",
    "wandb_offline_default",
    "check_run_config",
    "check_trainer_config",
    "precision_setup",
    "strategy_setup",
    "resume_checkpoint",
    "launch_rank",
    "ProgressLine",
    "main",
    "TrainConfigError",
]


class TrainConfigError(ValueError):
    """A training option or input that cannot work; the message names the key or file."""


def wandb_offline_default() -> bool:
    """Offline unless the user is logged in (``WANDB_API_KEY`` or a netrc entry) or ``WANDB_MODE`` says
    otherwise."""
    mode = os.environ.get("WANDB_MODE", "").lower()
    if mode in ("offline", "disabled", "dryrun"):
        return True
    if mode == "online" or os.environ.get("WANDB_API_KEY"):
        return False
    try:
        return netrc.netrc().authenticators("api.wandb.ai") is None
    except (FileNotFoundError, netrc.NetrcParseError):
        return True


def compose_config(overrides: list[str], out_dir: str | os.PathLike) -> DictConfig:
    """The config ``python train.py <overrides>`` would run, with its run directory set to ``out_dir``
    (for notebooks and scripts: :func:`run` then behaves as under the CLI)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import open_dict

    with initialize_config_dir(CONF_DIR, version_base="1.3"):
        cfg = compose("train", overrides=list(overrides), return_hydra_config=True)
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(out_dir)
    HydraConfig.instance().set_config(cfg)
    with open_dict(cfg):
        del cfg["hydra"]
    return cfg


def _logger(cfg: DictConfig):
    if not cfg.get("logger") or "_target_" not in cfg.logger:
        return False
    lcfg = OmegaConf.to_container(cfg.logger, resolve=True)
    if lcfg.get("offline", None) == "auto":
        lcfg["offline"] = wandb_offline_default()
    return hydra.utils.instantiate(lcfg)


def _positive_int(cfg: DictConfig, key: str, minimum: int = 1) -> int:
    v = OmegaConf.select(cfg, key)
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise TrainConfigError(f"{key} must be an integer >= {minimum}, got {v!r}")
    return v


def check_run_config(cfg: DictConfig, out_dir: Path) -> None:
    """Refuse options that cannot work before anything is built (one message naming the key)."""
    max_steps = _positive_int(cfg, "max_steps")
    _positive_int(cfg, "pretrain_steps", 0)
    every = cfg.get("checkpoint_every")
    if every is not None:
        _positive_int(cfg, "checkpoint_every")
    _positive_int(cfg, "data.batch_size")
    _positive_int(cfg, "data.num_points")
    if OmegaConf.select(cfg, "trainer.max_steps") not in (None, max_steps):
        raise TrainConfigError(
            f"trainer.max_steps ({cfg.trainer.max_steps}) differs from max_steps ({max_steps}): set "
            "max_steps only"
        )
    ckpt = cfg.get("ckpt_path")
    if ckpt not in (None, "last") and not Path(str(ckpt)).is_file():
        raise TrainConfigError(
            f"ckpt_path={ckpt}: no such checkpoint file (ckpt_path=last resumes this run directory's "
            "last.ckpt)"
        )
    check_writable_dir(out_dir, "run directory (hydra.run.dir)", TrainConfigError)


def resume_checkpoint(ckpt_path: Any, ckpt_dir: Path, module: L.LightningModule) -> str | None:
    """The checkpoint to resume from (None: start at step 0), checked to hold this model's weights.

    ``last`` without a ``last.ckpt`` warns and starts fresh; an explicit path must exist. Raises
    :class:`CheckpointError` naming the file when it is unreadable, unsafe or of another model.
    """
    if ckpt_path is None:
        return None
    if ckpt_path == "last":
        last = ckpt_dir / "last.ckpt"
        if not last.is_file():
            print(
                f"[vmfcontact] warning: ckpt_path=last but {last} does not exist; training starts at step 0",
                file=sys.stderr,
                flush=True,
            )
            return None
        ckpt_path = last
    path = Path(str(ckpt_path))
    ckpt = read_checkpoint(path)
    if "state_dict" not in ckpt or "loops" not in ckpt:
        raise CheckpointError(
            f"checkpoint {path} is not a resumable training checkpoint (no state_dict/loops)"
        )
    want = {k: tuple(v.shape) for k, v in module.state_dict().items()}
    have = {k: tuple(v.shape) for k, v in ckpt["state_dict"].items() if isinstance(v, torch.Tensor)}
    missing, extra = sorted(set(want) - set(have)), sorted(set(have) - set(want))
    shape = sorted(k for k in set(want) & set(have) if want[k] != have[k])
    if missing or extra or shape:
        what = "; ".join(
            f"{name} {keys[:2]}{' ...' if len(keys) > 2 else ''}"
            for name, keys in (("missing", missing), ("unexpected", extra), ("shape differs", shape))
            if keys
        )
        raise CheckpointError(f"checkpoint {path} is of another model or config ({what})")
    return str(path)


PRECISIONS = (
    "32-true",
    "16-mixed",
    "bf16-mixed",
    "16-true",
    "bf16-true",
    "64-true",
    "transformer-engine",
    "32",
    "16",
    "bf16",
    "64",
)  # the last four: Lightning's legacy aliases


def launch_rank() -> int:
    """This process's global rank as its launcher set it (Lightning's DDP children, torchrun, SLURM); 0
    alone."""
    for key in ("RANK", "SLURM_PROCID", "LOCAL_RANK"):
        if os.environ.get(key, "").isdigit():
            return int(os.environ[key])
    return 0


def check_trainer_config(cfg: DictConfig) -> None:
    """Refuse, before anything is built, a trainer that asks for GPUs this torch cannot see, or an unknown
    precision."""
    t = cfg.get("trainer") or {}
    accel = str(t.get("accelerator", "auto")).lower()
    if accel in ("gpu", "cuda"):
        devices = t.get("devices", 1)
        have = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if have == 0:
            build = torch.__version__ + ("" if torch.version.cuda else " (a CPU-only build)")
            raise TrainConfigError(
                f"trainer.accelerator={accel} but torch {build} sees no CUDA GPU; use trainer=cpu, or "
                "install a CUDA "
                "torch (TORCH_VARIANT=cu124 scripts/setup.sh) on a machine with a GPU"
            )
        want = len(devices) if isinstance(devices, (list, tuple)) or OmegaConf.is_list(devices) else devices
        if isinstance(want, int) and not isinstance(want, bool) and want > have:
            raise TrainConfigError(f"trainer.devices={want} but torch sees {have} CUDA GPU(s)")
    precision = t.get("precision")
    if precision is not None and str(precision) not in PRECISIONS:
        raise TrainConfigError(f"trainer.precision={precision!r}: use one of 32-true, 16-mixed, bf16-mixed")


def precision_setup(trainer_cfg: Any) -> tuple[dict[str, Any], list[Any]]:
    """Trainer keyword overrides and plugins for ``trainer.precision``.

    Lightning turns ``16-mixed`` on CPU into ``bf16-mixed``; here it stays float16 autocast with a CPU
    ``GradScaler`` (torch supports both), so a CPU run exercises what a GPU's ``16-mixed`` does
    (overflow steps skipped by the scaler). Elsewhere Lightning's own handling (no overrides)."""
    precision = str(trainer_cfg.get("precision", "32-true"))
    if precision == "16-mixed" and str(trainer_cfg.get("accelerator", "auto")).lower() == "cpu":
        from lightning.pytorch.plugins.precision import MixedPrecision

        return {"precision": None}, [MixedPrecision("16-mixed", "cpu", scaler=torch.amp.GradScaler("cpu"))]
    return {}, []


def strategy_setup(trainer_cfg: Any, model: VmfContact) -> dict[str, Any]:
    """Trainer keyword overrides for ``trainer.strategy``: plain ``ddp`` becomes
    ``DDPStrategy(find_unused_parameters=True)`` when the model has a flow or a FoldingNet head, which get no
    gradient before ``pretrain_steps`` (DDP's reducer refuses unused parameters otherwise, at step 2)."""
    if str(trainer_cfg.get("strategy", "auto")) == "ddp" and (
        model.flow is not None or model.folding is not None
    ):
        from lightning.pytorch.strategies import DDPStrategy

        return {"strategy": DDPStrategy(find_unused_parameters=True)}
    return {}


def _duration(seconds: float) -> str:
    """``42s``, ``9m``, ``1h05m``."""
    if not math.isfinite(seconds):
        return "?"
    if seconds < 60:
        return f"{seconds:.0f}s"
    if seconds < 3600:
        return f"{seconds / 60:.0f}m"
    return f"{int(seconds // 3600)}h{int(seconds % 3600 // 60):02d}m"


class ProgressLine(L.Callback):
    """Training progress as one printed line every ``every`` optimiser steps (for runs without Lightning's
    progress bar, e.g. logs and the presets): ``step 500/7500  loss 1.23  12.3 steps/s  eta 9m``; validation
    runs say when they start and how long they took. Rank zero only."""

    def __init__(self, every: int) -> None:
        self.every = max(1, int(every))
        self._t0, self._step0, self._last, self._eval_t0 = 0.0, 0, -1, 0.0

    @staticmethod
    def _print(trainer: L.Trainer, text: str) -> None:
        if trainer.is_global_zero:
            print(f"[vmfcontact] {text}", flush=True)

    def on_train_start(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        self._t0, self._step0 = time.perf_counter(), trainer.global_step
        self._print(trainer, f"training: step {trainer.global_step}/{trainer.max_steps}")

    def on_train_batch_end(
        self, trainer: L.Trainer, module: L.LightningModule, outputs: Any, batch: Any, batch_idx: int
    ) -> None:
        step, total = trainer.global_step, trainer.max_steps
        if step == self._last or (step % self.every and step != total):
            return
        self._last = step
        elapsed = time.perf_counter() - self._t0
        rate = (step - self._step0) / elapsed if elapsed > 0 else float("nan")
        eta = (total - step) / rate if rate > 0 else float("nan")
        loss = outputs.get("loss") if isinstance(outputs, dict) else outputs
        shown = f"  loss {float(loss):.4g}" if isinstance(loss, torch.Tensor) else ""
        self._print(trainer, f"step {step}/{total}{shown}  {rate:.2f} steps/s  eta {_duration(eta)}")

    def _eval_start(self, trainer: L.Trainer, what: str) -> None:
        if not trainer.sanity_checking:
            self._eval_t0 = time.perf_counter()
            self._print(trainer, f"{what} at step {trainer.global_step} ...")

    def _eval_end(self, trainer: L.Trainer, what: str) -> None:
        if not trainer.sanity_checking:
            self._print(trainer, f"{what} done in {_duration(time.perf_counter() - self._eval_t0)}")

    def on_validation_start(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        self._eval_start(trainer, "validation")

    def on_validation_end(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        self._eval_end(trainer, "validation")


def _clean(d: dict[str, float]) -> dict[str, float | None]:
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()}


def run(cfg: DictConfig) -> dict[str, Any]:
    """Train (or resume) one configuration; returns what it writes to ``<run dir>/metrics.json``."""
    t0 = time.time()
    out_dir = (
        Path(HydraConfig.get().runtime.output_dir)
        if HydraConfig.initialized()
        else Path(cfg.get("out_dir", "."))
    )
    check_run_config(cfg, out_dir)
    check_trainer_config(cfg)
    L.seed_everything(cfg.seed, workers=True)
    model, objective = build_model(cfg)
    module = VmfContactModule(
        model,
        objective,
        lr=cfg.optim.lr,
        flow_lr=cfg.optim.flow_lr,
        weight_decay=cfg.optim.weight_decay,
        scheduler=cfg.optim.scheduler,
        max_steps=cfg.max_steps,
        lipschitz_iterations=cfg.optim.lipschitz_iterations,
        plot_dir=str(out_dir),
    )
    module.run_config = OmegaConf.to_container(cfg, resolve=True)
    try:
        datamodule = hydra.utils.instantiate(cfg.data, _convert_="all")
    except InstantiationException as e:
        raise TrainConfigError(str(e.__cause__ or e).splitlines()[0]) from e
    datamodule.prepare_data()
    datamodule.setup("fit")  # finds missing or bad scene files now, not mid-training
    ckpt_dir = out_dir / "checkpoints"
    for stale in remove_stale_temporaries(ckpt_dir) if launch_rank() == 0 else ():  # rank 0 owns the files
        print(
            f"[vmfcontact] removed {stale}, left by a run killed while writing a checkpoint", file=sys.stderr
        )
    ckpt_path = resume_checkpoint(cfg.get("ckpt_path"), ckpt_dir, module)
    every = min(int(cfg.get("checkpoint_every") or 500), int(cfg.max_steps))
    checkpoint = ModelCheckpoint(dirpath=ckpt_dir, save_last=True, save_top_k=0, every_n_train_steps=every)
    callbacks = [checkpoint]
    if not cfg.trainer.get("enable_progress_bar", True):  # no bar: a status line every 5% of the steps
        callbacks.append(ProgressLine(max(1, int(cfg.max_steps) // 20)))
    precision_kw, precision_plugins = precision_setup(cfg.trainer)
    trainer = hydra.utils.instantiate(
        cfg.trainer,
        logger=_logger(cfg),
        callbacks=callbacks,
        plugins=[AtomicCheckpointIO(), *precision_plugins],
        **precision_kw,
        **strategy_setup(cfg.trainer, model),
    )
    # the evaluation metrics are pooled over DDP ranks by torchmetrics before they are logged
    warnings.filterwarnings("ignore", message=r"It is recommended to use `self.log\('(val|test|ood)/")
    # ResumableSampler resumes mid-epoch (Lightning can't tell)
    if getattr(datamodule, "sample_seed", None) is not None:
        warnings.filterwarnings(
            "ignore", message="You're resuming from a checkpoint that ended before the epoch ended"
        )
    trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt_path, weights_only=True)
    trainer.validate(module, datamodule=datamodule, verbose=False)
    choices = HydraConfig.get().runtime.choices if HydraConfig.initialized() else {}
    result = {
        "config": {
            "encoder": choices.get("encoder", cfg.encoder._target_),
            "loss": objective.baseline,
            "recon": bool(cfg.recon),
            "max_steps": int(cfg.max_steps),
            "pretrain_steps": int(cfg.pretrain_steps),
            "num_points": int(cfg.data.num_points),
            "num_contacts": int(cfg.encoder.num_contacts),
            "seed": int(cfg.seed),
        },
        "global_step": int(trainer.global_step),
        "start_step": module.start_step,
        "seconds": round(time.time() - t0, 1),
        "checkpoint": str(ckpt_dir / "last.ckpt"),
        **{split: _clean(vals) for split, vals in module.final_metrics.items()},
    }
    if not trainer.is_global_zero:  # DDP: rank zero evaluates the test sets and writes the run's files
        return result
    # written before the evaluation too: a failure there loses none of the training's record
    atomic_write_json(out_dir / "metrics.json", result, indent=2, sort_keys=True, default=float)
    atomic_write_text(out_dir / "config.yaml", OmegaConf.to_yaml(cfg))
    if cfg.get("run_test", True):  # the one evaluation loop: vmfcontact.evaluate (eval.json, its pictures)
        evaluated = final_evaluation(ckpt_dir / "last.ckpt", out_dir, trainer.logger)
        # the metrics this model has (validation's: no epistemic ones without a flow) and the set sizes
        keys = set(result.get("val") or evaluated["test"]) | {"num_scenes", "num_matched"}
        keys |= {f"{k}_ci" for k in keys}  # the gaps' scene-bootstrap intervals (evaluation only)
        for split in ("test", "ood"):
            if evaluated.get(split) is not None:
                result[split] = {k: v for k, v in evaluated[split].items() if k in keys}
        atomic_write_json(out_dir / "metrics.json", result, indent=2, sort_keys=True, default=float)
    print(summary(result, out_dir))
    if int(cfg.clearing.rounds) > 0:
        gripper = OmegaConf.to_container(cfg.gripper, resolve=True) if "gripper" in cfg else None
        result["clearing"] = clearing_check(ckpt_dir / "last.ckpt", cfg.clearing, out_dir, gripper)
        atomic_write_json(out_dir / "metrics.json", result, indent=2, sort_keys=True, default=float)
    return result


def final_evaluation(ckpt: Path, out_dir: Path, logger: Any) -> dict[str, Any]:
    """``vmfcontact.evaluate`` of the final checkpoint (``<out_dir>/eval.json``: per-object and per-scene OOD
    AUROC, the gap fractions, the sparsification and log-evidence PNGs), its pictures also as wandb panels
    (``eval/<name>``) when the run logs to wandb. Returns eval.json's content."""
    from vmfcontact.evaluate import evaluate, ood_summary
    from vmfcontact.lit.module import _wandb_run

    t0 = time.perf_counter()
    print(f"[vmfcontact] evaluating {ckpt} (test and OOD sets) -> {out_dir / 'eval.json'} ...", flush=True)
    res = evaluate(ckpt=ckpt, run_dir=out_dir)
    print(f"[vmfcontact] evaluation done in {_duration(time.perf_counter() - t0)}", flush=True)
    for line in ood_summary(res, ("epistemic",)):  # the flow's evidence; eval.json has the other scores
        print(f"[vmfcontact] {line}", flush=True)
    run = _wandb_run(logger)
    if run is not None:
        import wandb

        run.log({f"eval/{Path(png).stem}": wandb.Image(str(out_dir / png)) for png in res["plots"].values()})
    return res


def clearing_check(
    ckpt: Path, clear_cfg: Any, out_dir: Path, gripper: dict[str, Any] | None = None
) -> dict[str, Any]:
    """A short simulated bin-clearing run of the trained model and of the scripted oracle on the same scenes
    with the run's ``gripper`` (its config; None: Franka) (``python -m vmfcontact.clear``, its defaults
    otherwise); prints both success rates with 95% Wilson intervals and returns them. The JSON files go to
    ``<out_dir>/clear_{model,oracle}.json``."""
    from vmfcontact.gripper import gripper_from_config

    gripper = gripper_from_config(gripper, "gripper").to_dict()
    import subprocess
    import sys

    from vmfcontact.metrics import wilson_interval

    rows = {}
    # the run's gripper, as the run composed it, for both policies (the oracle's hand; the model's check)
    conf = out_dir / "clear_conf"
    atomic_write_text(conf / "gripper" / "this_run.yaml", OmegaConf.to_yaml(OmegaConf.create(gripper)))
    common = [
        f"rounds={clear_cfg.rounds}",
        f"objects={clear_cfg.objects}",
        f"layout={clear_cfg.layout}",
        f"seed={clear_cfg.seed}",
        "progress=false",
        f"hydra.searchpath=[file://{conf.resolve()}]",
        "gripper=this_run",
    ]
    for name, policy in (("model", [f"ckpt={ckpt}"]), ("oracle", ["policy=oracle"])):
        out = out_dir / f"clear_{name}.json"
        cmd = [sys.executable, "-m", "vmfcontact.clear", *policy, *common, f"out={out}"]
        print(f"[vmfcontact] clearing check: {' '.join(cmd[1:])}", flush=True)
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        r = json.loads(out.read_text())
        lo, hi = wilson_interval(r["successes"], r["attempts"])
        rows[name] = {
            "success_rate": r["success_rate"],
            "wilson_95": [lo, hi],
            "attempts": r["attempts"],
            "clearing_rate": r["clearing_rate"],
            "file": str(out),
        }
    lines = [
        f"\n[vmfcontact] clearing check: {clear_cfg.rounds} rounds of {clear_cfg.objects} "
        f"({clear_cfg.layout}), seed {clear_cfg.seed}",
        "| policy | success % (95% Wilson) | attempts | clearing % |",
        "|---|---|---|---|",
    ]
    for name, r in rows.items():
        sr = (
            "/"
            if r["success_rate"] is None
            else f"{100 * r['success_rate']:.1f} "
            f"({100 * r['wilson_95'][0]:.0f}-{100 * r['wilson_95'][1]:.0f})"
        )
        cr = "/" if r["clearing_rate"] is None else f"{100 * r['clearing_rate']:.1f}"
        lines.append(f"| {name} | {sr} | {r['attempts']} | {cr} |")
    print("\n".join(lines), flush=True)
    return rows


def _cell(metrics: dict[str, Any], key: str) -> str:
    """A metric's table cell: ``/`` where undefined; with its 95% interval where there is one (the gaps)."""
    v, ci = metrics.get(key), metrics.get(f"{key}_ci")
    if v is None:
        return "/"
    if ci is None or None in ci:
        return f"{v:.4g}"
    return f"{v:.3g} ({ci[0]:.2f} to {ci[1]:.2f})"


def summary(result: dict[str, Any], out_dir: Path) -> str:
    """A printed table of the final metrics and where the run's files are."""
    keys = [
        "one_minus_cos",
        "angle_deg",
        "ausc_al",
        "ause_al",
        "gap_al",
        "ausc_ep",
        "ause_ep",
        "gap_ep",
        "ausc_total",
        "ause_total",
        "gap_total",
        "score_ap",
        "width_mae",
        "log_evidence",
    ]
    splits = [s for s in ("val", "test", "ood") if s in result]
    lines = [
        f"\n[vmfcontact] {result['config']['encoder']} loss={result['config']['loss']} "
        f"recon={result['config']['recon']}: {result['global_step']} steps in {result['seconds']} s",
        "",
    ]
    lines.append("| metric | " + " | ".join(splits) + " |")
    lines.append("|---|" + "---|" * len(splits))
    for k in keys:
        if any(k in result[s] for s in splits):
            cells = [_cell(result[s], k) for s in splits]
            lines.append(f"| {k} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"metrics:    {out_dir / 'metrics.json'}",
        f"plots:      {out_dir / 'plots'}",
        f"checkpoint: {result['checkpoint']}",
    ]
    wandb_dirs = sorted((out_dir / "wandb").glob("offline-run-*")) if (out_dir / "wandb").is_dir() else []
    if wandb_dirs:
        lines.append(f"dashboard:  offline wandb run {wandb_dirs[-1]} (upload: wandb sync {wandb_dirs[-1]})")
    elif (out_dir / "wandb").is_dir():
        lines.append("dashboard:  online wandb run (see the link printed above)")
    return "\n".join(lines)


def log_lines_once() -> None:
    """Lightning's log lines once, through the handlers the application configured (Hydra's: the console and
    the run's ``train.log``). The ``lightning`` logger has a console handler of its own (and
    ``lightning.pytorch`` / ``lightning.fabric`` one each when imported before logging was configured): with
    the root logger's, every line was printed twice."""
    if not logging.getLogger().handlers:
        return
    for name in ("lightning", "lightning.pytorch", "lightning.fabric"):
        lg = logging.getLogger(name)
        for h in [h for h in lg.handlers if type(h) is logging.StreamHandler]:
            lg.removeHandler(h)
        lg.propagate = True


def _cli(cfg: DictConfig) -> None:
    # expected failures (a bad option, a missing or corrupt scene file or checkpoint, an unwritable run
    # directory, a diverged loss) end in one line naming the key or file and exit status 1; the ValueErrors
    # include TrainConfigError, SceneFileError and CheckpointError
    log_lines_once()
    try:
        run(cfg)
    except (OSError, ValueError, FloatingPointError) as e:
        sys.exit(f"[vmfcontact.train] error: {e}")


def main() -> None:
    """The Hydra CLI: ``python -m vmfcontact.train encoder=pointnext loss=bayes recon=true`` (also the
    repository's ``train.py``); the task function is module-level so launchers (joblib, submitit) pickle
    it."""
    hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="train")(_cli)()


if __name__ == "__main__":
    main()
