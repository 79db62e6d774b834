"""The learned KPM gate as a small NumPy function (no torch needed to detect groups).

The gate is two dense layers, ELU then hard-sigmoid, on a neighbour's current
relative gaze and rotated position: 4 inputs, one weight in [0, 1]. Copying its
weights out of a trained model gives a detector that runs in microseconds per
frame and can be shipped as a small JSON file.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from social_party_env._io import write_text

GATE_FILE_FORMAT = "social-party-kpm-gate"
GATE_FILE_VERSION = 1


@dataclass(frozen=True)
class NumpyKPMGate:
    """``K(rel_gaze, rel_pos) = hardsigmoid(W2 elu(W1 [g, l] + b1) + b2)``.

    Attributes:
        hidden_weight: ``(G, 4)``; inputs ordered ``[gaze_x, gaze_y, pos_x, pos_y]``.
        hidden_bias: ``(G,)``.
        output_weight: ``(1, G)``.
        output_bias: ``(1,)``.
        metadata: provenance (training command, protocol, chosen DBSCAN eps, ...).
    """

    hidden_weight: np.ndarray
    hidden_bias: np.ndarray
    output_weight: np.ndarray
    output_bias: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("hidden_weight", "hidden_bias", "output_weight", "output_bias"):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if not np.isfinite(value).all():
                raise ValueError(f"NumpyKPMGate.{name} has non-finite values")
            object.__setattr__(self, name, value)
        g = self.hidden_weight.shape[0]
        if (
            self.hidden_weight.shape != (g, 4)
            or self.hidden_bias.shape != (g,)
            or self.output_weight.shape != (1, g)
            or self.output_bias.shape != (1,)
        ):
            raise ValueError(
                "NumpyKPMGate: expected shapes (G, 4), (G,), (1, G), (1,), got "
                f"{self.hidden_weight.shape}, {self.hidden_bias.shape}, "
                f"{self.output_weight.shape}, {self.output_bias.shape}"
            )

    def __repr__(self) -> str:  # the weights are hundreds of numbers: say what the gate is
        return f"NumpyKPMGate(4 -> {self.hidden_weight.shape[0]} -> 1{_detector_note(self.metadata)})"

    def __call__(self, rel_gaze: np.ndarray, rel_pos: np.ndarray) -> np.ndarray:
        """Gate weights ``(...)`` for ``rel_gaze, rel_pos`` of shape ``(..., 2)``."""
        x = np.concatenate([np.asarray(rel_gaze, float), np.asarray(rel_pos, float)], axis=-1)
        hidden = x @ self.hidden_weight.T + self.hidden_bias
        hidden = np.where(hidden > 0, hidden, np.expm1(np.minimum(hidden, 0.0)))  # ELU
        out = hidden @ self.output_weight.T + self.output_bias
        return np.clip(out[..., 0] / 6.0 + 0.5, 0.0, 1.0)  # torch's hard-sigmoid

    @classmethod
    def from_model(cls, model: Any, metadata: dict[str, Any] | None = None) -> NumpyKPMGate:
        """Copy the gate out of a trained :class:`~mgpi_agent.models.ConversationPolicy`."""
        if getattr(model, "gate", None) is None:
            architecture = getattr(getattr(model, "config", None), "architecture", "?")
            raise ValueError(f"model of architecture {architecture!r} has no KPM gate to copy")
        first, _, second, _ = model.gate

        def array(t: Any) -> np.ndarray:
            return t.detach().cpu().double().numpy()

        return cls(array(first.weight), array(first.bias), array(second.weight), array(second.bias), dict(metadata or {}))

    def with_metadata(self, **updates: Any) -> NumpyKPMGate:
        return NumpyKPMGate(
            self.hidden_weight, self.hidden_bias, self.output_weight, self.output_bias, {**self.metadata, **updates}
        )

    def to_payload(self) -> dict[str, Any]:
        """The gate file's JSON object."""
        return {
            "format": GATE_FILE_FORMAT,
            "version": GATE_FILE_VERSION,
            "hidden_weight": self.hidden_weight.tolist(),
            "hidden_bias": self.hidden_bias.tolist(),
            "output_weight": self.output_weight.tolist(),
            "output_bias": self.output_bias.tolist(),
            "metadata": self.metadata,
        }

    @classmethod
    def from_payload(cls, payload: Any, where: str) -> NumpyKPMGate:
        """The gate of a gate file's JSON object (``where`` names it in errors)."""
        _check_format(payload, GATE_FILE_FORMAT, where)
        try:
            return cls(
                np.array(payload["hidden_weight"]),
                np.array(payload["hidden_bias"]),
                np.array(payload["output_weight"]),
                np.array(payload["output_bias"]),
                dict(payload.get("metadata", {})),
            )
        except KeyError as error:
            raise ValueError(f"{where}: gate file lacks field {error}") from error

    def save(self, path: str | os.PathLike) -> Path:
        """Write the gate as JSON, atomically."""
        path = Path(path)
        write_text(path, json.dumps(self.to_payload(), indent=1))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> NumpyKPMGate:
        return cls.from_payload(_read_json(path), str(path))


ENSEMBLE_FILE_FORMAT = "social-party-kpm-gate-ensemble"


@dataclass(frozen=True)
class GateEnsemble:
    """The mean of several KPM gates: ``K(g, l) = mean_k K_k(g, l)``.

    The distance ``D(n, j)`` is linear in the gate, so the ensemble's distances are the mean
    of its members' and every detector (DBSCAN, average linkage, the F-formation detector,
    the adaptive cut) takes it as it takes one gate. Gates trained under other rules or seeds
    err on different pairs; the mean keeps what they agree on.

    Attributes:
        members: the gates, each with its own metadata (how it was trained).
        metadata: the ensemble's (its default detector, the command that built it).
    """

    members: tuple[NumpyKPMGate, ...]
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        members = tuple(self.members)
        if len(members) < 2 or not all(isinstance(m, NumpyKPMGate) for m in members):
            raise ValueError(f"GateEnsemble needs two or more NumpyKPMGate members, got {len(members)}")
        object.__setattr__(self, "members", members)

    def __repr__(self) -> str:
        return f"GateEnsemble({len(self.members)} gates{_detector_note(self.metadata)})"

    def __call__(self, rel_gaze: np.ndarray, rel_pos: np.ndarray) -> np.ndarray:
        """Mean gate weight ``(...)`` of the members."""
        return sum(member(rel_gaze, rel_pos) for member in self.members) / len(self.members)

    def with_metadata(self, **updates: Any) -> GateEnsemble:
        return GateEnsemble(self.members, {**self.metadata, **updates})

    def save(self, path: str | os.PathLike) -> Path:
        """Write the ensemble as JSON (its members' gate files inside), atomically."""
        path = Path(path)
        payload = {"format": ENSEMBLE_FILE_FORMAT, "version": GATE_FILE_VERSION,
                   "members": [m.to_payload() for m in self.members], "metadata": self.metadata}
        write_text(path, json.dumps(payload, indent=1))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> GateEnsemble:
        payload = _read_json(path)
        _check_format(payload, ENSEMBLE_FILE_FORMAT, str(path))
        members = payload.get("members")
        if not isinstance(members, list):
            raise ValueError(f"{path}: gate ensemble file lacks its list of members")
        return cls(tuple(NumpyKPMGate.from_payload(m, f"{path}, member {k}") for k, m in enumerate(members)),
                   dict(payload.get("metadata", {})))


def load_gate(path: str | os.PathLike) -> NumpyKPMGate | GateEnsemble:
    """A gate file: one KPM gate or an ensemble of them (by its ``format``)."""
    payload = _read_json(path)
    if isinstance(payload, dict) and payload.get("format") == ENSEMBLE_FILE_FORMAT:
        return GateEnsemble.load(path)
    return NumpyKPMGate.from_payload(payload, str(path))


def _detector_note(metadata: dict[str, Any]) -> str:
    """``", average 0.72"``: the stored default detector, for a gate's repr."""
    stored = metadata.get("default_detector") or {}
    return f", {stored['method']} {stored['threshold']:g}" if "method" in stored and "threshold" in stored else ""


def _read_json(path: str | os.PathLike) -> Any:
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise
    except (OSError, ValueError) as error:
        raise ValueError(f"{path}: not a readable KPM gate file ({error})") from error


def _check_format(payload: Any, expected: str, where: str) -> None:
    if not isinstance(payload, dict) or payload.get("format") != expected:
        raise ValueError(f"{where}: not a KPM gate file (format {expected!r} expected)")
    if payload.get("version") != GATE_FILE_VERSION:
        raise ValueError(f"{where}: gate file version {payload.get('version')!r}, this code reads {GATE_FILE_VERSION}")


#: Where the shipped default gate lives (trained by ``mgpi groups train-default`` under the
#: paper's rules, the default).
DEFAULT_GATE_PATH = Path(__file__).resolve().parents[1] / "weights" / "kpm_gate_default.json"
#: Version 0.1's shipped gate, trained the same way under the ``attentive`` rules (kept: it
#: scores higher on the real sets, docs/groups.md); ``NumpyKPMGate.load(ATTENTIVE_GATE_PATH)``.
ATTENTIVE_GATE_PATH = DEFAULT_GATE_PATH.with_name("kpm_gate_attentive.json")


#: The default detector's gate: the mean of three label-free gates (two trained under the
#: attentive rules, seeds 1 and 2, and the shipped one; ``mgpi groups ensemble``), with
#: average linkage at the threshold chosen on wide simulated scenes; chosen among single gates
#: and ensembles by that F1 (label-free; docs/groups.md, "Gate ensembles").
ENSEMBLE_GATE_PATH = DEFAULT_GATE_PATH.with_name("kpm_gate_ensemble.json")


@lru_cache(maxsize=1)
def default_gate() -> NumpyKPMGate | None:
    """The shipped KPM gate (label-free protocol), or ``None`` if no weights are installed:
    the paper's detector's gate (DBSCAN with its stored eps) and the options' (F-formation,
    adaptive cut)."""
    if not DEFAULT_GATE_PATH.exists():
        return None
    return NumpyKPMGate.load(DEFAULT_GATE_PATH)


@lru_cache(maxsize=1)
def default_detector_gate() -> GateEnsemble | NumpyKPMGate | None:
    """The default detector's gate (:data:`ENSEMBLE_GATE_PATH`), else the shipped gate, else
    ``None``."""
    if not ENSEMBLE_GATE_PATH.exists():
        return default_gate()
    return load_gate(ENSEMBLE_GATE_PATH)
