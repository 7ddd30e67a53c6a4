"""Float32 regions under mixed precision (``trainer.precision=16-mixed`` / ``bf16-mixed``).

The encoder's convolutions and MLPs may run in half precision; the vMF math (concentrations, Bessel-ratio
terms, log-normalisers), the density flow, the posterior update and coordinates computed from soft
assignments must not: bf16 moves log-evidence by tenths of a nat and directions by degrees.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
from torch import Tensor

__all__ = ["float32_region", "to_float32"]


@contextlib.contextmanager
def float32_region(like: Tensor) -> Iterator[None]:
    """Autocast off for ``like``'s device type inside the block (a no-op where autocast is not on, e.g. on
    the meta device); combine with :func:`to_float32` on the block's inputs."""
    kind = like.device.type
    if kind in ("cpu", "cuda", "xpu", "mps") and torch.is_autocast_enabled(kind):
        with torch.autocast(device_type=kind, enabled=False):
            yield
    else:
        yield


def to_float32(x: Tensor) -> Tensor:
    """``x`` as float32 when it is a half or bfloat16 tensor; otherwise unchanged (float64 and integers
    stay).
    """
    return x.float() if x.dtype in (torch.float16, torch.bfloat16) else x
