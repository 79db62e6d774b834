"""Conversational-group detection from a gate function, and its metric."""

from __future__ import annotations

from functools import lru_cache

from mgpi_agent.groups.gate import DEFAULT_GATE_PATH, NumpyKPMGate


@lru_cache(maxsize=1)
def default_gate() -> NumpyKPMGate | None:
    """The shipped KPM gate (label-free protocol), or ``None`` if no weights are installed."""
    if not DEFAULT_GATE_PATH.exists():
        return None
    return NumpyKPMGate.load(DEFAULT_GATE_PATH)
