"""The levers of a detector that transfers, each measured under the label-free protocol.

:func:`run_levers` trains (or reuses, from its work folder) the models of
:mod:`mgpi_agent.groups.transfer`, chooses every threshold on simulated frames of held-out
**wide** procedural scenes (:func:`threshold_frames`), and scores each detector on the three
public data sets. Nothing real is read before scoring. Levers:

* **clustering**: DBSCAN (the paper's) or average-linkage agglomerative clustering over
  the same distances;
* **threshold**: chosen on the wide simulated frames (they span 3-20 people, densities and
  sizes), against the labelled upper bounds (one eps best on the scored frames; the paper's
  protocol, eps best per data set);
* **reference gate**: the KPM gate's network trained as a same-group classifier, on the
  default procedural scenes or on wide ones (**generator**), on few or many scenes
  (**budget**);
* **beyond pairs**: the context scorer (a set network over a frame), and average linkage
  that asks whether each merged group faces a common centre (an F-formation,
  :func:`~mgpi_agent.groups.transfer.fformation_linkage`) over the shipped gate's distances.

The shipped gate (behaviour cloning on procedural demonstrations) is scored the same way.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mgpi_agent.demonstrations import write_json_atomic
from mgpi_agent.groups import evaluation as ev
from mgpi_agent.groups import transfer as tr
from mgpi_agent.groups.frames import Frame
from mgpi_agent.groups.gate import NumpyKPMGate, default_gate
from mgpi_agent.groups.transfer import TRAIN_SEED, threshold_frames

__all__ = ["LeversConfig", "render_levers", "run_levers"]

@dataclass(frozen=True)
class LeversConfig:
    """Sizes of :func:`run_levers`."""

    train_scenes: int = 2000
    """Wide (or default) procedural scenes each model is trained on."""
    small_train_scenes: int = 300
    """Scenes of the small-budget reference gate."""
    threshold_scenes: int = 400
    """Held-out wide scenes thresholds are chosen on (label-free)."""
    gate_epochs: int = 10
    """Epochs of the reference gates."""
    gate_samples_per_epoch: int = 300_000
    """Pairs drawn per epoch of a reference gate."""
    context_epochs: int = 30
    """Epochs of the context scorer (all its frames each)."""
    seed: int = 0
    """Training seed."""
    data_dir: str | None = None
    """Folder of the public data sets, for scoring only (default ``$SOCIAL_PARTY_DATA``)."""


def _default_frames(n_layouts: int, seed: int) -> list[Frame]:
    from social_party_env.layouts import ProceduralLayouts

    source = ProceduralLayouts(n_layouts=n_layouts, seed=seed)
    return [Frame(lay.positions, lay.orientations, np.arange(lay.n_agents), lay.groups())
            for lay in (source[k] for k in range(n_layouts))]


def _cached(path: Path, load: Callable[[Path], Any], make: Callable[[], Any]) -> Any:
    if path.is_file():
        return load(path)
    model = make()
    model.save(path)
    return model


def _models(config: LeversConfig, work: Path, log: Callable[[str], None]) -> dict[str, tuple[Any, str]]:
    """name -> (distance function, how it was trained); trained models cached in ``work``."""
    c = config
    wide = tr.wide_frames(c.train_scenes, TRAIN_SEED)
    gate_args = {"epochs": c.gate_epochs, "samples_per_epoch": c.gate_samples_per_epoch, "seed": c.seed, "log": log}

    def gate(name: str, frames: Callable[[], list[Frame]]) -> NumpyKPMGate:
        return _cached(work / f"{name}.json", NumpyKPMGate.load,
                       lambda: tr.train_pair_gate(frames(), work / "runs" / name, **gate_args))

    models: dict[str, tuple[Any, str]] = {}
    shipped = default_gate()
    if shipped is not None:
        models["shipped gate (behaviour cloning)"] = (ev.gate_distances(shipped), "shipped")
    default_ref = gate("reference_default", lambda: _default_frames(c.train_scenes, TRAIN_SEED))
    models["reference gate, default scenes"] = (ev.gate_distances(default_ref), f"{c.train_scenes} default scenes")
    small = gate("reference_wide_small", lambda: wide[: c.small_train_scenes])
    models["reference gate, wide scenes, small budget"] = (ev.gate_distances(small),
                                                           f"{c.small_train_scenes} wide scenes")
    ref = gate("reference_wide", lambda: wide)
    models["reference gate, wide scenes"] = (ev.gate_distances(ref), f"{c.train_scenes} wide scenes")
    context = _cached(work / "context.json", tr.ContextScorer.load,
                      lambda: tr.train_context_scorer(wide, work / "runs" / "context", epochs=c.context_epochs,
                                                      seed=c.seed, log=log))
    models["context scorer (beyond pairs), wide scenes"] = (context.distance_matrix, f"{c.train_scenes} wide scenes")
    return models


def _score_model(fn: Any, real: dict[str, list[Frame]], chosen_on: list[Frame]) -> dict[str, Any]:
    """Per clustering: label-free threshold, and the two labelled upper bounds."""
    matrices = {n: [fn(f.positions, f.orientations) for f in fr] for n, fr in real.items()}
    out: dict[str, Any] = {}
    for method in ("dbscan", "average"):
        eps, curve = ev.eps_on_simulated(fn, chosen_on, ev.GATE_EPS_GRID, method=method)
        one = ev.eps_best_on_scored(fn, real, ev.GATE_EPS_GRID, matrices=matrices, method=method)
        per_set = ev.eps_best_per_set(fn, real, ev.GATE_EPS_GRID, matrices=matrices, method=method)
        out[method] = {"simulated_f1": float(curve.max())}
        for key, value in (("label-free", eps), ("best one (UPPER BOUND)", one),
                           ("best per set (UPPER BOUND)", per_set)):
            out[method][key] = ev.score_real(fn, real, value, matrices, method=method).to_dict()
    return out


FACING_WEIGHTS: tuple[float, ...] = (0.0, 0.1, 0.2, 0.4, 0.6)
"""Weights of the F-formation term tried (0: plain average linkage)."""
FFORMATION_THRESHOLDS: np.ndarray = np.round(np.arange(0.5, 0.99, 0.04), 4)


def _fformation_detected(matrices: list[np.ndarray], frames: list[Frame], threshold: float,
                         weight: float) -> list[list[list]]:
    from mgpi_agent.groups.detector import labels_to_groups

    return [labels_to_groups(tr.fformation_linkage(d, f.positions, f.orientations, threshold, weight),
                             f.person_ids) for d, f in zip(matrices, frames, strict=True)]


def _fformation_grid(matrices: list[np.ndarray], frames: list[Frame]) -> np.ndarray:
    """F1 (T=1) of every (weight, threshold) on the frames: ``(weights, thresholds)``."""
    from mgpi_agent.groups.metric import score_frames

    truth = [f.truth for f in frames]
    return np.array([[score_frames(_fformation_detected(matrices, frames, t, w), truth).f1
                      for t in FFORMATION_THRESHOLDS] for w in FACING_WEIGHTS])


def _best_cell(grid: np.ndarray) -> tuple[float, float]:
    """(weight, threshold) of the best F1; ties go to the smaller weight, then the lower threshold."""
    w, t = np.unravel_index(int(np.argmax(grid)), grid.shape)
    return FACING_WEIGHTS[w], float(FFORMATION_THRESHOLDS[t])


def _fformation_scores(matrices: dict[str, list[np.ndarray]], real: dict[str, list[Frame]],
                       params: dict[str, tuple[float, float]]) -> dict[str, Any]:
    from mgpi_agent.groups.metric import GroupScores, score_frames

    scores: dict[str, dict[str, Any]] = {}
    detected = {n: _fformation_detected(matrices[n], real[n], params[n][1], params[n][0]) for n in real}
    for key, tol in ev.TOLERANCES.items():
        per = {n: score_frames(detected[n], [f.truth for f in real[n]], tol) for n in real}
        p, r, f = (float(v) for v in np.mean([[s.precision, s.recall, s.f1] for s in per.values()], axis=0))
        per["mean"] = GroupScores(p, r, f, sum(s.n_frames for s in per.values()))
        scores[key] = per
    result = ev.RealScores(scores, {n: params[n][1] for n in real}).to_dict()
    result["facing_weight"] = {n: params[n][0] for n in real}
    return result


def _score_fformation(fn: Any, real: dict[str, list[Frame]], chosen_on: list[Frame]) -> dict[str, Any]:
    """Average linkage with the F-formation term: (weight, threshold) label-free on the wide
    scenes, and the two labelled upper bounds."""
    matrices = {n: [fn(f.positions, f.orientations) for f in fr] for n, fr in real.items()}
    simulated = _fformation_grid([fn(f.positions, f.orientations) for f in chosen_on], chosen_on)
    curves = {n: _fformation_grid(matrices[n], real[n]) for n in real}
    label_free = _best_cell(simulated)
    one = _best_cell(np.mean(list(curves.values()), axis=0))
    return {"simulated_f1": float(simulated.max()),
            "label-free": _fformation_scores(matrices, real, dict.fromkeys(real, label_free)),
            "best one (UPPER BOUND)": _fformation_scores(matrices, real, dict.fromkeys(real, one)),
            "best per set (UPPER BOUND)": _fformation_scores(
                matrices, real, {n: _best_cell(c) for n, c in curves.items()})}


def run_levers(config: LeversConfig, work: str | os.PathLike[str],
               log: Callable[[str], None] = print) -> dict[str, Any]:
    """Train (or reuse) every model, score every lever; write ``results.json`` and
    ``levers.md`` in ``work`` and return the results (``"markdown"`` the table)."""
    started = time.perf_counter()
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    models = _models(config, work, log)
    chosen_on = threshold_frames(config.threshold_scenes)
    real = ev.load_real_frames(config.data_dir)
    rows = {}
    for name, (fn, trained_on) in models.items():
        rows[name] = {"trained_on": trained_on, **_score_model(fn, real, chosen_on)}
        if trained_on == "shipped":  # beyond pairs with the shipped gate's affinities
            rows[name]["average + F-formation"] = _score_fformation(fn, real, chosen_on)
        log(f"{name}: label-free mean F1 (average linkage) "
            f"{rows[name]['average']['label-free']['scores']['T=1']['mean']['f1']:.3f}")
    results = {"config": dataclasses.asdict(config), "rows": rows, "threshold_frames": len(chosen_on),
               "seconds": round(time.perf_counter() - started, 1)}
    results["markdown"] = render_levers(results)
    write_json_atomic(work / "results.json", results)
    (work / "levers.md").write_text(results["markdown"])
    return results


def _cells(scores: dict[str, Any]) -> str:
    t1 = scores["scores"]["T=1"]
    eps = scores["eps"]
    weights = scores.get("facing_weight")
    eps_text = ", ".join(sorted({f"{v:g}" for v in eps.values()}))
    if weights:
        eps_text += " (facing weight " + ", ".join(sorted({f"{v:g}" for v in weights.values()})) + ")"
    return (" | ".join(f"{t1[n]['f1']:.3f}" for n in (*ev.DATASET_LABELS, "mean"))
            + f" | {scores['scores']['T=2/3']['mean']['f1']:.3f} | {eps_text} |")


def render_levers(results: dict[str, Any]) -> str:
    """The levers as one Markdown table: F1 at T=1 per set, mean, mean at T=2/3, threshold."""
    from mgpi_agent.groups.protocols import GCFF_THIS_METRIC

    gcff = GCFF_THIS_METRIC
    lines = ["| detector (trained on) | clustering | threshold | Synthetic | Coffee Break | Cocktail Party "
             "| mean T=1 | mean T=2/3 | threshold value |", "|---|---|---|---|---|---|---|---|---|"]
    lines.append("| GCFF, published detections | | | " + " | ".join(
        f"{gcff['T=1'][n]:.3f}" for n in (*ev.DATASET_LABELS, "mean")) + f" | {gcff['T=2/3']['mean']:.3f} | |")
    for name, row in results["rows"].items():
        for method in (m for m in ("dbscan", "average", "average + F-formation") if m in row):
            for key in ("label-free", "best one (UPPER BOUND)", "best per set (UPPER BOUND)"):
                lines.append(f"| {name} ({row['trained_on']}) | {method} | {key} | {_cells(row[method][key])}")
    lines.append("")
    lines.append(f"Label-free thresholds: best F1 (T=1) on {results['threshold_frames']} held-out wide "
                 f"procedural scenes. {results['seconds'] / 60:.1f} min.")
    return "\n".join(lines) + "\n"
