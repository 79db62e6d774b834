"""Procedural layout generation: milliseconds per layout (replaces a timed test).

    python benchmarks/bench_layouts.py [--layouts 200] [--repeats 5]

Each repeat builds a fresh :class:`~social_party_env.layouts.ProceduralLayouts` (so
nothing is cached) and generates ``--layouts`` layouts; the table gives the best
and the median repeat, since a shared machine only ever slows a run down.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

from social_party_env.layouts import ProceduralLayouts


def time_layouts(count: int, seed: int) -> float:
    """Seconds to generate ``count`` layouts from a fresh source."""
    source = ProceduralLayouts(n_layouts=count, seed=seed)
    start = time.perf_counter()
    for k in range(count):
        source[k]
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--layouts", type=int, default=200, help="layouts per repeat")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    if args.layouts < 1 or args.repeats < 1:
        parser.error("--layouts and --repeats must be >= 1")
    per_layout_ms = [1000 * time_layouts(args.layouts, seed) / args.layouts for seed in range(args.repeats)]
    print(f"Python {platform.python_version()}, {platform.machine()}; {args.layouts} layouts x {args.repeats} repeats")
    print()
    print("| ms per layout (best) | ms per layout (median) |")
    print("|---|---|")
    print(f"| {min(per_layout_ms):.2f} | {statistics.median(per_layout_ms):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
