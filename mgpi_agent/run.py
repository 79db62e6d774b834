"""A training run as it is saved: the model, its spec and its identity; :func:`load_run`.

A checkpoint written by :func:`mgpi_agent.train.train` holds, next to the weights,

- ``spec``: what the model reads and acts on (:class:`RunSpec`: the observation layout
  ``J``/``H``/``A``, the scenario and the expert's rule set) -- every reader of a
  checkpoint (``evaluate``, :class:`~mgpi_agent.policy.MGpiPolicy`, ``rollout``,
  ``kpm-map``, the main job) gets these from :func:`load_run` and never guesses them;
- ``identity``: everything that defines the run (:func:`run_identity`: the demonstrations'
  fingerprint, the fold, the model and every option that changes its weights, the rule
  set). A run folder is resumed only by a run of the same identity (:func:`check_resume`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from mgpi_agent.config import RESUMABLE_CHANGES, TrainConfig
from mgpi_agent.demonstrations import DemoSet
from mgpi_agent.errors import OtherRunError
from mgpi_agent.gate_pretraining import gate_pretraining_set
from mgpi_agent.models import ModelConfig, load_checkpoint, read_checkpoint
from social_party_env.core.observation import ObservationLayout

__all__ = ["Run", "RunSpec", "check_resume", "demo_fingerprint", "identity_differences", "load_run", "run_identity"]


@dataclass(frozen=True)
class RunSpec:
    """What a trained model observes and acts on."""

    observation: ObservationLayout
    """J (neighbour slots), H (history steps) and A (actions) of its observations."""

    scenario: str
    """``static`` or ``dynamic``."""

    rules: str
    """The expert's rule set it imitates."""

    def to_dict(self) -> dict[str, Any]:
        return {"observation": dataclasses.asdict(self.observation), "scenario": self.scenario,
                "rules": self.rules}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> RunSpec:
        return cls(ObservationLayout(**{k: int(v) for k, v in values["observation"].items()}),
                   str(values["scenario"]), str(values["rules"]))


@dataclass
class Run:
    """A checkpoint loaded by :func:`load_run`."""

    model: nn.Module
    model_config: ModelConfig
    spec: RunSpec
    train_config: TrainConfig
    identity: dict[str, Any]
    extra: dict[str, Any]
    path: Path

    @property
    def n_neighbours(self) -> int:
        return self.spec.observation.n_neighbours

    @property
    def history(self) -> int:
        return self.spec.observation.history


def demo_fingerprint(demo_set: DemoSet) -> str:
    """A hash of the episodes' metadata (scenario, layout, seed, steps, people): the data's identity."""
    rows = sorted((e.scenario, e.layout_source, e.layout_index, str(e.seed), e.steps, e.n_agents, e.episode)
                  for e in demo_set.episodes)
    return hashlib.sha256(json.dumps(rows).encode()).hexdigest()[:16]


def checkpoint_fingerprint(path: str | os.PathLike[str]) -> str:
    """A hash of a checkpoint's weights (names, shapes, values): the identity of a warm start,
    the same wherever the file lies (a copied folder is the same run)."""
    weights = read_checkpoint(path)["state_dict"]  # a file that is no checkpoint: a clear error
    digest = hashlib.sha256()
    for name in sorted(weights):
        tensor = weights[name]
        if isinstance(tensor, torch.Tensor):
            digest.update(f"{name}:{tuple(tensor.shape)}:{tensor.dtype}".encode())
            digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()[:16]


def run_identity(config: TrainConfig, demo_set: DemoSet, fold: int | None,
                 gate_set: DemoSet | None = None) -> dict[str, Any]:
    """Everything that defines a run; two runs with the same identity train the same weights.
    ``gate_set``: the run's :func:`~mgpi_agent.gate_pretraining.gate_pretraining_set`, when the
    caller has it already (else it is read from ``config.gate_pretraining``)."""
    # more epochs extend a run, unless its step size decays over the epochs it was asked for
    resumable = [k for k in RESUMABLE_CHANGES if not (k == "epochs" and config.lr_schedule != "constant")]
    if fold is None:  # no split: its seed changes nothing
        resumable.append("split_seed")
    identity = {k: v for k, v in config.to_dict().items() if k not in resumable}
    identity.update(fold=fold, demonstrations=demo_fingerprint(demo_set), demo_episodes=len(demo_set),
                    rules=demo_set.rules)
    if config.gate_pretraining is not None:  # the gate's scenes by what they hold, not by their path
        identity["gate_pretraining"] = demo_fingerprint(gate_set or gate_pretraining_set(config, demo_set))
    return identity


_OPTION_FLAGS = {"n_neighbours": "J, --neighbours", "history": "H, --history", "learning_rate": "--lr",
                 "demonstrations": "--demos", "demo_episodes": "--demos", "rules": "the expert's rule set"}


def identity_differences(saved: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """The options in which two run identities differ; an option newer than the saved run is
    missing from its identity, and it ran at the option's default; the split seed of a run
    without a fold (older versions kept it) changes nothing."""
    defaults = TrainConfig().to_dict()
    unused = {"split_seed"} if saved.get("fold") is None and current.get("fold") is None else set()
    return sorted(k for k in (set(saved) | set(current)) - unused
                  if saved.get(k, defaults.get(k)) != current.get(k, defaults.get(k)))


def check_resume(path: Path, saved: dict[str, Any] | None, current: dict[str, Any]) -> None:
    """:class:`~mgpi_agent.errors.OtherRunError` naming each option that differs between the saved run and this one."""
    if saved is None:
        raise OtherRunError(f"{path} was written by an older version that did not record the run's "
                         "identity: use another --out (or delete it) to train again")
    changed = identity_differences(saved, current)
    if changed:
        detail = "; ".join(f"{k} ({_OPTION_FLAGS.get(k, '--' + k.replace('_', '-'))}): "
                           f"{saved.get(k)!r} there, {current.get(k)!r} now" for k in changed)
        raise OtherRunError(f"{path} holds another run ({detail}): use another --out, or the same options")


def load_run(path: str | os.PathLike[str], map_location: str | torch.device = "cpu") -> Run:
    """Load a training checkpoint: the model, its :class:`RunSpec`, its config and identity.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a checkpoint, or a checkpoint without a training run's spec.
    """
    path = Path(path)
    model, model_config, extra = load_checkpoint(path, map_location=map_location)
    if not isinstance(extra.get("spec"), dict) or not isinstance(extra.get("train_config"), dict):
        raise ValueError(f"{path} is a model checkpoint without a training run's spec (J, H, scenario): "
                         "it was not written by `mgpi train` of this version; train it again")
    try:
        spec = RunSpec.from_dict(extra["spec"])
        train_config = TrainConfig(**extra["train_config"])
    except (KeyError, TypeError, ValueError) as error:
        raise ValueError(f"{path}: its run spec is unreadable: {error}") from error
    if spec.observation.n_actions != model_config.n_actions:
        raise ValueError(f"{path}: the spec says A={spec.observation.n_actions} actions but the model "
                         f"predicts {model_config.n_actions}")
    return Run(model, model_config, spec, train_config, extra.get("identity"), extra, path)
