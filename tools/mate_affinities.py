"""The KPM gate's affinity between group mates, against their distance, on procedural layouts.

A decentralised guest yields to a talker only if its gate attends to that talker. Prints,
for each layout, every ordered pair of mates in groups of at least ``--min-size`` people:
their distance (m) and the gate's output K, read with the checkpoint's own
:class:`~mgpi_agent.groups.gate.NumpyKPMGate` on the layout's initial positions and gazes:

    PYTHONPATH=. python tools/mate_affinities.py CHECKPOINT [--layouts 78,667] [--min-size 4]

A diagnosis tool (docs/closed_loop.md, "Where the conversations break"), not part of the package.
"""

from __future__ import annotations

import argparse

import numpy as np

from mgpi_agent.kpm_map import gate_to_map
from social_party_env.core.observation import pairwise_relative
from social_party_env.layouts import make_layout_source


def mate_affinities(gate, layout, min_size: int) -> tuple[np.ndarray, np.ndarray]:
    """``(distances, K)`` of the ordered mate pairs of groups of ``min_size`` or more, by distance."""
    positions, groups = layout.positions, layout.group_ids
    n = layout.n_agents
    affinity = gate(*pairwise_relative(positions, layout.gazes))  # [m, n]: n in m's frame, as the env observes
    mates = (groups[:, None] == groups[None, :]) & ~np.eye(n, dtype=bool)
    mates &= (np.bincount(groups)[groups] >= min_size)[:, None]
    distances = np.linalg.norm(positions[:, None] - positions[None, :], axis=-1)[mates]
    order = np.argsort(distances, kind="stable")
    return distances[order], affinity[mates][order]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint", help="checkpoint.pt of an MGpi run (its KPM gate)")
    parser.add_argument("--layouts", default="78,667", help="procedural layout indices")
    parser.add_argument("--min-size", type=int, default=4, help="groups of at least this many people")
    args = parser.parse_args()
    gate = gate_to_map(args.checkpoint)
    source = make_layout_source("procedural")
    for index in (int(k) for k in args.layouts.split(",") if k):
        layout = source[index]
        distances, affinity = mate_affinities(gate, layout, args.min_size)
        sizes = sorted(np.bincount(layout.group_ids).tolist(), reverse=True)
        print(f"layout {index} (groups {sizes}): {distances.size} ordered mate pairs, {(affinity < 0.2).sum()} "
              f"with K < 0.2")
        print("| distance (m) | " + " | ".join(f"{d:.2f}" for d in distances) + " |")
        print("| K | " + " | ".join(f"{k:.2f}" for k in affinity) + " |")


if __name__ == "__main__":
    main()
