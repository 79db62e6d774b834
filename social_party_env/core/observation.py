"""The paper's per-agent state S_t^m, as one vectorised function.

The same function serves the env (one time step, every agent observing) and the
learner (a batch of windows cut from recorded trajectories, on any torch device):
it is written against the array API (``array_api_compat``), so NumPy arrays and
torch tensors go through identical code and training can never disagree with
closed-loop use.

For observer ``m`` at step ``t`` and each of its ``J`` nearest neighbours at step
``t`` (nearest first; ties broken by index), over the ``H`` steps ``t-H+1 .. t``
(oldest first):

- ``rel_gaze``: the neighbour's gaze rotated into m's frame at that step
  (m's own gaze along +x), unit vectors;
- ``rel_pos``: the neighbour's position minus m's, rotated the same way, metres;
- ``neighbour_actions``: the neighbour's one-hot action at that step;
- ``own_actions``: m's own one-hot action history;
- ``mask``: 1 for a real neighbour slot, 0 for padding (a scene with fewer than
  ``J + 1`` people). Padded slots hold zeros everywhere.

Before ``H`` steps exist, the history is padded with the initial state
(:func:`window_times` clamps times at 0).

The envs evaluate the same function incrementally (:mod:`~social_party_env.core.window`):
each history entry is :func:`pair_frames` of one step's values, which never change once
the step is past.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any, NamedTuple

import array_api_compat
import numpy as np

Array = Any  # a NumPy array or a torch tensor

FIELDS = ("rel_gaze", "rel_pos", "neighbour_actions", "own_actions", "mask")


class Observation(NamedTuple):
    """Structured observations; leading dims ``(*batch)`` are shared by all fields."""

    rel_gaze: Array  # (*batch, J, H, 2) unit vectors in the observer's frame
    rel_pos: Array  # (*batch, J, H, 2) metres, observer's frame
    neighbour_actions: Array  # (*batch, J, H, A) one-hot
    own_actions: Array  # (*batch, H, A) one-hot
    mask: Array  # (*batch, J) 1 real neighbour, 0 padding


def _namespace(*arrays: Array):
    """NumPy itself for NumPy arrays (it implements the array API since 2.0, and its
    compat wrapper costs microseconds per call in the env's step); else the compat namespace."""
    if all(isinstance(a, np.ndarray) for a in arrays):
        return np
    return array_api_compat.array_namespace(*arrays)


def rotate_into_frame(vectors: Array, gaze: Array, out: Array | None = None) -> Array:
    """Rotate ``vectors (..., 2)`` by minus the angle of unit ``gaze (..., 2)``.

    After the rotation the gaze itself lies along +x: this is R(phi) of the paper
    with phi = -atan2(gaze). ``out``: an array of the result's shape to write into.
    """
    xp = _namespace(vectors, gaze)
    if out is None:
        shape = tuple(np.broadcast_shapes(tuple(vectors.shape), tuple(gaze.shape)))
        out = xp.empty(shape, dtype=xp.result_type(vectors, gaze), device=array_api_compat.device(vectors))
    return _rotate(xp, vectors[..., 0], vectors[..., 1], gaze[..., 0], gaze[..., 1], out)


def _rotate(xp: Any, x: Array, y: Array, c: Array, s: Array, out: Array) -> Array:
    """``out[..., 0] = c x + s y`` and ``out[..., 1] = c y - s x``: the rotation, from its
    components (the observation passes contiguous planes, so that every product runs over
    whole arrays; only the last step writes the interleaved pairs)."""
    first, second = c * x, s * y
    xp.add(first, second, out=out[..., 0])
    xp.multiply(c, y, out=first)
    xp.multiply(s, x, out=second)
    xp.subtract(first, second, out=out[..., 1])
    return out


def pairwise_relative(positions: Array, gazes: Array) -> tuple[Array, Array]:
    """Every person seen from every other, at one instant.

    Args:
        positions: ``(..., N, 2)`` metres.
        gazes: ``(..., N, 2)`` unit vectors.

    Returns:
        ``rel_gaze, rel_pos`` of shape ``(..., N, N, 2)``: entry ``[m, n]`` is
        person ``n`` in the frame of observer ``m`` (the KPM gate's input).
    """
    observer_gaze = gazes[..., :, None, :]
    rel_pos = rotate_into_frame(positions[..., None, :, :] - positions[..., :, None, :], observer_gaze)
    rel_gaze = rotate_into_frame(gazes[..., None, :, :], observer_gaze)
    return rel_gaze, rel_pos


def _contiguous(xp: Any, array: Array) -> Array:
    """``array`` laid out contiguously (a copy only when it is not)."""
    if xp is np:
        return np.ascontiguousarray(array)
    return array.contiguous() if hasattr(array, "contiguous") else array


def window_times(times: Array, history: int) -> Array:
    """``(B,)`` current steps -> ``(B, H)`` steps ``t-H+1 .. t``, clamped at 0."""
    xp = _namespace(times)
    offsets = xp.arange(history - 1, -1, -1, device=array_api_compat.device(times))
    return xp.clip(times[:, None] - offsets[None, :], 0, None)


def observe(
    positions: Array,
    gazes: Array,
    actions: Array,
    present: Array,
    *,
    n_neighbours: int,
    n_actions: int,
    observers: Array | None = None,
) -> Observation:
    """Observations of ``observers`` over history windows (see :func:`observe_with_neighbours`)."""
    return observe_with_neighbours(
        positions, gazes, actions, present, n_neighbours=n_neighbours, n_actions=n_actions, observers=observers
    )[0]


def _unpadded_fields(
    positions: Array,
    gazes: Array,
    actions: Array,
    present: Array,
    J: int,
    n_actions: int,
    observers: Array | None,
    into: Callable[[str, tuple[int, ...]], Array] | None = None,
) -> _Unpadded:
    """Every field of :func:`observe_with_neighbours` before padding to ``J`` neighbours;
    ``into(name, shape)``, if given, is where ``rel_pos`` and ``rel_gaze`` are written."""
    xp = _namespace(positions, gazes, actions, present)
    device = array_api_compat.device(positions)
    B, H, N = actions.shape
    if observers is None:
        observers = xp.arange(N, device=device)[None, :]  # broadcasts against the batch
    batch = xp.arange(B, device=device)
    order, valid = nearest_neighbours(positions[:, H - 1], present, observers, J)
    M, k = order.shape[1:]
    tables = _agent_tables(xp, positions, gazes, actions, n_actions)
    # rows of (B * N) people: one `take` of whole histories (torch's multi-index gather is slow);
    # the observer's own rows are repeated per neighbour slot, so that every product of the
    # rotation runs over whole contiguous arrays (no broadcasting over the slots)
    neighbour_rows = xp.reshape(batch[:, None, None] * N + order, (-1,))
    own_rows = xp.reshape(batch[:, None] * N + observers, (-1,))
    own_rows_per_slot = xp.reshape(xp.broadcast_to(xp.reshape(own_rows, (B, M, 1)), (B, M, k)), (-1,))

    def gather(table: Array, rows: Array, leading: tuple[int, ...] = (B, M, k)) -> Array:
        return xp.reshape(xp.take(table, rows, axis=0), (*leading, *table.shape[1:]))

    def destination(name: str) -> Array:
        if into is None:
            return xp.empty((B, M, k, H, 2), dtype=xp.float32, device=device)
        return into(name, (B, M, k, H, 2))

    rel_pos, rel_gaze = destination("rel_pos"), destination("rel_gaze")
    person = tuple(gather(getattr(tables, name), neighbour_rows) for name in _PLANES)
    observer = tuple(gather(getattr(tables, name), own_rows_per_slot) for name in _PLANES)
    pair_frames(xp, _Planes(*person), _Planes(*observer), rel_pos, rel_gaze)
    fields = _Unpadded(rel_gaze, rel_pos, gather(tables.one_hot, neighbour_rows),
                       gather(tables.one_hot, own_rows, (B, M)), valid, order)
    zero_absent_slots(fields)
    return fields


def nearest_neighbours(current: Array, present: Array, observers: Array, J: int) -> tuple[Array, Array]:
    """Each observer's ``k = min(J, N - 1)`` nearest people at the current step, nearest
    first (ties broken by slot), and which of them are real.

    Args:
        current: ``(B, N, 2)`` positions at the current step, metres.
        present: ``(B, N)`` bool, the slots that hold people.
        observers: ``(B, M)`` or ``(1, M)`` integer slots of the observers.

    Returns:
        ``order (B, M, k)`` slots, and ``valid (B, M, k)`` bool: a present person other than
        the observer (the candidates sort before the excluded, so the first of each row are).
    """
    xp = _namespace(current, present)
    device = array_api_compat.device(current)
    B, N = present.shape
    batch, slots = xp.arange(B, device=device), xp.arange(N, device=device)
    observer_now = current[batch[:, None], observers]  # (B, M, 2)
    # squared distances from the x and y planes: the sums over the last axis, without reductions
    # of length 2 (a float sum of two terms does not depend on their order)
    dx = current[:, None, :, 0] - observer_now[:, :, None, 0]
    dy = current[:, None, :, 1] - observer_now[:, :, None, 1]
    sq_dist = dx * dx + dy * dy
    invalid = xp.logical_not(present)[:, None, :] | (slots[None, None, :] == observers[..., None])
    sq_dist = xp.where(invalid, xp.asarray(float("inf"), dtype=sq_dist.dtype, device=device), sq_dist)
    k = max(0, min(J, N - 1))  # nobody is their own neighbour
    order = xp.argsort(sq_dist, axis=-1, stable=True)[..., :k]  # (B, M, k), nearest first
    count = xp.sum(xp.astype(xp.logical_not(invalid), xp.int64), axis=-1)
    return order, xp.arange(k, device=device)[None, None, :] < count[..., None]


class _Planes(NamedTuple):
    """Positions (metres) and unit gazes as separate x and y planes of one shape."""

    position_x: Array
    position_y: Array
    gaze_x: Array  # the cosine of the gaze's angle
    gaze_y: Array  # its sine


_PLANES = _Planes._fields


def pair_frames(xp: Any, person: _Planes, observer: _Planes, rel_pos: Array, rel_gaze: Array) -> None:
    """The per-pair function of the observation: ``person`` seen from ``observer`` at the same
    step (its position minus the observer's, and its gaze, rotated into the observer's frame),
    written into ``rel_pos`` (metres) and ``rel_gaze`` (unit vectors), ``(..., 2)`` each.

    Every history entry of :func:`observe` is this function of one step's values, so the
    stateless windows and the env's incremental ones (:mod:`~social_party_env.core.window`)
    call it on the same float32 numbers: the same operations, the same bits. The planes
    broadcast against each other."""
    x, y = person.position_x - observer.position_x, person.position_y - observer.position_y
    _rotate(xp, x, y, observer.gaze_x, observer.gaze_y, rel_pos)
    _rotate(xp, person.gaze_x, person.gaze_y, observer.gaze_x, observer.gaze_y, rel_gaze)


def zero_absent_slots(fields: _Unpadded) -> None:
    """Zero, in place, the neighbour slots of ``fields`` that hold nobody (``valid`` False):
    +0.0, whatever the arrays held there."""
    xp = _namespace(fields.valid)
    if bool(xp.all(fields.valid)):
        return
    absent = xp.logical_not(fields.valid)
    for field in (fields.rel_pos, fields.rel_gaze, fields.neighbour_actions):
        field[absent] = 0.0


class _AgentTables(NamedTuple):
    """Per-person tables of a window, one row of ``H`` steps per person of the ``B * N`` slots
    (agent-major copies of the inputs, small), so that gathering a person copies its whole
    history as one contiguous block; positions and gazes as separate x and y planes."""

    position_x: Array  # (B * N, H) metres
    position_y: Array
    gaze_x: Array  # the cosine of the gaze's angle
    gaze_y: Array  # its sine
    one_hot: Array  # (B * N, H, A) float32, the actions one-hot (before the gather multiplies them)


def _agent_tables(xp: Any, positions: Array, gazes: Array, actions: Array, n_actions: int) -> _AgentTables:
    B, H, N = actions.shape

    def by_agent(values: Array) -> Array:  # (B, H, N, ...) -> (B * N, H, ...)
        moved = xp.permute_dims(values, (0, 2, 1, *range(3, values.ndim)))
        return xp.reshape(_contiguous(xp, moved), (B * N, H, *values.shape[3:]))

    eye = xp.eye(n_actions, dtype=xp.float32, device=array_api_compat.device(actions))
    return _AgentTables(
        by_agent(positions[..., 0]), by_agent(positions[..., 1]), by_agent(gazes[..., 0]), by_agent(gazes[..., 1]),
        xp.reshape(eye[xp.permute_dims(actions, (0, 2, 1))], (B * N, H, n_actions)),  # agent-major as gathered
    )


class _Unpadded(NamedTuple):
    """The fields over the ``k = min(J, N - 1)`` neighbour slots that can hold someone."""

    rel_gaze: Array
    rel_pos: Array
    neighbour_actions: Array
    own_actions: Array
    valid: Array  # (B, M, k) bool
    order: Array  # (B, M, k) neighbour slots, nearest first


def observe_with_neighbours(
    positions: Array,
    gazes: Array,
    actions: Array,
    present: Array,
    *,
    n_neighbours: int,
    n_actions: int,
    observers: Array | None = None,
) -> tuple[Observation, Array]:
    """Observations of ``observers`` over history windows, and who their neighbours are.

    Args:
        positions: ``(B, H, N, 2)`` positions over the window, oldest first, metres.
        gazes: ``(B, H, N, 2)`` unit gaze vectors over the window.
        actions: ``(B, H, N)`` integer actions over the window.
        present: ``(B, N)`` bool, which of the ``N`` slots are real people.
        n_neighbours: ``J``, neighbour slots per observer.
        n_actions: ``A``, size of the one-hot action encoding.
        observers: ``(B, M)`` integer slots of the observers; default all ``N``.

    Returns:
        An :class:`Observation` with leading dims ``(B, M)``, float32, and the
        ``(B, M, J)`` slot of each neighbour (-1 for padding): a learner can then
        encode each person's own history once and share it among its observers.
    """
    xp = _namespace(positions, gazes, actions, present)
    device = array_api_compat.device(positions)
    J = int(n_neighbours)
    fields = _unpadded_fields(positions, gazes, actions, present, J, n_actions, observers)
    rel_gaze, rel_pos, neighbour_actions, own_actions, valid, order = fields
    B, M, k = valid.shape
    if k < J:  # fewer people than neighbour slots: zero padding
        def pad(field: Array) -> Array:
            out = xp.zeros((*field.shape[:2], J, *field.shape[3:]), dtype=field.dtype, device=device)
            out[:, :, :k] = field
            return out

        rel_pos, rel_gaze, neighbour_actions = pad(rel_pos), pad(rel_gaze), pad(neighbour_actions)
        order = xp.concat([order, xp.zeros((B, M, J - k), dtype=order.dtype, device=device)], axis=-1)
        valid = xp.concat([valid, xp.zeros((B, M, J - k), dtype=xp.bool, device=device)], axis=-1)
    mask = xp.astype(valid, xp.float32)
    observation = Observation(rel_gaze, rel_pos, neighbour_actions, own_actions, mask)
    return observation, xp.where(valid, order, xp.asarray(-1, dtype=order.dtype, device=device))


def observe_flat(
    positions: Array,
    gazes: Array,
    actions: Array,
    present: Array,
    layout: ObservationLayout,
    observers: Array | None = None,
) -> Array:
    """``layout.flatten(observe(...))`` written straight into one ``(B, M, size)`` float32
    array (no padded copies, no concatenation): what the envs return, the same bits."""
    xp = _namespace(positions, gazes, actions, present)
    device = array_api_compat.device(positions)
    B, N = present.shape
    M = N if observers is None else observers.shape[1]
    flat = xp.empty((B, M, layout.size), dtype=xp.float32, device=device)
    block = max(1, _block_elements(xp, device) // (M * N * layout.history))
    for first in range(0, B, block):
        parties = slice(first, min(B, first + block))
        chosen = observers if observers is None or observers.shape[0] == 1 else observers[parties]  # (1, M): all
        _observe_into(flat[parties], positions[parties], gazes[parties], actions[parties], present[parties], layout,
                      chosen)
    return flat


PARTY_BLOCK_ELEMENTS = {"numpy": 1 << 16, "cpu": 1 << 18}
"""On a CPU :func:`observe_flat` works through the parties in blocks of about this many
(observer, person, step) entries, NumPy's and torch's (whose per-call cost is higher)
apart: the temporaries of a block stay in the CPU's caches and the allocator reuses them
from block to block, instead of a batch's worth of fresh memory (page faults) per step.
Both were the fastest of 2^14 .. 2^30 at B = 256, 12 people (NumPy 11 ms a step's
observations against 13.6 ms unblocked, torch 13.7 against 14.8). On a GPU the whole batch
is one block."""


def _block_elements(xp: Any, device: Any, table: dict[str, int] = PARTY_BLOCK_ELEMENTS) -> int:
    if xp is np:
        return table["numpy"]
    if getattr(device, "type", str(device)) == "cpu":
        return table["cpu"]
    return 1 << 62  # a GPU: one block


def _observe_into(flat: Array, positions: Array, gazes: Array, actions: Array, present: Array,
                  layout: ObservationLayout, observers: Array | None) -> None:
    """:func:`observe_flat` of some parties, written into their rows ``flat``."""

    def into(name: str, shape: tuple[int, ...]) -> Array:  # the rotations write straight into `flat`
        return field_view(flat, layout, name, shape)

    fields = _unpadded_fields(positions, gazes, actions, present, layout.n_neighbours, layout.n_actions, observers, into)
    write_fields(flat, layout, fields)


def write_fields(flat: Array, layout: ObservationLayout, fields: _Unpadded) -> None:
    """The fields of ``k`` neighbour slots into the flat rows ``flat (B, M, size)``: the
    actions and the mask copied, the slots beyond ``k`` zeroed (``rel_pos`` and ``rel_gaze``
    are already there: they are written in place, through ``into``)."""
    xp = _namespace(flat)
    B, M, k = fields.valid.shape
    for name in ("rel_gaze", "rel_pos", "neighbour_actions", "own_actions", "mask"):
        # a field's first k neighbours are one contiguous run of each row: copy them as such
        # (the rotated ones are there already), and zero the rest (slots nobody can fill)
        part = layout.slices[name]
        width = (part.stop - part.start) if name == "own_actions" else (part.stop - part.start) // layout.n_neighbours * k
        middle = part.start + width
        if name in ("neighbour_actions", "own_actions", "mask"):
            field = xp.astype(fields.valid, xp.float32) if name == "mask" else getattr(fields, name)
            flat[:, :, part.start : middle] = xp.reshape(field, (B, M, width))
        if middle < part.stop:
            flat[:, :, middle : part.stop] = 0.0


def field_view(flat: Array, layout: ObservationLayout, name: str, shape: tuple[int, ...]) -> Array:
    """The first ``prod(shape[2:])`` entries of field ``name`` of the rows ``flat (B, M, size)``,
    as a writable view of ``shape`` (never a copy)."""
    field = layout.slices[name]
    return _field_view(flat[:, :, field.start : field.start + math.prod(shape[2:])], shape)


def _field_view(window: Array, shape: tuple[int, ...]) -> Array:
    """``window`` (a slice of the last axis of a flat array) as a writable view of ``shape``
    (never a copy)."""
    if isinstance(window, np.ndarray):
        view = window.view()
        view.shape = shape  # raises instead of copying
        return view
    return window.view(shape)


@dataclass(frozen=True)
class ObservationLayout:
    """Field-by-field layout of the flat ``Box`` observation.

    The flat vector is the concatenation, in this order, of ``rel_gaze``
    (J*H*2), ``rel_pos`` (J*H*2), ``neighbour_actions`` (J*H*A),
    ``own_actions`` (H*A) and ``mask`` (J), each flattened in C order.
    """

    n_neighbours: int
    history: int
    n_actions: int

    @cached_property
    def shapes(self) -> dict[str, tuple[int, ...]]:
        J, H, A = self.n_neighbours, self.history, self.n_actions
        return {
            "rel_gaze": (J, H, 2),
            "rel_pos": (J, H, 2),
            "neighbour_actions": (J, H, A),
            "own_actions": (H, A),
            "mask": (J,),
        }

    @cached_property
    def slices(self) -> dict[str, slice]:
        out, start = {}, 0
        for name, shape in self.shapes.items():
            size = int(np.prod(shape))
            out[name] = slice(start, start + size)
            start += size
        return out

    @cached_property
    def size(self) -> int:
        return sum(int(np.prod(s)) for s in self.shapes.values())

    def flatten(self, observation: Observation | Mapping[str, Array]) -> Array:
        """``Observation`` (or a dict observation, ``observation_format="dict"``) with leading
        dims ``(*batch)`` -> ``(*batch, size)``."""
        if isinstance(observation, Mapping):
            missing = [name for name in FIELDS if name not in observation]
            if missing:
                raise ValueError(f"flatten: the dict observation lacks {missing} (its fields are {list(FIELDS)})")
            observation = Observation(*(observation[name] for name in FIELDS))
        elif not isinstance(observation, Observation):
            raise TypeError(f"flatten takes an Observation or a dict observation, got {type(observation).__name__}")
        xp = _namespace(*observation)
        batch = observation.mask.shape[:-1]
        parts = [
            xp.reshape(getattr(observation, name), (*batch, int(np.prod(shape))))
            for name, shape in self.shapes.items()
        ]
        return xp.concat(parts, axis=-1)

    def split(self, flat: Array) -> Observation:
        """``(*batch, size)`` flat observations -> named :class:`Observation` views."""
        if flat.shape[-1] != self.size:
            raise ValueError(
                f"flat observation has {flat.shape[-1]} features, expected {self.size} "
                f"for J={self.n_neighbours}, H={self.history}, A={self.n_actions}"
            )
        xp = _namespace(flat)
        batch = flat.shape[:-1]
        slices = self.slices
        return Observation(
            *(xp.reshape(flat[..., slices[n]], (*batch, *self.shapes[n])) for n in FIELDS)
        )
