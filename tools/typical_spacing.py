"""How far conversation partners stand apart: the statistic the unit guess of
``mgpi groups score`` reads (``mgpi_agent.groups.frames.typical_spacing``).

    PYTHONPATH=. python tools/typical_spacing.py [--data-dir DIR] [--procedural 300]

Prints it, in metres, for the public data sets (``--data-dir`` or ``$SOCIAL_PARTY_DATA``,
skipped without one) and for procedural scenes of both varieties: the numbers
``docs/groups.md`` ("Your own annotated recordings") and ``frames.PLAUSIBLE_SPACING_M`` cite.
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from mgpi_agent.groups.frames import Frame, typical_spacing
from social_party_env.layouts import ProceduralLayouts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data-dir", default=os.environ.get("SOCIAL_PARTY_DATA"))
    parser.add_argument("--procedural", type=int, default=300, help="procedural scenes per variety")
    args = parser.parse_args()
    print("| frames | typical spacing (m) |\n|---|---|")
    if args.data_dir:
        from mgpi_agent.groups.evaluation import load_real_frames

        for name, frames in load_real_frames(args.data_dir).items():
            print(f"| {name} | {typical_spacing(frames):.3f} |")
    for variety in ("default", "wide"):
        source = ProceduralLayouts(n_layouts=args.procedural, seed=5, variety=variety)
        frames = [Frame(source[k].positions, source[k].orientations, np.arange(source[k].n_agents), [])
                  for k in range(args.procedural)]
        print(f"| procedural ({variety}) | {typical_spacing(frames):.3f} |")


if __name__ == "__main__":
    main()
