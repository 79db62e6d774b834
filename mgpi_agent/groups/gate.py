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

    def save(self, path: str | os.PathLike) -> Path:
        """Write the gate as JSON, atomically."""
        path = Path(path)
        payload = {
            "format": GATE_FILE_FORMAT,
            "version": GATE_FILE_VERSION,
            "hidden_weight": self.hidden_weight.tolist(),
            "hidden_bias": self.hidden_bias.tolist(),
            "output_weight": self.output_weight.tolist(),
            "output_bias": self.output_bias.tolist(),
            "metadata": self.metadata,
        }
        write_text(path, json.dumps(payload, indent=1))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> NumpyKPMGate:
        path = Path(path)
        try:
            payload = json.loads(path.read_text())
        except FileNotFoundError:
            raise
        except (OSError, ValueError) as error:
            raise ValueError(f"{path}: not a readable KPM gate file ({error})") from error
        if not isinstance(payload, dict) or payload.get("format") != GATE_FILE_FORMAT:
            raise ValueError(f"{path}: not a KPM gate file (format {GATE_FILE_FORMAT!r} expected)")
        if payload.get("version") != GATE_FILE_VERSION:
            raise ValueError(f"{path}: gate file version {payload.get('version')!r}, this code reads {GATE_FILE_VERSION}")
        try:
            return cls(
                np.array(payload["hidden_weight"]),
                np.array(payload["hidden_bias"]),
                np.array(payload["output_weight"]),
                np.array(payload["output_bias"]),
                dict(payload.get("metadata", {})),
            )
        except KeyError as error:
            raise ValueError(f"{path}: gate file lacks field {error}") from error


#: Where the shipped default gate lives (trained by ``mgpi groups train-default`` under the
#: paper's rules, the default).
DEFAULT_GATE_PATH = Path(__file__).resolve().parents[1] / "weights" / "kpm_gate_default.json"
#: Version 0.1's shipped gate, trained the same way under the ``attentive`` rules (kept: it
#: scores higher on the real sets, docs/groups.md); ``NumpyKPMGate.load(ATTENTIVE_GATE_PATH)``.
ATTENTIVE_GATE_PATH = DEFAULT_GATE_PATH.with_name("kpm_gate_attentive.json")


@lru_cache(maxsize=1)
def default_gate() -> NumpyKPMGate | None:
    """The shipped KPM gate (label-free protocol), or ``None`` if no weights are installed."""
    if not DEFAULT_GATE_PATH.exists():
        return None
    return NumpyKPMGate.load(DEFAULT_GATE_PATH)
