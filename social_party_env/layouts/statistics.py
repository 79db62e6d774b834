"""Proxemic statistics of a layout source, to compare procedural scenes with real ones.

``python -m social_party_env.layouts.statistics [--data-dir DIR] [--n 2000]`` prints a
Markdown table comparing :class:`ProceduralLayouts` with the three public data sets
(these only when ``--data-dir`` or ``$SOCIAL_PARTY_DATA`` is available).

Definitions (distances in metres, angles in degrees):

* *within-group nearest*: for each member of a group of 2 or more, the distance to the
  nearest fellow member.
* *within-group mean*: for each group of 2 or more, the mean distance over its pairs.
* *pair distance*: the distance between the two members of each group of exactly 2.
* *o-space radius*: for each member of a group of 2 or more, the distance to the group
  centre (mean of the members' positions).
* *between-group nearest*: for each person, the distance to the nearest person of
  another group (singletons are groups); scenes of a single group contribute nothing.
* *nearest anyone*: for each person, the distance to the nearest other person.
* *facing angle*: for each member of a group of 2 or more, the absolute angle between
  the person's orientation and the direction from the person to the group centre
  (0 = facing the o-space centre, 180 = facing away).
* *group sizes*: the share of groups of each size (singletons included); *people per
  scene*: the number of people in a layout.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

import numpy as np

from social_party_env.layouts.layout import Layout
from social_party_env.layouts.source import LayoutSource

__all__ = ["layout_statistics", "layout_samples", "markdown_table", "main"]

_DISTANCE_KEYS = (
    "within_group_nearest",
    "within_group_mean",
    "pair_distance",
    "ospace_radius",
    "between_group_nearest",
    "nearest_anyone",
    "facing_angle",
)


def layout_samples(layout: Layout) -> dict[str, np.ndarray]:
    """The per-person/per-group samples of one layout (see the module docstring)."""
    pos = layout.positions
    gid = layout.group_ids
    n = pos.shape[0]
    dist = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
    np.fill_diagonal(dist, np.inf)
    same = gid[:, None] == gid[None, :]
    np.fill_diagonal(same, False)
    sizes = np.bincount(gid)
    size_of = sizes[gid]
    grouped = size_of >= 2

    within_nearest = np.where(same, dist, np.inf).min(axis=1)[grouped]
    other = np.where(same | np.eye(n, dtype=bool), np.inf, dist).min(axis=1)
    between = other[np.isfinite(other)]
    nearest = dist.min(axis=1) if n > 1 else np.empty(0)

    centres = np.zeros((sizes.shape[0], 2))
    np.add.at(centres, gid, pos)
    centres /= sizes[:, None]
    to_centre = centres[gid] - pos
    radius = np.linalg.norm(to_centre, axis=1)[grouped]
    angle_to = np.arctan2(to_centre[:, 1], to_centre[:, 0])
    diff = np.angle(np.exp(1j * (layout.orientations - angle_to)))
    facing = np.degrees(np.abs(diff))[grouped]

    # mean pairwise distance per group of >= 2
    pair_sum = np.zeros(sizes.shape[0])
    finite = np.where(same, dist, 0.0)
    np.add.at(pair_sum, gid, finite.sum(axis=1))
    multi = sizes >= 2
    within_mean = pair_sum[multi] / (sizes[multi] * (sizes[multi] - 1))
    pairs = within_mean[sizes[multi] == 2]
    return {
        "within_group_nearest": within_nearest,
        "within_group_mean": within_mean,
        "pair_distance": pairs,
        "ospace_radius": radius,
        "between_group_nearest": between,
        "nearest_anyone": nearest,
        "facing_angle": facing,
        "group_sizes": sizes,
        "people": np.array([n]),
    }


def _summary(values: np.ndarray) -> dict[str, float]:
    if values.size == 0:
        nan = float("nan")
        return {"mean": nan, "median": nan, "p5": nan, "p95": nan, "count": 0}
    p5, med, p95 = np.percentile(values, [5, 50, 95])
    return {
        "mean": float(values.mean()),
        "median": float(med),
        "p5": float(p5),
        "p95": float(p95),
        "count": int(values.size),
    }


def layout_statistics(source: LayoutSource, max_layouts: int | None = None) -> dict[str, Any]:
    """Proxemic statistics of ``source`` (all layouts, or ``max_layouts`` evenly spaced).

    Returns a dict with ``name``, ``n_layouts`` (used), one summary dict
    (``mean``/``median``/``p5``/``p95``/``count``) per distance or angle statistic (keys
    of the module docstring: ``within_group_nearest``, ``within_group_mean``,
    ``pair_distance``, ``ospace_radius``, ``between_group_nearest``,
    ``nearest_anyone``, ``facing_angle``), ``group_size_hist`` (size -> share of
    groups), ``group_size_counts`` (size -> number of groups), ``people_per_scene``
    (``min``/``mean``/``max``) and ``samples`` (the pooled raw samples, numpy arrays).
    """
    total = len(source)
    if max_layouts is None or max_layouts >= total:
        indices = np.arange(total)
    else:
        if max_layouts < 1:
            raise ValueError(f"max_layouts must be >= 1, got {max_layouts}")
        indices = np.unique(np.linspace(0, total - 1, max_layouts).round().astype(int))
    per_layout = [layout_samples(source[int(k)]) for k in indices]
    samples = {
        key: np.concatenate([s[key] for s in per_layout])
        for key in (*_DISTANCE_KEYS, "group_sizes", "people")
    }
    counts = np.bincount(samples["group_sizes"])
    n_groups = counts.sum()
    people = samples["people"]
    out: dict[str, Any] = {"name": source.name, "n_layouts": int(indices.size)}
    for key in _DISTANCE_KEYS:
        out[key] = _summary(samples[key])
    out["group_size_counts"] = {int(s): int(c) for s, c in enumerate(counts) if c}
    out["group_size_hist"] = {int(s): float(c / n_groups) for s, c in enumerate(counts) if c}
    out["people_per_scene"] = {
        "min": int(people.min()),
        "mean": float(people.mean()),
        "max": int(people.max()),
    }
    out["samples"] = samples
    return out


_ROWS: tuple[tuple[str, str], ...] = (
    ("within_group_nearest", "within-group nearest (m)"),
    ("within_group_mean", "within-group mean (m)"),
    ("pair_distance", "pair distance (m)"),
    ("ospace_radius", "o-space radius (m)"),
    ("between_group_nearest", "between-group nearest (m)"),
    ("nearest_anyone", "nearest anyone (m)"),
    ("facing_angle", "facing angle (deg)"),
)


def markdown_table(stats: list[dict[str, Any]]) -> str:
    """A Markdown table, one column per source: median [p5, p95] of each statistic."""
    head = "| statistic | " + " | ".join(s["name"] for s in stats) + " |"
    lines = [head, "|---" * (len(stats) + 1) + "|"]
    lines.append("| layouts | " + " | ".join(str(s["n_layouts"]) for s in stats) + " |")
    for key, label in _ROWS:
        cells = []
        for s in stats:
            v = s[key]
            fmt = "{:.0f}" if key == "facing_angle" else "{:.2f}"
            cells.append(
                f"{fmt.format(v['median'])} [{fmt.format(v['p5'])}, {fmt.format(v['p95'])}]"
            )
        lines.append(f"| {label}: median [p5, p95] | " + " | ".join(cells) + " |")
    lines.append(
        "| facing angle (deg): mean | "
        + " | ".join(f"{s['facing_angle']['mean']:.0f}" for s in stats)
        + " |"
    )
    max_size = max(max(s["group_size_hist"]) for s in stats)
    for size in range(1, max_size + 1):
        label = "singletons" if size == 1 else f"groups of {size}"
        cells = [f"{100 * s['group_size_hist'].get(size, 0.0):.0f} %" for s in stats]
        lines.append(f"| {label} (share of groups) | " + " | ".join(cells) + " |")
    lines.append(
        "| people per scene: mean [min, max] | "
        + " | ".join(
            f"{s['people_per_scene']['mean']:.1f} "
            f"[{s['people_per_scene']['min']}, {s['people_per_scene']['max']}]"
            for s in stats
        )
        + " |"
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from social_party_env.layouts.datasets import DATA_ENV_VAR, DATASET_NAMES, DatasetLayouts
    from social_party_env.layouts.procedural import ProceduralLayouts
    from social_party_env.scoring import positive_int

    parser = argparse.ArgumentParser(
        prog="python -m social_party_env.layouts.statistics", description=__doc__.split("\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--data-dir", default=None, help=f"data sets folder (default: ${DATA_ENV_VAR})")
    parser.add_argument("--n", type=positive_int, default=2000, help="procedural layouts to measure")
    parser.add_argument("--seed", type=int, default=0, help="procedural seed")
    args = parser.parse_args(argv)

    try:
        stats = [layout_statistics(ProceduralLayouts(n_layouts=args.n, seed=args.seed))]
        data_dir = args.data_dir or os.environ.get(DATA_ENV_VAR)
        if data_dir:
            stats += [layout_statistics(DatasetLayouts(name, data_dir)) for name in DATASET_NAMES]
    except (OSError, ValueError) as error:  # a user's folder or option: the message, not a traceback
        parser.exit(2, f"{parser.prog}: error: {error}\n")
    if not data_dir:
        print(f"(set {DATA_ENV_VAR} or pass --data-dir to compare with the public data sets)\n")
    print(markdown_table(stats))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
