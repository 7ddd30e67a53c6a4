"""Atomic file writes: the one way this package writes an output file.

A reader (or a run killed mid-write) never sees a partial file: the content goes to a temporary file beside
the target, ``[.]<name>.tmp-<pid>[<suffix>]``, which is renamed onto it (``os.replace``, atomic on POSIX)
when the write has finished; on an error the temporary file is removed and the target left as it was.

* :func:`atomic_write_text`, :func:`atomic_write_bytes`, :func:`atomic_write_json`: whole contents at once.
* :func:`atomic_open`: a file object for writers that stream (``np.savez``, ``torch.save``), fsynced.
* :func:`atomic_path`: a temporary path for writers that take a file name and infer the format from its
  extension (matplotlib's ``savefig``, PIL's ``save``): pass ``suffix=path.suffix``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

__all__ = ["atomic_path", "atomic_open", "atomic_write_bytes", "atomic_write_text", "atomic_write_json"]


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "", hidden: bool = False) -> Iterator[Path]:
    """A temporary path beside ``path`` (its folder made) to write to; renamed onto ``path`` when the block
    ends without an error, removed in any case.

    suffix: appended to the temporary name (for writers that pick the format from the extension);
    hidden: a leading dot (for folders that list their files by a pattern, e.g. ``scene_*.npz``).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{'.' if hidden else ''}{path.name}.tmp-{os.getpid()}{suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


@contextmanager
def atomic_open(
    path: str | os.PathLike, mode: str = "wb", hidden: bool = False, fsync: bool = True, **kwargs: Any
) -> Iterator[IO]:
    """``open(tmp, mode)`` for :func:`atomic_path`'s temporary file; flushed (and fsynced, so that a crash
    after the rename cannot leave an empty file) before the rename. kwargs: ``open``'s (e.g. encoding)."""
    with atomic_path(path, hidden=hidden) as tmp:
        with open(tmp, mode, **kwargs) as f:
            yield f
            f.flush()
            if fsync:
                os.fsync(f.fileno())


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_open(path, "wb", fsync=False) as f:
        f.write(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str | None = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    with atomic_open(path, "w", fsync=False, encoding=encoding) as f:
        f.write(text)
    return Path(path)


def atomic_write_json(path: str | os.PathLike, obj: Any, **dumps: Any) -> Path:
    """Write ``json.dumps(obj, **dumps)`` to ``path`` atomically; returns the path."""
    return atomic_write_text(path, json.dumps(obj, **dumps))
