"""Variants of the default group detector that were measured and not adopted, scored on both
label-free proxies (the 400 held-out wide scenes that choose thresholds, and the simulated
recordings that choose the temporal window) and, for the record, on the public sets.

    PYTHONPATH=. python tools/detector_proxies.py [--threshold-scenes 400]    # about 4 min

Prints four tables (docs/groups.md, "GCFF, label-free and as published" and "The F-formation
detector"):

- how a pair's two directions combine: ``1 - mean``, ``1 - min`` or ``1 - sqrt(product)``
  of the gate's two weights (each threshold chosen on the wide scenes), with a paired
  bootstrap of the wide-scene F1 difference of ``min`` against ``mean``;
- the mix ``(1 - w) D_gate + w D_GCFF`` of the default ensemble's distances and GCFF's
  partition (its label-free setting);
- the gate and GCFF on the simulated recordings: F1 at each one's stored threshold, the
  gate's best threshold there, and what that threshold scores on the real frames;
- the public recordings themselves: how far a person moves between consecutive annotated
  frames (median and 90th percentile, metres), and the frames whose detected groups the
  temporal window changes (of them, how many it puts right and wrong at T=1).

A diagnosis tool, not part of the package: nothing here is a default.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import numpy as np

from mgpi_agent.groups import evaluation as ev
from mgpi_agent.groups.detector import (
    _gazes,
    cluster,
    labels_to_groups,
    resolve_default_gate,
    validate_frame,
)
from mgpi_agent.groups.gcff import GCFF
from mgpi_agent.groups.metric import TOLERANCE_ALL, frame_precision_recall
from mgpi_agent.groups.transfer import threshold_frames
from social_party_env.core.observation import pairwise_relative

Distances = Callable[[np.ndarray, np.ndarray], np.ndarray]


def combined(gate: object, how: str) -> Distances:
    """The gate's distances with its two directions combined by ``how``."""
    def distances(positions: np.ndarray, orientations: np.ndarray) -> np.ndarray:
        pos, ori = validate_frame(positions, orientations)
        if pos.shape[0] < 2:
            return np.zeros((pos.shape[0],) * 2)
        weights = np.asarray(gate(*pairwise_relative(pos, _gazes(ori))), dtype=np.float64)  # type: ignore[operator]
        both = {"mean": (weights + weights.T) / 2, "min": np.minimum(weights, weights.T),
                "geometric": np.sqrt(weights * weights.T)}[how]
        out = np.clip(1.0 - both, 0.0, 1.0)
        np.fill_diagonal(out, 0.0)
        return out
    return distances


def wide_choice(matrices: list[np.ndarray], frames: list) -> tuple[float, float]:
    """(threshold, F1) of average linkage, best on the wide scenes."""
    curve = ev.sweep(matrices, frames, ev.GATE_EPS_GRID, method="average")
    best = int(np.argmax(curve))
    return float(ev.GATE_EPS_GRID[best]), float(curve[best])


def real_row(real: dict, matrices: dict, threshold: float) -> str:
    scores = ev.score_real(None, real, threshold, matrices=matrices, method="average")  # type: ignore[arg-type]
    return " | ".join(f"{scores.f1(n):.3f}" for n in [*real, "mean"]) + f" | {scores.f1('mean', 'T=2/3'):.3f}"


def per_frame_pr(distances: Distances, frames: list, threshold: float) -> np.ndarray:
    return np.array([frame_precision_recall(labels_to_groups(cluster(distances(f.positions, f.orientations),
                                                                     threshold, method="average"), f.person_ids),
                                            f.truth, TOLERANCE_ALL) for f in frames])


def f1(pr: np.ndarray) -> float:
    p, r = pr.mean(axis=0)
    return float(2 * p * r / (p + r))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threshold-scenes", type=int, default=400)
    parser.add_argument("--bootstrap", type=int, default=2000)
    args = parser.parse_args()
    gate = resolve_default_gate()
    wide = threshold_frames(args.threshold_scenes)
    real = ev.load_real_frames()
    header = "| wide-scene F1 | threshold | Synthetic | Coffee Break | Cocktail Party | mean T=1 | mean T=2/3 |"

    print("How a pair's two directions combine (average linkage):\n| combination " + header + "\n" + "|---" * 8 + "|")
    chosen = {}
    for how in ("mean", "min", "geometric"):
        distances = combined(gate, how)
        threshold, score = wide_choice([distances(f.positions, f.orientations) for f in wide], wide)
        chosen[how] = (distances, threshold)
        matrices = {n: [distances(f.positions, f.orientations) for f in fr] for n, fr in real.items()}
        print(f"| {how} | {score:.3f} | {threshold:g} | {real_row(real, matrices, threshold)} |")
    mean_pr, min_pr = (per_frame_pr(chosen[how][0], wide, chosen[how][1]) for how in ("mean", "min"))
    rng = np.random.default_rng(0)
    draws = [rng.integers(0, len(wide), len(wide)) for _ in range(args.bootstrap)]
    diffs = np.array([f1(min_pr[d]) - f1(mean_pr[d]) for d in draws])
    print(f"paired bootstrap over the wide scenes ({args.bootstrap} resamples): min ahead of mean in "
          f"{(diffs > 0).mean():.0%}, 95% interval of the difference {np.percentile(diffs, 2.5):+.3f} to "
          f"{np.percentile(diffs, 97.5):+.3f}\n")

    gate_d, gcff = chosen["mean"][0], GCFF()
    wide_g = [gate_d(f.positions, f.orientations) for f in wide]
    wide_c = [gcff.distance_matrix(f.positions, f.orientations) for f in wide]
    real_g = {n: [gate_d(f.positions, f.orientations) for f in fr] for n, fr in real.items()}
    real_c = {n: [gcff.distance_matrix(f.positions, f.orientations) for f in fr] for n, fr in real.items()}
    print(f"The mix (1 - w) D_gate + w D_GCFF ({gcff!r}):\n| w " + header + "\n" + "|---" * 8 + "|")
    for w in (0.0, 0.2, 0.35, 0.5, 0.65):
        threshold, score = wide_choice([(1 - w) * a + w * b for a, b in zip(wide_g, wide_c)], wide)
        mixed = {n: [(1 - w) * a + w * b for a, b in zip(real_g[n], real_c[n])] for n in real}
        print(f"| {w:g} | {score:.3f} | {threshold:g} | {real_row(real, mixed, threshold)} |")

    frames = [f for recording in ev.simulated_recordings() for f in recording]
    print(f"\nOn the simulated recordings ({len(frames)} frames, choose-window's), frame by frame:")
    for name, distances, threshold in (("gate ensemble", gate_d, 0.72), ("GCFF", gcff.distance_matrix, 0.5)):
        matrices = [distances(f.positions, f.orientations) for f in frames]
        at = ev.sweep(matrices, frames, [threshold], method="average")[0]
        curve = ev.sweep(matrices, frames, ev.GATE_EPS_GRID, method="average")
        best = float(ev.GATE_EPS_GRID[int(np.argmax(curve))])
        line = f"- {name}: F1 {at:.3f} at its threshold {threshold:g}, best {curve.max():.3f} at {best:g}"
        if name == "gate ensemble":
            line += f"; on the real sets at {best:g}: {real_row(real, {n: real_g[n] for n in real}, best)}"
        print(line)

    recordings(real, gate_d)


def recordings(real: dict, distances: Distances) -> None:
    """Movement between frames, and the frames the default temporal window changes."""
    from mgpi_agent.groups.temporal import TEMPORAL_WINDOW, steadied_distances

    print(f"\nThe public recordings (window {TEMPORAL_WINDOW} against frame by frame):")
    for name, frames in real.items():
        moves = []
        for before, after in zip(frames, frames[1:]):
            rows = {person: k for k, person in enumerate(before.person_ids.tolist())}
            moves += [float(np.linalg.norm(after.positions[k] - before.positions[rows[person]]))
                      for k, person in enumerate(after.person_ids.tolist()) if person in rows]
        alone = [distances(f.positions, f.orientations) for f in frames]
        steady = steadied_distances(frames, alone, TEMPORAL_WINDOW)
        changed = better = worse = 0
        for frame, a, b in zip(frames, alone, steady):
            one, other = (sorted(map(sorted, labels_to_groups(cluster(d, 0.72, method="average"), frame.person_ids,
                                                              min_size=2))) for d in (a, b))
            if one != other:
                changed += 1
                right = sorted(map(sorted, (g for g in frame.truth if len(g) > 1)))
                better += (other == right) and (one != right)
                worse += (one == right) and (other != right)
        print(f"- {name}: a person moves a median {np.median(moves):.2f} m between frames (90 %: "
              f"{np.percentile(moves, 90):.2f} m); the window changes {changed} of {len(frames)} frames' groups, "
              f"{better} to the annotation's, {worse} away from it")


if __name__ == "__main__":
    main()
