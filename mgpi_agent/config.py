"""The training options, declared once: :class:`TrainConfig` and its presets.

Every other config that trains (``mgpi tables``' :class:`~mgpi_agent.experiments.TablesConfig`,
the main job's :class:`~mgpi_agent.quickstart.QuickstartConfig`) embeds a ``TrainConfig``;
the command line of ``mgpi train`` / ``tables`` / ``run`` is made from these fields and
their docstrings by :mod:`mgpi_agent._cli`. ``J`` and ``H`` are checked against the env's
own limits (:data:`social_party_env.env.MAX_NEIGHBOURS`, ``MAX_HISTORY``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from mgpi_agent._cli import cli
from mgpi_agent.devices import resolve_device  # noqa: F401  (re-exported: one resolver)
from mgpi_agent.models import ARCHITECTURES, KPM_GATED
from social_party_env.env import MAX_HISTORY, MAX_NEIGHBOURS

__all__ = ["PAPER", "SMALL", "TINY", "TRAIN_PRESETS", "TrainConfig", "check_window", "resolve_device"]

SCENARIOS = ("static", "dynamic")
LR_SCHEDULES = ("constant", "cosine")

#: Fields that may differ between a run and the run it resumes (they do not change the model).
RESUMABLE_CHANGES = ("epochs", "device", "out_dir", "checkpoint_every", "progress")
#: Of those, the options of how a run ran, not of what it trains: left out of a checkpoint's
#: ``train_config`` and of a DAgger folder's record (another device, folder or progress bar,
#: the same run).
HOW_IT_RAN = tuple(name for name in RESUMABLE_CHANGES if name != "epochs")


#: The options of the KPM gate, each with its value when off: an architecture without the gate
#: refuses any other value, and :meth:`TrainConfig.for_architecture` turns them off for it.
GATE_OPTIONS_OFF: dict[str, Any] = {
    "two_hop_gate": False, "history_gate": False, "gate_supervision": 0.0, "gate_learns_groups_only": False,
    "context_gate_steps": 0, "context_gate_actions": False, "gate_pretraining": None, "gate_pretraining_scope": "gate",
}


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of one training run (defaults: the paper's Sec. 5 values, preset ``paper``)."""

    architecture: str = field(default="mgpi", metadata=cli(choices=sorted(ARCHITECTURES)))
    """Network: mgpi, nso, sso, eqpool, socpool or histkpm (see ``mgpi_agent.models``)."""

    scenario: str = field(default="static", metadata=cli(choices=SCENARIOS))
    """Which demonstrations to learn from: static (A=6 actions) or dynamic (A=7)."""

    n_neighbours: int = field(default=12, metadata=cli("-J", "--neighbours"))
    """J, neighbour slots per observation (paper: 2, 4, 8, 12; 12 for group identification)."""

    history: int = field(default=15, metadata=cli("-H", "--history"))
    """H, steps of history per observation (paper: 15; appendix 10, 5, 1)."""

    batch_size: int = 4096
    """Samples per mini-batch (paper: 4096)."""

    epochs: int = 30
    """Passes over the training samples (paper: 30; 20 for group identification)."""

    learning_rate: float = field(default=1e-3, metadata=cli("--lr"))
    """Adam step size (the paper does not state it; Adam's usual default)."""

    hidden_size: int = 64
    """Units of every GRU (paper: 64)."""

    seed: int = 0
    """Seed of the weight initialisation and of the shuffling generator."""

    class_balanced: bool = False
    """Weight the loss by the training targets' balanced class weights (the authors'
    compute_class_weight("balanced"); on in the paper preset)."""

    mirror: bool = False
    """Train on every window a second time with the scene mirrored (the authors' reflection
    augmentation; on in the paper preset)."""

    position_noise_m: float = 0.0
    """Standard deviation of the noise added once to every training position (metres; the
    authors: 1 data-set unit, 0.01 m at 100 units per metre)."""

    gaze_noise: float = 0.0
    """Standard deviation of the noise added once to every training gaze vector, which is then
    renormalised (the authors: 0.1)."""

    soft_labels: bool = False
    """Train on the expert's whole action distribution at every state (cross-entropy against
    the stored expert_probs) instead of the one action it sampled there."""

    gaze_alignment: bool = False
    """Feed the neighbour encoder the two mutual-gaze cosines too (``ModelConfig.gaze_alignment``)."""

    action_durations: bool = False
    """Give the policy head everyone's time in their current action too (``ModelConfig.action_durations``)."""

    two_hop_gate: bool = False
    """Weight each neighbour by its best two-hop KPM gate path too (``ModelConfig.two_hop_gate``)."""

    history_gate: bool = False
    """Let the KPM gate read each neighbour's gaze, position and action history too (``ModelConfig.history_gate``)."""

    gate_supervision: float = 0.0
    """Weight of a second loss that teaches the KPM gate the simulator's groups: the logistic loss
    of each neighbour's gate (its value before the hard sigmoid, read as a logit) against whether
    the neighbour is in the agent's group, averaged over the agent's neighbours and added to the
    agent's cross-entropy (0: off, the paper's gate learns from imitation alone). The groups are
    the simulator's, never a real recording's; KPM-gated architectures only."""

    context_gate_steps: int = 0
    """Add a context term to the KPM gate: a set network over all the agent's neighbours and
    their last this many steps (``ModelConfig.context_gate_steps``; at most H; 0: off)."""

    context_gate_actions: bool = False
    """The context term reads the actions too (``ModelConfig.context_gate_actions``)."""

    gate_pretraining: str | None = field(default=None, metadata=cli(metavar="DEMOS"))
    """A demonstration folder (``mgpi simulate``) whose simulator groups the KPM gate learns
    first, as a same-group classifier: before behaviour cloning, ``gate_pretraining_updates``
    Adam steps (step size 0.002, batches of about 256 samples) of the logistic loss of every
    (agent, neighbour) pair's gate value against whether they are in one group (episodes of
    the run's own layouts are left out), after which the gate (every term of it) stays frozen
    through the run and through DAgger's rounds, and the policy learns to use it, unless
    ``gate_supervision`` goes on teaching it the groups on the run's own states. The groups
    are the simulator's, never a real recording's (unset: the paper's gate, learned from
    imitation alone); KPM-gated architectures only."""

    gate_learns_groups_only: bool = False
    """Keep the imitation loss's gradient from the KPM gate: its weights enter the pooling as
    constants, and it learns from ``gate_supervision`` (and its pretraining) alone, a
    same-group classifier that the policy uses but does not bend to its own ends (DAgger's
    aggregate, the policy's own states with the simulator's groups, included). Needs
    ``gate_supervision``."""

    gate_pretraining_scope: str = field(default="gate", metadata=cli(choices=("gate", "context")))
    """What the pretraining trains and then freezes: the whole gate, or its context term alone
    (``context``: the pairwise term, and a history term, then learn from imitation as the
    paper's gate does, so that ``kpm_gate`` stays the paper's label-free gate)."""

    gate_pretraining_updates: int = 3000
    """Optimizer steps of the gate's pretraining (``gate_pretraining``)."""

    lr_schedule: str = field(default="constant", metadata=cli(choices=LR_SCHEDULES))
    """How the Adam step size runs over the run's optimizer steps: constant, or cosine (from
    --lr down to 0 at the last step; with cosine the number of epochs defines the run)."""

    decision_weight: float = 0.0
    """Extra loss weight of the expert's decision points: each sample weighs
    ``1 + decision_weight * (1 - p)``, ``p`` the expert's probability of the agent keeping its
    current action there (0: plain behaviour cloning). A weight of the state, not of its
    label, so the loss is still minimised by the expert's own distribution at every state
    (class weights are not); it spends the training on the rare hand-overs (measured in
    docs/closed_loop.md: no help at the main job's budget)."""

    weight_average: float = 0.0
    """Decay of an exponential moving average of the weights, updated after every optimizer
    step: the run tests, saves and returns the average instead of the last step's weights
    (0: no average). It steadies where a run at a constant step size ends (each DAgger
    round); 0.99 averages over about the last 100 steps."""

    split_seed: int = 0
    """Seed of the two-fold split by layout (used with a fold)."""

    samples_per_epoch: int | None = None
    """Samples drawn (without replacement) per epoch, at most every training sample once (the
    epoch log's ``samples`` is what ran); unset: every training sample once (paper)."""

    device: str = "auto"
    """Torch device; auto is cuda when available, else cpu."""

    out_dir: str | None = field(default=None, metadata=cli("--out", metavar="DIR"))
    """Run folder: checkpoint.pt, log.jsonl, result.json (required by ``mgpi train``; from Python,
    unset keeps nothing and cannot resume)."""

    checkpoint_every: int = 1
    """Write the checkpoint every this many epochs (and always after the last)."""

    progress: bool = True
    """Show progress bars and one line per epoch."""

    def __post_init__(self) -> None:
        if self.architecture not in ARCHITECTURES:
            raise ValueError(
                f"unknown architecture {self.architecture!r}: expected one of {sorted(ARCHITECTURES)}"
            )
        if self.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {self.scenario!r}: expected 'static' or 'dynamic'")
        check_window(self.n_neighbours, self.history)
        for name in ("batch_size", "epochs", "hidden_size", "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"TrainConfig.{name} must be a positive int, got {value!r}")
        if not (self.position_noise_m >= 0 and self.gaze_noise >= 0):
            raise ValueError(f"TrainConfig noise must be >= 0, got position_noise_m={self.position_noise_m!r}, "
                             f"gaze_noise={self.gaze_noise!r}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"unknown lr_schedule {self.lr_schedule!r}: expected one of {list(LR_SCHEDULES)}")
        if not self.decision_weight >= 0:
            raise ValueError(f"TrainConfig.decision_weight must be >= 0, got {self.decision_weight!r}")
        if not 0.0 <= self.weight_average < 1.0:
            raise ValueError(f"TrainConfig.weight_average must be in [0, 1), got {self.weight_average!r}")
        if not self.learning_rate > 0:
            raise ValueError(f"TrainConfig.learning_rate must be > 0, got {self.learning_rate}")
        if self.samples_per_epoch is not None and self.samples_per_epoch < 1:
            raise ValueError(f"TrainConfig.samples_per_epoch must be unset or >= 1, got {self.samples_per_epoch}")
        if not self.gate_supervision >= 0:
            raise ValueError(f"TrainConfig.gate_supervision must be >= 0, got {self.gate_supervision!r}")
        steps = self.context_gate_steps
        if isinstance(steps, bool) or not isinstance(steps, int) or not 0 <= steps <= self.history:
            raise ValueError(f"--context-gate-steps must be an int from 0 (off) to H={self.history}, got {steps!r}")
        if isinstance(self.gate_pretraining_updates, bool) or not isinstance(self.gate_pretraining_updates, int) \
                or self.gate_pretraining_updates < 1:
            raise ValueError(f"--gate-pretraining-updates must be a positive int, got {self.gate_pretraining_updates!r}")
        if self.gate_pretraining_scope not in ("gate", "context"):
            raise ValueError(f"--gate-pretraining-scope must be gate or context, got {self.gate_pretraining_scope!r}")
        if self.gate_pretraining_scope == "context" and not steps:
            raise ValueError("--gate-pretraining-scope context pretrains the context term: give --context-gate-steps S")
        if self.context_gate_actions and not steps:
            raise ValueError("--context-gate-actions needs a context gate: give --context-gate-steps S too")
        if self.gate_learns_groups_only and not self.gate_supervision:
            raise ValueError("--gate-learns-groups-only leaves the gate nothing to learn from without "
                             "--gate-supervision W (W > 0)")
        if self.architecture not in KPM_GATED:
            for name, off in GATE_OPTIONS_OFF.items():
                if getattr(self, name) != off:
                    raise ValueError(f"--{name.replace('_', '-')} changes the KPM gate, and {self.architecture} has "
                                     f"no KPM gate: use it with {', '.join(KPM_GATED)}")

    def for_architecture(self, architecture: str) -> TrainConfig:
        """The same options for another architecture, as a grid or the main job trains its
        baselines: the options of the KPM gate (:data:`GATE_OPTIONS_OFF`) apply to the gated ones
        and are off for the others (given to one of those alone, ``mgpi train`` refuses them)."""
        gate_options = {} if architecture in KPM_GATED else GATE_OPTIONS_OFF
        return dataclasses.replace(self, architecture=architecture, **gate_options)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def check_window(n_neighbours: Any, history: Any) -> None:
    """``ValueError`` unless J and H are integers within the env's limits (one set of limits)."""
    for name, value, high in (("n_neighbours", n_neighbours, MAX_NEIGHBOURS), ("history", history, MAX_HISTORY)):
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= high:
            raise ValueError(f"{name} ({'J' if name == 'n_neighbours' else 'H'}) must be an integer in "
                             f"[1, {high}] (the env's limits), got {value!r}")


#: The paper's Sec. 5 values (30 epochs of batch 4096 over every sample), trained as the
#: authors' code trains (class-balanced loss, mirrored scenes, input noise).
PAPER = TrainConfig(class_balanced=True, mirror=True, position_noise_m=0.01, gaze_noise=0.1)
#: A few minutes on a 2-core CPU (the main job): a higher step size, because a few hundred
#: steps at 1e-3 barely move the KPM gate from 0.5; batches of 128, since four epochs of a
#: small demonstration set are few steps (batch 512: 190) and the closed loop needs more
#: (docs/closed_loop.md, "Levers on the training"); plain behaviour cloning.
SMALL = TrainConfig(epochs=4, batch_size=128, learning_rate=5e-3)
#: Seconds, for tests and smoke runs.
TINY = dataclasses.replace(SMALL, epochs=1, samples_per_epoch=1000, hidden_size=16, batch_size=512)
TRAIN_PRESETS: dict[str, TrainConfig] = {"paper": PAPER, "small": SMALL, "tiny": TINY}
