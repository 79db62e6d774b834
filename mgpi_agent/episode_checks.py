"""Checks that a recorded episode's arrays are what the learner assumes, naming the file.

A damaged or hand-edited ``.npz`` (out-of-range actions, NaN positions, arrays of the
wrong shape) would otherwise surface as an ``IndexError`` deep in a batch, or as a NaN
loss after an epoch. :func:`check_episode_arrays` runs when the data is loaded and says
which file is wrong and how. It imports nothing of the project, so that any reader
(:mod:`mgpi_agent.demonstrations`, :mod:`mgpi_agent.data`) can call it without an import
cycle.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np


class EpisodeFileError(ValueError):
    """An episode file whose arrays cannot be a recorded episode (the message names the file)."""


def check_episode_arrays(arrays: Mapping[str, np.ndarray], n_actions: int, where: str) -> None:
    """Raise :class:`EpisodeFileError` unless the arrays form one episode of ``n_actions`` actions.

    Args:
        arrays: ``positions`` (T+1, n, 2), ``gazes`` (T+1, n, 2), ``actions`` (T+1, n),
            ``group_ids`` (T+1, n), ``expert_probs`` (T, n, A), as written by ``simulate``.
        n_actions: ``A``, the scenario's number of actions.
        where: the file (or a description of it) named in the message.
    """
    positions, gazes = np.asarray(arrays["positions"]), np.asarray(arrays["gazes"])
    actions, group_ids = np.asarray(arrays["actions"]), np.asarray(arrays["group_ids"])
    expert_probs = np.asarray(arrays["expert_probs"])

    def fail(what: str) -> None:
        raise EpisodeFileError(f"{where}: {what}: not an episode `mgpi simulate` wrote (simulate it again)")

    if positions.ndim != 3 or positions.shape[-1] != 2 or positions.shape[0] < 2:
        fail(f"positions have shape {positions.shape}, expected (T+1, n, 2) with T >= 1")
    steps_plus_one, n = positions.shape[:2]
    expected = {
        "gazes": (gazes, (steps_plus_one, n, 2)),
        "actions": (actions, (steps_plus_one, n)),
        "group_ids": (group_ids, (steps_plus_one, n)),
        "expert_probs": (expert_probs, (steps_plus_one - 1, n, int(n_actions))),
    }
    for name, (array, shape) in expected.items():
        if array.shape != shape:
            fail(f"{name} have shape {array.shape}, expected {shape} (from positions {positions.shape}, A = {n_actions})")
    for name, array in (("positions", positions), ("gazes", gazes), ("expert_probs", expert_probs)):
        if not np.issubdtype(array.dtype, np.floating):
            fail(f"{name} have dtype {array.dtype}, expected floats")
        bad = ~np.isfinite(array)
        if bad.any():
            t = int(np.argwhere(bad)[0][0])
            fail(f"{name} hold {int(bad.sum())} non-finite value(s) (NaN or inf), the first at step {t}")
    for name, array in (("actions", actions), ("group_ids", group_ids)):
        if not np.issubdtype(array.dtype, np.integer):
            fail(f"{name} have dtype {array.dtype}, expected integers")
    outside = (actions < 0) | (actions >= n_actions)
    if outside.any():
        t, agent = (int(k) for k in np.argwhere(outside)[0])
        fail(
            f"{int(outside.sum())} action(s) outside 0 .. {n_actions - 1}, the first "
            f"{int(actions[t, agent])} at step {t}, agent {agent}"
        )
    if ((expert_probs < 0) | (expert_probs > 1)).any():
        fail("expert_probs hold values outside [0, 1]")
