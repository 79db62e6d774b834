"""``mgpi groups``: detect, score, regenerate the group-identification table, train the default gate.

Actions:

- ``mgpi groups detect SCENE``: groups of one scene file (format below).
- ``mgpi groups score``: a gate (file, ``default`` or ``pose-only``) on the three real
  data sets, with eps chosen on simulated episodes, by cross-validation across the
  real sets, or best on the scored frames (upper bound), or the gate's stored eps.
- ``mgpi groups table --work DIR``: the three training protocols x scenarios x seeds,
  cached in DIR (a rerun resumes), written as Markdown.
- ``mgpi groups train-default``: the shipped gate, label-free protocol
  (``mgpi_agent/weights/kpm_gate_default.json``).

Scene files (``detect``): a CSV with a header naming the columns ``x``, ``y``,
``orientation`` (metres, metres, radians; 0 = +x, counter-clockwise) and optionally
``id``; or a JSON list of objects with those keys, or an object ``{"people": [...]}``.
"""

from __future__ import annotations

import argparse
import csv
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from mgpi_agent.cli import Formatter, _add_json, _csv_ints, _csv_strs, _report
from mgpi_agent.launch import add_launch_options, launch_config

__all__ = ["add_groups", "read_scene"]


# --------------------------------------------------------------------------- scene files


def read_scene(path: str | Path) -> tuple[np.ndarray, np.ndarray, list[Any]]:
    """``(positions (N, 2), orientations (N,), ids)`` of a scene file (CSV or JSON).

    Raises:
        FileNotFoundError: no such file.
        ValueError: a missing column/key or a value that is not a number (the message
            names the row).
    """
    path = Path(path)
    text = path.read_text()
    rows: list[dict[str, Any]]
    if path.suffix.lower() == ".json" or text.lstrip().startswith(("[", "{")):
        try:
            payload = json.loads(text)
        except json.JSONDecodeError as error:
            raise ValueError(f"{path}: not valid JSON ({error})") from error
        if isinstance(payload, dict):
            payload = payload.get("people")
        if not isinstance(payload, list) or not all(isinstance(r, dict) for r in payload):
            raise ValueError(f"{path}: expected a JSON list of {{x, y, orientation}} objects or "
                             "{\"people\": [...]}")
        rows = payload
    else:
        reader = csv.DictReader(line for line in text.splitlines() if line.strip())
        fields = [f.strip() for f in (reader.fieldnames or [])]
        missing = [k for k in ("x", "y", "orientation") if k not in fields]
        if missing:
            raise ValueError(f"{path}: the CSV header must name x, y, orientation (missing {missing})")
        rows = [{(k or "").strip(): v for k, v in r.items()} for r in reader]
    positions, orientations, ids = [], [], []
    for k, row in enumerate(rows):
        try:
            positions.append([float(row["x"]), float(row["y"])])
            orientations.append(float(row["orientation"]))
        except KeyError as error:
            raise ValueError(f"{path}: person {k} lacks {error}") from error
        except (TypeError, ValueError) as error:
            raise ValueError(f"{path}: person {k}: {error}") from error
        ids.append(row.get("id", k))
    return np.asarray(positions, dtype=np.float64).reshape(-1, 2), np.asarray(orientations), ids


# --------------------------------------------------------------------------- gates


def _load_gate(spec: str) -> Any:
    """``default`` -> the shipped gate, ``pose-only`` -> None, else a gate JSON file."""
    from mgpi_agent.groups.detector import resolve_default_gate
    from mgpi_agent.groups.gate import NumpyKPMGate

    if spec == "pose-only":
        return None
    if spec == "default":
        return resolve_default_gate()
    return NumpyKPMGate.load(spec)


# --------------------------------------------------------------------------- detect


def run_detect(args: argparse.Namespace) -> int:
    from mgpi_agent.groups.detector import DEFAULT_POSE_EPS, GroupDetector

    positions, orientations, ids = read_scene(args.scene)
    gate = _load_gate(args.gate)
    if gate is None:
        detector = GroupDetector.from_pose_only(args.eps if args.eps is not None else DEFAULT_POSE_EPS)
    else:
        detector = GroupDetector(gate, args.eps)
    groups = detector.groups(positions, orientations, ids) if len(ids) else []
    for k, group in enumerate(groups):
        print(f"group {k}: {' '.join(map(str, group))}")
    _report(args, {"scene": str(args.scene), "gate": args.gate, "eps": detector.eps, "groups": groups})
    return 0


# --------------------------------------------------------------------------- score


def run_score(args: argparse.Namespace) -> int:
    from mgpi_agent.groups import evaluation as ev

    gate = _load_gate(args.gate)
    fn = ev.pose_distances if gate is None else ev.gate_distances(gate)
    grid = ev.POSE_EPS_GRID if gate is None else ev.GATE_EPS_GRID
    real = ev.load_real_frames(args.data_dir)
    choice = args.protocol_eps
    info: dict[str, Any] = {"gate": args.gate, "protocol_eps": choice}
    if args.eps is not None:
        eps: float | dict[str, float] = args.eps
        choice = "given"
    elif choice == "simulated":
        frames = ev.simulate_group_frames(args.eps_scenarios, args.eps_episodes, args.eps_steps,
                                          args.eps_stride, layout_seed=1)
        eps, curve = ev.eps_on_simulated(fn, frames, grid)
        info["simulated_frames"] = len(frames)
        info["simulated_f1_curve"] = dict(zip(map(float, grid), map(float, curve), strict=True))
    elif choice == "cv":
        eps = ev.eps_cross_validated(fn, real, grid)
    elif choice == "best":
        eps = ev.eps_best_on_scored(fn, real, grid)
    else:  # stored
        if gate is None:
            raise ValueError("--protocol-eps stored needs a gate (pose-only stores no eps)")
        eps = float(gate.metadata.get("eps", 0.5))
    result = ev.score_real(fn, real, eps)
    label = " (UPPER BOUND: eps chosen on the scored frames)" if choice == "best" else ""
    print(f"{args.gate}, eps {choice}{label}: {json.dumps(result.eps)}")
    print("| data set | P (T=1) | R (T=1) | F1 (T=1) | F1 (T=2/3) |\n|---|---|---|---|---|")
    for name in (*ev.DATASET_LABELS, "mean"):
        s, s2 = result.scores["T=1"][name], result.scores["T=2/3"][name]
        label_name = ev.DATASET_LABELS.get(name, "mean of three")
        print(f"| {label_name} | {s.precision:.3f} | {s.recall:.3f} | {s.f1:.3f} | {s2.f1:.3f} |")
    print(f"{result.seconds_per_frame * 1e3:.3f} ms per frame (distances)")
    _report(args, {**info, "eps_choice": choice, **result.to_dict()})
    return 0


# --------------------------------------------------------------------------- table


def _protocol_config(args: argparse.Namespace) -> Any:
    from mgpi_agent.groups.protocols import ProtocolConfig

    seeds = tuple(range(args.seeds)) if isinstance(args.seeds, int) else args.seeds
    other = getattr(args, "other_seeds", None)
    other_seeds = tuple(range(other)) if isinstance(other, int) else other
    return ProtocolConfig(
        other_seeds=other_seeds,
        protocols=args.protocols, scenarios=args.scenarios, seeds=seeds, epochs=args.epochs,
        samples_per_epoch=args.samples_per_epoch, batch_size=args.batch_size, learning_rate=args.lr,
        steps=args.steps, procedural_layouts=args.procedural_layouts, real_layouts=args.real_layouts,
        loo_procedural=args.loo_procedural, eps_scenarios=args.eps_scenarios,
        eps_episodes=args.eps_episodes, eps_steps=args.eps_steps, eps_stride=args.eps_stride,
        over_time_episodes=args.over_time_episodes, over_time_steps=args.over_time_steps,
        data_dir=args.data_dir, progress=args.progress,
    )


def run_table(args: argparse.Namespace) -> int:
    from mgpi_agent.grids import train_gates
    from mgpi_agent.groups.protocols import run_protocols

    config = _protocol_config(args)
    train_gates(config, args.work, launch_config(args))  # issue 12 hook: every gate through the launcher
    results = run_protocols(config, args.work, figure=args.figure,
                            log=lambda m: print(m, file=sys.stderr, flush=True))
    results["command"] = "mgpi " + shlex.join(sys.argv[1:]) if sys.argv else ""
    print(results["markdown"])
    if args.markdown:
        Path(args.markdown).write_text(results["markdown"])
    _report(args, results)
    return 0


# --------------------------------------------------------------------------- train-default


def run_train_default(args: argparse.Namespace) -> int:
    from mgpi_agent.groups import evaluation as ev
    from mgpi_agent.groups.protocols import train_gate

    config = _protocol_config(args)
    started = time.perf_counter()
    work = Path(args.work)
    gate = train_gate(work, "default", [("procedural", config.procedural_layouts)], args.scenario,
                      args.seed, config, {"protocol": "label-free"})
    frames = ev.simulate_group_frames(config.eps_scenarios, config.eps_episodes, config.eps_steps,
                                      config.eps_stride, layout_seed=1, seed=config.demo_seed)
    fn = ev.gate_distances(gate)
    eps, curve = ev.eps_on_simulated(fn, frames, ev.GATE_EPS_GRID)
    command = "mgpi " + shlex.join(sys.argv[1:]) if sys.argv[1:2] == ["groups"] else args.command_text
    metadata = {
        **{k: v for k, v in gate.metadata.items() if k != "identity"},
        "training": gate.metadata.get("identity"),
        "command": command,
        "seed": args.seed,
        "scenario": args.scenario,
        "protocol": "label-free: demonstrations on procedural scenes only; eps by best F1 (T=1) on "
                    "simulated procedural episodes (layout seed 1); no real annotation used",
        "eps": eps,
        "eps_simulated_f1": float(curve.max()),
        "eps_frames": len(frames),
        "eps_scenarios": list(config.eps_scenarios),
        "seconds": round(time.perf_counter() - started, 1),
    }
    out = gate.with_metadata(**metadata).save(args.out)
    print(f"wrote {out}: eps {eps:g} (simulated F1 {curve.max():.3f} on {len(frames)} frames)")
    _report(args, {"out": str(out), **metadata})
    return 0


# --------------------------------------------------------------------------- parser


def _add_data_dir(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data-dir", default=None,
                        help="folder of the public data sets (default: $SOCIAL_PARTY_DATA)")


def _add_eps_frames(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--eps-scenarios", type=_csv_strs, default="static",
                        help="scenarios of the simulated procedural episodes the label-free eps is "
                        "chosen on (comma-separated: static, dynamic)")
    parser.add_argument("--eps-episodes", type=int, default=12,
                        help="simulated procedural episodes per scenario for the label-free eps")
    parser.add_argument("--eps-steps", type=int, default=300, help="steps per eps episode")
    parser.add_argument("--eps-stride", type=int, default=25, help="a frame every this many steps")


def _add_protocol_options(parser: argparse.ArgumentParser, seeds_default: Any) -> None:
    parser.add_argument("--epochs", type=int, default=20, help="training epochs per gate (paper: 20)")
    parser.add_argument("--samples-per-epoch", type=int, default=None,
                        help="samples drawn per epoch (default: all of them)")
    parser.add_argument("--batch-size", type=int, default=4096, help="samples per mini-batch")
    parser.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate")
    parser.add_argument("--steps", type=int, default=600, help="T, steps per demonstration episode")
    parser.add_argument("--procedural-layouts", type=int, default=300,
                        help="procedural layouts of the label-free demonstrations")
    parser.add_argument("--real-layouts", type=int, default=100,
                        help="layouts per real data set (leave-one-out and paper protocols)")
    parser.add_argument("--loo-procedural", action="store_true",
                        help="leave-one-out: add the procedural layouts to the two other sets'")
    parser.add_argument("--protocols", type=_csv_strs, default="label-free,leave-one-out,paper",
                        help="comma-separated subset of label-free, leave-one-out, paper")
    parser.add_argument("--scenarios", type=_csv_strs, default="static,dynamic",
                        help="demonstration scenarios, comma-separated (one gate per scenario and seed)")
    parser.add_argument("--over-time-episodes", type=int, default=8,
                        help="dynamic simulated episodes of the F1-over-time figure")
    parser.add_argument("--over-time-steps", type=int, default=600, help="steps per over-time episode")
    parser.add_argument("--progress", action="store_true", help="per-run progress bars")
    _add_eps_frames(parser)
    _add_data_dir(parser)


def _seeds(text: str) -> int | tuple[int, ...]:
    """``N`` -> seeds 0..N-1; ``a,b,c`` -> those seeds."""
    return int(text) if "," not in text else _csv_ints(text)


def add_groups(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "groups", formatter_class=Formatter, help="conversational-group detection with the KPM gate",
        description="Detect conversational groups (KPM gate distances + DBSCAN), score detectors on "
        "the real data sets, regenerate the group-identification table, train the default gate.",
    )
    actions = parser.add_subparsers(dest="action", metavar="ACTION", required=True)

    detect = actions.add_parser(
        "detect", formatter_class=Formatter, help="print the groups of a scene file",
        description="Groups of one scene. SCENE is a CSV with header x,y,orientation[,id] (metres, "
        "metres, radians, 0 = +x, counter-clockwise) or a JSON list of {x, y, orientation[, id]} "
        "objects (or {\"people\": [...]}). Prints one line per group, singletons included.",
    )
    detect.add_argument("scene", help="scene file (.csv or .json)")
    detect.add_argument("--gate", default="default",
                        help="'default' (the shipped gate), 'pose-only', or a gate JSON file")
    detect.add_argument("--eps", type=float, default=None,
                        help="DBSCAN radius (unitless distance); default: the gate's stored eps "
                        "(pose-only: 0.2 of the frame's largest distance)")
    _add_json(detect)
    detect.set_defaults(func=run_detect)

    score = actions.add_parser(
        "score", formatter_class=Formatter, help="score a gate on the three real data sets",
        description="P/R/F1 at T=1 and T=2/3 on Synthetic, Coffee Break (119 frames pooled) and "
        "Cocktail Party, and their mean. eps: 'simulated' = best F1 on simulated procedural episodes "
        "(label-free), 'cv' = per data set, best on the two others, 'best' = best on the scored "
        "frames (an UPPER BOUND, not a result), 'stored' = the gate's metadata eps.",
    )
    score.add_argument("--gate", default="default",
                       help="'default' (the shipped gate), 'pose-only', or a gate JSON file")
    score.add_argument("--protocol-eps", choices=("simulated", "cv", "best", "stored"),
                       default="simulated", help="how eps is chosen")
    score.add_argument("--eps", type=float, default=None, help="use this eps (overrides --protocol-eps)")
    _add_eps_frames(score)
    _add_data_dir(score)
    _add_json(score)
    score.set_defaults(func=run_score)

    table = actions.add_parser(
        "table", formatter_class=Formatter, help="the three protocols x scenarios x seeds, as Markdown",
        description="Train the gates of the label-free, leave-one-data-set-out and paper protocols "
        "(static and dynamic, several seeds), score them on the real data sets and write the table. "
        "Demonstrations, training runs and gates are cached in --work: a rerun resumes. Defaults are "
        "the full paper-sized version (days on a laptop CPU).",
    )
    table.add_argument("--work", required=True, help="cache folder (demos/, runs/, results.json, table.md)")
    table.add_argument("--seeds", type=_seeds, default=5,
                       help="training seeds: N for 0..N-1, or a comma-separated list")
    table.add_argument("--other-seeds", type=_seeds, default=None,
                       help="seeds of the leave-one-out and paper protocols, N or a list "
                       "(default: the same as --seeds)")
    table.add_argument("--markdown", default=None, help="also write the table to this Markdown file")
    table.add_argument("--figure", default=None,
                       help="PNG of F1 vs step over dynamic episodes (default: WORK/over_time.png)")
    _add_protocol_options(table, 5)
    add_launch_options(table)  # issue 12: gates and demonstrations through the launcher
    _add_json(table)
    table.set_defaults(func=run_table)

    default = actions.add_parser(
        "train-default", formatter_class=Formatter, help="train the shipped default gate (label-free)",
        description="Train MGpi on procedural demonstrations only, copy its KPM gate, choose eps on "
        "simulated episodes, and write the gate JSON with its metadata (command, seed, protocol, eps).",
    )
    from mgpi_agent.groups.gate import DEFAULT_GATE_PATH

    default.add_argument("--out", default=str(DEFAULT_GATE_PATH), help="gate JSON file to write")
    default.add_argument("--work", default="runs/groups_default",
                         help="cache folder of the demonstrations and the training run")
    default.add_argument("--seed", type=int, default=0, help="training seed")
    default.add_argument("--scenario", choices=("static", "dynamic"), default="static",
                         help="scenario of the demonstrations")
    _add_protocol_options(default, 1)
    _add_json(default)
    default.set_defaults(func=run_train_default, seeds=(0,), command_text="")
