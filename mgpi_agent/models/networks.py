"""The MGpi network (Sanghvi et al., AAMAS 2020) and its ablation baselines.

One class, :class:`ConversationPolicy`, builds every architecture from a
:class:`ModelConfig`; the architectures differ only in which modules exist:

=========  =================  ==============  ========================
name       Social-STM (N, C)  pooling         Self-STM (C')
=========  =================  ==============  ========================
mgpi       yes                KPM-gated mean  yes
nso        yes                KPM-gated mean  no
sso        no                 --              yes
eqpool     yes                plain mean      yes
socpool    yes                4 x 4 grid      yes
histkpm    joint (one GRU)    KPM-gated mean  yes
=========  =================  ==============  ========================

``histkpm`` is the variant the authors' code calls ``HistKPM`` (``train_model.py``,
``vStt``): one Social-STM GRU over each neighbour's joint ``[rel_gaze, rel_pos,
actions]`` history instead of the separate N and C. MGpi averages ``[N, C]`` over the
neighbours, so its policy sees "someone addressed four steps ago" and "someone looks
at me" but not that they are the same person -- what an addressee must know to respond
([closed loop](../../docs/closed_loop.md)); a joint message can carry it.

Every forward pass takes an :class:`~social_party_env.core.observation.Observation`
with leading dims ``(*batch)``, any number of neighbour slots ``J`` and any
history length ``H``, and returns action logits ``(*batch, A)`` (softmax lives in
the loss, or in :meth:`ConversationPolicy.probs`).

Speed notes (training runs at J=12, H=15, batch 4096 on a 2-core CPU): the
neighbour GRUs run as ONE batched call over ``batch x J`` rows, and only on the
rows of real neighbours (boolean selection, then a scatter back into a zero
tensor), so padded slots cost nothing but the selection.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from mgpi_agent.models.config import ARCHITECTURES, ModelConfig
from social_party_env.core.observation import Observation

#: Size of a neighbour's non-verbal feature at one step: relative gaze (2) + rotated position (2).
NONVERBAL_FEATURES = 4
#: The two mutual-gaze cosines ``ModelConfig.gaze_alignment`` adds to the neighbour encoder's input.
ALIGNMENT_FEATURES = 2


def encoder_nonverbal_features(config: ModelConfig) -> int:
    """Inputs per step of the neighbour (non-verbal or joint) encoder, before any actions."""
    return NONVERBAL_FEATURES + (ALIGNMENT_FEATURES if config.gaze_alignment else 0)


def with_gaze_alignment(rel_gaze: torch.Tensor, rel_pos: torch.Tensor) -> torch.Tensor:
    """``(..., 6)``: the relative gaze and position, then the cosine between the neighbour's gaze
    and its direction to me (``-rel_pos``) and between my gaze (+x) and my direction to it; zero
    for a neighbour at my own position (padding)."""
    distance = torch.linalg.vector_norm(rel_pos, dim=-1, keepdim=True)
    direction = rel_pos / distance.clamp(min=1e-12)  # a zero position stays zero
    looks_at_me = -(rel_gaze * direction).sum(dim=-1, keepdim=True)
    i_look_at_it = direction[..., :1]
    return torch.cat([rel_gaze, rel_pos, looks_at_me, i_look_at_it], dim=-1)


def action_durations(actions: torch.Tensor) -> torch.Tensor:
    """``(..., A)``: the last step's one-hot action of ``(..., H, A)`` one-hot histories, scaled
    by the number of trailing steps in that action over ``H`` (in ``(0, 1]``; zeros for an
    all-zero history, a padded slot)."""
    history = actions.shape[-2]
    current = actions[..., -1:, :]
    same = (actions * current).sum(dim=-1)  # (..., H): 1 where the step's action is the last one
    run = torch.cumprod(same.flip(-1), dim=-1).sum(dim=-1, keepdim=True)  # trailing run length
    return current.squeeze(-2) * run / history


#: How each architecture pools its neighbours' messages (``None``: it has no neighbour branch).
POOLING: dict[str, str | None] = {
    "mgpi": "kpm",
    "nso": "kpm",
    "sso": None,
    "eqpool": "mean",
    "socpool": "grid",
    "histkpm": "kpm",
}

#: Architectures whose Social-STM is one GRU over the joint non-verbal and action history.
JOINT_SOCIAL_STM: frozenset[str] = frozenset({"histkpm"})

#: Architectures that keep the Self-STM encoder C'.
HAS_SELF_MEMORY: dict[str, bool] = {
    "mgpi": True,
    "nso": False,
    "sso": True,
    "eqpool": True,
    "socpool": True,
    "histkpm": True,
}


#: Width of the context gate's per-neighbour embedding and attention (``ModelConfig.context_gate_steps``).
CONTEXT_GATE_WIDTH = 64
#: Attention heads of the context gate.
CONTEXT_GATE_HEADS = 4


class ContextGate(nn.Module):
    """The KPM gate's context term (``ModelConfig.context_gate_steps``): one logit per neighbour
    slot from a set network over all the agent's neighbours.

    Each neighbour's last ``steps`` steps of ``[rel_gaze, rel_pos]`` (with ``reads_actions``,
    ``[rel_gaze, rel_pos, actions]`` and the agent's own last ``steps`` one-hot actions),
    flattened, are embedded by ``Linear -> ELU -> Linear -> ELU``; one self-attention layer lets every neighbour's embedding read the others' (padded
    slots are no keys); ``[embedding, attended]`` goes through ``Linear -> ELU -> Linear``.
    Equivariant to the order of the slots; padded slots' inputs are zeroed, so garbage (even
    NaN) in them changes nothing.
    """

    def __init__(self, steps: int, n_actions: int, reads_actions: bool = False) -> None:
        super().__init__()
        self.steps, self.reads_actions = steps, reads_actions
        width = CONTEXT_GATE_WIDTH
        inputs = context_gate_inputs(steps, n_actions, reads_actions)
        self.embed = nn.Sequential(nn.Linear(inputs, width), nn.ELU(), nn.Linear(width, width), nn.ELU())
        self.attention = nn.MultiheadAttention(width, CONTEXT_GATE_HEADS, batch_first=True)
        self.out = nn.Sequential(nn.Linear(2 * width, width), nn.ELU(), nn.Linear(width, 1))

    def forward(self, rel_gaze: torch.Tensor, rel_pos: torch.Tensor, neighbour_actions: torch.Tensor,
                own_actions: torch.Tensor, is_real: torch.Tensor) -> torch.Tensor:
        """``(B, J)`` logits from ``(B, J, H, 2)``, ``(B, J, H, 2)``, ``(B, J, H, A)``, own ``(B, H, A)``
        and ``is_real (B, J)``; ``H >= steps``, of which the last ``steps`` are read."""
        steps, history = self.steps, rel_gaze.shape[-2]
        if history < steps:
            raise ValueError(f"the context gate reads the last {steps} steps (ModelConfig.context_gate_steps), "
                             f"but the observation has H={history}: observe with H >= {steps}")
        fields = [rel_gaze[:, :, -steps:], rel_pos[:, :, -steps:]]
        if self.reads_actions:
            fields.append(neighbour_actions[:, :, -steps:])
        window = torch.where(is_real[..., None], torch.cat(fields, dim=-1).flatten(2), 0.0)  # (B, J, steps * F)
        if self.reads_actions:
            own = own_actions[:, -steps:].flatten(1)[:, None, :].expand(-1, window.shape[1], -1)
            window = torch.cat([window, own], dim=-1)
        embedded = self.embed(window)
        no_key = ~is_real & ~(~is_real).all(dim=1, keepdim=True)  # nobody real: attend to all (masked later)
        attended, _ = self.attention(embedded, embedded, embedded, key_padding_mask=no_key, need_weights=False)
        return self.out(torch.cat([embedded, attended], dim=-1)).squeeze(-1)

    def multiply_adds(self, n_neighbours: int) -> int:
        """Multiply-adds of one agent's term over ``n_neighbours`` slots (the attention's
        projections and its score and value products included)."""
        return context_gate_multiply_adds(self.embed[0].in_features, n_neighbours)


def context_gate_inputs(steps: int, n_actions: int, reads_actions: bool) -> int:
    """Inputs per neighbour of the context gate: ``steps`` steps of gaze and position, and with
    ``reads_actions`` the neighbour's and the agent's one-hot actions."""
    return steps * (NONVERBAL_FEATURES + (2 * n_actions if reads_actions else 0))


def context_gate_multiply_adds(inputs: int, n_neighbours: int) -> int:
    """Multiply-adds of :class:`ContextGate` for one agent with ``inputs`` per neighbour: the
    embedding, the attention's four projections, its scores and values, and the output layers."""
    width = CONTEXT_GATE_WIDTH
    per_slot = inputs * width + width * width + 4 * width * width + 2 * n_neighbours * width + 2 * width * width + width
    return n_neighbours * per_slot


class NoKPMGateError(RuntimeError):
    """Raised when the KPM gate of an architecture that has none is asked for."""


def last_hidden_state(gru: nn.GRU, sequences: torch.Tensor) -> torch.Tensor:
    """Final hidden state of a one-layer ``batch_first`` GRU: ``(R, H, I) -> (R, hidden)``.

    This is the paper's "linearly-activated GRU" message: the last state as is,
    with no extra nonlinearity on top.
    """
    _, final_state = gru(sequences)
    return final_state[0]


class ConversationPolicy(nn.Module):
    """MGpi or one of its baselines, chosen by ``config.architecture``.

    Attributes:
        nonverbal_encoder: N, GRU over a neighbour's ``[rel_gaze, rel_pos]`` history.
        conversational_encoder: C, GRU over a neighbour's one-hot action history.
        gate: K, the KPM gate ``Linear(4, G) -> ELU -> Linear(G, 1) -> hard-sigmoid``.
        history_gate, context_gate: the optional terms added to the gate's value before its
            hard sigmoid (``ModelConfig.history_gate``, ``ModelConfig.context_gate_steps``).
        self_encoder: C', GRU over the agent's own one-hot action history.
        policy: ``Linear -> ELU -> Linear`` to action logits.
        Modules an architecture does not use are ``None``.
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.pooling = POOLING[config.architecture]
        self.has_self_memory = HAS_SELF_MEMORY[config.architecture]
        hidden, n_actions = config.hidden_size, config.n_actions

        self.nonverbal_encoder: nn.GRU | None = None
        self.conversational_encoder: nn.GRU | None = None
        self.gate: nn.Sequential | None = None
        self.self_encoder: nn.GRU | None = None
        self.joint_encoder: nn.GRU | None = None

        policy_inputs = 0
        if self.pooling is not None and config.architecture in JOINT_SOCIAL_STM:
            self.joint_encoder = nn.GRU(encoder_nonverbal_features(config) + n_actions, hidden, batch_first=True)
            message_size = hidden
        elif self.pooling is not None:
            self.nonverbal_encoder = nn.GRU(encoder_nonverbal_features(config), hidden, batch_first=True)
            self.conversational_encoder = nn.GRU(n_actions, hidden, batch_first=True)
            message_size = 2 * hidden
        if self.pooling is not None and config.action_durations:
            message_size += n_actions
        if self.pooling is not None:
            n_cells = config.socpool_grid**2 if self.pooling == "grid" else 1
            policy_inputs += n_cells * message_size
        if self.pooling == "kpm":
            self.gate = nn.Sequential(
                nn.Linear(NONVERBAL_FEATURES, config.gate_hidden_size),
                nn.ELU(),
                nn.Linear(config.gate_hidden_size, 1),
                nn.Hardsigmoid(),
            )
        self.history_gate: nn.Sequential | None = None
        if self.pooling == "kpm" and config.history_gate:
            self.history_gate = nn.Sequential(
                nn.Linear(message_size, config.gate_hidden_size), nn.ELU(), nn.Linear(config.gate_hidden_size, 1)
            )
        self.pooling_trains_gate = True
        """Whether the pooling's gradient reaches the gate (a training switch, not part of the
        network: ``TrainConfig.gate_learns_groups_only`` turns it off)."""
        self.context_gate: ContextGate | None = None
        if self.pooling == "kpm" and config.context_gate_steps:
            self.context_gate = ContextGate(config.context_gate_steps, n_actions, config.context_gate_actions)
        if self.has_self_memory:
            self.self_encoder = nn.GRU(n_actions, hidden, batch_first=True)
            policy_inputs += hidden + (n_actions if config.action_durations else 0)
        self.policy = nn.Sequential(
            nn.Linear(policy_inputs, config.policy_hidden_size),
            nn.ELU(),
            nn.Linear(config.policy_hidden_size, n_actions),
        )

    @property
    def has_kpm_gate(self) -> bool:
        """Whether :meth:`kpm_gate` is available (``mgpi``, ``nso`` and ``histkpm``)."""
        return self.gate is not None

    def kpm_gate(self, rel_gaze: torch.Tensor, rel_pos: torch.Tensor) -> torch.Tensor:
        """Importance weight K in [0, 1] of neighbours seen at one instant.

        Args:
            rel_gaze: ``(..., 2)`` neighbour gaze in the observer's frame (unit vectors).
            rel_pos: ``(..., 2)`` neighbour position in the observer's frame, metres.

        Returns:
            ``(...)`` weights, the same function the forward pass applies to each
            neighbour's current (last-step) ``rel_gaze, rel_pos``.

        Raises:
            NoKPMGateError: the architecture has no KPM gate.
        """
        return self._existing_gate()(torch.cat([rel_gaze, rel_pos], dim=-1)).squeeze(-1)

    def _existing_gate(self) -> nn.Sequential:
        if self.gate is None:
            gated = sorted(name for name, pooling in POOLING.items() if pooling == "kpm")
            raise NoKPMGateError(
                f"architecture {self.config.architecture!r} has no KPM gate; only {gated} have one"
            )
        return self.gate

    def forward(
        self, observation: Observation, neighbour_index: torch.Tensor | None = None, with_gate_logits: bool = False
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor | None]:
        """Action logits ``(*batch, A)`` of observations with leading dims ``(*batch)``.

        ``neighbour_index`` (optional, ``(W, N, J)``, -1 for padding) says that the
        batch is ``W`` whole windows with every one of their ``N`` slots observing,
        and which slot each neighbour is. The conversational encoder C depends only
        on the neighbour's own action history, which is that slot's ``own_actions``,
        so it then runs once per person instead of once per (observer, neighbour)
        pair; the result is the same up to float rounding.

        With ``with_gate_logits`` it returns ``(logits, gate_logits)``: the KPM gate's value z
        before its hard sigmoid (``K = clamp(z / 6 + 1/2, 0, 1)``) for every neighbour slot,
        ``(*batch, J)`` (padded slots hold the value of zero inputs), or ``None`` for an
        architecture without the gate; what ``TrainConfig.gate_supervision`` trains, reading z
        as a logit (unlike K, it has a gradient everywhere).
        """
        own_actions = observation.own_actions
        batch_shape = own_actions.shape[:-2]
        history, n_actions = own_actions.shape[-2:]
        if n_actions != self.config.n_actions:
            raise ValueError(
                f"observation has A={n_actions} actions, model was built for "
                f"A={self.config.n_actions}"
            )
        features: list[torch.Tensor] = []
        gate_logits = None
        if self.pooling is not None:
            pooled, gate_logits = self._pooled_neighbour_message(observation, neighbour_index)
            features.append(pooled)
        if self.self_encoder is not None:
            own = own_actions.reshape(-1, history, n_actions)
            features.append(last_hidden_state(self.self_encoder, own))
            if self.config.action_durations:
                features.append(action_durations(own))
        logits = self.policy(torch.cat(features, dim=-1)).reshape(*batch_shape, n_actions)
        if not with_gate_logits:
            return logits
        return logits, None if gate_logits is None else gate_logits.reshape(*batch_shape, -1)

    def probs(self, observation: Observation) -> torch.Tensor:
        """Action probabilities ``(*batch, A)`` (softmax of :meth:`forward`)."""
        return torch.softmax(self(observation), dim=-1)

    # ------------------------------------------------------------------ social signal gating

    def _pooled_neighbour_message(
        self, observation: Observation, neighbour_index: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``(B, P)`` pooled neighbour message, ``B`` the flattened batch, and the KPM gate's
        logits ``(B, J)`` (``None`` without the gate)."""
        rel_gaze, rel_pos = observation.rel_gaze, observation.rel_pos
        n_neighbours, history = rel_gaze.shape[-3:-1]
        n_actions = self.config.n_actions
        rel_gaze = rel_gaze.reshape(-1, n_neighbours, history, 2)
        rel_pos = rel_pos.reshape(-1, n_neighbours, history, 2)
        neighbour_actions = observation.neighbour_actions.reshape(
            -1, n_neighbours, history, n_actions
        )
        is_real = observation.mask.reshape(-1, n_neighbours) > 0.5  # (B, J)

        if self.config.gaze_alignment:
            nonverbal = with_gaze_alignment(rel_gaze, rel_pos)  # (B, J, H, 6)
        else:
            nonverbal = torch.cat([rel_gaze, rel_pos], dim=-1)  # (B, J, H, 4)
        shared = None
        if neighbour_index is not None and self.joint_encoder is None:
            shared = self._shared_conversational_messages(observation.own_actions, neighbour_index)
        messages = self._neighbour_messages(nonverbal, neighbour_actions, is_real, shared)  # (B, J, 2h)
        if self.config.action_durations:  # padded slots zeroed: garbage (even NaN) must not reach the output
            durations = torch.where(is_real[..., None], action_durations(neighbour_actions), 0.0)
            messages = torch.cat([messages, durations], dim=-1)

        # current step only; padded slots are zeroed so that garbage (even NaN) in
        # them can reach neither the output nor the gradients
        current_gaze = torch.where(is_real[..., None], rel_gaze[:, :, -1], 0.0)
        current_pos = torch.where(is_real[..., None], rel_pos[:, :, -1], 0.0)
        real_weight = is_real.to(messages.dtype)

        gate_logits = None
        if self.pooling == "grid":
            return self._grid_pool(messages, current_pos, is_real), None
        if self.pooling == "kpm":
            gate = self._existing_gate()
            own_actions = observation.own_actions.reshape(-1, history, n_actions)
            gate_logits = self._gate_value(rel_gaze, rel_pos, neighbour_actions, own_actions, is_real, messages)
            # the imitation loss may be kept from the gate (TrainConfig.gate_learns_groups_only)
            weights = gate[-1](gate_logits if self.pooling_trains_gate else gate_logits.detach())
            if self.config.two_hop_gate:
                weights = self._two_hop(weights, current_gaze, current_pos, is_real)
            weights = weights * real_weight
        else:  # "mean": every real neighbour counts the same
            weights = real_weight
        n_real = real_weight.sum(dim=1, keepdim=True).clamp(min=1.0)  # no neighbour -> zero message
        return torch.einsum("bj,bjd->bd", weights, messages) / n_real, gate_logits

    def _gate_value(self, rel_gaze: torch.Tensor, rel_pos: torch.Tensor, neighbour_actions: torch.Tensor,
                    own_actions: torch.Tensor, is_real: torch.Tensor, messages: torch.Tensor | None) -> torch.Tensor:
        """The KPM gate's value before its hard sigmoid ``(B, J)``: the pairwise term of the current
        step (padded slots read zeros), plus the history term of ``messages`` and the context term
        where the model has them."""
        current = torch.cat([rel_gaze[:, :, -1], rel_pos[:, :, -1]], dim=-1)
        current = torch.where(is_real[..., None], current, 0.0)  # garbage (even NaN) stays out
        value = self._existing_gate()[:-1](current).squeeze(-1)
        if self.history_gate is not None:  # padded slots' messages are zeros, and masked after
            assert messages is not None
            value = value + self.history_gate(messages).squeeze(-1)
        if self.context_gate is not None:
            value = value + self.context_gate(rel_gaze, rel_pos, neighbour_actions, own_actions, is_real)
        return value

    def gate_logits(self, observation: Observation, neighbour_index: torch.Tensor | None = None) -> torch.Tensor:
        """``(*batch, J)``: the KPM gate's value before its hard sigmoid, as ``forward(...,
        with_gate_logits=True)`` gives it, without the policy (and without the Social-STM unless
        the history term reads its messages); what the gate's pretraining trains."""
        rel_gaze, rel_pos = observation.rel_gaze, observation.rel_pos
        batch_shape, (n_neighbours, history) = rel_gaze.shape[:-3], rel_gaze.shape[-3:-1]
        if self.history_gate is not None:
            return self(observation, neighbour_index=neighbour_index, with_gate_logits=True)[1]
        n_actions = self.config.n_actions
        value = self._gate_value(rel_gaze.reshape(-1, n_neighbours, history, 2),
                                 rel_pos.reshape(-1, n_neighbours, history, 2),
                                 observation.neighbour_actions.reshape(-1, n_neighbours, history, n_actions),
                                 observation.own_actions.reshape(-1, history, n_actions),
                                 observation.mask.reshape(-1, n_neighbours) > 0.5, None)
        return value.reshape(*batch_shape, n_neighbours)

    def _two_hop(self, direct: torch.Tensor, gaze: torch.Tensor, pos: torch.Tensor, is_real: torch.Tensor) -> torch.Tensor:
        """``max(K_j, max_k min(K_k, K_kj))`` ``(B, J)`` (``ModelConfig.two_hop_gate``): ``K_kj``
        the gate of neighbour j as neighbour k sees it, j's gaze and offset from k rotated into
        k's frame by k's gaze ``(c, s)``, as the env rotates into an observer's: ``(c x + s y, c y - s x)``."""
        # the env's rotate_into_frame writes into out= arrays, which autograd refuses: the same
        # products, written out
        c, s = gaze[:, :, None, 0], gaze[:, :, None, 1]  # neighbour k's gaze, (B, J, 1)
        offset = pos[:, None, :, :] - pos[:, :, None, :]  # (B, k, j, 2): j's position from k
        other = gaze[:, None, :, :].expand_as(offset)  # j's gaze
        seen_by_k = torch.stack([c * offset[..., 0] + s * offset[..., 1], c * offset[..., 1] - s * offset[..., 0],
                                 c * other[..., 0] + s * other[..., 1], c * other[..., 1] - s * other[..., 0]], -1)
        via = self.kpm_gate(seen_by_k[..., 2:], seen_by_k[..., :2])  # (B, k, j)
        n = direct.shape[1]
        path = is_real[:, :, None] & is_real[:, None, :] & ~torch.eye(n, dtype=torch.bool, device=direct.device)
        through = torch.where(path, torch.minimum(direct[:, :, None], via), 0.0)
        return torch.maximum(direct, through.amax(dim=1)) if n > 1 else direct

    def _shared_conversational_messages(
        self, own_actions: torch.Tensor, neighbour_index: torch.Tensor
    ) -> torch.Tensor:
        """C of every neighbour ``(W*N*J, h)`` from one C pass over the ``W*N`` people."""
        if own_actions.dim() != 4 or neighbour_index.shape[:2] != own_actions.shape[:2]:
            raise ValueError(
                "neighbour_index needs window batches: own_actions (W, N, H, A) and "
                f"neighbour_index (W, N, J), got {tuple(own_actions.shape)} and "
                f"{tuple(neighbour_index.shape)}"
            )
        assert self.conversational_encoder is not None
        windows, slots, history, n_actions = own_actions.shape
        per_person = last_hidden_state(
            self.conversational_encoder, own_actions.reshape(windows * slots, history, n_actions)
        ).reshape(windows, slots, -1)
        window = torch.arange(windows, device=own_actions.device)[:, None, None]
        gathered = per_person[window, neighbour_index.clamp(min=0)]  # (W, N, J, h)
        return gathered.reshape(-1, gathered.shape[-1])

    def _neighbour_messages(
        self,
        nonverbal: torch.Tensor,
        neighbour_actions: torch.Tensor,
        is_real: torch.Tensor,
        shared_conversational: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Social-STM messages ``[N, C]`` ``(B, J, 2h)``; zeros for padded slots.

        Both GRUs run once over all real ``(sample, neighbour)`` rows together; with
        ``shared_conversational`` (``(B*J, h)``) C is taken from it instead.
        """
        n_samples, n_neighbours, history, _ = nonverbal.shape
        rows = n_samples * n_neighbours
        nonverbal = nonverbal.reshape(rows, history, nonverbal.shape[-1])
        neighbour_actions = neighbour_actions.reshape(rows, history, -1)
        joint = self.joint_encoder
        message_size = self.config.hidden_size * (1 if joint is not None else 2)

        def encode(nonverbal_rows: torch.Tensor, action_rows: torch.Tensor, row_index: torch.Tensor | None) -> torch.Tensor:
            if joint is not None:  # histkpm: one GRU over both histories
                return last_hidden_state(joint, torch.cat([nonverbal_rows, action_rows], dim=-1))
            assert self.nonverbal_encoder is not None and self.conversational_encoder is not None
            if shared_conversational is None:
                conversational = last_hidden_state(self.conversational_encoder, action_rows)
            else:
                conversational = shared_conversational if row_index is None else shared_conversational[row_index]
            return torch.cat([last_hidden_state(self.nonverbal_encoder, nonverbal_rows), conversational], dim=-1)

        is_real_row = is_real.reshape(rows)
        if bool(is_real_row.all()):
            messages = encode(nonverbal, neighbour_actions, None)
        else:
            real_rows = is_real_row.nonzero().squeeze(1)
            messages = nonverbal.new_zeros(rows, message_size)
            if real_rows.numel() > 0:
                real_messages = encode(nonverbal[real_rows], neighbour_actions[real_rows], real_rows)
                messages = messages.index_copy(0, real_rows, real_messages)
        return messages.reshape(n_samples, n_neighbours, message_size)

    def _grid_pool(
        self, messages: torch.Tensor, current_pos: torch.Tensor, is_real: torch.Tensor
    ) -> torch.Tensor:
        """SOCPOOL: average messages per grid cell, cells concatenated -> ``(B, G*G*2h)``.

        The ``G x G`` grid of ``socpool_cell_size_m`` cells is centred on the agent
        in its rotated frame (+x = its gaze). Cell ``(i, j)`` covers
        ``x in [(i - G/2) c, (i - G/2 + 1) c)`` and likewise ``y`` with ``j``; cells
        are concatenated row-major in ``(i, j)``. Neighbours off the grid are
        dropped; an empty cell contributes zeros.
        """
        grid, cell_size = self.config.socpool_grid, self.config.socpool_cell_size_m
        n_samples = messages.shape[0]
        cell_xy = torch.floor(current_pos / cell_size + grid / 2).long()  # (B, J, 2)
        on_grid = is_real & ((cell_xy >= 0) & (cell_xy < grid)).all(dim=-1)
        cell_index = (cell_xy[..., 0] * grid + cell_xy[..., 1]).clamp(0, grid * grid - 1)
        membership = F.one_hot(cell_index, grid * grid).to(messages.dtype)
        membership = membership * on_grid[..., None].to(messages.dtype)  # (B, J, cells)
        cell_sums = torch.einsum("bjc,bjd->bcd", membership, messages)
        cell_counts = membership.sum(dim=1).clamp(min=1.0)  # (B, cells)
        return (cell_sums / cell_counts[..., None]).reshape(n_samples, -1)


def build_model(config: ModelConfig) -> ConversationPolicy:
    """The network ``config`` describes (``ValueError`` for an unknown architecture)."""
    if config.architecture not in ARCHITECTURES:
        raise ValueError(
            f"unknown architecture {config.architecture!r}: expected one of {sorted(ARCHITECTURES)}"
        )
    return ConversationPolicy(config)


def count_flops_per_sample(config: ModelConfig, n_neighbours: int, history: int) -> int:
    """Forward-pass FLOPs of one sample with ``J = n_neighbours`` real neighbours.

    Counted as 2 x multiply-adds of the matrix products (elementwise gate
    arithmetic, activations, biases and pooling are ignored, a few percent):

    - a GRU with input size ``I`` and ``h`` units over ``H`` steps:
      ``H * 3h * (I + h)`` multiply-adds (reset, update and candidate gates, each
      an input and a hidden projection);
    - Social-STM: ``J * (GRU(I=4) + GRU(I=A))`` (histkpm: ``J * GRU(I=4+A)``);
    - KPM gate (mgpi, nso, histkpm): ``J * (4 g + g)``, ``g = gate_hidden_size``, and with
      ``history_gate`` ``J * (M g + g)`` more, ``M`` the size of a neighbour's message, and
      with ``context_gate_steps`` :meth:`ContextGate.multiply_adds` more;
    - Self-STM (all but nso): ``GRU(I=A)``;
    - policy: ``P_in * p + p * A``, ``p = policy_hidden_size`` and ``P_in`` the
      pooled message (``2h``, or ``G^2 * 2h`` for socpool) plus ``h`` with a Self-STM.

    A training step (forward + backward) costs about 3x this.
    """
    hidden, n_actions = config.hidden_size, config.n_actions
    pooling = POOLING[config.architecture]

    def gru_multiply_adds(input_size: int) -> int:
        return history * 3 * hidden * (input_size + hidden)

    multiply_adds = 0
    policy_inputs = 0
    n_cells = config.socpool_grid**2 if pooling == "grid" else 1
    if pooling is not None and config.architecture in JOINT_SOCIAL_STM:
        multiply_adds += n_neighbours * gru_multiply_adds(encoder_nonverbal_features(config) + n_actions)
        policy_inputs += hidden
    elif pooling is not None:
        multiply_adds += n_neighbours * (
            gru_multiply_adds(encoder_nonverbal_features(config)) + gru_multiply_adds(n_actions)
        )
        policy_inputs += n_cells * 2 * hidden
    if pooling is not None and config.action_durations:
        policy_inputs += n_cells * n_actions
    if pooling == "kpm":
        gate_hidden = config.gate_hidden_size
        multiply_adds += n_neighbours * (NONVERBAL_FEATURES * gate_hidden + gate_hidden)
        if config.history_gate:  # its term of the neighbour's message
            message = hidden * (1 if config.architecture in JOINT_SOCIAL_STM else 2)
            message += n_actions if config.action_durations else 0
            multiply_adds += n_neighbours * (message * gate_hidden + gate_hidden)
        if config.context_gate_steps:
            inputs = context_gate_inputs(config.context_gate_steps, n_actions, config.context_gate_actions)
            multiply_adds += context_gate_multiply_adds(inputs, n_neighbours)
    if HAS_SELF_MEMORY[config.architecture]:
        multiply_adds += gru_multiply_adds(n_actions)
        policy_inputs += hidden + (n_actions if config.action_durations else 0)
    multiply_adds += (
        policy_inputs * config.policy_hidden_size + config.policy_hidden_size * n_actions
    )
    return 2 * multiply_adds
