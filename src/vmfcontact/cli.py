"""``key=value`` argument parsing shared by the small CLIs (``vmfcontact.evaluate``, ``vmfcontact.predict``,
``vmfcontact.table``): the one parser, :func:`parse_key_values`, and checks of the values."""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from pathlib import Path

__all__ = [
    "parse_key_values",
    "check_output_path",
    "check_writable_dir",
    "parse_floats",
    "parse_int",
    "parse_float",
    "check_device",
]


def check_output_path(path: str | os.PathLike, key: str, suffixes: Iterable[str] = ()) -> Path:
    """An output file's path, checked before any work: its extension (one of ``suffixes``) and that its folder
    exists or can be made and is writable. ``ValueError`` naming ``key``."""
    path = Path(path)
    suffixes = tuple(suffixes)
    if suffixes and path.suffix.lower() not in suffixes:
        raise ValueError(f"{key}={path}: the file must end in {' or '.join(suffixes)}")
    if path.is_dir():
        raise ValueError(f"{key}={path} is a directory; give a file name")
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{key}={path}: {parent} is not a writable folder")
    if path.exists() and not os.access(path, os.W_OK):
        raise ValueError(f"{key}={path}: the file exists and is not writable")
    return path


def check_writable_dir(d: str | os.PathLike, key: str, error: type[Exception] = ValueError) -> Path:
    """Make folder ``d`` (parents too) and prove it writable with a probe file; ``error`` naming ``key``
    otherwise."""
    d = Path(d)
    try:
        d.mkdir(parents=True, exist_ok=True)
        probe = d / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise error(f"{key}={d} is not a writable directory ({e.strerror or e})") from e
    return d


def parse_int(value: str, key: str, minimum: int | None = None) -> int:
    """``int(value)``; ``ValueError`` naming ``key`` when it is not an integer (or below ``minimum``)."""
    try:
        v = int(value)
    except ValueError:
        raise ValueError(f"{key} must be an integer, got {value!r}") from None
    if minimum is not None and v < minimum:
        raise ValueError(f"{key} must be >= {minimum}, got {v}")
    return v


def parse_float(value: str, key: str) -> float:
    """A finite ``float(value)``; ``ValueError`` naming ``key`` otherwise."""
    try:
        v = float(value)
    except ValueError:
        raise ValueError(f"{key} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{key} must be finite, got {value!r}")
    return v


def parse_floats(value: str, key: str, n: int) -> list[float]:
    """``"x,y,z" -> [x, y, z]`` (exactly ``n`` finite numbers); ``ValueError`` naming ``key`` otherwise."""
    parts = value.split(",")
    if len(parts) != n:
        raise ValueError(f"{key} must be {n} comma-separated numbers, got {value!r}")
    return [parse_float(p, key) for p in parts]


def check_device(device: str, key: str = "device") -> str:
    """A torch device string that exists on this machine; ``ValueError`` naming ``key`` otherwise."""
    import torch

    try:
        d = torch.device(device)
    except (RuntimeError, TypeError):
        raise ValueError(f"{key}={device!r} is not a torch device (cpu, cuda, cuda:0, ...)") from None
    if d.type == "cuda" and (not torch.cuda.is_available() or (d.index or 0) >= torch.cuda.device_count()):
        raise ValueError(f"{key}={device}: CUDA is not available here (use {key}=cpu)")
    if d.type == "mps" and not torch.backends.mps.is_available():
        raise ValueError(f"{key}={device}: MPS is not available here (use {key}=cpu)")
    return device


def parse_key_values(
    argv: list[str], allowed: Iterable[str], required: Iterable[str] = (), usage: str = ""
) -> dict[str, str]:
    """``["a=1", "b=x"] -> {"a": "1", "b": "x"}``; ``SystemExit`` naming an unknown or missing key (and the
    ``usage`` line when given)."""
    allowed = set(allowed)
    args: dict[str, str] = {}
    for a in argv:
        key, sep, value = a.partition("=")
        if not sep or key not in allowed:
            raise SystemExit(
                f"unknown argument {a!r}; use key=value with keys {sorted(allowed)}"
                f"{'; usage: ' + usage if usage else ''}"
            )
        args[key] = value
    for need in required:
        if need not in args:
            raise SystemExit(f"missing argument {need}=...{'; usage: ' + usage if usage else ''}")
    return args
