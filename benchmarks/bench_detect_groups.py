"""Per-frame latency of ``detect_groups``: gate distances, clustering, reference.

Run as ``python benchmarks/bench_detect_groups.py`` (``--help`` for options).
Prints a Markdown table, in milliseconds per frame (median over batches), for
frames of 6, 12, 20 and 50 people standing in small facing groups:

- ``distances``: :func:`gate_distance_matrix` (pairwise frames + the gate call +
  symmetrising), and within it ``gate call``, the gate alone;
- clustering: :func:`cluster` with scikit-learn's DBSCAN (``sklearn``), the
  equivalent NumPy backend (``numpy``), and average linkage (SciPy);
- whole calls (validation, distances, clustering): the paper's detector (DBSCAN,
  NumPy backend), ``detect_groups`` with the gate's stored default detector,
  :func:`steadied_distances` of one frame (``TEMPORAL_WINDOW`` frames each side, on a
  recording of one scene with a tracker's jitter) and ``detect_groups_over_time`` over that
  recording, per frame, and
  with ``--context FILE`` the context scorer (average linkage), and the F-formation
  linkage over the gate's distances (threshold 0.98, facing weight 0.4), and the F-formation
  detector (``detect_groups(..., method="fformation")``) on the frames as drawn and with their
  orientations snapped to 4 directions (its quantisation-aware distances then average the
  gate over 3 x 3 orientation errors), and the adaptive cut (``detect_groups(...,
  method="adaptive")``: the average-linkage dendrogram cut per frame by its silhouette);
- GCFF (``mgpi_agent.groups.gcff``, its label-free setting) on the same frames;
- references measured in the same run: a bare ``DBSCAN(metric="precomputed").fit``
  on the same matrices, and the pose-only baseline end to end, with ratios.

By default the gate is the SHIPPED KPM gate
(``mgpi_agent/weights/kpm_gate_default.json``, a :class:`~mgpi_agent.groups.gate.NumpyKPMGate`
trained by ``mgpi groups train-default``) with the eps stored in its metadata, and the
``default detect_groups`` column is the package's default detector itself (``detect_groups``
with no gate: the gate ensemble of ``kpm_gate_ensemble.json``, average linkage).
``--gate module:attr`` plugs in any other :class:`~mgpi_agent.groups.detector.GateFunction`
(or a factory of one), ``--gate PATH.json`` a gate file, ``--gate standin`` the
NumPy stand-in gate below.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import platform
import statistics
import time
from collections.abc import Callable

import numpy as np
from sklearn.cluster import DBSCAN

from mgpi_agent.groups.detector import (
    DEFAULT_GATE_EPS,
    GateFunction,
    GroupDetector,
    cluster,
    detect_groups,
    gate_distance_matrix,
    stored_detector,
)
from mgpi_agent.groups.frames import Frame
from mgpi_agent.groups.gcff import GCFF
from mgpi_agent.groups.temporal import TEMPORAL_WINDOW, detect_groups_over_time, steadied_distances
from mgpi_agent.groups.transfer import fformation_linkage
from social_party_env.core.observation import pairwise_relative


def standin_gate(rel_gaze: np.ndarray, rel_pos: np.ndarray) -> np.ndarray:
    """NumPy stand-in for the KPM gate: neighbour in front, within ~1.5 m, facing back."""
    dist = np.sqrt(np.einsum("...k,...k->...", rel_pos, rel_pos))
    unit = rel_pos / np.maximum(dist, 1e-9)[..., None]
    facing_back = -np.einsum("...k,...k->...", rel_gaze, unit)
    z = np.minimum(unit[..., 0], facing_back) * 10.0 - 2.0 + (1.5 - dist) * 20.0
    return 1.0 / (1.0 + np.exp(-np.clip(z, -50.0, 50.0)))


def gate_of_spec(spec: str | None) -> tuple[GateFunction, str]:
    """The gate to time: shipped default (``None``), ``standin``, a ``.json`` file or ``module:attr``."""
    if spec is None:
        from mgpi_agent.groups.detector import resolve_shipped_gate
        from mgpi_agent.groups.gate import DEFAULT_GATE_PATH

        return resolve_shipped_gate(), f"shipped KPM gate ({DEFAULT_GATE_PATH.name}, NumpyKPMGate)"
    if spec == "standin":
        return standin_gate, "NumPy stand-in gate (benchmarks.bench_detect_groups.standin_gate)"
    if spec.endswith(".json"):
        from mgpi_agent.groups.gate import load_gate as load_gate_file

        return load_gate_file(spec), f"KPM gate file {spec}"
    module_name, _, attr = spec.partition(":")
    if not attr:
        raise SystemExit(f"--gate must look like module:attr, got {spec!r}")
    obj = getattr(importlib.import_module(module_name), attr, None)
    if obj is None:
        raise SystemExit(f"--gate {spec}: {module_name} has no attribute {attr!r}")
    required = [
        p
        for p in inspect.signature(obj).parameters.values()
        if p.default is p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
    ]
    if not required:  # a factory such as mgpi_agent.groups.default_gate
        obj = obj()
    return obj, spec


def make_frame(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` people in groups of 1 to 5 around o-space centres, facing the centre."""
    sizes: list[int] = []
    while sum(sizes) < n:
        sizes.append(int(min(rng.integers(1, 6), n - sum(sizes))))
    side = 3.0 * np.sqrt(len(sizes))
    pos, ori = [], []
    for size in sizes:
        centre = rng.uniform(0.0, side, 2)
        theta = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(size) / size
        radius = 0.45 + 0.1 * size
        pos.append(centre + radius * np.stack([np.cos(theta), np.sin(theta)], axis=1))
        ori.append(theta + np.pi + rng.normal(0.0, 0.2, size))
    return np.concatenate(pos), np.concatenate(ori)


def per_frame_ms(fn: Callable[[int], object], n_frames: int, batches: int) -> float:
    """Median over ``batches`` of the mean time of ``fn(k)``, k over frames, in ms."""
    for k in range(min(n_frames, 20)):  # warm-up
        fn(k)
    times = []
    for _ in range(batches):
        start = time.perf_counter()
        for k in range(n_frames):
            fn(k)
        times.append((time.perf_counter() - start) / n_frames * 1e3)
    return statistics.median(times)


def bench_size(
    n: int,
    frames: list[tuple[np.ndarray, np.ndarray]],
    gate: GateFunction,
    args: argparse.Namespace,
    context: object | None,
) -> str:
    """One Markdown row for frames of ``n`` people."""
    pose_only = GroupDetector.from_pose_only()
    bare = DBSCAN(eps=args.eps, min_samples=2, metric="precomputed")
    pairs = [pairwise_relative(p, np.stack([np.cos(o), np.sin(o)], 1)) for p, o in frames]
    mats = [gate_distance_matrix(p, o, gate) for p, o in frames]
    quantised = [(p, np.round(o / (np.pi / 2)) * (np.pi / 2)) for p, o in frames]

    def ms(fn: Callable[[int], object]) -> float:
        return per_frame_ms(fn, args.frames, args.batches)

    method, threshold = stored_detector(gate)
    # a recording: each frame a small tracker's error away from the one before (all still)
    jitter = np.random.default_rng(n)
    track = [frames[0]]
    for _ in range(args.frames - 1):
        p, o = track[-1]
        track.append((frames[0][0] + jitter.normal(0.0, 0.05, p.shape), frames[0][1] + jitter.normal(0.0, 0.2, o.shape)))
    track_matrices = [gate_distance_matrix(p, o, gate) for p, o in track]
    ids = [np.arange(n)] * len(track)
    track_frames = [Frame(p, o, i, []) for (p, o), i in zip(track, ids)]
    cells = [
        ms(lambda k: gate_distance_matrix(*frames[k], gate)),
        ms(lambda k: gate(*pairs[k])),
        ms(lambda k: cluster(mats[k], args.eps)),
        ms(lambda k: cluster(mats[k], args.eps, backend="numpy")),
        ms(lambda k: cluster(mats[k], threshold, method="average")),
        ms(lambda k: detect_groups(*frames[k], gate, args.eps, backend="numpy", method="dbscan")),
        ms(lambda k: detect_groups(*frames[k], gate if args.gate else None)),  # no --gate: the package default
        ms(lambda k: steadied_distances(track_frames[k - 1 : k + 2], track_matrices[k - 1 : k + 2], TEMPORAL_WINDOW)
           if 0 < k < len(track) - 1 else None),
        per_frame_ms(lambda _: detect_groups_over_time(*zip(*track), ids, gate if args.gate else None),
                     1, args.batches) / len(track),
        ms(lambda k: detect_groups(*frames[k], context, 0.5, method="average")) if context else float("nan"),
        ms(lambda k: fformation_linkage(gate_distance_matrix(*frames[k], gate), *frames[k], 0.98, 0.4)),
        ms(lambda k: detect_groups(*frames[k], gate, method="fformation")),
        ms(lambda k: detect_groups(*quantised[k], gate, method="fformation")),
        ms(lambda k: detect_groups(*frames[k], gate, method="adaptive")),
        ms(lambda k: GCFF().labels(*frames[k])),
        ms(lambda k: bare.fit(mats[k])),
        ms(lambda k: pose_only(*frames[k])),
    ]
    return f"| {n} | " + " | ".join(f"{c:.3f}" for c in cells) + f" | {method} |"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gate", default=None,
                        help="gate to time: default = the shipped KPM gate; 'standin', a gate .json "
                        "file, or module:attr of a GateFunction (or factory)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[6, 12, 20, 50])
    parser.add_argument("--context", default=None,
                        help="a context scorer JSON (mgpi groups levers writes WORK/context.json) to time too")
    parser.add_argument("--frames", type=int, default=200, help="distinct frames per size")
    parser.add_argument("--batches", type=int, default=7)
    parser.add_argument("--eps", type=float, default=None,
                        help="DBSCAN radius (default: the gate's stored eps, else 0.5)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    gate, gate_name = gate_of_spec(args.gate)
    if args.eps is None:
        args.eps = float((getattr(gate, "metadata", None) or {}).get("eps", DEFAULT_GATE_EPS))
    rng = np.random.default_rng(args.seed)

    print(f"Gate: {gate_name}")
    print(
        f"Per-frame latency in ms (median of {args.batches} batches of {args.frames} frames); "
        f"eps={args.eps}, min_samples=2; {platform.processor() or platform.machine()}, "
        f"Python {platform.python_version()}, NumPy {np.__version__}"
    )
    print()
    context = None
    if args.context:
        from mgpi_agent.groups.transfer import ContextScorer

        context = ContextScorer.load(args.context)
    print(
        "| people | distances | gate call | DBSCAN sklearn | DBSCAN numpy | average linkage "
        "| paper's detector (DBSCAN numpy) | default detect_groups | steadying (window 1) "
        "| default over a recording | context scorer detect "
        "| F-formation linkage detect | F-formation detect | F-formation detect, 4 directions "
        "| adaptive cut detect | GCFF (NumPy) | bare DBSCAN.fit | pose-only detect | default method |"
    )
    print("|" + "---|" * 19)
    for n in args.sizes:
        print(bench_size(n, [make_frame(n, rng) for _ in range(args.frames)], gate, args, context))
    print()
    print(
        "Clustering columns exclude the gate; 'distances' includes the gate call; the detect columns "
        "are whole calls (validation, distances, clustering). The pose-only baseline uses the "
        "sklearn backend; 'default detect_groups' is the package's default detector (the gate ensemble, "
        "average linkage) without --gate, and the gate's stored default detector with it."
    )


if __name__ == "__main__":
    main()
