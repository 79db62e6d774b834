"""Conversational-group detection from a gate function, and its metric.

``from mgpi_agent.groups import detect_groups`` gives the detector with the shipped gate;
see ``docs/groups.md``.
"""

from __future__ import annotations

from mgpi_agent.groups.detector import GroupDetector, detect_groups
from mgpi_agent.groups.gate import GateEnsemble, NumpyKPMGate, default_gate, load_gate

__all__ = ["GateEnsemble", "GroupDetector", "NumpyKPMGate", "default_gate", "detect_groups", "load_gate"]
