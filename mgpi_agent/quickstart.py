"""The main job, ``mgpi run --out DIR``: the whole pipeline on the built-in procedural scenes.

Steps (each prints its progress; finished steps are reused when ``mgpi run`` is run
again with the same ``DIR`` and options, so an interrupted run resumes):

1. ``demos``: expert demonstrations on procedural layouts (``DIR/demos``, one scenario,
   ``--scenario static`` by default);
2. ``train``: MGpi on fold 0 of the two-fold split by layout (``DIR/runs/mgpi``),
   tested on fold 1 (the held-out layouts), at ``--baseline-epochs`` and at ``--epochs``;
3. ``baselines``: SSO and EQPOOL for ``--baseline-epochs`` epochs on the same fold,
   tested on the same held-out fold (plus the confusion matrix of MGpi);
4. ``dagger``: DAgger rounds from the MGpi run (:mod:`mgpi_agent.dagger`, ``DIR/dagger``):
   roll out the policy mixed with the expert on the training layouts, label every state
   with the expert, aggregate, retrain warm-started;
5. ``rollout``: the expert, behaviour cloning (the MGpi run) and DAgger in closed loop on
   every held-out layout (``--rollout-episodes``, one layout after another), the same env
   seeds for all, every statistic as mean +/- std over
   ``--rollout-seeds`` (:func:`mgpi_agent.rollout.closed_loop`; ``DIR/rollout.gif``
   side by side);
6. ``kpm_map``: the learned gate of the final policy (DAgger's last round; the MGpi run
   with ``--dagger-rounds 0``) around an agent (``DIR/kpm_map.png``);
7. ``groups``: group identification on simulated frames of the held-out layouts, with the
   final policy's gate (DBSCAN eps chosen on simulated frames of the training layouts, no real
   labels) and the pose-only baseline (eps chosen the same way); with
   ``$SOCIAL_PARTY_DATA`` (or ``--data-dir``) also on the real data sets;
8. ``report``: ``DIR/report.md`` and ``DIR/report.json`` (``closed_loop.expert``,
   ``closed_loop.bc``, ``closed_loop.dagger``).

Wall time on this project's 2-core CPU, otherwise idle: ``mgpi run --out outputs/quickstart``
took 279 s end to end (MGpi 24 s, baselines 16 s, DAgger 205 s, closed loop 27 s, groups
3 s; docs/closed_loop.md, "Time"). Rerunning it reuses the finished steps; ``mgpi run
--tiny`` takes about 10 s.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from mgpi_agent import _cli
from mgpi_agent.config import SMALL, TrainConfig
from mgpi_agent.config import TINY as TINY_TRAINING
from mgpi_agent.dagger import DaggerConfig, dagger
from mgpi_agent.data import two_fold_split
from mgpi_agent.demonstrations import (
    DemoConfig,
    DemoSet,
    folder_lock,
    load_demonstrations,
    simulate,
)
from mgpi_agent.errors import OtherRunError, describe_differences
from mgpi_agent.kpm_map import gate_to_map, save_kpm_map
from mgpi_agent.metrics import save_confusion_png
from mgpi_agent.policy import MGpiPolicy
from mgpi_agent.quickstart_report import render_report
from mgpi_agent.rollout import EXPERT, closed_loop, closed_loop_lines, rollout
from mgpi_agent.run import load_run
from mgpi_agent.train import CHECKPOINT_NAME, epochs_done, train
from social_party_env._io import folder_relative, write_json, write_text

__all__ = ["PRESETS", "QuickstartConfig", "TINY", "add_run", "run_quickstart"]

STEPS = ("demos", "train", "baselines", "dagger", "rollout", "kpm_map", "groups", "report")


#: The main job's training: the ``small`` preset with J = 6 neighbour slots, 32 GRU units, an
#: Adam step of 0.01 and the weights averaged over the steps (decay 0.99). Six slots hold a
#: guest's whole group for 98 % of the guests of the procedural layouts (four: 86 %; a guest
#: who cannot see a talking group mate cannot yield to it), and 32 units instead of 64 make
#: each training sample about half as dear, which buys DAgger rounds of 75 000 samples within
#: the five minutes. The larger step with the average: BC's one talker 0.694 against 0.584
#: and DAgger's 0.792 against 0.779, over all eight held-out layouts and training seeds 0-3
#: (docs/closed_loop.md, "The main job's J, width and rounds").
MAIN_JOB_TRAINING = dataclasses.replace(SMALL, n_neighbours=6, hidden_size=32, learning_rate=0.01,
                                        weight_average=0.99)


#: Steps of each episode recorded for the gate's pretraining (``--gate-pretraining-layouts``):
#: many layouts of a few turns each, since what the gate learns is who stands with whom.
GATE_SCENE_STEPS = 60


@dataclass(frozen=True)
class QuickstartConfig:
    """Sizes of the main job (defaults: a few minutes on a 2-core CPU)."""

    train: TrainConfig = MAIN_JOB_TRAINING
    """Training options of MGpi and the baselines (their model, folder and CPU device are the job's)."""

    n_layouts: int = field(default=16, metadata=_cli.cli("--layouts"))
    """Procedural layouts simulated (half train, half held out; at least 2)."""

    steps: int = 300
    """Steps per demonstration episode."""

    gate_pretraining_layouts: int = 0
    """Procedural layouts recorded (one episode of 60 steps each, ``GATE_SCENE_STEPS``, into
    ``DIR/gate_demos``) for the KPM gate to learn the simulator's groups from before behaviour
    cloning (``TrainConfig.gate_pretraining``; the job's own layouts are left out); 0: none,
    the paper's gate."""

    dagger_visits_gate_layouts: bool = False
    """DAgger's rounds visit the layouts recorded for the gate (``--gate-pretraining-layouts``),
    a new set each round, instead of the training fold's (``DaggerConfig.visit_layouts``)."""

    baseline_epochs: int = 2
    """Epochs of each baseline (MGpi is also tested after this many)."""

    baselines: tuple[str, ...] = ("sso", "eqpool")
    """Baseline architectures."""

    dagger_rounds: int = 12
    """DAgger rounds after behaviour cloning (0: no DAgger stage beyond the BC policy); twelve
    at J = 6 fit the five minutes of the main job, and rounds are what the closed loop needs
    (docs/closed_loop.md)."""

    dagger_beta_decay: float = 0.5
    """DAgger's round k mixes in the expert with probability dagger_beta_decay**k per guest and step."""

    dagger_epochs: int = 1
    """Epochs of each DAgger round's retraining."""

    dagger_samples: int | None = 75_000
    """Samples of each DAgger epoch (unset: the whole aggregate); the aggregate holds about
    38 000 in round 1 and passes 75 000 from round 4 on."""

    dagger_steps: int = 150
    """Steps of each recorded DAgger episode (one per training layout and round)."""

    dagger_soft_labels: bool = True
    """DAgger rounds train on the expert's whole distribution (soft labels)."""

    rollout_episodes: int | None = None
    """Closed-loop episodes per seed of the expert, BC and DAgger, on the held-out layouts in
    turn (unset: one per held-out layout, so that every one is rolled out once)."""

    rollout_seeds: int = 2
    """Root seeds of the closed-loop table (mean +/- std over them)."""

    rollout_steps: int = 150
    """Steps per rollout episode (150: about fourteen turns)."""

    video_steps: int = 120
    """Steps of the side-by-side rollout GIF."""

    group_frame_every: int = 10
    """Every this many steps of a simulated episode is one group-identification frame."""

    def __post_init__(self) -> None:
        """Every option checked here, before the job spends minutes on the steps before it."""
        from mgpi_agent.models import ARCHITECTURES

        if self.n_layouts < 2:
            raise ValueError("--layouts must be >= 2 (half are held out)")
        if self.gate_pretraining_layouts < 0:
            raise ValueError(f"--gate-pretraining-layouts must be >= 0, got {self.gate_pretraining_layouts}")
        if self.dagger_visits_gate_layouts and not self.gate_pretraining_layouts:
            raise ValueError("--dagger-visits-gate-layouts needs the layouts the job records for the gate: "
                             "give --gate-pretraining-layouts N too")
        if self.gate_pretraining_layouts and self.train.gate_pretraining is not None:
            raise ValueError("give either --gate-pretraining-layouts (the job records the gate's scenes) or "
                             "--gate-pretraining DEMOS (your own), not both")
        for name in ("rollout_episodes", "rollout_seeds", "rollout_steps", "dagger_steps", "dagger_samples",
                     "baseline_epochs", "dagger_epochs", "video_steps", "group_frame_every"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if self.dagger_rounds < 0:
            raise ValueError(f"--dagger-rounds must be >= 0, got {self.dagger_rounds}")
        if not 0.0 <= self.dagger_beta_decay <= 1.0:
            raise ValueError(f"--dagger-beta-decay must be in [0, 1], got {self.dagger_beta_decay}")
        unknown = [b for b in self.baselines if b not in ARCHITECTURES or b == "mgpi"]
        if unknown:
            raise ValueError(f"--baselines {','.join(unknown)}: not a baseline; choose among "
                             f"{', '.join(a for a in ARCHITECTURES if a != 'mgpi')}")
        for name in ("steps", "dagger_steps"):  # a window of H steps must fit in an episode
            if getattr(self, name) <= self.train.history:
                raise ValueError(f"--{name.replace('_', '-')} {getattr(self, name)} must exceed the history "
                                 f"H = {self.train.history} (--history)")

    def to_dict(self) -> dict[str, Any]:
        values = dataclasses.asdict(self)
        values["baselines"] = list(self.baselines)
        return values


#: ``--preset tiny`` (``--tiny``): seconds, for tests.
TINY = QuickstartConfig(
    train=TINY_TRAINING, n_layouts=4, steps=40, baseline_epochs=1, dagger_rounds=1, dagger_samples=1000,
    dagger_steps=30, rollout_seeds=1, rollout_steps=30, video_steps=8, group_frame_every=5,
)
PRESETS = {"small": QuickstartConfig(), "tiny": TINY}
#: Training options the job sets itself.
JOB_SET = ("train.architecture", "train.out_dir", "train.checkpoint_every", "train.device", "train.progress",
           "train.split_seed")


_DAGGER_OPTIONS = ("dagger_rounds", "dagger_beta_decay", "dagger_epochs", "dagger_samples", "dagger_steps",
                   "dagger_soft_labels", "dagger_visits_gate_layouts")
_ROLLOUT_OPTIONS = ("rollout_episodes", "rollout_seeds", "rollout_steps", "video_steps")


def step_options(name: str, config: QuickstartConfig) -> dict[str, Any]:
    """The options step ``name`` depends on: those it reads and those of the steps whose
    results it uses. A step reruns when one of them changes, and only then: ``mgpi run
    --rollout-steps 300`` on a finished folder rolls out again, ``--dagger-rounds 16``
    continues DAgger (and reruns what follows it), and ``--epochs 8`` continues MGpi's
    training without touching its first part (which reads ``min(--baseline-epochs,
    --epochs)`` epochs only)."""
    values = config.to_dict()
    train = values["train"]
    demos = {"n_layouts": values["n_layouts"], "steps": values["steps"], "scenario": train["scenario"],
             "seed": train["seed"], "gate_pretraining_layouts": values["gate_pretraining_layouts"]}
    early_epochs = min(values["baseline_epochs"], train["epochs"])
    policy = {**demos, "train": train}  # what MGpi's BC policy depends on
    mgpi = {**policy, "early_epochs": early_epochs}  # the step's result also carries part 1's metrics
    dagger = {**policy, **{k: values[k] for k in _DAGGER_OPTIONS}}
    options = {
        "demos": demos,
        "train_early": {**demos, "train": {**train, "epochs": early_epochs}},
        "train": mgpi,
        "baselines": {**mgpi, "baseline_epochs": values["baseline_epochs"], "baselines": values["baselines"]},
        "dagger": dagger,
        "rollout": {**dagger, **{k: values[k] for k in _ROLLOUT_OPTIONS}},
        "kpm_map": dagger,
        "groups": {**dagger, "group_frame_every": values["group_frame_every"]},
    }
    return options[name]


class _Steps:
    """Finished steps as JSON files under ``DIR/steps``, keyed by the options that made them
    (:func:`step_options`) and checked for the files they made."""

    def __init__(self, out: Path, config: QuickstartConfig) -> None:
        self.out = out
        self.folder = out / "steps"
        self.folder.mkdir(parents=True, exist_ok=True)
        self.config = config
        self.timings: dict[str, float] = {}

    def _options(self, name: str) -> dict[str, Any]:
        return step_options(name, self.config)

    def run(
        self, index: int, name: str, work: Callable[[], dict[str, Any]], extra_key: Any = None,
        files: tuple[str, ...] = (),
    ) -> dict[str, Any]:
        """Step ``name``: its saved result when its options are the same and the files it made
        are there (``files``, relative to the job folder, and every file its result names),
        else ``work()``, saved."""
        path = self.folder / f"{name}.json"
        key = {"config": self._options(name), "extra": extra_key}
        label = f"[{index}/{len(STEPS)}] {_STEP_LABELS.get(name, name)}"
        saved: dict[str, Any] = {}
        if path.is_file():
            try:
                saved = json.loads(path.read_text())
            except json.JSONDecodeError:
                saved = {}
            if saved.get("key") == key:
                result = _located(saved["result"], self.out)
                missing = _missing_files(result, [self.out / f for f in files])
                if not missing:
                    print(f"{label}: done before, reused ({path})", flush=True)
                    self.timings[name] = float(saved.get("seconds", 0.0))
                    return result
                print(f"{label}: done before, but {missing} is missing or empty: running it again", flush=True)
        print(f"{label} ...", flush=True)
        started = time.perf_counter()
        try:
            result = work()
        except OtherRunError as error:  # a refusal of what the step left in the folder, nothing else
            if not isinstance(saved.get("key"), dict):
                raise
            # the step ran before with other options (or under another version of the job),
            # and what it left in the folder refuses them: say which options moved
            changed = _changed_options(saved["key"], key) or "none of the options, the step's inputs"
            remedy = _REMEDIES.get(name, "remove the folder to start over").format(out=self.folder.parent)
            raise OtherRunError(
                f"{self.folder.parent} holds the step {name!r} made with other options ({changed}), and "
                f"its outputs refuse these: use another --out, the same options, or {remedy} ({error})") from error
        seconds = time.perf_counter() - started
        self.timings[name] = seconds
        write_json(path, {"key": key, "seconds": seconds, "result": _portable(result, self.out)})
        print(f"{label}: {seconds:.1f} s", flush=True)
        return result


#: What to remove so that a step whose folder holds another run can run with the new options
#: (DAgger's rounds start from the BC policy: new training options make them another run).
_MGPI_REMEDY = "remove {out}/runs/mgpi (and {out}/dagger, whose rounds start from it) to train MGpi again"
_REMEDIES = {
    "dagger": "remove {out}/dagger to run DAgger again with these options",
    "train_early": _MGPI_REMEDY,
    "train": _MGPI_REMEDY,
    "baselines": "remove the baseline's run folder named below to train it again",
}

#: Step names shown otherwise than their cache names (step 2 trains MGpi in two parts).
_STEP_LABELS = {"train_early": "train, part 1 (MGpi after --baseline-epochs, as the baselines)",
                "train": "train, part 2 (MGpi at its --epochs)"}

#: How a step's saved result names a file of the job folder: relative to it, so that a copied
#: or moved job folder reuses its own files (not the ones where it was made).
_JOB = "$JOB/"


def _portable(value: Any, out: Path) -> Any:
    """``value`` with every path inside the job folder ``out`` written as ``$JOB/...``."""
    if isinstance(value, dict):
        return {k: _portable(v, out) for k, v in value.items()}
    if isinstance(value, list):
        return [_portable(v, out) for v in value]
    if isinstance(value, str) and os.sep in value and Path(value).exists():  # a file the step made, not text
        relative = folder_relative(value, out)
        return value if relative is None else _JOB + relative
    return value


def _located(value: Any, out: Path) -> Any:
    """The inverse of :func:`_portable`, for the job folder where it is now."""
    if isinstance(value, dict):
        return {k: _located(v, out) for k, v in value.items()}
    if isinstance(value, list):
        return [_located(v, out) for v in value]
    if isinstance(value, str) and value.startswith(_JOB):
        return str(out / value[len(_JOB):])
    return value


def _missing_files(result: Any, files: list[Path]) -> Path | None:
    """The first of ``files`` and of the job folder's files ``result`` names (after
    :func:`_located`) that is missing or empty, else ``None``."""
    named: list[Path] = []

    def collect(value: Any) -> None:
        if isinstance(value, dict):
            for item in value.values():
                collect(item)
        elif isinstance(value, list):
            for item in value:
                collect(item)
        elif isinstance(value, str) and Path(value).suffix in _STEP_FILE_SUFFIXES:
            named.append(Path(value))

    collect(result)
    for file in [*files, *named]:
        if not (file.is_file() and file.stat().st_size > 0):
            return file
    return None


#: Which strings of a step's result are files it made (checkpoints; the figures are given by name).
_STEP_FILE_SUFFIXES = (".pt",)


def _changed_options(before: dict[str, Any], now: dict[str, Any]) -> str:
    """``"a.b: x there, y now; c: new since"``: the options in which two step keys differ."""
    return describe_differences(before.get("config", {}), now.get("config", {}), shown=3)


def _scalar_metrics(metrics: dict[str, Any]) -> dict[str, Any]:
    keys = ("map", "cross_entropy", "accuracy", "expert_cross_entropy", "gap_to_expert", "n_samples")
    return {k: metrics[k] for k in keys if k in metrics}


def _scores_payload(scores: Any, name: str) -> dict[str, float]:
    """One frame set's P/R/F1 at both tolerances, flat (the report's keys)."""
    out: dict[str, float] = {}
    for key, tname in (("t1", "T=1"), ("t23", "T=2/3")):
        s = scores.scores[tname][name]
        out.update({f"precision_{key}": s.precision, f"recall_{key}": s.recall, f"f1_{key}": s.f1})
    out["n_frames"] = scores.scores["T=1"][name].n_frames
    return out


def _real_scores(detectors: dict[str, tuple[Any, float]], data_dir: str) -> dict[str, Any]:
    """Each ``key -> (distances, eps)`` on the public sets, by the groups package's scoring."""
    from mgpi_agent.groups import evaluation as ev

    real = ev.load_real_frames(data_dir)
    out: dict[str, Any] = {}
    for key, (distance_fn, eps) in detectors.items():
        scores = ev.score_real(distance_fn, real, eps)
        out[key] = {tname: {n: {"precision": s.precision, "recall": s.recall, "f1": s.f1,
                                "n_frames": s.n_frames} for n, s in scores.scores[tol].items()}
                    for tname, tol in (("t1", "T=1"), ("t23", "T=2/3"))}
    return out


def _group_identification(checkpoint: str | Path, train_fold: Any, test_fold: Any, every: int,
                          out: Path, data_dir: str | None) -> dict[str, Any]:
    """The main job's group step: eps chosen and detectors scored on simulated frames, by
    the same functions as ``mgpi groups`` (:mod:`mgpi_agent.groups.evaluation`)."""
    from mgpi_agent.groups import evaluation as ev
    from mgpi_agent.groups.detector import cluster, labels_to_groups
    from mgpi_agent.groups.gate import NumpyKPMGate
    gate = NumpyKPMGate.from_model(load_run(checkpoint).model, {"checkpoint": str(checkpoint)})
    train_frames = ev.recorded_frames(train_fold.episodes, every)
    test_frames = ev.recorded_frames(test_fold.episodes, every)
    detectors = {"kpm_gate": (ev.gate_distances(gate), ev.GATE_EPS_GRID),
                 "pose_only": (ev.pose_distances, ev.POSE_EPS_GRID)}
    result: dict[str, Any] = {"gate_json": "kpm_gate.json", "frames_for_eps": len(train_frames)}
    chosen: dict[str, tuple[Any, float]] = {}
    for key, (distance_fn, grid) in detectors.items():
        eps, f1 = ev.eps_on_simulated(distance_fn, train_frames, grid)
        chosen[key] = (distance_fn, eps)
        scores = ev.score_real(distance_fn, {"held_out": test_frames}, eps)
        result[key] = {"eps": eps, "train_f1_t1": float(f1.max()), **_scores_payload(scores, "held_out")}
    gate.with_metadata(eps=chosen["kpm_gate"][1], protocol="eps chosen on simulated training-fold frames").save(
        out / "kpm_gate.json")
    first = test_frames[0]
    result["scene"] = {"true": [g for g in first.truth if len(g) > 1]}
    for key, (distance_fn, eps) in chosen.items():
        labels = cluster(distance_fn(first.positions, first.orientations), eps)
        result["scene"][key] = labels_to_groups(labels, min_size=2)
    result["real"] = _real_scores(chosen, data_dir) if data_dir is not None else None
    return result


def _identify_groups(checkpoint: str, train_fold: Any, test_fold: Any, config: QuickstartConfig, out: Path,
                     data_dir: str | None) -> dict[str, Any]:
    """Step 6: group identification on simulated frames (and the real data sets with ``data_dir``)."""
    return _group_identification(checkpoint, train_fold, test_fold, config.group_frame_every, out, data_dir)


@dataclass
class _Job:
    """The main job's folder, options and data; one method per step."""

    out: Path
    config: QuickstartConfig
    data_dir: str | None
    progress: bool

    @property
    def demos_dir(self) -> Path:
        return self.out / "demos"

    @property
    def gate_demos_dir(self) -> Path:
        return self.out / "gate_demos"

    def train_config(self, architecture: str, epochs: int, folder: str | None = None) -> TrainConfig:
        options = self.config.train
        if self.config.gate_pretraining_layouts:
            options = dataclasses.replace(options, gate_pretraining=str(self.gate_demos_dir))
        return dataclasses.replace(
            options.for_architecture(architecture), epochs=epochs, split_seed=self.config.train.seed,
            device="cpu", out_dir=str(self.out / "runs" / (folder or architecture)), progress=self.progress,
        )

    def demos(self) -> dict[str, Any]:
        """Step 1: the demonstrations."""
        train_options = self.config.train
        demo_config = DemoConfig(layouts=(("procedural", self.config.n_layouts),), scenarios=(train_options.scenario,),
                                 steps=self.config.steps, seed=train_options.seed)
        simulate(demo_config, self.demos_dir, progress=self.progress)
        demo_set = load_demonstrations(self.demos_dir)
        result = {"folder": str(self.demos_dir), "episodes": len(demo_set), "samples": demo_set.n_samples,
                  "config": demo_config.to_manifest()}
        if self.config.gate_pretraining_layouts:  # other env seeds than the demonstrations'
            gate_config = DemoConfig(layouts=(("procedural", self.config.gate_pretraining_layouts),),
                                     scenarios=(train_options.scenario,), steps=GATE_SCENE_STEPS,
                                     seed=train_options.seed + 1)
            simulate(gate_config, self.gate_demos_dir, progress=self.progress)
            result["gate_pretraining"] = {"folder": str(self.gate_demos_dir), "config": gate_config.to_manifest()}
        return result

    def folds(self) -> tuple[DemoSet, DemoSet, DemoSet]:
        """(every episode, training fold 0, held-out fold 1)."""
        demo_set = load_demonstrations(self.demos_dir, scenario=self.config.train.scenario)
        train_fold, test_fold = two_fold_split(demo_set, self.config.train.seed)
        return demo_set, train_fold, test_fold

    def train_early(self, demo_set: DemoSet) -> dict[str, Any]:
        """Step 2a: MGpi after ``baseline_epochs``: the same run folder, continued by step 2b,
        unless the step size decays over the epochs (then a run of its own, as the baselines')."""
        epochs = min(self.config.baseline_epochs, self.config.train.epochs)
        config = self.train_config("mgpi", epochs)
        if self.config.train.lr_schedule != "constant":
            return self._train_early_apart(config, demo_set)  # its epochs define it: a run of its own
        # another run there is refused before anything is trained (the step's record stays)
        if epochs_done(config, demo_set, 0) > epochs:  # part 1 rerun after --baseline-epochs changed
            return self._train_early_apart(config, demo_set)
        return _scalar_metrics(train(config, demo_set, fold=0).test_metrics)

    def _train_early_apart(self, config: TrainConfig, demo_set: DemoSet) -> dict[str, Any]:
        """MGpi's part 1 as a run of its own, ``runs/mgpi-epochs-K``: with a constant step size,
        training is deterministic, so its weights are the shared run's at epoch K."""
        folder = str(self.out / "runs" / f"mgpi-epochs-{config.epochs}")
        return _scalar_metrics(train(dataclasses.replace(config, out_dir=folder), demo_set, fold=0).test_metrics)

    def train_mgpi(self, demo_set: DemoSet, train_fold: DemoSet, test_fold: DemoSet,
                   early: dict[str, Any]) -> dict[str, Any]:
        """Step 2b: MGpi to ``epochs``, tested on the held-out fold."""
        final = train(self.train_config("mgpi", self.config.train.epochs), demo_set, fold=0)
        return {
            "checkpoint": final.checkpoint,
            "epochs": self.config.train.epochs,
            "epoch_log": final.epoch_log,
            "test_at_baseline_epochs": early,
            "test": _scalar_metrics(final.test_metrics),
            "confusion": final.test_metrics["confusion"],
            "train_layouts": sorted({e.layout_index for e in train_fold.episodes}),
            "test_layouts": sorted({e.layout_index for e in test_fold.episodes}),
        }

    def baselines(self, demo_set: DemoSet, confusion: list) -> dict[str, Any]:
        """Step 3: the baselines on the same fold, and MGpi's confusion matrix."""
        result: dict[str, Any] = {}
        for architecture in self.config.baselines:
            run = train(self.train_config(architecture, self.config.baseline_epochs), demo_set, fold=0)
            result[architecture] = _scalar_metrics(run.test_metrics)
        save_confusion_png(confusion, self.out / "confusion.png",
                           f"MGpi on held-out layouts ({self.config.train.scenario})")
        result["confusion_png"] = "confusion.png"
        return result

    def dagger(self, checkpoint: str) -> dict[str, Any]:
        """Step 4: DAgger rounds, starting from the MGpi run (round 0)."""
        c = self.config
        round_training = dataclasses.replace(self.train_config("mgpi", c.train.epochs), soft_labels=c.dagger_soft_labels,
                                             samples_per_epoch=c.dagger_samples)
        config = DaggerConfig(train=round_training, rounds=c.dagger_rounds, beta_decay=c.dagger_beta_decay,
                              round_epochs=c.dagger_epochs, steps=c.dagger_steps, fold=0,
                              visit_layouts=str(self.gate_demos_dir) if c.dagger_visits_gate_layouts else None)
        rounds = dagger(config, self.demos_dir, self.out / "dagger", initial_checkpoint=checkpoint)
        return {"folder": "dagger", "rounds": rounds, "checkpoint": rounds[-1]["checkpoint"]}

    def rollouts(self, bc: str, dagger_checkpoint: str, held_out: list[int]) -> dict[str, Any]:
        """Step 5: the expert, BC and DAgger in closed loop on held-out layouts, over seeds."""
        config = self.config
        episodes = config.rollout_episodes or len(held_out)
        layouts = [held_out[i % len(held_out)] for i in range(episodes)]
        env_kwargs = {"scenario": config.train.scenario, "layouts": "procedural", "max_cycles": config.rollout_steps,
                      "n_neighbours": config.train.n_neighbours, "history": config.train.history}
        seeds = [config.train.seed + k for k in range(config.rollout_seeds)]
        result = closed_loop({"bc": bc, "dagger": dagger_checkpoint}, env_kwargs, episodes=episodes,
                             seeds=seeds, layouts=layouts, progress=self.progress)
        print("\n".join(closed_loop_lines(result)), flush=True)
        self._video(bc, dagger_checkpoint, env_kwargs, layouts[0])
        return {**result["policies"], "seeds": result["seeds"], "episodes": result["episodes"],
                "steps": config.rollout_steps, "layouts": result["layouts"], "video": "rollout.gif"}

    def _video(self, bc: str, dagger_checkpoint: str, env_kwargs: dict[str, Any], layout: int) -> None:
        """``DIR/rollout.gif``: expert | BC | DAgger, the same layout and env seed."""
        from social_party_env.rendering import save_video, side_by_side

        kwargs = {**env_kwargs, "max_cycles": self.config.video_steps}
        common = {"episodes": 1, "seed": self.config.train.seed, "layouts": [layout], "video_episode": 0,
                  "video_steps": self.config.video_steps}
        frames = [rollout(p if p == EXPERT else MGpiPolicy.from_checkpoint(p), kwargs, **common)["frames"]
                  for p in (EXPERT, bc, dagger_checkpoint)]
        learned = side_by_side(frames[1], frames[2], labels=("BC (MGpi)", "DAgger"))
        save_video(side_by_side(frames[0], learned, labels=("expert", "")), self.out / "rollout.gif", fps=10)

    def kpm_map(self, checkpoint: str) -> dict[str, Any]:
        """Step 5: the learned gate around an agent."""
        summary = save_kpm_map(gate_to_map(checkpoint=checkpoint), self.out / "kpm_map.png")
        summary["png"] = "kpm_map.png"
        return summary


def _real_data_dir(data_dir: str | None) -> str | None:
    """The data sets' folder: ``--data-dir`` (checked now, not at the groups step minutes later),
    else ``$SOCIAL_PARTY_DATA`` when it names a folder, else ``None`` (no real-data scores)."""
    from social_party_env.layouts.datasets import DATASET_SEQUENCES

    wanted = [folder for folders in DATASET_SEQUENCES.values() for folder in folders]
    if data_dir is not None:
        root = Path(data_dir).expanduser()
        if not root.is_dir():
            raise FileNotFoundError(f"--data-dir {data_dir}: no such folder (the folder holding the public "
                                    f"data sets: {', '.join(wanted)})")
        missing = [folder for folder in wanted if not (root / folder).is_dir()]
        if missing:
            raise FileNotFoundError(f"--data-dir {data_dir} holds no {', '.join(missing)}: give the folder holding "
                                    f"the public data sets ({', '.join(wanted)})")
        return data_dir
    env_dir = os.environ.get("SOCIAL_PARTY_DATA", "").strip()
    if env_dir and not Path(env_dir).is_dir():  # set, but wrong: said, not silently skipped
        print(f"warning: SOCIAL_PARTY_DATA={env_dir} is not a folder: the gate is not scored on the real data sets",
              file=sys.stderr, flush=True)
    return env_dir if env_dir and Path(env_dir).is_dir() else None


def run_quickstart(
    out_dir: str | os.PathLike[str],
    config: QuickstartConfig = QuickstartConfig(),
    data_dir: str | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run (or resume) the main job in ``out_dir``; returns the report's payload.

    ``data_dir``: folder of the real data sets (default ``$SOCIAL_PARTY_DATA``; without
    either the real-data scoring is skipped).
    """
    started = time.perf_counter()
    job = _Job(Path(out_dir), config, _real_data_dir(data_dir), progress)
    job.out.mkdir(parents=True, exist_ok=True)
    with folder_lock(job.out, command="mgpi run", name=JOB_LOCK):  # one job at a time in a folder
        return _run_steps(job, config, started)


#: The main job's lock file in its folder.
JOB_LOCK = ".run.lock"


def _run_steps(job: _Job, config: QuickstartConfig, started: float) -> dict[str, Any]:
    """The main job's steps in order, each reused when finished (:class:`_Steps`)."""
    steps = _Steps(job.out, config)
    demo_info = steps.run(1, "demos", job.demos)
    demo_set, train_fold, test_fold = job.folds()
    early = steps.run(2, "train_early", lambda: job.train_early(demo_set))
    mgpi = steps.run(2, "train", lambda: job.train_mgpi(demo_set, train_fold, test_fold, early))
    checkpoint = mgpi["checkpoint"]
    payload: dict[str, Any] = {
        "config": config.to_dict(),
        # the weights' last bits depend on torch's threads (docs/scale.md): resume with the same --threads
        "torch_threads": torch.get_num_threads(),
        "data_dir": job.data_dir,
        "demos": demo_info,
        "mgpi": {k: v for k, v in mgpi.items() if k != "confusion"},
        "baselines": steps.run(3, "baselines", lambda: job.baselines(demo_set, mgpi["confusion"]),
                               files=("confusion.png", *(f"runs/{b}/{CHECKPOINT_NAME}" for b in config.baselines))),
    }
    payload["dagger"] = steps.run(4, "dagger", lambda: job.dagger(checkpoint))
    payload["closed_loop"] = steps.run(
        5, "rollout", lambda: job.rollouts(checkpoint, payload["dagger"]["checkpoint"], mgpi["test_layouts"]),
        files=("rollout.gif",))
    # the gate of the job's final policy: DAgger's rounds train it on about ten times BC's
    # samples, and its groups are far better (docs/closed_loop.md, "The gate of the final policy")
    final = payload["dagger"]["checkpoint"]
    payload |= {
        "kpm_map": steps.run(6, "kpm_map", lambda: job.kpm_map(final), files=("kpm_map.png",)),
        "groups": steps.run(7, "groups", lambda: _identify_groups(final, train_fold, test_fold, config,
                                                                  job.out, job.data_dir),
                            extra_key={"data_dir": job.data_dir}, files=("kpm_gate.json",)),
    }
    # the report is always rewritten (cheap), so its wall time covers this invocation
    print(f"[{len(STEPS)}/{len(STEPS)}] report ...", flush=True)
    payload["timings_s"] = {**steps.timings, "total (this invocation)": time.perf_counter() - started}
    write_json(job.out / "report.json", payload)
    write_text(job.out / "report.md", render_report(payload))
    print(f"report: {job.out / 'report.md'} (numbers in {job.out / 'report.json'}); "
          f"{payload['timings_s']['total (this invocation)']:.0f} s", flush=True)
    return payload


# --------------------------------------------------------------------------- command


def add_run(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "run", formatter_class=_cli.Formatter,
        help="the main job: demonstrations, training, baselines, rollout, groups, report (resumable)",
        description="Simulate procedural demonstrations, train MGpi, compare it with baselines on held-out "
        "layouts, roll it out in closed loop against the expert, draw its KPM gate, identify groups, and "
        "write DIR/report.md and DIR/report.json. Rerunning with the same DIR reuses finished steps. "
        "Option defaults shown are the small preset's.",
    )
    parser.add_argument("--out", required=True, help="output folder (report.md, report.json, figures, runs)")
    parser.add_argument("--preset", choices=sorted(PRESETS), default=None, help="named sizes of the job (default: small)")
    parser.add_argument("--tiny", action="store_true", help="the same as --preset tiny (seconds; tests)")
    _cli.add_options(parser, QuickstartConfig, PRESETS["small"], exclude=JOB_SET)
    parser.add_argument("--data-dir", default=None,
                        help="real data sets to score the gate on (default: $SOCIAL_PARTY_DATA if set)")
    _cli.add_threads_option(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    _cli.add_json_option(parser)
    parser.set_defaults(func=run_run)


def run_run(args: argparse.Namespace) -> int:
    _cli.apply_threads(args)
    if args.tiny and args.preset not in (None, "tiny"):
        raise ValueError(f"--tiny is --preset tiny: give it or --preset {args.preset}, not both")
    config = _cli.from_args(args, PRESETS["tiny" if args.tiny else args.preset or "small"])
    payload = run_quickstart(args.out, config, data_dir=args.data_dir, progress=not args.no_progress)
    _cli.report_json(args, payload)
    return 0
