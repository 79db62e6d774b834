"""Errors the package raises on purpose, so that a caller can tell one kind of refusal from
another bad input (each is a ``ValueError``: code that catches bad input keeps working)."""

from __future__ import annotations

__all__ = ["OtherRunError"]


class OtherRunError(ValueError):
    """An output folder holds a run made with other options (or by another version) than
    the ones asked for, so resuming it would mix two runs: the message names what differs
    and says to use another folder, the same options, or delete it."""
