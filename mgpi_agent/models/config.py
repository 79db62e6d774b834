"""Hyper-parameters of the MGpi network and of its ablation baselines."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

#: Architectures :func:`mgpi_agent.models.build_model` knows, with what each keeps of MGpi.
ARCHITECTURES: dict[str, str] = {
    "mgpi": "Social-STM + KPM gate + average pooling, and Self-STM (the full model)",
    "nso": "neighbour state only: MGpi without the Self-STM",
    "sso": "self state only: MGpi without the social signal gating module",
    "eqpool": "equal pooling: MGpi without the KPM gate (plain average of messages)",
    "socpool": "social pooling: messages averaged per cell of a grid around the agent",
    "histkpm": "MGpi with one joint Social-STM GRU over each neighbour's gaze, position and actions "
               "(the authors' HistKPM variant): a message can say who looks at me and what they did",
}


#: The architectures whose pooling is weighted by the KPM gate (``networks.POOLING`` ``"kpm"``).
KPM_GATED = ("mgpi", "nso", "histkpm")


@dataclass(frozen=True)
class ModelConfig:
    """Everything needed to rebuild a network; plain types only (checkpoint-safe).

    The number of neighbour slots ``J`` and the history length ``H`` are *not*
    here: a model accepts any ``J`` (each sample's real neighbours given by the
    mask) and, being recurrent, any ``H`` (with a context gate, any ``H >=
    context_gate_steps``).
    """

    architecture: str = "mgpi"
    """One of :data:`ARCHITECTURES`: ``mgpi``, ``nso``, ``sso``, ``eqpool``, ``socpool``, ``histkpm``."""

    n_actions: int = 7
    """``A``, the size of the one-hot action encoding: 6 static scenario, 7 dynamic."""

    hidden_size: int = 64
    """Units of every GRU (non-verbal N, conversational C, Self-STM C'); the paper uses 64."""

    gate_hidden_size: int = 32
    """Units of the KPM gate's hidden (ELU) layer; the paper does not give it.

    The gate maps 4 numbers (current relative gaze and rotated position) to one
    weight, a smooth function of relative pose (roughly: near and facing me ->
    1). 32 ELU units are plenty for such a 4-D -> 1-D map while keeping the gate
    a negligible share of the compute (it runs once per neighbour, on the
    current step only), and few parameters keep it smooth, which helps when its
    output is reused as an affinity for group identification.
    """

    policy_hidden_size: int = 64
    """Units of the interaction policy's hidden (ELU) layer; the paper does not give
    it, 64 matches the GRU width."""

    socpool_grid: int = 4
    """SOCPOOL only: the grid has ``socpool_grid x socpool_grid`` cells (paper: 4 x 4)."""

    socpool_cell_size_m: float = 0.75
    """SOCPOOL only: side of one square grid cell, metres.

    The paper used 50 x 50 pixel cells on Synthetic, whose metric scale it does
    not state. We pick 0.75 m so that the 4 x 4 grid, centred on the agent in
    its rotated frame, spans 3 m x 3 m (+-1.5 m ahead/behind and left/right, up to
    2.1 m in the corners). That covers Hall's personal zone (<= 1.2 m) and the
    far side of an F-formation's o-space for groups of up to ~6 people (ring
    diameter ~1.5-2 m), while cells stay small enough (about one person wide) to
    separate neighbours, and people in other groups a few metres away fall off
    the grid, as in the paper's setting.
    """

    gaze_alignment: bool = False
    """Also feed the neighbour encoder, at every step, two cosines computed from the relative
    gaze and position it already gets: how straight the neighbour looks at me and how straight
    I look at the neighbour. The same observation (no new information), the products a GRU
    computes poorly from raw vectors; who is addressed is one of them. Off: the paper's 4
    inputs. The KPM gate keeps the paper's 4 inputs either way."""

    action_durations: bool = False
    """Also give the policy head how long each person has been in their current action: for
    the agent and for every neighbour, the one-hot current action scaled by the number of
    trailing steps of the window in it, divided by H (``A`` numbers each; a neighbour's go
    into its message before pooling). The same observation (no new information), a count a
    GRU learns slowly; the expert's hand-over rules read it (turn over after 10-11 steps,
    responding after 4-5, the longest talker keeping the floor). Off: the paper's network."""

    two_hop_gate: bool = False
    """Weight each neighbour by the better of its own KPM gate output and its best two-hop
    path, ``max(K_j, max_k min(K_k, K_kj))``: ``K_kj`` is the same gate applied to neighbour
    j as neighbour k sees it (j's position and gaze rotated into k's frame, computed from
    the observation). A mate across a large circle that the pairwise gate misses (2 m
    away) is reached through the mate beside it, and someone behind a mate's back is not
    (the gate reads orientation). Context beyond the pair, from the same observation.
    Off: the paper's gate. :meth:`ConversationPolicy.kpm_gate` (group identification, the
    KPM map) stays the pairwise gate either way. KPM-gated architectures only."""

    history_gate: bool = False
    """Let the KPM gate read each neighbour's Social-STM message too, not only its current gaze
    and position: the gate's value before its hard sigmoid becomes the paper's pairwise term
    plus ``Linear -> ELU -> Linear`` of the message (``[N, C]``: the neighbour's gaze,
    position and action history), so that who talks when can tell a mate from someone of
    another group. The same observation (no new information). Off: the paper's gate, which
    reads one instant. :meth:`ConversationPolicy.kpm_gate` (group identification, the KPM
    map) stays the pairwise term either way. KPM-gated architectures only."""

    context_gate_steps: int = 0
    """Add to the KPM gate's value a **context term**: a set network over every neighbour the
    agent sees, reading each one's last ``context_gate_steps`` steps of relative gaze and
    position (``Linear -> ELU -> Linear -> ELU`` of width 64 per neighbour, one masked
    self-attention layer of 4 heads across the neighbours, ``Linear -> ELU -> Linear`` to one
    number each). So whether a neighbour is a mate can depend on everyone else in view and on
    how they turned over the last steps, not on one instant of the pair. The same observation
    (no new information); observations need ``H >= context_gate_steps``. 0: no context term,
    the paper's gate. Best trained as a same-group classifier of simulated scenes first
    (``TrainConfig.gate_pretraining``). :meth:`ConversationPolicy.kpm_gate` (group
    identification, the KPM map) stays the pairwise term either way. KPM-gated architectures
    only."""

    context_gate_actions: bool = False
    """The context term also reads every neighbour's one-hot actions and the agent's own over
    those steps. Off by default: in the expert's conversations mates never talk at once, a cue
    that a gate reading the actions learns and that points the wrong way once the policy's
    own conversations break it (docs/closed_loop.md, "A gate that learns the groups in
    simulation")."""

    def __post_init__(self) -> None:
        for name in ("gaze_alignment", "action_durations", "two_hop_gate", "history_gate", "context_gate_actions"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"ModelConfig.{name} must be a bool, got {getattr(self, name)!r}")
        if self.architecture not in ARCHITECTURES:
            raise ValueError(
                f"unknown architecture {self.architecture!r}: expected one of {sorted(ARCHITECTURES)}"
            )
        for name in (
            "n_actions",
            "hidden_size",
            "gate_hidden_size",
            "policy_hidden_size",
            "socpool_grid",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"ModelConfig.{name} must be a positive int, got {value!r}")
        steps = self.context_gate_steps
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
            raise ValueError(f"ModelConfig.context_gate_steps must be an int >= 0 (0: off), got {steps!r}")
        if self.context_gate_actions and not self.context_gate_steps:
            raise ValueError("ModelConfig.context_gate_actions needs a context gate (context_gate_steps >= 1)")
        for name in ("two_hop_gate", "history_gate", "context_gate_steps"):
            if getattr(self, name) and self.architecture not in KPM_GATED:
                raise ValueError(f"ModelConfig.{name} needs a KPM-gated architecture ({', '.join(KPM_GATED)}), "
                                 f"not {self.architecture!r}")
        cell = self.socpool_cell_size_m
        if isinstance(cell, bool) or not isinstance(cell, (int, float)) or not cell > 0:
            raise ValueError(f"ModelConfig.socpool_cell_size_m must be > 0 metres, got {cell!r}")

    def to_dict(self) -> dict[str, Any]:
        """The config as a dict of plain Python types."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> ModelConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error (``ValueError``)."""
        if not isinstance(values, dict):
            raise ValueError(f"a model config must be a dict, got {type(values).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown ModelConfig fields {unknown}; known fields: {sorted(known)}")
        return cls(**values)
