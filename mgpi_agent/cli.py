"""The ``mgpi`` command: simulate demonstrations, train, evaluate, regenerate the tables.

Each subcommand is one builder function ``add_<name>(subparsers)`` that declares its
options and sets ``func``; registering a new one is one entry in :data:`SUBCOMMANDS`.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import zipfile
from collections.abc import Callable, Sequence
from typing import Any

from mgpi_agent.demonstrations import PRESETS, write_json_atomic


class Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows every option's default, except for required options and unset (``None``) ones."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.required or action.default is None:
            return action.help or ""
        return super()._get_help_string(action)


def _csv_ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from error


def _csv_strs(text: str) -> tuple[str, ...]:
    return tuple(part.strip() for part in text.split(",") if part.strip())


def _add_json(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", metavar="PATH", default=None,
                        help="also write the reported numbers to this JSON file (atomically)")


def _report(args: argparse.Namespace, payload: dict[str, Any]) -> None:
    if args.json:
        write_json_atomic(args.json, payload)


def _add_train_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", choices=("static", "dynamic"), default="static",
                        help="which demonstrations to learn from")
    parser.add_argument("-J", "--neighbours", type=int, default=12, help="J, neighbour slots per observation")
    parser.add_argument("-H", "--history", type=int, default=15, help="H, history window (steps)")
    parser.add_argument("--batch-size", type=int, default=4096, help="samples per mini-batch")
    parser.add_argument("--epochs", type=int, default=30, help="passes over the training samples")
    parser.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate")
    parser.add_argument("--hidden-size", type=int, default=64, help="units of every GRU")
    parser.add_argument("--samples-per-epoch", type=int, default=None,
                        help="samples drawn per epoch (default: all of them)")
    parser.add_argument("--device", default="auto", help="torch device; auto = cuda if available, else cpu")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars or epoch lines")


# --------------------------------------------------------------------------- simulate


def add_simulate(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "simulate", formatter_class=Formatter,
        help="record expert demonstrations (one .npz per episode; resumable)",
        description="Run the scripted expert and record raw trajectories. Rerunning with the "
        "same options resumes an interrupted simulation.",
    )
    parser.add_argument("--preset", choices=sorted(PRESETS), default="small",
                        help="named config: paper (needs SOCIAL_PARTY_DATA), small, procedural")
    parser.add_argument("--out", required=True, help="output folder of the demonstrations")
    parser.add_argument("--steps", type=int, default=None, help="T, steps per episode (default: the preset's)")
    parser.add_argument("--seed", type=int, default=None, help="root seed (default: the preset's, 0)")
    parser.add_argument("--scenarios", type=_csv_strs, default=None,
                        help="comma-separated scenarios (default: the preset's, static,dynamic)")
    parser.add_argument("--layouts-per-source", type=int, default=None,
                        help="take this many layouts (evenly spaced) from each of the preset's layout "
                        "sources instead of the preset's counts (a reduced 'paper' set)")
    parser.add_argument("--data-dir", default=None, help="folder of the data sets (default: $SOCIAL_PARTY_DATA)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_json(parser)
    parser.set_defaults(func=run_simulate)


def run_simulate(args: argparse.Namespace) -> int:
    import dataclasses

    from mgpi_agent.demonstrations import load_demonstrations, simulate

    config = PRESETS[args.preset]
    changes = {k: v for k, v in (("steps", args.steps), ("seed", args.seed), ("scenarios", args.scenarios),
                                 ("data_dir", args.data_dir)) if v is not None}
    if args.layouts_per_source is not None:
        changes["layouts"] = tuple((source, args.layouts_per_source) for source, _ in config.layouts)
    config = dataclasses.replace(config, **changes)
    out = simulate(config, args.out, progress=not args.no_progress)
    demo_set = load_demonstrations(out)
    payload = {"out": str(out), "episodes": len(demo_set), "samples": demo_set.n_samples,
               "config": config.to_manifest()}
    print(f"{len(demo_set)} episodes, {demo_set.n_samples:,} samples in {out}")
    _report(args, payload)
    return 0


# --------------------------------------------------------------------------- train


def add_train(subparsers: argparse._SubParsersAction) -> None:
    from mgpi_agent.models import ARCHITECTURES

    parser = subparsers.add_parser(
        "train", formatter_class=Formatter, help="behaviour-clone the expert (resumable)",
        description="Train one network on demonstrations; rerunning with the same --out resumes.",
    )
    parser.add_argument("--demos", required=True, help="demonstration folder (from `mgpi simulate`)")
    parser.add_argument("--out", required=True, help="run folder: checkpoint.pt, log.jsonl, result.json")
    parser.add_argument("--architecture", choices=sorted(ARCHITECTURES), default="mgpi", help="network")
    parser.add_argument("--seed", type=int, default=0, help="seed of initialisation and shuffling")
    parser.add_argument("--fold", type=int, choices=(0, 1), default=None,
                        help="train on this fold of the two-fold split by layout and test on the other "
                        "(default: train on everything)")
    parser.add_argument("--split-seed", type=int, default=0, help="seed of the two-fold split")
    parser.add_argument("--checkpoint-every", type=int, default=1, help="epochs between checkpoints")
    _add_train_options(parser)
    _add_json(parser)
    parser.set_defaults(func=run_train)


def run_train(args: argparse.Namespace) -> int:
    from mgpi_agent.train import TrainConfig, result_summary, train

    config = TrainConfig(
        architecture=args.architecture, scenario=args.scenario, n_neighbours=args.neighbours,
        history=args.history, batch_size=args.batch_size, epochs=args.epochs, learning_rate=args.lr,
        hidden_size=args.hidden_size, seed=args.seed, split_seed=args.split_seed,
        samples_per_epoch=args.samples_per_epoch, device=args.device, out_dir=args.out,
        checkpoint_every=args.checkpoint_every, progress=not args.no_progress,
    )
    result = train(config, args.demos, fold=args.fold)
    summary = result_summary(result)
    if result.test_metrics is not None:
        m = result.test_metrics
        print(f"test: mAP {m['map']:.4f}  CE {m['cross_entropy']:.4f}  acc {m['accuracy']:.4f}  "
              f"expert CE {m['expert_cross_entropy']:.4f} (gap {m['gap_to_expert']:.4f})")
    _report(args, summary)
    return 0


# --------------------------------------------------------------------------- evaluate


def add_evaluate(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "evaluate", formatter_class=Formatter, help="metrics of a checkpoint on demonstrations",
        description="mAP, cross-entropy, accuracy, confusion matrix and the expert's own "
        "cross-entropy (the floor) of a trained checkpoint.",
    )
    parser.add_argument("--checkpoint", required=True, help="checkpoint.pt of a training run")
    parser.add_argument("--demos", required=True, help="demonstration folder")
    parser.add_argument("--fold", type=int, choices=(0, 1), default=None,
                        help="the run was trained on this fold: test on the other one "
                        "(default: every episode)")
    parser.add_argument("-J", "--neighbours", type=int, default=None, help="J (default: the training J)")
    parser.add_argument("-H", "--history", type=int, default=None, help="H, steps (default: the training H)")
    parser.add_argument("--batch-size", type=int, default=4096, help="samples per evaluation batch")
    parser.add_argument("--device", default="auto", help="torch device; auto = cuda if available, else cpu")
    parser.add_argument("--confusion-png", default=None, help="save the confusion matrix as this PNG")
    _add_json(parser)
    parser.set_defaults(func=run_evaluate)


def run_evaluate(args: argparse.Namespace) -> int:
    from mgpi_agent.evaluate import evaluate_checkpoint

    metrics = evaluate_checkpoint(
        args.checkpoint, args.demos, fold=args.fold, n_neighbours=args.neighbours,
        history=args.history, batch_size=args.batch_size, device=args.device,
        confusion_png=args.confusion_png,
    )
    print(f"{metrics['architecture']} on {metrics['n_samples']:,} {metrics['scenario']} samples: "
          f"mAP {metrics['map']:.4f}  CE {metrics['cross_entropy']:.4f}  acc {metrics['accuracy']:.4f}  "
          f"expert CE {metrics['expert_cross_entropy']:.4f} (gap {metrics['gap_to_expert']:.4f})")
    _report(args, metrics)
    return 0


# --------------------------------------------------------------------------- tables


def add_tables(subparsers: argparse._SubParsersAction) -> None:
    from mgpi_agent.evaluate import TABLE_ARCHITECTURES

    parser = subparsers.add_parser(
        "tables", formatter_class=Formatter, help="regenerate the paper's Tables 1, 2 and A1, A2",
        description="Two-fold cross-validated action prediction over models x J (x H), as "
        "Markdown. Runs are stored under --out and resumed/reused.",
    )
    parser.add_argument("--demos", required=True, help="demonstration folder (both scenarios)")
    parser.add_argument("--out", required=True, help="folder of the runs, tables.md and tables.json")
    parser.add_argument("--scenarios", type=_csv_strs, default="static,dynamic", help="comma-separated")
    parser.add_argument("--architectures", type=_csv_strs, default=",".join(TABLE_ARCHITECTURES), help="comma-separated")
    parser.add_argument("--neighbours", type=_csv_ints, default="2,4,8,12", help="J values, comma-separated")
    parser.add_argument("--history", type=int, default=15, help="H of the main tables (steps)")
    parser.add_argument("--appendix-histories", type=_csv_ints, default="10,5,1",
                        help="H values of the appendix tables, comma-separated ('' for none)")
    parser.add_argument("--appendix-source", default="synthetic",
                        help="layout source of the appendix runs; 'all' for every layout")
    parser.add_argument("--seeds", type=_csv_ints, default="0", help="training seeds, comma-separated")
    parser.add_argument("--epochs", type=int, default=30, help="epochs per run")
    parser.add_argument("--batch-size", type=int, default=4096, help="samples per mini-batch")
    parser.add_argument("--samples-per-epoch", type=int, default=None, help="samples per epoch (default: all)")
    parser.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate of every run")
    parser.add_argument("--device", default="auto", help="torch device; auto = cuda if available, else cpu")
    parser.add_argument("--progress", action="store_true", help="per-run progress bars and epoch lines")
    _add_json(parser)
    parser.set_defaults(func=run_tables)


def run_tables(args: argparse.Namespace) -> int:
    from mgpi_agent.evaluate import TablesConfig, tables

    config = TablesConfig(
        scenarios=args.scenarios, architectures=args.architectures, neighbours=args.neighbours,
        history=args.history, appendix_histories=args.appendix_histories,
        appendix_layout_source=None if args.appendix_source == "all" else args.appendix_source,
        seeds=args.seeds, epochs=args.epochs, batch_size=args.batch_size,
        samples_per_epoch=args.samples_per_epoch, device=args.device, progress=args.progress,
        learning_rate=args.lr,
    )
    payload = tables(args.demos, config, args.out)
    print(payload["markdown"])
    _report(args, payload)
    return 0


def _elsewhere(module: str, builder: str) -> Callable[[argparse._SubParsersAction], None]:
    """A builder that lives in another module (imported when the parser is built)."""

    def add(subparsers: argparse._SubParsersAction) -> None:
        getattr(importlib.import_module(module), builder)(subparsers)

    return add


#: Subcommand name -> builder. Adding a subcommand: write ``add_x`` (which sets ``func``), register it here.
SUBCOMMANDS: dict[str, Callable[[argparse._SubParsersAction], None]] = {
    "simulate": add_simulate,
    "train": add_train,
    "evaluate": add_evaluate,
    "tables": add_tables,
    "kpm-map": _elsewhere("mgpi_agent.kpm_map", "add_kpm_map"),
    "groups": _elsewhere("mgpi_agent.groups.commands", "add_groups"),
    "rollout": _elsewhere("mgpi_agent.rollout", "add_rollout"),
    "run": _elsewhere("mgpi_agent.quickstart", "add_run"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mgpi", formatter_class=Formatter,
        description="MGpi (AAMAS 2020): expert demonstrations, behaviour cloning, evaluation.",
    )
    parser.add_argument("--debug", action="store_true",
                        help="show the Python traceback of an error instead of one line")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in SUBCOMMANDS.values():
        add(subparsers)
    return parser


#: Errors a user's input causes (bad option, folder, file, device, environment): one line and
#: exit status 2. Anything else is a bug and keeps its traceback.
USER_ERRORS: tuple[type[BaseException], ...] = (
    ValueError, OSError, EOFError, zipfile.BadZipFile, KeyError, IndexError, ModuleNotFoundError,
)
#: Names of the local variables that hold the file being read, in the project's readers.
_PATH_NAMES = ("path", "file", "filename", "folder", "out", "out_dir")


def _file_in_traceback(error: BaseException) -> str | None:
    """The file or folder the innermost frame of ``error`` was working on, if it names one.

    ``EOFError``, ``BadZipFile`` and ``KeyError`` from NumPy or a dict say what is wrong but
    not where; the reader's local ``path`` (or ``file`` ...) does.
    """
    frames = []
    tb = error.__traceback__
    while tb is not None:
        frames.append(tb.tb_frame)
        tb = tb.tb_next
    for frame in reversed(frames):
        for name in _PATH_NAMES:
            value = frame.f_locals.get(name)
            if isinstance(value, (str, os.PathLike)) and str(value):
                return os.fspath(value)
    return None


#: Longest message printed; the rest of a library's long explanation is in ``--debug``.
_MESSAGE_CHARS = 400


def describe_error(error: BaseException) -> str:
    """One line that says what is wrong and with which file or option."""
    text = _describe(error)
    first = next((line.strip() for line in text.splitlines() if line.strip()), type(error).__name__)
    if len(first) > _MESSAGE_CHARS:
        first = first[: _MESSAGE_CHARS - 3].rstrip() + "..."
    return first


def _describe(error: BaseException) -> str:
    where = _file_in_traceback(error)
    if isinstance(error, OSError) and error.filename:
        hints = {
            PermissionError: "check its permissions, or write somewhere else (--out)",
            FileExistsError: "a file is in the way where a folder is needed: remove it or choose another --out",
            NotADirectoryError: "a file is in the way where a folder is needed: choose another --out",
            IsADirectoryError: "this is a folder where a file is expected",
            FileNotFoundError: "no such file or folder",
        }
        hint = next((text for kind, text in hints.items() if isinstance(error, kind)), None)
        message = f"{error.strerror or type(error).__name__}: {error.filename}"
        return f"{message} ({hint})" if hint and hint != "no such file or folder" else message
    if isinstance(error, (EOFError, zipfile.BadZipFile)):
        detail = str(error) or type(error).__name__
        return (f"{where or 'a file'} is empty or truncated ({detail}): delete it and write it again"
                if where else f"a file is empty or truncated ({detail})")
    if isinstance(error, KeyError):
        key = error.args[0] if error.args else "?"
        return f"missing entry {key!r}" + (f" in {where}" if where else "") + ": not a file this version wrote?"
    if isinstance(error, ModuleNotFoundError) and error.name and str(error).startswith("No module"):
        return f"this needs the Python package {error.name!r}, which is not installed"
    message = str(error) or type(error).__name__
    if where and where not in message and isinstance(error, IndexError):
        message += f" (while reading {where})"
    return message


def _check_device(args: argparse.Namespace) -> None:
    """Refuse an unusable ``--device`` before any data is loaded."""
    device = getattr(args, "device", None)
    if isinstance(device, str):
        from mgpi_agent.devices import resolve_device

        resolve_device(device)


def main(argv: Sequence[str] | None = None) -> int:
    """Run one ``mgpi`` command; a user's mistake prints one line to stderr and returns 2.

    ``mgpi --debug ...`` (the flag may stand anywhere) re-raises instead, with the traceback.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    rest = [a for a in argv if a != "--debug"]  # a global flag, also accepted after the command
    args = build_parser().parse_args(["--debug", *rest] if debug else rest)
    try:
        _check_device(args)
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        if debug:
            raise
        print(f"mgpi {args.command}: interrupted", file=sys.stderr)
        return 130
    except USER_ERRORS as error:
        if debug:
            raise
        print(f"mgpi {args.command}: error: {describe_error(error)} (mgpi --debug shows the traceback)",
              file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
