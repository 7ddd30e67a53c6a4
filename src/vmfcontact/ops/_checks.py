"""Input validation shared by the point operations (ValueError naming the argument)."""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Iterator

import numpy as np
import torch
from torch import Tensor

_TRUSTED: contextvars.ContextVar[bool] = contextvars.ContextVar("vmfcontact_trusted_inputs", default=False)


@contextlib.contextmanager
def trusted_inputs() -> Iterator[None]:
    """Inside the block the operations skip their checks of tensor *values* (NaN/inf, index ranges, negative
    concentrations), each a host synchronisation on a GPU; shape, dtype and device checks stay. For code
    that validated its inputs once at its entry (the encoders, the model) and calls the operations on
    tensors it computed itself."""
    token = _TRUSTED.set(True)
    try:
        yield
    finally:
        _TRUSTED.reset(token)


def value_checks() -> bool:
    """Whether checks of tensor values run here (False inside :func:`trusted_inputs`)."""
    return not _TRUSTED.get()


def check_points(x: Tensor, name: str, dim: int | None = 3, finite: bool = True) -> None:
    """Raise ``ValueError`` unless ``x`` is a floating ``(B, N, dim)`` tensor (``dim=None``: any C);
    ``finite``: also unless every entry is finite (skipped inside :func:`trusted_inputs`)."""
    if not isinstance(x, Tensor):
        raise ValueError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.dim() != 3 or (dim is not None and x.shape[-1] != dim):
        want = f"(B, N, {dim})" if dim is not None else "(B, N, C)"
        raise ValueError(f"{name} must have shape {want}, got {tuple(x.shape)}")
    if not x.is_floating_point():
        raise ValueError(f"{name} must be a floating-point tensor, got {x.dtype}")
    if finite and not _TRUSTED.get() and not _all_finite(x):
        raise ValueError(f"{name} contains NaN or inf")


def _all_finite(x: Tensor) -> bool:
    """Whether every entry is finite. CPU float32/64 go through NumPy (single-threaded, microseconds):
    torch's parallel reduction can stall for milliseconds waking threads on a busy machine."""
    if x.device.type == "cpu" and x.dtype in (torch.float32, torch.float64):
        return bool(np.isfinite(x.detach().numpy()).all())
    return bool(torch.isfinite(x).all())


def check_same_batch(a: Tensor, b: Tensor, name_a: str, name_b: str) -> None:
    """Raise ``ValueError`` unless ``a`` and ``b`` share batch size and device."""
    if a.shape[0] != b.shape[0]:
        raise ValueError(
            f"{name_a} and {name_b} must have the same batch size, got {a.shape[0]} and {b.shape[0]}"
        )
    if a.device != b.device:
        raise ValueError(f"{name_a} and {name_b} must be on the same device, got {a.device} and {b.device}")


def check_positive_int(v: int, name: str) -> int:
    """Return ``int(v)`` or raise ``ValueError`` if it is not a positive integer."""
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise ValueError(f"{name} must be a positive integer, got {v!r}")
    return int(v)


def check_index(idx: Tensor, name: str, size: int) -> None:
    """Raise ``ValueError`` unless ``idx`` is an integer tensor with values in ``[0, size)``."""
    if not isinstance(idx, Tensor) or idx.dtype not in (torch.int64, torch.int32):
        raise ValueError(f"{name} must be an int64/int32 tensor")
    if idx.numel() and not _TRUSTED.get() and (int(idx.min()) < 0 or int(idx.max()) >= size):
        raise ValueError(f"{name} has values outside [0, {size})")


def chunk_size(batch: int, rows: int, cols: int, budget_elems: int) -> int:
    """Number of rows per chunk so that ``batch * chunk * cols <= budget_elems`` (at least 1)."""
    return max(1, min(rows, budget_elems // max(1, batch * cols)))
