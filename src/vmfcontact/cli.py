"""``key=value`` argument parsing shared by the small CLIs (``vmfcontact.evaluate``, ``vmfcontact.predict``)."""

from __future__ import annotations

from collections.abc import Iterable

__all__ = ["parse_key_values"]


def parse_key_values(argv: list[str], allowed: Iterable[str], required: Iterable[str] = (), usage: str = "") -> dict[str, str]:
    """``["a=1", "b=x"] -> {"a": "1", "b": "x"}``; ``SystemExit`` naming an unknown or missing key."""
    allowed = set(allowed)
    args: dict[str, str] = {}
    for a in argv:
        key, sep, value = a.partition("=")
        if not sep or key not in allowed:
            raise SystemExit(f"unknown argument {a!r}; use key=value with keys {sorted(allowed)}")
        args[key] = value
    for need in required:
        if need not in args:
            raise SystemExit(f"missing argument {need}=...{'; usage: ' + usage if usage else ''}")
    return args
