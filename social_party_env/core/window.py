"""The env's observations step by step: :func:`~social_party_env.core.observation.observe_flat`
evaluated incrementally over a sliding window.

Every history entry of an observation is a function of one step alone: person n at step
t', seen from observer m in m's frame at that same step t'
(:func:`~social_party_env.core.observation.pair_frames`). Once step t' is past, the
value of the pair (m, n) at t' never changes. :class:`ObservationWindow` therefore keeps,
per party, every pair's rotated relative position and gaze (and every person's one-hot
action) for the last ``H`` steps, computes each step only the newest step's ``B * N * N``
pairs (a stateless window rotates ``H`` times as many entries every step), and builds the
observation as a gather of whole windows of the nearest-J rows, written straight into the
flat observation rows. The same bits as ``observe_flat`` of the same history
(``tests/test_window.py``).

**The ring.** Each buffer has ``2 H`` step slots; the newest step goes to slots ``g`` and
``g + H`` (``g``: the window's step count mod ``H``, one for the whole batch, since every
party steps at once), so that the last ``H`` steps, oldest first, are the contiguous slots
``g + 1 .. g + H`` of every pair: one slice, no per-row wrap-around. A party that starts
(or restarts inside the batch) gets its initial state in all ``2 H`` slots: until ``H``
steps exist its window repeats that state, as :func:`window_times`' clamp at 0 does.
"""

from __future__ import annotations

from typing import Any

import array_api_compat
import numpy as np

from social_party_env.core.observation import (
    Array,
    ObservationLayout,
    _block_elements,
    _namespace,
    _Planes,
    _Unpadded,
    field_view,
    nearest_neighbours,
    pair_frames,
    write_fields,
    zero_absent_slots,
)

_PAIR_FIELDS = ("rel_gaze", "rel_pos")

WINDOW_BLOCK_ELEMENTS = {"numpy": 1 << 18, "cpu": 1 << 20}
"""On a CPU :meth:`ObservationWindow.observe` works through the parties in blocks of about this
many (observer, person, step) entries, NumPy's and torch's apart (a GPU: one block). Larger
than ``observe_flat``'s (:data:`~social_party_env.core.observation.PARTY_BLOCK_ELEMENTS`):
with nothing to rotate, a block's cost is mostly its few dozen calls, and at B = 256, 12
people, 2^18 (NumPy, 121 parties a block) and 2^20 (torch, the whole batch) were the fastest
of 2^12 .. 2^22 (9 ms a step's push and observations against 10 ms at 2^16 and 26 ms at
2^12, one party a block; torch 18 ms against 21 ms at 2^16)."""


class ObservationWindow:
    """The last ``H`` steps of ``n_parties`` parties of ``slots`` slots each, kept as the
    observation's rotated pairs, on the backend and device of ``like`` (a NumPy array or a
    torch tensor).

    Feed it what ``observe_flat`` would read: :meth:`start` when parties (re)start,
    :meth:`push` after every step, each with the step's float32 positions and gazes and
    integer actions, absent slots included (their values never reach an observation)."""

    def __init__(self, layout: ObservationLayout, n_parties: int, slots: int, like: Array) -> None:
        xp = _namespace(like)
        self._device, self.layout = array_api_compat.device(like), layout
        B, N, H, A = n_parties, slots, layout.history, layout.n_actions
        zeros = dict(dtype=xp.float32, device=self._device)
        # (observer, person) pairs: rows of 2 H steps of (x, y); a window is 2 H contiguous floats
        self._pairs = {name: xp.zeros((B, N, N, 2 * H, 2), **zeros) for name in _PAIR_FIELDS}
        self._one_hot = xp.zeros((B, N, 2 * H, A), **zeros)  # per person, as the pairs
        self._current = xp.zeros((B, N, 2), **zeros)  # the newest positions: the neighbour sort's
        self._eye = xp.eye(A, **zeros)
        self._newest = 0  # g: the newest step's slot
        # the newest step's values, until written into the ring: observe() writes each block of
        # parties just before it reads their windows (the lines it writes are then in the cache)
        self._pending: dict[str, Array] | None = None

    @property
    def _xp(self) -> Any:
        """The arrays' namespace (looked up, not stored: a module does not pickle, and the envs do)."""
        return _namespace(self._current)

    def start(self, parties: Array, positions: Array, gazes: Array, actions: Array) -> None:
        """Parties ``parties`` (integer indices) start from a step's ``positions (P, N, 2)``,
        ``gazes (P, N, 2)`` and ``actions (P, N)``: every slot of their window holds it."""
        self._write_pending(0, self._one_hot.shape[0])  # the other parties' last step first
        values = self._step_values(positions, gazes, actions)
        for name in _PAIR_FIELDS:
            self._pairs[name][parties] = values[name][:, :, :, None, :]
        self._one_hot[parties] = values["one_hot"][:, :, None, :]
        self._current[parties] = positions

    def push(self, positions: Array, gazes: Array, actions: Array) -> None:
        """Every party's newest step: ``positions (B, N, 2)``, ``gazes (B, N, 2)``, ``actions (B, N)``."""
        self._write_pending(0, self._one_hot.shape[0])  # a step never observed
        self._newest = (self._newest + 1) % self.layout.history
        self._pending = self._step_values(positions, gazes, actions)
        self._current[...] = positions

    def _write_pending(self, first: int, last: int) -> None:
        """The pending newest step of parties ``first .. last - 1`` into the ring (at ``g``
        and ``g + H``: every window is one contiguous run); all written: none pending."""
        if self._pending is None:
            return
        parties = slice(first, last)
        xp = self._xp
        for slot in (self._newest, self._newest + self.layout.history):
            for name in _PAIR_FIELDS:
                _as_words(xp, self._pairs[name])[parties, :, :, slot] = _as_words(xp, self._pending[name])[parties]
            self._one_hot[parties, :, slot] = self._pending["one_hot"][parties]
        if last == self._one_hot.shape[0]:
            self._pending = None

    def _step_values(self, positions: Array, gazes: Array, actions: Array) -> dict[str, Array]:
        """One step's every (observer, person) pair, ``(P, N, N, 2)``, and one-hot actions."""
        xp = self._xp
        shape = (*positions.shape[:2], positions.shape[1], 2)
        values = {name: xp.empty(shape, dtype=xp.float32, device=self._device) for name in _PAIR_FIELDS}
        # observers along axis 1, persons along axis 2 (broadcast views, no copies)
        person = _Planes(positions[:, None, :, 0], positions[:, None, :, 1], gazes[:, None, :, 0], gazes[:, None, :, 1])
        observer = _Planes(positions[:, :, None, 0], positions[:, :, None, 1], gazes[:, :, None, 0],
                           gazes[:, :, None, 1])
        pair_frames(xp, person, observer, values["rel_pos"], values["rel_gaze"])
        values["one_hot"] = self._eye[actions]
        return values

    def observe(self, present: Array) -> Array:
        """``observe_flat`` of the last ``H`` steps, every slot observing: ``(B, N, size)``
        float32 (``present (B, N)`` bool: who is in each party now)."""
        xp, layout = self._xp, self.layout
        B, N = present.shape
        flat = xp.empty((B, N, layout.size), dtype=xp.float32, device=self._device)
        block = max(1, _block_elements(xp, self._device, WINDOW_BLOCK_ELEMENTS) // (N * N * layout.history))
        for first in range(0, B, block):
            last = min(B, first + block)
            self._write_pending(first, last)
            self._observe_into(flat[first:last], first, present[first:last])
        return flat

    def _observe_into(self, flat: Array, first: int, present: Array) -> None:
        """The observations of the parties ``first ..`` (as many as ``flat`` has rows)."""
        xp, layout = self._xp, self.layout
        B, N = present.shape
        H, A = layout.history, layout.n_actions
        batch = xp.arange(first, first + B, device=self._device)
        observers = xp.arange(N, device=self._device)[None, :]
        order, valid = nearest_neighbours(self._current[first : first + B], present, observers, layout.n_neighbours)
        k = order.shape[-1]
        people = batch[:, None, None] * N + order  # (B, N, k) rows of the per-person tables
        pair_rows = xp.reshape((batch[:, None, None] * N + observers[..., None]) * N + order, (-1,))
        oldest = self._newest + 1
        for name in _PAIR_FIELDS:
            rows = xp.reshape(self._pairs[name], (-1, 4 * H))[:, 2 * oldest : 2 * (oldest + H)]
            field_view(flat, layout, name, (B, N, k, H, 2))[...] = xp.reshape(_take_rows(xp, rows, pair_rows),
                                                                              (B, N, k, H, 2))
        actions = xp.reshape(self._one_hot, (-1, 2 * H * A))[:, oldest * A : (oldest + H) * A]
        neighbour_actions = xp.reshape(_take_rows(xp, actions, xp.reshape(people, (-1,))), (B, N, k, H, A))
        own_actions = xp.reshape(actions[first * N : (first + B) * N], (B, N, H, A))
        fields = _Unpadded(field_view(flat, layout, "rel_gaze", (B, N, k, H, 2)),
                           field_view(flat, layout, "rel_pos", (B, N, k, H, 2)),
                           neighbour_actions, own_actions, valid, order)
        zero_absent_slots(fields)
        write_fields(flat, layout, fields)


def _as_words(xp: Any, pairs: Array) -> Array:
    """``pairs (..., 2)`` float32 (C-contiguous last axis) as a view ``(...)`` of 8-byte words:
    a pair (x, y) is one element, so that a copy into every pair's slot of the ring runs as
    one strided loop instead of a loop of two floats per pair (a third faster at B = 256).
    A copy of bits: nothing is computed in the other type."""
    return pairs.view(xp.int64)[..., 0]


def _take_rows(xp: Any, table: Array, rows: Array) -> Array:
    """``table[rows]`` of a 2-D ``table`` that is a strided view (NumPy's ``take`` would first
    copy it whole; torch's ``index_select`` reads the strides)."""
    if xp is np:
        return table[rows]
    return xp.take(table, rows, axis=0)
