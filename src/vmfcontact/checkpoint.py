"""Checkpoints that load without running code, written atomically, with the RNG state needed for exact resume.

* :func:`read_checkpoint` reads with ``torch.load(weights_only=True)``: tensors, numbers, strings and plain
  containers only; a pickled object of any other type is refused and never constructed.
* :func:`check_model_config` refuses a stored config whose ``_target_`` (at any depth of the parts that are
  instantiated: ``encoder``, ``loss``, ``flow``, ``model``) is not one of this package's model classes
  (:data:`MODEL_TARGETS`), any other Hydra special key, and any ``${...}`` interpolation (resolvers run code).
* :class:`AtomicCheckpointIO` writes ``<name>.tmp-<pid>`` beside the target, fsyncs and renames: a run killed
  mid-write leaves the previous checkpoint intact and its temporary file in the run directory.
* :func:`rng_state` / :func:`set_rng_state`: Python, NumPy and torch global RNG states as plain data.
* :func:`build_model` builds the network and objective a config describes; :func:`load_checkpoint` builds
  them from a checkpoint's stored config and loads its weights (what ``predict``, ``evaluate`` and
  ``train`` share).
"""

from __future__ import annotations

import os
import pickle
import random
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from lightning.pytorch.plugins.io import TorchCheckpointIO

from vmfcontact.io import atomic_open
from vmfcontact.nn.model import VmfContact

__all__ = [
    "CheckpointError",
    "MODEL_TARGETS",
    "read_checkpoint",
    "check_model_config",
    "AtomicCheckpointIO",
    "rng_state",
    "set_rng_state",
    "remove_stale_temporaries",
    "build_model",
    "load_checkpoint",
]

# the only classes a stored config may name (those the conf/ groups encoder, loss, flow and model use)
MODEL_TARGETS = frozenset(
    {
        "vmfcontact.nn.encoders.PointNet2Encoder",
        "vmfcontact.nn.encoders.PointNeXtEncoder",
        "vmfcontact.nn.encoders.SPoTrEncoder",
        "vmfcontact.nn.flow.DensityFlow",
        "vmfcontact.nn.stage_density.StageDensity",
        "vmfcontact.nn.heads.ContactHeads",
        "vmfcontact.nn.folding.FoldingHead",
        "vmfcontact.objective.GraspObjective",
    }
)
MODEL_SECTIONS = ("encoder", "loss", "flow", "model")
# Hydra keys other than _target_: _args_ (positional arguments) is refused; the flags are allowed with plain
# values
_FLAGS = {
    "_convert_": ("none", "partial", "object", "all"),
    "_recursive_": (True, False),
    "_partial_": (True, False),
}


class CheckpointError(ValueError):
    """A checkpoint that is missing, unreadable, unsafe or not one of vmfcontact's; the message names the
    file."""


def read_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """The checkpoint dict at ``path``, loaded with ``weights_only=True`` onto the CPU.

    Raises :class:`CheckpointError` naming the file when it is missing, truncated, not a dict, or holds a
    pickled object that is not plain data (refused: nothing of it is constructed or run).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        first = str(e).strip().splitlines()
        detail = next(
            (ln.strip() for ln in first if "GLOBAL" in ln or "Unsupported" in ln), first[0] if first else ""
        )
        raise CheckpointError(
            f"checkpoint {path} refused: it holds pickled objects that are not plain data "
            f"(weights_only load: {detail[:200]})"
        ) from e
    except Exception as e:  # truncated or foreign files raise many different errors
        raise CheckpointError(
            f"cannot read checkpoint {path}: {type(e).__name__}: {str(e).strip()[:200]}"
        ) from e
    if not isinstance(ckpt, dict):
        raise CheckpointError(f"checkpoint {path} holds a {type(ckpt).__name__}, not a checkpoint dict")
    return ckpt


def _walk(node: Any, key: str):
    if isinstance(node, Mapping):
        for k, v in node.items():
            yield from _walk(v, f"{key}.{k}")
        yield key, node
    elif isinstance(node, Sequence) and not isinstance(node, (str, bytes)):
        for i, v in enumerate(node):
            yield from _walk(v, f"{key}[{i}]")
    else:
        yield key, node


def check_model_config(cfg: Any, source: str | os.PathLike = "config") -> None:
    """Refuse a stored config that would make ``build_model`` instantiate anything but :data:`MODEL_TARGETS`.

    Raises :class:`CheckpointError` naming ``source`` and the key (e.g. ``loss._target_``).
    """
    if not isinstance(cfg, Mapping):
        raise CheckpointError(f"{source}: the stored config is a {type(cfg).__name__}, not a mapping")
    for key, value in _walk(cfg, ""):
        key = key.lstrip(".")
        if isinstance(value, str) and "${" in value:
            raise CheckpointError(
                f"{source}: refused config key {key}: interpolation {value[:80]!r} "
                "(stored configs are resolved)"
            )
    for section in MODEL_SECTIONS:
        for key, node in _walk(cfg.get(section), section):
            if not isinstance(node, Mapping):
                continue
            if "_args_" in node:
                raise CheckpointError(
                    f"{source}: refused config key {key}._args_ (not allowed in a stored config)"
                )
            for flag, allowed in _FLAGS.items():
                if flag in node and node[flag] not in allowed:
                    raise CheckpointError(
                        f"{source}: refused config key {key}.{flag} = {node[flag]!r} (allowed: {allowed})"
                    )
            if "_target_" in node and node["_target_"] not in MODEL_TARGETS:
                raise CheckpointError(
                    f"{source}: refused config key {key}._target_ = {str(node['_target_'])[:120]!r}: "
                    "not one of vmfcontact's model classes"
                )
        # keys outside the model sections are never instantiated by load_checkpoint


def remove_stale_temporaries(directory: str | os.PathLike) -> list[Path]:
    """Delete ``*.tmp-<pid>`` files a killed run left in ``directory``; returns them."""
    d = Path(directory)
    stale = sorted(d.glob("*.tmp-*")) if d.is_dir() else []
    for p in stale:
        p.unlink(missing_ok=True)
    return stale


class AtomicCheckpointIO(TorchCheckpointIO):
    """Lightning checkpoint IO that never leaves a partial checkpoint: temporary file beside it, fsync,
    rename."""

    def save_checkpoint(
        self, checkpoint: dict[str, Any], path: str | os.PathLike, storage_options: Any = None
    ) -> None:
        with atomic_open(path) as f:  # <name>.tmp-<pid>, fsynced, renamed
            torch.save(checkpoint, f)

    def load_checkpoint(
        self, path: str | os.PathLike, map_location: Any = None, weights_only: bool | None = None
    ) -> dict[str, Any]:
        return read_checkpoint(path)


def rng_state() -> dict[str, Any]:
    """Python, NumPy and torch (CPU, and CUDA when initialised) global RNG states, as tensors and plain
    data."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    state: dict[str, Any] = {
        "python": random.getstate(),
        "numpy": {
            "kind": kind,
            "keys": torch.from_numpy(keys.astype(np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "gauss": float(gauss),
        },
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: Mapping[str, Any]) -> None:
    """Restore what :func:`rng_state` returned."""
    v, internal, gauss = state["python"]
    random.setstate((v, tuple(internal), gauss))
    n = state["numpy"]
    np.random.set_state(
        (n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["gauss"])
    )
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def build_model(cfg: Any) -> tuple[VmfContact, Any]:
    """The network and the objective described by ``cfg`` (encoder, loss, flow, recon, model)."""
    import hydra

    objective = hydra.utils.instantiate(cfg.loss, _convert_="all")
    model = VmfContact(
        encoder=hydra.utils.instantiate(cfg.encoder),
        heads=hydra.utils.instantiate(
            cfg.model.heads, _convert_="all", detach_concentration=objective.mean_loss == "cosine"
        ),
        flow=hydra.utils.instantiate(cfg.flow, _convert_="all") if objective.uses_flow else None,
        folding=hydra.utils.instantiate(cfg.model.folding) if cfg.recon else None,
        prior_concentration=cfg.model.prior_concentration,
        exact_posterior=cfg.model.exact_posterior,
        stage_flow=(
            hydra.utils.instantiate(cfg.model.stage_flow, _convert_="all")
            if objective.uses_flow and cfg.model.get("stage_flow")
            else None
        ),
    )
    return model, objective


def load_checkpoint(path: str | Path) -> tuple[VmfContact, Any, dict[str, Any], int]:
    """The model (eval mode, CPU), objective, composed config and global step stored in a Lightning
    checkpoint.

    Raises FileNotFoundError / ValueError naming ``path`` when it is missing, unreadable, unsafe (a pickled
    object, a ``_target_`` outside :data:`MODEL_TARGETS`) or not a vmfcontact checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    ckpt = read_checkpoint(path)  # weights_only: a pickled object is refused, never constructed
    if "vmfcontact_config" not in ckpt or "state_dict" not in ckpt:
        raise ValueError(
            f"checkpoint {path} has no 'vmfcontact_config'/'state_dict' (not written by vmfcontact.train)"
        )
    cfg = ckpt["vmfcontact_config"]
    check_model_config(cfg, path)  # only this package's model classes are instantiated
    from omegaconf import OmegaConf

    try:
        model, objective = build_model(OmegaConf.create(cfg))
    except Exception as e:  # a stored config of another version: wrong or missing arguments
        raise ValueError(
            f"checkpoint {path}: its stored config does not build a model: {type(e).__name__}: {str(e)[:200]}"
        ) from e
    state = {k[len("model.") :]: v for k, v in ckpt["state_dict"].items() if k.startswith("model.")}
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as e:
        lines = [ln.strip() for ln in str(e).splitlines()[1:] if ln.strip()] or [str(e)]
        more = f" ... ({len(lines) - 3} more)" if len(lines) > 3 else ""
        raise ValueError(
            f"checkpoint {path}: weights do not match its config (a checkpoint of another config?): "
            + "; ".join(lines[:3])
            + more
        ) from e
    model.eval()
    return model, objective, cfg, int(ckpt.get("global_step", -1))
