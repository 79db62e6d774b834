"""The three training protocols of the KPM-gate group detector, and their table.

Each protocol trains MGpi (``J = 12``, ``H = 15``) by behaviour cloning on expert
demonstrations, copies its KPM gate out (:class:`~mgpi_agent.groups.gate.NumpyKPMGate`)
and scores gate distances + DBSCAN on the three real data sets
(:mod:`mgpi_agent.groups.evaluation`), once per training seed and per scenario
(static, dynamic):

1. ``label-free`` (the headline): demonstrations on **procedural** scenes only; eps
   chosen by best F1 on **simulated** procedural episodes (held-out layouts, the
   simulator's own truth). No real annotation is used anywhere; real layouts are
   never simulated.
2. ``leave-one-out``: for each real data set, demonstrations on the layouts of the two
   **other** real sets (plus procedural scenes when ``loo_procedural``); eps chosen on
   the other two sets' annotated frames; scored on the held-out set.
3. ``paper`` (the paper's protocol, Sec. 6): demonstrations on layouts of **all
   three** real sets; eps by best F1 **on the scored frames** -- an upper bound,
   labelled as such.

Rows added for reference: the pose-only baseline (eps simulated, and best-on-scored
upper bound), the label-free gates with the best-on-scored eps (how much the
label-free eps choice costs), GCFF under this metric (from the reference files when
found) and the paper's Table 3.

Everything is cached under a work folder, so an interrupted :func:`run_protocols`
resumes: demonstrations (``demos/``, resumable :func:`~mgpi_agent.demonstrations.simulate`),
training runs (``runs/<protocol>/<scenario>/<variant>/seed<k>/``: checkpoint, log and
``gate.json``), and the results (``results.json``, ``table.md``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mgpi_agent._cli import cli, seed_list
from mgpi_agent.demonstrations import (
    DemoConfig,
    DemoSet,
    load_demonstrations,
    simulate,
    write_json_atomic,
)
from mgpi_agent.groups import evaluation as ev
from mgpi_agent.groups.gate import NumpyKPMGate
from social_party_env._io import write_text
from social_party_env.core.params import RULE_SETS

__all__ = [
    "PAPER_TABLE3",
    "PROTOCOLS",
    "GCFF_THIS_METRIC",
    "ProtocolConfig",
    "demo_folder",
    "render_table",
    "run_protocols",
    "train_gate",
]

PROTOCOLS: tuple[str, ...] = ("label-free", "leave-one-out", "paper")

DATASETS: tuple[str, ...] = tuple(ev.DATASET_LABELS)

PAPER_TABLE3: dict[str, dict[str, float]] = {
    "KPM gate, static (paper)": {"synthetic": 0.98, "coffee_break": 0.63, "cocktail_party": 0.58, "mean": 0.73},
    "KPM gate, dynamic (paper)": {"synthetic": 0.99, "coffee_break": 0.62, "cocktail_party": 0.59, "mean": 0.73},
    "GCFF (as reported in the paper)": {"synthetic": 0.91, "coffee_break": 0.63, "cocktail_party": 0.64, "mean": 0.72},
    "Pose-only (paper)": {"synthetic": 0.70, "coffee_break": 0.49, "cocktail_party": 0.28, "mean": 0.49},
}
"""F1 under the |G| criterion (T = 1) from the paper's Table 3."""

GCFF_THIS_METRIC: dict[str, dict[str, float]] = {
    "T=1": {"synthetic": 0.909, "coffee_break": 0.625, "cocktail_party": 0.640, "mean": 0.725},
    "T=2/3": {"synthetic": 0.973, "coffee_break": 0.879, "cocktail_party": 0.848, "mean": 0.900},
}
"""GCFF's published detections scored by :mod:`mgpi_agent.groups.metric` (tested)."""


@dataclass(frozen=True)
class ProtocolConfig:
    """What :func:`run_protocols` runs. Defaults are the full (paper-sized) version."""

    protocols: tuple[str, ...] = PROTOCOLS
    """Which protocols (of :data:`PROTOCOLS`)."""
    scenarios: tuple[str, ...] = ("static", "dynamic")
    """Scenarios of the demonstrations (one gate per scenario and seed)."""
    seeds: tuple[int, ...] = field(default=(0, 1, 2, 3, 4), metadata=cli(type=seed_list))
    """Training seeds (paper: 5 runs): N for seeds 0..N-1, or a comma-separated list."""
    other_seeds: tuple[int, ...] | None = field(default=None, metadata=cli(type=seed_list))
    """Seeds of the leave-one-out and paper protocols; ``None``: the same as ``seeds``
    (fewer saves CPU: leave-one-out trains three gates per seed)."""
    epochs: int = 20
    """Training epochs (paper: 20)."""
    samples_per_epoch: int | None = None
    """Samples per epoch (``None``: all, as in the paper)."""
    batch_size: int = 4096
    """Samples per mini-batch (paper: 4096)."""
    learning_rate: float = field(default=1e-3, metadata=cli("--lr"))
    """Adam step size."""
    n_neighbours: int = 12
    """``J`` (paper: 12 for group identification)."""
    history: int = 15
    """``H``, steps."""
    steps: int = 600
    """``T``, steps per demonstration episode (paper: 600)."""
    procedural_layouts: int = 300
    """Procedural layouts of the label-free demonstrations (paper-sized: 300)."""
    real_layouts: int = 100
    """Layouts per real data set for the leave-one-out and paper protocols (paper: 100)."""
    loo_procedural: bool = False
    """Leave-one-out: add the procedural layouts to the two other sets' layouts."""
    demo_seed: int = 0
    """Root seed of the demonstrations."""
    rules: str = field(default="paper", metadata=cli(choices=RULE_SETS))
    """The expert's rule set of the demonstrations and of the eps episodes (``"paper"``, the
    default; ``"attentive"``: v0.1's, whose listeners turn to the speaker)."""
    eps_scenarios: tuple[str, ...] = ("static",)
    """Scenarios of the simulated episodes eps is chosen on (label-free). Static by
    default: the real data sets are snapshots of standing conversations (in dynamic
    frames walkers are counted alone, :func:`~mgpi_agent.groups.evaluation.truth_of_step`)."""
    eps_episodes: int = 12
    """Simulated episodes per scenario for the label-free eps (procedural layouts seed 1)."""
    eps_steps: int = 300
    """Steps per eps episode."""
    eps_stride: int = 25
    """A frame every this many steps of the eps episodes."""
    over_time_episodes: int = 8
    """Dynamic episodes of the F1-over-time evaluation (procedural layouts seed 2)."""
    over_time_steps: int = 600
    """Steps per over-time episode."""
    include_default_gate: bool = True
    """Add a row (and an over-time curve) for the shipped default gate, when installed."""
    data_dir: str | None = None
    """Folder of the public data sets (default ``$SOCIAL_PARTY_DATA``); not recorded."""
    progress: bool = False
    """Per-run progress bars."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "protocols", tuple(self.protocols))
        object.__setattr__(self, "scenarios", tuple(self.scenarios))
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        if self.other_seeds is not None:
            object.__setattr__(self, "other_seeds", tuple(int(s) for s in self.other_seeds))
        object.__setattr__(self, "eps_scenarios", tuple(self.eps_scenarios))
        for p in self.protocols:
            if p not in PROTOCOLS:
                raise ValueError(f"unknown protocol {p!r}: expected one of {PROTOCOLS}")
        if self.rules not in RULE_SETS:
            raise ValueError(f"unknown rules {self.rules!r}: expected one of {RULE_SETS}")
        for s in (*self.scenarios, *self.eps_scenarios):
            if s not in ("static", "dynamic"):
                raise ValueError(f"unknown scenario {s!r}: expected 'static' or 'dynamic'")
        if not self.seeds or not self.scenarios or not self.protocols:
            raise ValueError("protocols, scenarios and seeds must not be empty")
        for name in ("epochs", "batch_size", "steps", "procedural_layouts", "real_layouts",
                     "eps_episodes", "eps_steps", "eps_stride", "over_time_episodes", "over_time_steps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"ProtocolConfig.{name} must be >= 1, got {getattr(self, name)!r}")
        if self.history > self.steps:
            raise ValueError(f"history H={self.history} exceeds steps T={self.steps}")

    @property
    def reference_seeds(self) -> tuple[int, ...]:
        """Seeds of the leave-one-out and paper protocols."""
        return self.seeds if self.other_seeds is None else self.other_seeds

    def training(self) -> dict[str, Any]:
        """The training hyper-parameters (part of every cached run's identity; the rules
        only when they are not the default, so that runs cached before the option keep theirs)."""
        rules = {} if self.rules == "paper" else {"rules": self.rules}
        return {"epochs": self.epochs, "samples_per_epoch": self.samples_per_epoch,
                "batch_size": self.batch_size, "learning_rate": self.learning_rate,
                "n_neighbours": self.n_neighbours, "history": self.history, **rules}

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d.pop("data_dir")
        d.pop("progress")
        return d


# --------------------------------------------------------------------------- demos, gates


def demo_plan(work: Path, source: str, count: int, config: ProtocolConfig) -> tuple[Path, DemoConfig]:
    """The folder and :class:`DemoConfig` of one layout source's demonstrations (the one
    definition, for :func:`demo_folder` and the launcher's grids alike).

    Both scenarios are always simulated (simulation is cheap next to training), so that
    runs of one scenario and of both share the folder.
    """
    rules = "" if config.rules == "paper" else f"_{config.rules}"
    folder = work / "demos" / f"{source}_{count}x{config.steps}_seed{config.demo_seed}{rules}"
    demo = DemoConfig(layouts=((source, count),), scenarios=("static", "dynamic"), steps=config.steps,
                      seed=config.demo_seed, data_dir=config.data_dir, rules=config.rules)
    return folder, demo


def demo_folder(work: Path, source: str, count: int, config: ProtocolConfig) -> Path:
    """Simulate (or resume) the demonstrations of one layout source (:func:`demo_plan`)."""
    folder, demo = demo_plan(work, source, count, config)
    return simulate(demo, folder, progress=config.progress)


def _demo_set(work: Path, sources: Sequence[tuple[str, int]], config: ProtocolConfig) -> DemoSet:
    episodes = []
    for source, count in sources:
        episodes.extend(load_demonstrations(demo_folder(work, source, count, config)).episodes)
    return DemoSet(tuple(episodes), {"sources": [list(s) for s in sources]}, None)


def train_gate(
    work: Path,
    run: str,
    sources: Sequence[tuple[str, int]],
    scenario: str,
    seed: int,
    config: ProtocolConfig,
    metadata: dict[str, Any] | None = None,
) -> NumpyKPMGate:
    """Train MGpi on ``sources`` (or reuse the cached gate) and return its KPM gate.

    The run folder ``work/runs/<run>/<scenario>/seed<seed>`` keeps the training
    checkpoint (an interrupted run resumes) and ``gate.json``. Asking for more epochs
    than a cached gate had resumes its training; any other change is refused.
    """
    import torch

    from mgpi_agent.train import TrainConfig, train

    out = work / "runs" / run / scenario / f"seed{seed}"
    gate_path = out / "gate.json"
    identity = {"sources": [list(s) for s in sources], "scenario": scenario, "seed": seed,
                "steps": config.steps, "demo_seed": config.demo_seed, **config.training()}
    if gate_path.exists():
        gate = NumpyKPMGate.load(gate_path)
        stored = dict(gate.metadata.get("identity") or {})
        if stored == identity:
            return gate
        longer = {**stored, "epochs": config.epochs} == identity and stored.get("epochs", 0) < config.epochs
        if not (longer and (out / "checkpoint.pt").exists()):
            raise ValueError(
                f"{gate_path} was trained with other settings ({stored}); "
                f"requested {identity}: use another --work folder"
            )
        # more epochs than cached: the training below resumes from the checkpoint
    demos = _demo_set(work, sources, config)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        started = time.perf_counter()
        result = train(
            TrainConfig(architecture="mgpi", scenario=scenario, n_neighbours=config.n_neighbours,
                        history=config.history, batch_size=config.batch_size, epochs=config.epochs,
                        learning_rate=config.learning_rate, samples_per_epoch=config.samples_per_epoch,
                        seed=seed, device="cpu", out_dir=str(out), progress=config.progress),
            demos,
        )
        seconds = time.perf_counter() - started
    finally:
        torch.set_num_threads(threads)
    gate = NumpyKPMGate.from_model(
        result.model,
        {**(metadata or {}), "identity": identity, "train_seconds": round(seconds, 1),
         "final_loss": result.history[-1]["loss"] if result.history else None},
    )
    gate.save(gate_path)
    return gate


# --------------------------------------------------------------------------- the protocols


def _summarise(values: Sequence[float]) -> dict[str, float]:
    arr = np.asarray(values, dtype=np.float64)
    return {"mean": float(arr.mean()), "std": float(arr.std()), "n": int(arr.size)}


def _row(per_seed: Sequence[ev.RealScores]) -> dict[str, Any]:
    """Mean and std over seeds of P, R, F1 per data set and tolerance."""
    out: dict[str, Any] = {}
    for tol in ev.TOLERANCES:
        out[tol] = {
            n: {m: _summarise([getattr(r.scores[tol][n], m) for r in per_seed])
                for m in ("precision", "recall", "f1")}
            for n in (*DATASETS, "mean")
        }
    out["eps"] = [r.eps for r in per_seed]
    out["per_seed"] = [r.to_dict() for r in per_seed]
    return out


def _combine_heldout(parts: dict[str, ev.RealScores]) -> ev.RealScores:
    """Leave-one-out: each data set's score from the gate that did not see it."""
    scores: dict[str, dict[str, Any]] = {}
    for tol in ev.TOLERANCES:
        per = {n: parts[n].scores[tol][n] for n in DATASETS}
        values = np.array([[s.precision, s.recall, s.f1] for s in per.values()])
        p, r, f = (float(v) for v in values.mean(axis=0))
        per["mean"] = ev.GroupScores(p, r, f, sum(s.n_frames for s in per.values()))
        scores[tol] = per
    return ev.RealScores(scores, {n: parts[n].eps[n] for n in DATASETS})


def _gcff_rows() -> dict[str, dict[str, float]] | None:
    """GCFF's published detections under this metric, when the reference files are found."""
    from mgpi_agent.groups.gcff_reference import find_reference_dir, load_gcff_reference
    from mgpi_agent.groups.metric import score_datasets

    here = Path(__file__).resolve().parents[3] / "shared" / "reference" / "gcff"
    found = find_reference_dir(here)
    if found is None:
        return None
    reference = load_gcff_reference(found)
    out = {}
    for tol, value in ev.TOLERANCES.items():
        s = score_datasets({k: [f.detected for f in v] for k, v in reference.items()},
                           {k: [f.truth for f in v] for k, v in reference.items()}, value)
        out[tol] = {**{k: v.f1 for k, v in s.per_dataset.items()}, "mean": s.mean.f1}
    return out


@dataclass
class _Run:
    """What the steps of :func:`run_protocols` share: inputs, and the rows they add."""

    config: ProtocolConfig
    work: Path
    log: Callable[[str], None]
    real: dict[str, list[ev.Frame]]
    rows: dict[str, Any] = dataclasses.field(default_factory=dict)
    timing: dict[str, float] = dataclasses.field(default_factory=dict)
    eps_frames: list[ev.Frame] = dataclasses.field(default_factory=list)
    pose_eps: float = 0.0
    shipped: NumpyKPMGate | None = None
    label_free_gates: dict[str, list[NumpyKPMGate]] = dataclasses.field(default_factory=dict)

    def timed(self, key: str, started: float) -> None:
        self.timing[key] = time.perf_counter() - started


def _upper_bound_rows(run: _Run, name: str, fn: ev.DistanceFn, grid: np.ndarray,
                      matrices: dict[str, list[np.ndarray]] | None = None) -> None:
    """The two labelled upper bounds: one eps best on the scored frames, and the paper's
    protocol (the authors' ``test_group.py``), eps best per data set."""
    one = ev.eps_best_on_scored(fn, run.real, grid, matrices=matrices)
    run.rows[f"{name}, eps best on scored frames (UPPER BOUND)"] = _row(
        [ev.score_real(fn, run.real, one, matrices)])
    per_set = ev.eps_best_per_set(fn, run.real, grid, matrices=matrices)
    run.rows[f"{name}, eps best per data set (paper's protocol, UPPER BOUND)"] = _row(
        [ev.score_real(fn, run.real, per_set, matrices)])


def _simulate_eps_frames(run: _Run) -> None:
    """Label-free eps frames: simulated procedural episodes, held-out layouts (seed 1)."""
    t0, c = time.perf_counter(), run.config
    run.eps_frames = ev.simulate_group_frames(c.eps_scenarios, c.eps_episodes, c.eps_steps, c.eps_stride,
                                              layout_seed=1, seed=c.demo_seed, rules=c.rules)
    run.timed("eps_frames_s", t0)
    run.log(f"{len(run.eps_frames)} simulated frames for the label-free eps ({run.timing['eps_frames_s']:.1f} s)")


def _pose_only_rows(run: _Run) -> None:
    run.pose_eps, _ = ev.eps_on_simulated(ev.pose_distances, run.eps_frames, ev.POSE_EPS_GRID)
    run.rows["pose-only, eps on simulated episodes"] = _row(
        [ev.score_real(ev.pose_distances, run.real, run.pose_eps)])
    _upper_bound_rows(run, "pose-only", ev.pose_distances, ev.POSE_EPS_GRID)


def _shipped_rows(run: _Run) -> None:
    """The shipped default gate (label-free, `mgpi groups train-default`), if installed."""
    from mgpi_agent.groups.gate import default_gate

    run.shipped = default_gate() if run.config.include_default_gate else None
    if run.shipped is None:
        return
    fn = ev.gate_distances(run.shipped)
    run.rows["shipped default gate (label-free, 1 seed), its stored eps (chosen on simulated episodes)"] = _row(
        [ev.score_real(fn, run.real, float(run.shipped.metadata.get("eps", 0.5)))])
    _upper_bound_rows(run, "shipped default gate", fn, ev.GATE_EPS_GRID)


def _label_free_rows(run: _Run, scenario: str) -> None:
    t0, c = time.perf_counter(), run.config
    sim_scores, best_scores, gates = [], [], []
    for seed in c.seeds:
        gate = train_gate(run.work, "label-free", [("procedural", c.procedural_layouts)],
                          scenario, seed, c, {"protocol": "label-free"})
        fn = ev.gate_distances(gate)
        matrices = {n: [fn(f.positions, f.orientations) for f in fr] for n, fr in run.real.items()}
        eps, _ = ev.eps_on_simulated(fn, run.eps_frames, ev.GATE_EPS_GRID)
        sim_scores.append(ev.score_real(fn, run.real, eps, matrices))
        best = ev.eps_best_on_scored(fn, run.real, ev.GATE_EPS_GRID, matrices=matrices)
        best_scores.append(ev.score_real(fn, run.real, best, matrices))
        gates.append(gate)
        run.log(f"label-free {scenario} seed {seed}: eps {eps:g}, mean F1 {sim_scores[-1].f1('mean'):.3f}")
    run.label_free_gates[scenario] = gates
    run.rows[f"KPM gate, label-free, {scenario}, eps on simulated episodes"] = _row(sim_scores)
    run.rows[f"KPM gate, label-free, {scenario}, eps best on scored frames (UPPER BOUND)"] = _row(best_scores)
    run.timed(f"label-free/{scenario}_s", t0)


def _leave_one_out_rows(run: _Run, scenario: str) -> None:
    t0, c = time.perf_counter(), run.config
    per_seed = []
    for seed in c.reference_seeds:
        parts = {}
        for held in DATASETS:
            sources = [(n, c.real_layouts) for n in DATASETS if n != held]
            if c.loo_procedural:
                sources.append(("procedural", c.procedural_layouts))
            gate = train_gate(run.work, f"leave-out-{held}", sources, scenario, seed, c,
                              {"protocol": "leave-one-out", "held_out": held})
            fn = ev.gate_distances(gate)
            eps = ev.eps_cross_validated(fn, run.real, ev.GATE_EPS_GRID)[held]
            parts[held] = ev.score_real(fn, {held: run.real[held]}, eps)
            parts[held].eps[held] = eps
        per_seed.append(_combine_heldout(parts))
        run.log(f"leave-one-out {scenario} seed {seed}: mean F1 {per_seed[-1].f1('mean'):.3f}")
    run.rows[f"KPM gate, leave-one-data-set-out, {scenario}, eps on the two other sets"] = _row(per_seed)
    run.timed(f"leave-one-out/{scenario}_s", t0)


def _paper_rows(run: _Run, scenario: str) -> None:
    t0, c = time.perf_counter(), run.config
    one, per_set = [], []
    for seed in c.reference_seeds:
        gate = train_gate(run.work, "paper", [(n, c.real_layouts) for n in DATASETS],
                          scenario, seed, c, {"protocol": "paper"})
        fn = ev.gate_distances(gate)
        matrices = {n: [fn(f.positions, f.orientations) for f in fr] for n, fr in run.real.items()}
        best = ev.eps_best_on_scored(fn, run.real, ev.GATE_EPS_GRID, matrices=matrices)
        one.append(ev.score_real(fn, run.real, best, matrices))
        per_set.append(ev.score_real(fn, run.real, ev.eps_best_per_set(fn, run.real, ev.GATE_EPS_GRID,
                                                                       matrices=matrices), matrices))
        run.log(f"paper {scenario} seed {seed}: eps {best:g}, mean F1 {one[-1].f1('mean'):.3f}")
    name = f"KPM gate, paper's protocol (real layouts), {scenario}"
    run.rows[f"{name}, eps best on scored frames (UPPER BOUND)"] = _row(one)
    run.rows[f"{name}, eps best per data set (paper's protocol, UPPER BOUND)"] = _row(per_set)
    run.timed(f"paper/{scenario}_s", t0)


def _over_time(run: _Run, figure: str | os.PathLike[str] | None) -> dict[str, Any] | None:
    """F1 per step over dynamic episodes (layout seed 2), for the label-free gates."""
    if not run.label_free_gates:
        return None
    t0, c = time.perf_counter(), run.config
    episodes = ev.simulate_group_episodes("dynamic", c.over_time_episodes, c.over_time_steps,
                                          layout_seed=2, seed=c.demo_seed + 1)
    detectors: dict[str, tuple[ev.DistanceFn, float]] = {"pose-only": (ev.pose_distances, run.pose_eps)}
    if run.shipped is not None:
        detectors["shipped default gate"] = (ev.gate_distances(run.shipped),
                                             float(run.shipped.metadata.get("eps", 0.5)))
    for scenario, gates in run.label_free_gates.items():
        fn = ev.gate_distances(gates[0])
        detectors[f"KPM gate ({scenario}, seed {c.seeds[0]})"] = (
            fn, ev.eps_on_simulated(fn, run.eps_frames, ev.GATE_EPS_GRID)[0])
    over = ev.f1_over_time(episodes, detectors)
    figure_path = ev.plot_over_time(over, figure if figure is not None else run.work / "over_time.png")
    run.timed("over_time_s", t0)
    return {**over.to_dict(), "figure": str(figure_path)}


def _write_results(run: _Run, over_time: dict[str, Any] | None) -> dict[str, Any]:
    results = {"config": run.config.to_dict(), "rows": run.rows, "gcff": _gcff_rows(), "over_time": over_time,
               "timing": run.timing, "n_frames": {n: len(f) for n, f in run.real.items()},
               "n_eps_frames": len(run.eps_frames)}
    results["markdown"] = render_table(results)
    write_json_atomic(run.work / "results.json", results)
    write_text(run.work / "table.md", results["markdown"])
    return results


_PROTOCOL_STEPS: dict[str, Callable[[_Run, str], None]] = {
    "label-free": _label_free_rows, "leave-one-out": _leave_one_out_rows, "paper": _paper_rows,
}


def run_protocols(
    config: ProtocolConfig,
    work: str | os.PathLike[str],
    figure: str | os.PathLike[str] | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run (or resume) every protocol x scenario x seed; write ``results.json`` and ``table.md``.

    Args:
        config: the protocols and their sizes.
        work: the cache folder.
        figure: where to save the F1-over-time PNG (default ``work/over_time.png``).
        log: progress messages.

    Returns:
        The results, with ``"markdown"`` the table.
    """
    started = time.perf_counter()
    run = _Run(config, Path(work), log, ev.load_real_frames(config.data_dir))
    run.work.mkdir(parents=True, exist_ok=True)
    _simulate_eps_frames(run)
    _pose_only_rows(run)
    _shipped_rows(run)
    for scenario in config.scenarios:
        for protocol in (p for p in PROTOCOLS if p in config.protocols):
            _PROTOCOL_STEPS[protocol](run, scenario)
    over_time = _over_time(run, figure)
    run.timed("total_s", started)
    return _write_results(run, over_time)


# --------------------------------------------------------------------------- the table


def _cell(stat: dict[str, float]) -> str:
    if stat["n"] > 1:
        return f"{stat['mean']:.3f} ± {stat['std']:.3f}"
    return f"{stat['mean']:.3f}"


def _eps_text(row: dict[str, Any]) -> str:
    values = sorted({round(v, 3) for e in row["eps"] for v in e.values()})
    return ", ".join(f"{v:g}" for v in values)


_ROW_ORDER: tuple[str, ...] = (
    "pose-only, eps on", "pose-only, eps best on", "pose-only, eps best per", "shipped default gate (",
    "shipped default gate, eps best on", "shipped default gate, eps best per",
    "KPM gate, label-free, static, eps on", "KPM gate, label-free, static, eps best",
    "KPM gate, leave-one-data-set-out, static", "KPM gate, paper's protocol (real layouts), static, eps best on",
    "KPM gate, paper's protocol (real layouts), static, eps best per",
    "KPM gate, label-free, dynamic, eps on", "KPM gate, label-free, dynamic, eps best",
    "KPM gate, leave-one-data-set-out, dynamic", "KPM gate, paper's protocol (real layouts), dynamic, eps best on",
    "KPM gate, paper's protocol (real layouts), dynamic, eps best per",
)


def _row_rank(name: str) -> int:
    """Fixed order of the table's rows (``results.json`` stores them sorted by name)."""
    return next((k for k, prefix in enumerate(_ROW_ORDER) if name.startswith(prefix)), len(_ROW_ORDER))


def render_table(results: dict[str, Any]) -> str:
    """The results as Markdown: F1 at T=1 (with the paper's Table 3) and at T=2/3."""
    cfg = results["config"]
    head = ("| method | " + " | ".join(ev.DATASET_LABELS.values()) + " | mean of three | eps |\n"
            "|---|---|---|---|---|---|\n")
    lines = []
    for tol in ev.TOLERANCES:
        n_other = len(cfg["other_seeds"] or cfg["seeds"])
        seeds_text = f"{len(cfg['seeds'])} training seeds"
        if set(cfg["protocols"]) - {"label-free"}:
            seeds_text = (f"training seeds: {len(cfg['seeds'])} for the label-free gates, {n_other} "
                          "for the leave-one-out and paper protocols")
        lines.append(f"**F1 at {tol}** (mean ± std over {seeds_text})\n\n" + head)
        if tol == "T=1":
            for name, values in PAPER_TABLE3.items():
                lines.append(f"| {name} | " + " | ".join(f"{values[n]:.2f}" for n in (*DATASETS, "mean"))
                             + " | |\n")
        gcff = results.get("gcff") or {tol: GCFF_THIS_METRIC[tol]}
        lines.append("| GCFF, published detections, this metric | "
                     + " | ".join(f"{gcff[tol][n]:.3f}" for n in (*DATASETS, "mean")) + " | |\n")
        for name, row in sorted(results["rows"].items(), key=lambda item: _row_rank(item[0])):
            lines.append(f"| {name} | " + " | ".join(_cell(row[tol][n]["f1"]) for n in (*DATASETS, "mean"))
                         + f" | {_eps_text(row)} |\n")
        lines.append("\n")
    timing = results.get("timing", {})
    lines.append(f"Demonstrations: {cfg['procedural_layouts']} procedural layouts (label-free), "
                 f"{cfg['real_layouts']} layouts per real set (other protocols), T={cfg['steps']}; "
                 f"training: {cfg['epochs']} epochs of "
                 f"{cfg['samples_per_epoch'] or 'all'} samples, batch {cfg['batch_size']}, "
                 f"lr {cfg['learning_rate']:g}, J={cfg['n_neighbours']}, H={cfg['history']}; "
                 f"label-free eps on {results.get('n_eps_frames')} simulated frames. "
                 f"Total {timing.get('total_s', 0.0) / 60:.1f} min.\n")
    over = results.get("over_time")
    if over:
        parts = ", ".join(f"{n}: {s['mean']:.3f}" for n, s in sorted(over["summary"].items()))
        lines.append(f"\nF1 (T=1) over {over['n_episodes']} dynamic simulated episodes, mean over "
                     f"steps: {parts}.\n")
    return "".join(lines)


def load_results(work: str | os.PathLike[str]) -> dict[str, Any]:
    """``work/results.json`` of an earlier :func:`run_protocols`."""
    return json.loads((Path(work) / "results.json").read_text())
