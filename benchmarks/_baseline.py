"""Import the package of another commit next to the working one, for before/after timings in one process.

``load(commit)`` extracts ``src/vmfcontact`` of ``commit`` (``git archive``) into a temporary directory and
imports it; its modules are then moved out of ``sys.modules`` (kept alive in the returned namespace), so
``import vmfcontact`` afterwards gets the working tree again. Every module of either package binds its
imports at import time, so objects built from each keep using their own code.
"""

from __future__ import annotations

import importlib
import io
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from types import SimpleNamespace

from vmfcontact import CONF_DIR

ROOT = Path(__file__).resolve().parents[1]
PKG = "vmfcontact"


def _own_modules() -> dict:
    return {k: v for k, v in sys.modules.items() if k == PKG or k.startswith(PKG + ".")}


class _Active:
    """``with ns.active():`` puts that package's modules in ``sys.modules`` (e.g. while Hydra instantiates
    ``_target_`` names, which it imports when called), then restores the working tree's."""

    def __init__(self, modules: dict) -> None:
        self.modules, self.saved = modules, {}

    def __enter__(self) -> None:
        self.saved = _own_modules()
        for k in self.saved:
            del sys.modules[k]
        sys.modules.update(self.modules)

    def __exit__(self, *exc: object) -> None:
        for k in _own_modules():
            del sys.modules[k]
        sys.modules.update(self.saved)


def load(
    commit: str, modules: tuple[str, ...] = ("predict", "train", "lit", "data.datamodule", "objective")
) -> SimpleNamespace:
    """The package at ``commit`` as a namespace of its ``modules`` (attribute names with dots -> ``_``)."""
    tar = subprocess.run(
        ["git", "-C", str(ROOT), "archive", commit, "src/" + PKG], check=True, capture_output=True
    ).stdout
    tmp = Path(tempfile.mkdtemp(prefix=f"{PKG}-{commit[:7]}-"))
    tarfile.open(fileobj=io.BytesIO(tar)).extractall(tmp)
    current = _own_modules()
    for k in current:
        del sys.modules[k]
    sys.path.insert(0, str(tmp / "src"))
    try:
        ns = SimpleNamespace(commit=commit, path=tmp)
        for m in modules:
            setattr(ns, m.replace(".", "_"), importlib.import_module(f"{PKG}.{m}"))
        ns._modules = _own_modules()
        ns.active = lambda: _Active(ns._modules)
    finally:
        sys.path.remove(str(tmp / "src"))
        for k in _own_modules():
            del sys.modules[k]
        sys.modules.update(current)
    return ns


def interleaved(fns: dict, rounds: int) -> dict[str, list[float]]:
    """Seconds of each ``fns[name]()`` call, ``rounds`` rounds, the variants alternating within a round (so a
    changing machine load hits them alike; take the median)."""
    import time

    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(rounds):
        for k, fn in fns.items():
            t = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t)
    return times


def compose(overrides: list[str]):
    """The training config of ``python train.py <overrides>`` (working tree's conf/), without Hydra's own."""
    from hydra import compose as _compose
    from hydra import initialize_config_dir

    with initialize_config_dir(CONF_DIR, version_base="1.3"):
        return _compose("train", overrides=overrides)
