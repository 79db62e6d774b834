"""Slow, obviously-correct reference implementations for the tests (no vectorisation).

They share no code with the package: rotations use complex numbers, neighbours are
ranked with Python's ``sorted``, windows are cut with explicit loops. A test that
compares the package with these catches a bug in either; a test that compares the
package with itself catches nothing.
"""

from __future__ import annotations

import numpy as np


def in_frame(vector, gaze) -> tuple[float, float]:
    """``vector`` seen by someone whose gaze is ``gaze`` (gaze along +x): z * conj(g)."""
    z = complex(vector[0], vector[1]) * complex(gaze[0], -gaze[1])
    return (z.real, z.imag)


def reference_observation(positions, gazes, actions, present, t, observer, J, H, A):
    """The observation of ``observer`` at step ``t`` from a ``(T, N, ...)`` trajectory.

    Returns a dict with the five fields and ``neighbours`` (the ranked slots).
    """
    now = positions[t]
    candidates = [n for n in range(len(present)) if present[n] and n != observer]
    ranked = sorted(
        candidates,
        key=lambda n: ((now[n][0] - now[observer][0]) ** 2 + (now[n][1] - now[observer][1]) ** 2, n),
    )[:J]
    steps = [max(0, t - H + 1 + i) for i in range(H)]  # oldest first, padded with step 0
    out = {
        "rel_gaze": np.zeros((J, H, 2)),
        "rel_pos": np.zeros((J, H, 2)),
        "neighbour_actions": np.zeros((J, H, A)),
        "own_actions": np.zeros((H, A)),
        "mask": np.zeros(J),
        "neighbours": ranked + [-1] * (J - len(ranked)),
    }
    for h, s in enumerate(steps):
        out["own_actions"][h, int(actions[s][observer])] = 1
        for j, n in enumerate(ranked):
            offset = (positions[s][n][0] - positions[s][observer][0], positions[s][n][1] - positions[s][observer][1])
            out["rel_pos"][j, h] = in_frame(offset, gazes[s][observer])
            out["rel_gaze"][j, h] = in_frame(gazes[s][n], gazes[s][observer])
            out["neighbour_actions"][j, h, int(actions[s][n])] = 1
    out["mask"][: len(ranked)] = 1
    return out
