"""A lever measured and not adopted: members facing away from their group leave it.

    PYTHONPATH=. python tools/facing_prune.py [--data-dir DIR] [--threshold-scenes 400]

After the default detector (over a recording on the public sets, frame by frame on the
label-free wide scenes), a member whose gaze points away from its group's o-space centre
(the mean of position + r * gaze; cosine below a threshold) leaves the group, the worst
first, until every member faces it. Prints F1 (T=1, T=2/3) for r = 0.3 and 0.6 m and
thresholds -0.5, 0 and 0.3 against the default: every setting scores lower on both the
wide scenes and the real mean (the closing note of the session that measured it).
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from mgpi_agent.groups.detector import detect_groups, labels_to_groups
from mgpi_agent.groups.evaluation import load_real_frames
from mgpi_agent.groups.metric import score_frames
from mgpi_agent.groups.temporal import detect_groups_over_time
from mgpi_agent.groups.transfer import threshold_frames


def facing_pruned(labels: np.ndarray, positions: np.ndarray, orientations: np.ndarray, radius_m: float,
                  min_cosine: float) -> np.ndarray:
    """``labels`` with each member that faces away from its group's o-space centre made alone."""
    labels = labels.copy()
    alone = labels.max() + 1 if labels.size else 0
    for group in np.unique(labels):
        members = np.flatnonzero(labels == group)
        while members.size >= 2:
            gaze = np.stack([np.cos(orientations[members]), np.sin(orientations[members])], axis=1)
            to_centre = (positions[members] + radius_m * gaze).mean(axis=0) - positions[members]
            cosine = (to_centre * gaze).sum(axis=1) / (np.linalg.norm(to_centre, axis=1) + 1e-9)
            worst = int(np.argmin(cosine))
            if cosine[worst] >= min_cosine:
                break
            labels[members[worst]] = alone
            alone += 1
            members = np.delete(members, worst)
    return labels


def scores(frames: list, labels: list[np.ndarray]) -> tuple[float, float]:
    detected = [[list(g) for g in labels_to_groups(lab, f.person_ids, min_size=2)] for f, lab in zip(frames, labels)]
    truth = [f.truth for f in frames]
    return score_frames(detected, truth).f1, score_frames(detected, truth, 2 / 3).f1


def over_recordings(frames: list) -> list[np.ndarray]:
    """The default detector over each sequence of a data set, in its order."""
    labels: list[np.ndarray] = []
    for sequence in sorted({f.sequence for f in frames}):
        part = [f for f in frames if f.sequence == sequence]
        labels += detect_groups_over_time([f.positions for f in part], [f.orientations for f in part],
                                          [f.person_ids for f in part])
    return labels


def pruned(frames: list, labels: list[np.ndarray], radius_m: float | None, min_cosine: float | None
           ) -> list[np.ndarray]:
    """``labels`` of ``frames`` pruned at one setting (``None``: the default detector's, as they are)."""
    if radius_m is None or min_cosine is None:
        return labels
    return [facing_pruned(lab, f.positions, f.orientations, radius_m, min_cosine) for f, lab in zip(frames, labels)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data-dir", default=os.environ.get("SOCIAL_PARTY_DATA"))
    parser.add_argument("--threshold-scenes", type=int, default=400)
    args = parser.parse_args()
    wide = threshold_frames(args.threshold_scenes)
    real = load_real_frames(args.data_dir)
    wide_labels = [detect_groups(f.positions, f.orientations) for f in wide]
    real_labels = {name: over_recordings(frames) for name, frames in real.items()}
    print("| r (m) | min cosine | wide T=1 | wide T=2/3 | " + " | ".join(real) + " | real mean T=1 |")
    print("|---" * (5 + len(real)) + "|")
    settings = [(None, None)] + [(r, c) for r in (0.3, 0.6) for c in (-0.5, 0.0, 0.3)]
    for radius, cosine in settings:
        w = scores(wide, pruned(wide, wide_labels, radius, cosine))
        r = {name: scores(real[name], pruned(real[name], real_labels[name], radius, cosine)) for name in real}
        cells = " | ".join(f"{v[0]:.3f}" for v in r.values())
        name = ("default", "") if radius is None else (f"{radius}", f"{cosine}")
        print(f"| {name[0]} | {name[1]} | {w[0]:.3f} | {w[1]:.3f} | {cells} | {np.mean([v[0] for v in r.values()]):.3f} |")


if __name__ == "__main__":
    main()
