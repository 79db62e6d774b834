"""The main job, ``mgpi run --out DIR``: the whole pipeline on the built-in procedural scenes.

Steps (each prints its progress; finished steps are reused when ``mgpi run`` is run
again with the same ``DIR`` and options, so an interrupted run resumes):

1. ``demos``: expert demonstrations on procedural layouts (``DIR/demos``, one scenario,
   ``--scenario static`` by default);
2. ``train``: MGpi on fold 0 of the two-fold split by layout (``DIR/runs/mgpi``),
   tested on fold 1 (the held-out layouts), at ``--baseline-epochs`` and at ``--epochs``;
3. ``baselines``: SSO and EQPOOL for ``--baseline-epochs`` epochs on the same fold,
   tested on the same held-out fold (plus the confusion matrix of MGpi);
4. ``rollout``: the learned policy in closed loop vs the expert, on held-out layouts
   with the same seeds (statistics, ``DIR/rollout.gif`` side by side);
5. ``kpm_map``: the learned gate around an agent (``DIR/kpm_map.png``);
6. ``groups``: group identification on simulated frames of the held-out layouts, with the
   learned gate (DBSCAN eps chosen on simulated frames of the training layouts, no real
   labels) and the pose-only baseline (eps chosen the same way); with
   ``$SOCIAL_PARTY_DATA`` (or ``--data-dir``) also on the real data sets;
7. ``report``: ``DIR/report.md`` and ``DIR/report.json``.

Wall time measured on this project's 2-core CPU (torch CPU, ``OMP_NUM_THREADS=1``), while
other jobs shared the machine (load average about 4): ``mgpi run --out outputs/quickstart``
took 197 s end to end (demonstrations 3 s, MGpi 98 s, baselines 67 s, rollout 9 s, KPM map
0.2 s, groups 17 s). Rerunning it reuses the finished steps; ``mgpi run --tiny`` takes
about 10 s.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mgpi_agent.demonstrations import write_json_atomic

__all__ = ["QuickstartConfig", "TINY", "add_run", "run_quickstart"]

STEPS = ("demos", "train", "baselines", "rollout", "kpm_map", "groups", "report")


@dataclass(frozen=True)
class QuickstartConfig:
    """Sizes of the main job (defaults: a few minutes on a 2-core CPU)."""

    scenario: str = "static"
    n_layouts: int = 16
    """Procedural layouts simulated (half train, half held out)."""
    steps: int = 300
    """Steps per demonstration episode."""
    epochs: int = 4
    """MGpi training epochs."""
    baseline_epochs: int = 2
    """Epochs of each baseline (MGpi is also tested after this many)."""
    baselines: tuple[str, ...] = ("sso", "eqpool")
    batch_size: int = 512
    learning_rate: float = 5e-3
    """Adam step size: higher than the paper's default because the main job takes only a few
    hundred steps; at 1e-3 the KPM gate barely leaves 0.5 in that budget."""
    samples_per_epoch: int | None = None
    hidden_size: int = 64
    n_neighbours: int = 12
    history: int = 15
    rollout_episodes: int = 2
    rollout_steps: int = 300
    video_steps: int = 120
    group_frame_every: int = 10
    """Every this many steps of a simulated episode is one group-identification frame."""
    seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        values = dataclasses.asdict(self)
        values["baselines"] = list(self.baselines)
        return values


#: ``--tiny``: seconds, for tests.
TINY = QuickstartConfig(
    n_layouts=4, steps=40, epochs=1, baseline_epochs=1, batch_size=512, samples_per_epoch=1000,
    hidden_size=16, rollout_episodes=1, rollout_steps=30, video_steps=8, group_frame_every=5,
)


class _Steps:
    """Finished steps as JSON files under ``DIR/steps``, keyed by the config that made them."""

    def __init__(self, out: Path, config: QuickstartConfig) -> None:
        self.folder = out / "steps"
        self.folder.mkdir(parents=True, exist_ok=True)
        self.config = config.to_dict()
        self.timings: dict[str, float] = {}

    def run(
        self, index: int, name: str, work: Callable[[], dict[str, Any]], extra_key: Any = None
    ) -> dict[str, Any]:
        path = self.folder / f"{name}.json"
        key = {"config": self.config, "extra": extra_key}
        label = f"[{index}/{len(STEPS)}] {name}"
        if path.is_file():
            try:
                saved = json.loads(path.read_text())
            except json.JSONDecodeError:
                saved = {}
            if saved.get("key") == key:
                print(f"{label}: done before, reused ({path})", flush=True)
                self.timings[name] = float(saved.get("seconds", 0.0))
                return saved["result"]
        print(f"{label} ...", flush=True)
        started = time.perf_counter()
        result = work()
        seconds = time.perf_counter() - started
        self.timings[name] = seconds
        write_json_atomic(path, {"key": key, "seconds": seconds, "result": result})
        print(f"{label}: {seconds:.1f} s", flush=True)
        return result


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


def _group_identification(checkpoint: Path, train_fold: Any, test_fold: Any, every: int,
                          out: Path, data_dir: str | None) -> dict[str, Any]:
    """The main job's group step: eps chosen and detectors scored on simulated frames, by
    the same functions as ``mgpi groups`` (:mod:`mgpi_agent.groups.evaluation`)."""
    from mgpi_agent.groups import evaluation as ev
    from mgpi_agent.groups.detector import cluster, labels_to_groups
    from mgpi_agent.groups.gate import NumpyKPMGate
    from mgpi_agent.models import load_checkpoint

    model, _, _ = load_checkpoint(checkpoint)
    gate = NumpyKPMGate.from_model(model, {"checkpoint": str(checkpoint)})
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
    from mgpi_agent.data import two_fold_split
    from mgpi_agent.demonstrations import DemoConfig, load_demonstrations, simulate
    from mgpi_agent.evaluate import save_confusion_png
    from mgpi_agent.train import TrainConfig, train

    started = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if data_dir is None:
        env_dir = os.environ.get("SOCIAL_PARTY_DATA", "").strip()
        data_dir = env_dir if env_dir and Path(env_dir).is_dir() else None
    steps = _Steps(out, config)
    demos_dir = out / "demos"
    demo_config = DemoConfig(layouts=(("procedural", config.n_layouts),), scenarios=(config.scenario,),
                             steps=config.steps, seed=config.seed)

    def demos() -> dict[str, Any]:
        simulate(demo_config, demos_dir, progress=progress)
        demo_set = load_demonstrations(demos_dir)
        return {"folder": str(demos_dir), "episodes": len(demo_set), "samples": demo_set.n_samples,
                "config": demo_config.to_manifest()}

    demo_info = steps.run(1, "demos", demos)
    demo_set = load_demonstrations(demos_dir, scenario=config.scenario)
    train_fold, test_fold = two_fold_split(demo_set, config.seed)

    def train_config(architecture: str, epochs: int) -> TrainConfig:
        return TrainConfig(
            architecture=architecture, scenario=config.scenario, n_neighbours=config.n_neighbours,
            history=config.history, batch_size=config.batch_size, epochs=epochs,
            hidden_size=config.hidden_size, seed=config.seed, split_seed=config.seed,
            samples_per_epoch=config.samples_per_epoch, device="cpu", learning_rate=config.learning_rate,
            out_dir=str(out / "runs" / architecture), progress=progress,
        )

    def train_mgpi() -> dict[str, Any]:
        early = train(train_config("mgpi", min(config.baseline_epochs, config.epochs)), demo_set, fold=0)
        final = train(train_config("mgpi", config.epochs), demo_set, fold=0)
        return {
            "checkpoint": final.checkpoint,
            "epochs": config.epochs,
            "history": final.history,
            "test_at_baseline_epochs": _scalar_metrics(early.test_metrics),
            "test": _scalar_metrics(final.test_metrics),
            "confusion": final.test_metrics["confusion"],
            "train_layouts": sorted({e.layout_index for e in train_fold.episodes}),
            "test_layouts": sorted({e.layout_index for e in test_fold.episodes}),
        }

    mgpi = steps.run(2, "train", train_mgpi)
    checkpoint = mgpi["checkpoint"]

    def baselines() -> dict[str, Any]:
        result: dict[str, Any] = {}
        for architecture in config.baselines:
            run = train(train_config(architecture, config.baseline_epochs), demo_set, fold=0)
            result[architecture] = _scalar_metrics(run.test_metrics)
        save_confusion_png(mgpi["confusion"], out / "confusion.png",
                           f"MGpi on held-out layouts ({config.scenario})")
        result["confusion_png"] = "confusion.png"
        return result

    baseline_metrics = steps.run(3, "baselines", baselines)

    def rollouts() -> dict[str, Any]:
        from mgpi_agent.rollout import compare, json_ready, summary_lines

        held_out = mgpi["test_layouts"]
        layouts = [held_out[i % len(held_out)] for i in range(config.rollout_episodes)]
        env_kwargs = {"scenario": config.scenario, "layouts": "procedural", "max_cycles": config.rollout_steps,
                      "n_neighbours": config.n_neighbours, "history": config.history}
        result = compare(checkpoint, env_kwargs, episodes=config.rollout_episodes, seed=config.seed,
                         layouts=layouts, video=out / "rollout.gif", video_steps=config.video_steps,
                         progress=progress)
        print("\n".join(summary_lines(result)), flush=True)
        result = json_ready(result)
        result["video"] = "rollout.gif"
        return result

    rollout_result = steps.run(4, "rollout", rollouts)

    def kpm_map() -> dict[str, Any]:
        from mgpi_agent.kpm_map import load_gate, save_kpm_map

        summary = save_kpm_map(load_gate(checkpoint=checkpoint), out / "kpm_map.png")
        summary["png"] = "kpm_map.png"
        return summary

    kpm = steps.run(5, "kpm_map", kpm_map)

    def groups() -> dict[str, Any]:
        return _group_identification(checkpoint, train_fold, test_fold, config.group_frame_every, out, data_dir)

    group_result = steps.run(6, "groups", groups, extra_key={"data_dir": data_dir})

    payload: dict[str, Any] = {
        "config": config.to_dict(),
        "data_dir": data_dir,
        "demos": demo_info,
        "mgpi": {k: v for k, v in mgpi.items() if k != "confusion"},
        "baselines": baseline_metrics,
        "rollout": rollout_result,
        "kpm_map": kpm,
        "groups": group_result,
        "timings_s": dict(steps.timings),
    }

    def report() -> dict[str, Any]:
        payload["timings_s"]["total (this invocation)"] = time.perf_counter() - started
        write_json_atomic(out / "report.json", payload)
        markdown = render_report(payload)
        temporary = out / ".report.md.tmp"
        temporary.write_text(markdown)
        os.replace(temporary, out / "report.md")
        return {"report_md": str(out / "report.md"), "report_json": str(out / "report.json")}

    # the report is always rewritten (cheap), so its wall time covers this invocation
    print(f"[{len(STEPS)}/{len(STEPS)}] report ...", flush=True)
    report()
    print(f"report: {out / 'report.md'} (numbers in {out / 'report.json'}); "
          f"{payload['timings_s']['total (this invocation)']:.0f} s", flush=True)
    return payload


def _f(value: Any, spec: str = ".3f") -> str:
    return "–" if value is None else format(value, spec)


def render_report(p: dict[str, Any]) -> str:
    """``report.md`` from the payload of :func:`run_quickstart`."""
    c, m, b, r, k, g = p["config"], p["mgpi"], p["baselines"], p["rollout"], p["kpm_map"], p["groups"]
    lines = [
        "# MGpi quick start report",
        "",
        f"Scenario **{c['scenario']}**; {p['demos']['episodes']} procedural demonstration episodes of "
        f"{c['steps']} steps ({p['demos']['samples']:,} samples), two-fold split by layout (train on fold 0: "
        f"layouts {m['train_layouts']}; test on fold 1: {m['test_layouts']}). J={c['n_neighbours']}, "
        f"H={c['history']}, hidden {c['hidden_size']}, batch {c['batch_size']}.",
        "",
        "## Action prediction on held-out layouts",
        "",
        "| model | epochs | mAP | CE (nats) | accuracy | gap to expert CE |",
        "|---|---|---|---|---|---|",
    ]
    t0, t1 = m["test_at_baseline_epochs"], m["test"]
    lines.append(f"| MGpi | {c['baseline_epochs']} | {_f(t0['map'])} | {_f(t0['cross_entropy'])} | "
                 f"{_f(t0['accuracy'])} | {_f(t0['gap_to_expert'])} |")
    for name in c["baselines"]:
        s = b[name]
        lines.append(f"| {name.upper()} | {c['baseline_epochs']} | {_f(s['map'])} | {_f(s['cross_entropy'])} | "
                     f"{_f(s['accuracy'])} | {_f(s['gap_to_expert'])} |")
    lines.append(f"| MGpi | {c['epochs']} | {_f(t1['map'])} | {_f(t1['cross_entropy'])} | {_f(t1['accuracy'])} | "
                 f"{_f(t1['gap_to_expert'])} |")
    lines += [
        "",
        f"The expert's own cross-entropy on these samples (the floor) is {_f(t1['expert_cross_entropy'], '.4f')} "
        "nats.",
        "",
        "![Confusion matrix of MGpi on held-out layouts](confusion.png)",
        "",
        "## Closed-loop rollout: learned policy vs expert",
        "",
        f"{c['rollout_episodes']} episode(s) of {c['rollout_steps']} steps on held-out layouts "
        f"{r['expert']['layouts']}, same env seeds for both; the learned policy samples from its softmax, "
        "each agent from its own observation.",
        "",
        "| statistic | expert | learned |",
        "|---|---|---|",
    ]
    rows = [("mean expert reward", "mean_expert_reward"), ("one-talker fraction of group-steps", "one_talker_fraction"),
            ("no-talker fraction", "no_talker_fraction"), ("several-talkers fraction", "many_talkers_fraction"),
            ("mean turn length (steps)", "mean_turn_length"), ("mean response delay (steps)", "mean_response_delay"),
            ("moves per episode", "moves_per_episode"), ("joins per episode", "joins_per_episode")]
    e, learned = r["expert"], r["learned"]
    for name, key in rows:
        lines.append(f"| {name} | {_f(e.get(key))} | {_f(learned.get(key))} |")
    for i, name in enumerate(e["action_names"]):
        lines.append(f"| frequency of {name} | {_f(e['action_frequencies'][i])} | "
                     f"{_f(learned['action_frequencies'][i])} |")
    d = r["distance"]
    lines += [
        "",
        f"Total variation between the action frequencies: **{_f(d['action_tv'], '.4f')}**; mean row-wise total "
        f"variation between the transition matrices: **{_f(d['transition_tv'], '.4f')}**.",
        "",
        "![Expert (left) and learned policy (right), same layout and seed](rollout.gif)",
        "",
        "## Learned social attention (KPM gate)",
        "",
        f"Agent at the origin looking {k['agent_looks']}, neighbour facing back toward it. "
        f"K ranges over [{_f(k['k_min'])}, {_f(k['k_max'])}]; 1 m ahead {_f(k['k_1m_ahead'])}, "
        f"1 m behind {_f(k['k_1m_behind'])}.",
        "",
        "![KPM gate map](kpm_map.png)",
        "",
        "## Group identification",
        "",
        f"DBSCAN eps chosen on {g['frames_for_eps']} simulated frames of the training layouts (no real labels); "
        "scored on simulated frames of the held-out layouts.",
        "",
        "| detector | eps | P (T=1) | R (T=1) | F1 (T=1) | F1 (T=2/3) |",
        "|---|---|---|---|---|---|",
    ]
    for key, name in (("kpm_gate", "KPM gate (learned)"), ("pose_only", "pose only")):
        s = g[key]
        lines.append(f"| {name} | {s['eps']:g} | {_f(s['precision_t1'])} | {_f(s['recall_t1'])} | "
                     f"{_f(s['f1_t1'])} | {_f(s['f1_t23'])} |")
    scene = g["scene"]
    lines += ["", f"One held-out scene: true groups {scene['true']}; KPM gate {scene['kpm_gate']}; "
              f"pose only {scene['pose_only']} (row indices, groups of two or more)."]
    if g.get("real"):
        lines += ["", "### Real data sets", "", "| detector | T | " + " | ".join(
            n for n in g["real"]["kpm_gate"]["t1"]) + " |", "|---|---|" + "---|" * len(g["real"]["kpm_gate"]["t1"])]
        for key, name in (("kpm_gate", "KPM gate (learned)"), ("pose_only", "pose only")):
            for tname, tlabel in (("t1", "1"), ("t23", "2/3")):
                cells = " | ".join(_f(v["f1"]) for v in g["real"][key][tname].values())
                lines.append(f"| {name} | {tlabel} | {cells} |")
        lines += ["", "(F1 per data set; same eps as above, chosen on simulated frames.)"]
    else:
        lines += ["", "Real data sets: not scored (set `SOCIAL_PARTY_DATA` to the data sets folder)."]
    tm = p["timings_s"]
    lines += ["", "## Run time", "", "| step | seconds |", "|---|---|"]
    lines += [f"| {name} | {tm[name]:.1f} |" for name in tm]
    lines.append("")
    return "\n".join(lines)


# --------------------------------------------------------------------------- command


def add_run(subparsers: argparse._SubParsersAction) -> None:
    from mgpi_agent.cli import Formatter, _add_json

    parser = subparsers.add_parser(
        "run", formatter_class=Formatter,
        help="the main job: demonstrations, training, baselines, rollout, groups, report (resumable)",
        description="Simulate procedural demonstrations, train MGpi, compare it with baselines on held-out "
        "layouts, roll it out in closed loop against the expert, draw its KPM gate, identify groups, and "
        "write DIR/report.md and DIR/report.json. Rerunning with the same DIR reuses finished steps.",
    )
    parser.add_argument("--out", required=True, help="output folder (report.md, report.json, figures, runs)")
    parser.add_argument("--scenario", choices=("static", "dynamic"), default="static", help="scenario")
    parser.add_argument("--layouts", type=int, default=None, help="procedural layouts to simulate (default 16)")
    parser.add_argument("--epochs", type=int, default=None, help="MGpi epochs (default 4)")
    parser.add_argument("--seed", type=int, default=0, help="root seed")
    parser.add_argument("--data-dir", default=None,
                        help="real data sets to score the gate on (default: $SOCIAL_PARTY_DATA if set)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--tiny", action="store_true", help="a seconds-long run (tests, smoke checks)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    _add_json(parser)
    parser.set_defaults(func=run_run)


def run_run(args: argparse.Namespace) -> int:
    import torch

    if args.threads >= 1:
        torch.set_num_threads(args.threads)
    config = TINY if args.tiny else QuickstartConfig()
    changes: dict[str, Any] = {"scenario": args.scenario, "seed": args.seed}
    if args.layouts is not None:
        changes["n_layouts"] = args.layouts
    if args.epochs is not None:
        changes["epochs"] = args.epochs
    config = dataclasses.replace(config, **changes)
    if config.n_layouts < 2:
        raise ValueError("--layouts must be >= 2 (half are held out)")
    payload = run_quickstart(args.out, config, data_dir=args.data_dir, progress=not args.no_progress)
    if args.json:
        write_json_atomic(args.json, payload)
    return 0
