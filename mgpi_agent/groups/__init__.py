"""Conversational-group detection from a gate function, and its metric.

``from mgpi_agent.groups import detect_groups`` gives the detector with the shipped gate (one
frame); ``detect_groups_over_time`` runs it over a recording, each frame steadied by the frames
around it; see ``docs/groups.md``.
"""

from __future__ import annotations

from mgpi_agent.groups.detector import GroupDetector, detect_groups
from mgpi_agent.groups.gate import GateEnsemble, NumpyKPMGate, default_gate, load_gate
from mgpi_agent.groups.temporal import detect_groups_over_time

__all__ = ["GateEnsemble", "GroupDetector", "NumpyKPMGate", "default_gate", "detect_groups",
           "detect_groups_over_time", "load_gate"]
