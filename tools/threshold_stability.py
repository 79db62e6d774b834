"""A label-free threshold per recording from its own frames: the most stable cut over time?

For each cut of the default detector's average linkage (thresholds 0.30 .. 0.96), the
agreement (adjusted Rand index, scikit-learn) of consecutive frames' groups over the people
tracked in both (three or more, same sequence) is a label-free score of that cut on the
recording itself. Prints, for each folder, the threshold it picks, its F1 (T=1, frame by
frame), the best threshold's on the annotation (an upper bound) and the shipped 0.72's:

    PYTHONPATH=. python tools/threshold_stability.py FOLDER[@UNITS_PER_METRE] ...
    PYTHONPATH=. python tools/threshold_stability.py $SOCIAL_PARTY_DATA/Synth@60 \\
        $SOCIAL_PARTY_DATA/CoffeeBreak@100 $SOCIAL_PARTY_DATA/CocktailParty@100

A diagnosis tool (docs/groups.md, "A cut per recording from its own stability"), not part of the package.
"""

from __future__ import annotations

import argparse

import numpy as np
from sklearn.metrics import adjusted_rand_score

from mgpi_agent.groups import evaluation as ev
from mgpi_agent.groups.detector import (
    cluster,
    distance_function,
    labels_to_groups,
    resolve_default_gate,
)
from mgpi_agent.groups.frames import load_annotated
from mgpi_agent.groups.metric import TOLERANCE_ALL, score_frames

THRESHOLDS = np.round(np.arange(0.30, 0.97, 0.02), 2)
SHIPPED = 0.72


def stability(frames, labels) -> float:
    """Mean adjusted Rand index of consecutive frames' labels over the people both track."""
    scores = []
    for before, after, a, b in zip(frames, frames[1:], labels, labels[1:], strict=False):
        if before.sequence != after.sequence:
            continue
        rows_a = {str(pid): k for k, pid in enumerate(before.person_ids)}
        rows_b = {str(pid): k for k, pid in enumerate(after.person_ids)}
        common = [pid for pid in rows_a if pid in rows_b]
        if len(common) >= 3:
            scores.append(adjusted_rand_score([a[rows_a[p]] for p in common], [b[rows_b[p]] for p in common]))
    return float(np.mean(scores)) if scores else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folders", nargs="+", help="annotated folders, FOLDER@UNITS_PER_METRE (default 1)")
    args = parser.parse_args()
    distances = distance_function(resolve_default_gate("average"), "average")
    print("| recording | threshold by stability | its F1 | best threshold (UPPER BOUND) | its F1 | F1 at 0.72 |")
    print("|---|---|---|---|---|---|")
    for spec in args.folders:
        path, _, scale = spec.partition("@")
        frames, _ = load_annotated(path, float(scale or 1))
        matrices = ev.recording_matrices(distances, {"r": frames}, 0)[0]["r"]
        stable, f1 = [], []
        for eps in THRESHOLDS:
            labels = [cluster(d, eps, method="average") if len(d) > 1 else np.zeros(len(d), int) for d in matrices]
            stable.append(stability(frames, labels))
            found = [labels_to_groups(lab, f.person_ids) for lab, f in zip(labels, frames, strict=True)]
            f1.append(score_frames(found, [f.truth for f in frames], TOLERANCE_ALL).f1)
        if np.all(np.isnan(stable)):
            print(f"| {spec} | no two consecutive frames share three people: nothing to read stability from | | | | |")
            continue
        pick, best = int(np.nanargmax(stable)), int(np.argmax(f1))
        shipped = f1[int(np.flatnonzero(THRESHOLDS == SHIPPED)[0])]
        print(f"| {spec} | {THRESHOLDS[pick]:.2f} | {f1[pick]:.3f} | {THRESHOLDS[best]:.2f} | {f1[best]:.3f} | "
              f"{shipped:.3f} |", flush=True)


if __name__ == "__main__":
    main()
