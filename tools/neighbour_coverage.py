"""How often a guest's J neighbour slots miss a member of its own group (procedural layouts).

A decentralised guest sees its J nearest people (the env's own neighbour choice,
:func:`social_party_env.core.observation.nearest_neighbours`); a group mate outside them is
a talker it cannot yield to. Prints, for each J, the share of guests missing at least one
mate and the share of (guest, mate) pairs missed, over every ``--every``-th layout, and the
missed pairs of each given layout:

    PYTHONPATH=. python tools/neighbour_coverage.py [--J 4 6 8 12] [--every 20]
        [--layouts 667,4000,5333,5999,7999,8666,9332,9999]

A diagnosis tool (docs/closed_loop.md, "The main job's J, width and rounds"), not part of
the package.
"""

from __future__ import annotations

import argparse

import numpy as np

from social_party_env.core.observation import nearest_neighbours
from social_party_env.layouts import make_layout_source


def missed_mates(layout, n_neighbours: int) -> tuple[int, int, int]:
    """``(guests missing a mate, mates missed, mates)`` of one layout."""
    n = layout.n_agents
    order, valid = nearest_neighbours(layout.positions[None], np.ones((1, n), bool), np.arange(n)[None],
                                      n_neighbours)
    seen = np.zeros((n, n), bool)
    rows = np.repeat(np.arange(n), order.shape[-1])
    seen[rows, order[0].ravel()] = valid[0].ravel()
    mates = (layout.group_ids[:, None] == layout.group_ids[None, :]) & ~np.eye(n, dtype=bool)
    missed = mates & ~seen
    return int(missed.any(axis=1).sum()), int(missed.sum()), int(mates.sum())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--J", type=int, nargs="+", default=[4, 6, 8, 12], help="neighbour slots")
    parser.add_argument("--every", type=int, default=20, help="count every this many procedural layouts")
    parser.add_argument("--layouts", default="667,4000,5333,5999,7999,8666,9332,9999",
                        help="layouts listed one by one (the main job's held-out ones at seed 0)")
    args = parser.parse_args()
    source = make_layout_source("procedural")
    counted = [source[k] for k in range(0, len(source), args.every)]
    guests = sum(layout.n_agents for layout in counted)
    print(f"{len(counted)} procedural layouts (every {args.every}th), {guests} guests")
    print("| J | guests missing a mate | (guest, mate) pairs missed |\n|---|---|---|")
    for j in args.J:
        totals = np.sum([missed_mates(layout, j) for layout in counted], axis=0)
        print(f"| {j} | {totals[0] / guests:.3f} | {totals[1] / totals[2]:.3f} |")
    for index in (int(k) for k in args.layouts.split(",") if k):
        layout = source[index]
        cells = ", ".join(f"J={j}: {missed_mates(layout, j)[1]}" for j in args.J)
        print(f"layout {index}: {layout.n_agents} people, {missed_mates(layout, 4)[2]} mate pairs; missed {cells}")


if __name__ == "__main__":
    main()
