"""Errors the package raises on purpose, so that a caller can tell one kind of refusal from
another bad input (each is a ``ValueError``: code that catches bad input keeps working)."""

from __future__ import annotations

from typing import Any

__all__ = ["OtherRunError", "describe_differences"]


class OtherRunError(ValueError):
    """An output folder holds a run made with other options (or by another version) than
    the ones asked for, so resuming it would mix two runs: the message names what differs
    and says to use another folder, the same options, or delete it."""


def _flat(value: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(value, dict):
        return {prefix: value}
    out: dict[str, Any] = {}
    for key, item in value.items():
        out.update(_flat(item, f"{prefix}.{key}" if prefix else str(key)))
    return out


def describe_differences(saved: dict[str, Any], wanted: dict[str, Any], shown: int = 4) -> str:
    """``"a.b: x there, y now; c: new since"``: the (nested) entries in which a folder's
    saved identity and the one asked for differ, the first ``shown`` of them."""
    old, new = _flat(saved), _flat(wanted)
    parts = [f"{name}: {old[name]!r} there, {new[name]!r} now" for name in sorted(old.keys() & new.keys())
             if old[name] != new[name]]
    parts += [f"{name}: new since" for name in sorted(new.keys() - old.keys())]
    parts += [f"{name}: no longer read" for name in sorted(old.keys() - new.keys())]
    return "; ".join(parts[:shown]) + (f"; {len(parts) - shown} more" if len(parts) > shown else "")
