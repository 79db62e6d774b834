"""The world's state (:class:`World`), who is with whom (:class:`GroupView`), and helpers
shared by every rule set. Pure NumPy; nothing here mutates its inputs.

**A batch of parties.** Every per-slot array of a :class:`World` may carry a leading
batch axis: ``(B, n)`` for B parties padded to the same ``n`` slots (``in_party`` False
for a padding slot), with ``t`` of shape ``(B,)``. The rule sets are written for such
batches; a world of one party (``(n,)`` arrays, an int ``t``) goes through the same
functions as a batch of one (:func:`as_batch`, :func:`party`). Random draws come from one
generator per party (:class:`PartyRandom`), so party b's episode never depends on B or on
the other parties: each party draws exactly what it would draw alone, in the same order.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from functools import cached_property
from typing import NamedTuple

import numpy as np

from social_party_env.core.actions import TALKING_ACTIONS, Action

# Plain ints and lookup tables indexed by action: IntEnum attribute access and np.isin are
# slow in the step loop. Public, so that the expert, rollouts and rendering share them.
SPEAKING, LISTENING, DISTRACTED, STRONGLY_ADDRESSING, WEAKLY_ADDRESSING, RESPONDING, MOVING = (int(a) for a in Action)
IS_TALKING = np.array([a in TALKING_ACTIONS for a in Action])
"""``IS_TALKING[action]``: the action holds the floor (speaking, addressing, responding)."""
IS_ADDRESSING = np.isin(np.arange(len(Action)), (STRONGLY_ADDRESSING, WEAKLY_ADDRESSING))
"""``IS_ADDRESSING[action]``: strong or weak addressing."""
IS_TALKING_TO_PARTNER = np.isin(np.arange(len(Action)), (STRONGLY_ADDRESSING, WEAKLY_ADDRESSING, RESPONDING))
"""``IS_TALKING_TO_PARTNER[action]``: addressing or responding (an action aimed at one person)."""
_EPS = 1e-9


@dataclass(frozen=True)
class World:
    """State of every agent at one step. Arrays are indexed by agent slot.

    Slots ``0 .. n_people - 1`` are the layout's people, in layout order. Under
    ``rules="paper"`` every person alone gets an invisible partner (the authors' simulator
    talks with them): its slot comes after all people, ``visible`` is False, and nothing
    outside the core sees it (the env observes, rewards and records people only).

    Attributes:
        positions: ``(n, 2)`` metres.
        gazes: ``(n, 2)`` unit gaze vectors.
        actions: ``(n,)`` current action (the one taken at the last step).
        group_ids: ``(n,)`` ground-truth group; changes only when a mover arrives.
        steps_in_action: ``(n,)`` steps spent in the current action (1 on its first step).
        turn_length: ``(n,)`` drawn length of the current speaking turn (steps).
        response_delay: ``(n,)`` drawn time an addressee waits before it responds (steps;
            under ``"attentive"``: how long the addresser addresses).
        respond_length: ``(n,)`` drawn RESPONDING time (steps; ``"attentive"`` only).
        partner: ``(n,)`` the other end of an address: for the addresser its addressee, for
            the addressee its addresser, else -1 (``"paper"``: kept from the address until the
            hand-over; ``"attentive"``: while addressing or responding).
        distraction_targets: ``(n, 2)`` the point the agent looks toward when it looks at no
            one in particular (metres): ``"attentive"``: where a distracted agent looks;
            ``"paper"``: every agent's look-at point (the authors' ``look_at``).
        move_targets: ``(n,)`` group a mover walks to, -1 when not walking.
        newcomer: ``(n,)`` joined its group and not yet welcomed (``"attentive"``).
        t: step counter (0 at reset).
        visible: ``(n,)`` a person of the layout (False: an invisible partner). Default: all.
        waiting_since: ``(n,)`` ``"paper"``: the step from which an addressee (or a welcomed
            newcomer) counts its response delay, -1 when not waiting. Default: all -1.
        floor_changed_at: ``(n,)`` ``"paper"``: the last step at which the agent's group
            changed speaker (the dynamic scenario's distraction onset counts from it).
            Default: all 0.
        home_gazes: ``(n, 2)`` the layout's gazes, which the static ``"paper"`` listeners
            look back along at a turn change. Default: ``gazes``.
        in_party: ``(n,)`` the slot holds someone (a person or an invisible partner); False
            only for the padding slots of a batch of parties. Default: all.

    In a batch every array gains a leading axis ``(B, ...)`` and ``t`` is ``(B,)``.
    """

    positions: np.ndarray
    gazes: np.ndarray
    actions: np.ndarray
    group_ids: np.ndarray
    steps_in_action: np.ndarray
    turn_length: np.ndarray
    response_delay: np.ndarray
    respond_length: np.ndarray
    partner: np.ndarray
    distraction_targets: np.ndarray
    move_targets: np.ndarray
    newcomer: np.ndarray
    t: int = 0
    visible: np.ndarray = field(default=None)  # type: ignore[assignment]
    waiting_since: np.ndarray = field(default=None)  # type: ignore[assignment]
    floor_changed_at: np.ndarray = field(default=None)  # type: ignore[assignment]
    home_gazes: np.ndarray = field(default=None)  # type: ignore[assignment]
    in_party: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        # built on every step: only the fields left out get their defaults (no per-step dict)
        if self.visible is None:
            object.__setattr__(self, "visible", np.ones(self.actions.shape, dtype=bool))
        if self.waiting_since is None:
            object.__setattr__(self, "waiting_since", np.full(self.actions.shape, -1, dtype=np.int64))
        if self.floor_changed_at is None:
            object.__setattr__(self, "floor_changed_at", np.zeros(self.actions.shape, dtype=np.int64))
        if self.home_gazes is None:
            object.__setattr__(self, "home_gazes", np.asarray(self.gazes, dtype=np.float64).copy())
        if self.in_party is None:
            object.__setattr__(self, "in_party", np.ones(self.actions.shape, dtype=bool))

    @property
    def n_agents(self) -> int:
        """Slots in the world (of each party), invisible partners and padding included."""
        return int(self.actions.shape[-1])

    @property
    def batched(self) -> bool:
        """The arrays carry a leading batch axis (a batch of parties)."""
        return self.actions.ndim == 2

    @cached_property
    def n_people(self):
        """The layout's people (the visible slots, which come first): an int, or ``(B,)``."""
        if self.batched:
            return np.count_nonzero(self.visible, axis=-1)
        return int(np.count_nonzero(self.visible))

    @cached_property
    def view(self) -> GroupView:
        """Who is with whom (computed once per world, shared by the rules and the expert)."""
        return group_view(self)


class GroupView(NamedTuple):
    """Who is with whom right now (derived from a :class:`World`, never stored)."""

    participant: np.ndarray  # (n,) not MOVING
    same_group: np.ndarray  # (n, n) both participants of the same group (diagonal included)
    others: np.ndarray  # (n, n) same_group without the diagonal
    n_others: np.ndarray  # (n,) other participants in my group
    holder: np.ndarray  # (n,) floor holder of my group, -1 if nobody talks
    centre_of_others: np.ndarray  # (n, 2) mean position of the other participants (own position if none)


def group_view(world: World) -> GroupView:
    """Who is with whom in ``world`` (one party or a batch: leading axes are kept)."""
    n = world.n_agents
    participant = (world.actions != MOVING) & world.in_party
    groups = world.group_ids
    same = (groups[..., :, None] == groups[..., None, :]) & participant[..., :, None] & participant[..., None, :]
    others = same & ~np.eye(n, dtype=bool)
    n_others = others.sum(axis=-1)
    talking = IS_TALKING[world.actions] & participant
    # The floor holder is the group's talker who has talked longest (ties: lowest slot); the
    # expert sends every other talker back to listening, so with the expert it is unique.
    index = np.arange(n)
    score = np.where(same & talking[..., None, :], world.steps_in_action[..., None, :] * (n + 1) + (n - index), -1)
    holder = np.where(score.max(axis=-1) >= 0, score.argmax(axis=-1), -1)
    counts = np.maximum(n_others, 1)[..., None]
    centre = np.where(n_others[..., None] > 0, _summed_positions(world, others) / counts, world.positions)
    return GroupView(participant, same, others, n_others, holder, centre)


def _summed_positions(world: World, others: np.ndarray) -> np.ndarray:
    if not world.batched:
        return others.astype(float) @ world.positions
    shape = others.shape
    parties = np.repeat(np.arange(shape[0]), shape[1])
    sums = member_centres(others.reshape(-1, shape[2]), world.positions, parties, world.in_party.sum(axis=-1))
    return sums.reshape(shape[0], shape[1], -1)


def draw_duration(mean: float, noise: float, rng: np.random.Generator, size: int) -> np.ndarray:
    """``round(mean * (1 + noise * N(0, 1)))``, at least one step (relative noise)."""
    return np.maximum(1, np.rint(mean * (1.0 + noise * rng.standard_normal(size)))).astype(np.int64)


def draw_whole_steps(mean: float, sd: float, rng: np.random.Generator, size: int) -> np.ndarray:
    """``max(ceil(N(mean, sd)), 1)`` whole steps (absolute noise, the authors' draw)."""
    return np.maximum(1, np.ceil(mean + sd * rng.standard_normal(size))).astype(np.int64)


def unit(vectors: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Row-normalise ``vectors``; rows of (near) zero length take ``fallback`` instead: no NaN."""
    norm = np.sqrt((vectors * vectors).sum(axis=-1, keepdims=True))
    return np.where(norm > _EPS, vectors / np.maximum(norm, _EPS), fallback)


def choose_among(candidates: np.ndarray, rng) -> np.ndarray:
    """For each row of boolean ``candidates (k, n)`` one column uniformly, -1 for an empty row.

    ``rng``: a generator, or the :class:`RowDraws` of a batch's rows."""
    keys = np.where(candidates, rng.random(candidates.shape), -1.0)
    return np.where(candidates.any(axis=1), keys.argmax(axis=1), -1)


def one_per_group(groups: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``(n,)`` bool: one member of each group, drawn uniformly (one uniform per slot)."""
    n = groups.size
    key = rng.random(n)
    order = np.lexsort((key, groups))
    first = np.ones(n, dtype=bool)
    first[1:] = groups[order][1:] != groups[order][:-1]
    chosen = np.zeros(n, dtype=bool)
    chosen[order[first]] = True
    return chosen


def pick_target_groups(world: World, rows, rng) -> np.ndarray:
    """A group for each new mover in ``rows`` to walk to, uniformly among the other groups
    with participants (-1 if there is none): one candidate column per group, so that big
    groups are not favoured.

    ``rows``: slots of a one-party world (with a generator), or ``(parties, slots)`` of a
    batch (with the rows' :class:`RowDraws`)."""
    if not world.batched:
        parties = np.zeros_like(rows)
        return pick_target_groups(as_batch(world), (parties, rows), PartyRandom([rng], [world.n_agents]).rows(parties))
    parties, slots = rows
    view = world.view
    groups = world.group_ids[parties]
    other_groups = (groups != world.group_ids[parties, slots][:, None]) & view.participant[parties]
    # a participant is its group's first when no lower slot is a participant of the same group
    lower = np.tri(world.n_agents, k=-1, dtype=bool)
    first_of_group = view.participant & ~(view.same_group & lower).any(axis=-1)
    chosen = choose_among(other_groups & first_of_group[parties], rng)
    return np.where(chosen >= 0, np.take_along_axis(groups, np.maximum(chosen, 0)[:, None], axis=1)[:, 0], -1)


class FirstMatch:
    """An expert's ordered rules, first match wins: a deterministic choice per slot, plus at
    most one alternative action taken with some probability instead. Any array shape."""

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.choice = np.full(shape, LISTENING)
        self.alternative_action = np.full(shape, LISTENING)
        self.p_alternative = np.zeros(shape)
        self.decided = np.zeros(shape, dtype=bool)
        self.has_alternative = np.zeros(shape, dtype=bool)

    def deterministic(self, where: np.ndarray, action: np.ndarray | int) -> None:
        """Undecided slots in ``where`` take ``action`` (a scalar, or an array of the shape)."""
        where = where & ~self.decided
        self.choice[where] = action if np.isscalar(action) else np.asarray(action)[where]
        self.decided |= where

    def alternative(self, where: np.ndarray, action: int, p: np.ndarray | float) -> None:
        """Undecided slots in ``where`` with no alternative yet take ``action`` with probability ``p``
        instead of what a later rule decides."""
        where = where & ~self.decided & ~self.has_alternative
        self.alternative_action[where] = action
        self.p_alternative[where] = p if np.isscalar(p) else np.asarray(p)[where]
        self.has_alternative |= where

    def probabilities(self, n_actions: int) -> np.ndarray:
        return action_distribution(self.choice, self.alternative_action, self.p_alternative, n_actions)


def _party_runs(parties: np.ndarray):
    """``(party, start, stop)`` of each run of equal entries of the sorted ``parties``."""
    if parties.size == 0:
        return []
    if parties[0] == parties[-1]:  # one party (always so for a party alone): no search
        return [(int(parties[0]), 0, int(parties.size))]
    cuts = np.flatnonzero(parties[1:] != parties[:-1]) + 1
    starts, stops = [0, *cuts.tolist()], [*cuts.tolist(), int(parties.size)]
    return [(int(parties[start]), start, stop) for start, stop in zip(starts, stops)]


def member_centres(members: np.ndarray, positions: np.ndarray, parties: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """``(k, 2)`` sums of the positions of each row's members (``members (k, n)``, row r in
    party ``parties[r]`` (sorted) of ``positions (B, n, 2)``, whose first ``slots[b]`` slots
    are in the party).

    One matrix product per party over its own slots: BLAS's sums (and NumPy's pairwise
    ones) depend on the arrays' sizes, so this gives the float sums the party computes
    alone, whatever else (and whatever padding) is in the batch."""
    out = np.zeros((members.shape[0], positions.shape[-1]))
    for b, start, stop in _party_runs(parties):
        out[start:stop] = members[start:stop, : slots[b]].astype(float) @ positions[b, : slots[b]]
    return out


def party_row_sums(values: np.ndarray, parties: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """``(k,)`` each row of ``values (k, n)`` summed over its party's own slots (see
    :func:`member_centres`: the sums a party alone computes)."""
    out = np.zeros(values.shape[0])
    for b, start, stop in _party_runs(parties):
        out[start:stop] = values[start:stop, : slots[b]].sum(axis=1)
    return out


def action_distribution(choice: np.ndarray, alternative: np.ndarray, p_alternative: np.ndarray,
                        n_actions: int) -> np.ndarray:
    """``(..., n_actions)``: ``choice`` with probability ``1 - p_alternative``, ``alternative``
    with ``p_alternative`` (the two add up where they are the same action)."""
    actions = np.arange(n_actions)
    return ((choice[..., None] == actions) * (1.0 - p_alternative)[..., None]
            + (alternative[..., None] == actions) * p_alternative[..., None])


def advance_steps(world: World, new: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(started, steps_in_action)`` after the joint action ``new``."""
    started = new != world.actions
    return started, np.where(started, 1, world.steps_in_action + 1)


def turn_gazes(gazes: np.ndarray, positions: np.ndarray, targets: np.ndarray, shift: float) -> np.ndarray:
    """``gaze <- normalize(shift * unit(target - pos) + (1 - shift) * gaze)``, NaN-free."""
    direction = unit(targets - positions, gazes)
    blended = shift * direction + (1.0 - shift) * gazes
    # exactly opposite target with shift 0.5: turn a quarter instead of dividing by zero
    perpendicular = np.stack([-gazes[..., 1], gazes[..., 0]], axis=-1)
    return unit(blended, perpendicular)


# --- batches of parties ---------------------------------------------------------------------


class RowDraws:
    """Random draws for some rows of a batch, each row from its own party's generator.

    ``parties`` (sorted, as ``np.nonzero`` gives them) says whose each row is; a draw of
    ``k`` rows hands party b its own rows' share, drawn exactly as that party would draw
    them alone (a ``(k, n)`` draw takes the party's own ``n`` slots; padding columns get 0).
    Offers the ``Generator`` methods the rules use."""

    def __init__(self, generators, slots: np.ndarray, parties: np.ndarray) -> None:
        self._generators, self._slots = generators, slots
        self._parties = np.asarray(parties)
        self._runs = _party_runs(self._parties)

    def _check(self, rows: int) -> None:
        if rows != self._parties.size:
            raise ValueError(f"a draw of {rows} rows from RowDraws of {self._parties.size} rows")

    def standard_normal(self, size: int) -> np.ndarray:
        self._check(int(size))
        out = np.empty(int(size))
        for party, start, stop in self._runs:
            out[start:stop] = self._generators[party].standard_normal(stop - start)
        return out

    def uniform(self, low: float, high: float, size: int) -> np.ndarray:
        self._check(int(size))
        out = np.empty(int(size))
        for party, start, stop in self._runs:
            out[start:stop] = self._generators[party].uniform(low, high, stop - start)
        return out

    def random(self, shape) -> np.ndarray:
        shape = (shape,) if np.isscalar(shape) else tuple(shape)
        self._check(shape[0])
        out = np.zeros(shape)
        for party, start, stop in self._runs:
            if len(shape) == 1:
                out[start:stop] = self._generators[party].random(stop - start)
            else:
                columns = int(self._slots[party])
                out[start:stop, :columns] = self._generators[party].random((stop - start, columns))
        return out


class PartyRandom:
    """One generator per party of a batch, and the slots each party occupies."""

    def __init__(self, generators, slots) -> None:
        self.generators = list(generators)
        self.slots = np.asarray(slots, dtype=np.int64)

    @classmethod
    def of(cls, world: World, rng) -> PartyRandom:
        """``rng``: a generator (one party) or one generator per party of the batch ``world``."""
        if isinstance(rng, PartyRandom):
            return rng
        if isinstance(rng, np.random.Generator):
            return cls([rng], [world.n_agents])
        generators = list(rng)
        if len(generators) != world.actions.shape[0]:
            raise ValueError(f"a batch of {world.actions.shape[0]} parties needs as many generators, got {len(generators)}")
        return cls(generators, world.in_party.sum(axis=-1))

    def party(self, b: int) -> np.random.Generator:
        return self.generators[b]

    def rows(self, parties: np.ndarray) -> RowDraws:
        return RowDraws(self.generators, self.slots, parties)


ARRAY_FIELDS = tuple(f.name for f in fields(World) if f.name != "t")
"""The :class:`World` fields that hold one entry per slot (all but ``t``)."""


def as_batch(world: World) -> World:
    """A one-party world as a batch of one (views, no copies; a computed view is kept)."""
    if world.batched:
        return world
    arrays = {name: getattr(world, name)[None] for name in ARRAY_FIELDS}
    batch = World(t=np.array([world.t], dtype=np.int64), **arrays)
    if "view" in world.__dict__:
        batch.__dict__["view"] = GroupView(*(part[None] for part in world.view))
    return batch


def party(world: World, b: int, slots: int | None = None) -> World:
    """Party ``b`` of a batch as a one-party world of its first ``slots`` slots (default:
    the slots in the party, ``in_party``): views into the batch's arrays."""
    if slots is None:
        slots = int(np.count_nonzero(world.in_party[b]))
    arrays = {name: getattr(world, name)[b, :slots] for name in ARRAY_FIELDS}
    one = World(t=int(world.t[b]), **arrays)
    if "view" in world.__dict__ and slots == world.n_agents:
        one.__dict__["view"] = GroupView(*(part[b] for part in world.view))
    return one


def transition_one_or_batch(batch_transition, world: World, actions: np.ndarray, params, rng) -> World:
    """Run a rule set's batched ``transition`` on a batch, or on one party as a batch of one
    (``rng``: a generator for one party, one per party for a batch)."""
    draws = PartyRandom.of(world, rng)
    if world.batched:  # padding slots hold nobody: whatever they were given, they do nothing
        return batch_transition(world, np.where(world.in_party, actions, world.actions), params, draws)
    batch = as_batch(world)
    result = party(batch_transition(batch, np.asarray(actions)[None], params, draws), 0, world.n_agents)
    _keep_view(batch, world)
    return result


def one_or_batch(batch_function, world: World, *args):
    """Run a batched function of the world (``(B, n, ...)`` results) on a batch, or on one
    party as a batch of one (its ``(n, ...)`` result); array arguments follow the world."""
    if world.batched:
        return batch_function(world, *args)
    args = tuple(np.asarray(a)[None] if isinstance(a, np.ndarray) else a for a in args)
    batch = as_batch(world)
    result = batch_function(batch, *args)[0]
    _keep_view(batch, world)
    return result


def _keep_view(batch: World, world: World) -> None:
    """Hand the group view a batch of one computed back to its one-party ``world`` (the
    same world, so the same view): the next rule that reads it (the expert, then the
    transition, every step) does not compute it again."""
    if "view" in batch.__dict__ and "view" not in world.__dict__:
        world.__dict__["view"] = GroupView(*(part[0] for part in batch.view))


def pad_worlds(worlds, slots: int) -> World:
    """One-party worlds stacked into a batch of ``slots`` slots each; padding slots are
    inert (``in_party`` and ``visible`` False, LISTENING, group -1, in no one's group)."""
    fill = {"gazes": 0.0, "home_gazes": 0.0, "actions": LISTENING, "group_ids": -1, "steps_in_action": 1,
            "turn_length": 1, "response_delay": 1, "respond_length": 1, "partner": -1, "move_targets": -1,
            "waiting_since": -1}
    arrays = {}
    for name in ARRAY_FIELDS:
        parts = [getattr(w, name) for w in worlds]
        first = np.asarray(parts[0])
        out = np.full((len(parts), slots, *first.shape[1:]), fill.get(name, 0), dtype=first.dtype)
        if name in ("gazes", "home_gazes"):
            out[..., 0] = 1.0
        for b, part in enumerate(parts):
            if part.shape[0] > slots:
                raise ValueError(f"party {b} has {part.shape[0]} slots, more than the batch's {slots}")
            out[b, : part.shape[0]] = part
        arrays[name] = out
    return World(t=np.array([w.t for w in worlds], dtype=np.int64), **arrays)
