"""The ``mgpi`` command: simulate demonstrations, train, evaluate, regenerate the tables.

Each subcommand is one builder function ``add_<name>(subparsers)`` that declares its
options and sets ``func``; registering a new one is one entry in :data:`SUBCOMMANDS`.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import zipfile
from collections.abc import Callable, Sequence
from typing import Any

from mgpi_agent import _cli
from mgpi_agent._cli import (
    Formatter,
    add_json_option,
    add_options,
    add_threads_option,
    apply_threads,
    from_args,
    report_json,
)
from social_party_env._io import check_figure_path, check_writable_file

# the old private names, still imported by mgpi_agent/groups/commands.py (which should import
# mgpi_agent._cli instead: then nothing imports this module back)
_add_json, _report, _csv_ints, _csv_strs = add_json_option, report_json, _cli.csv_ints, _cli.csv_strs


# --------------------------------------------------------------------------- simulate


def add_simulate(subparsers: argparse._SubParsersAction) -> None:
    from mgpi_agent.demonstrations import PRESETS, DemoConfig
    from mgpi_agent.launch import add_launch_options

    parser = subparsers.add_parser(
        "simulate", formatter_class=Formatter,
        help="record expert demonstrations (one .npz per episode; resumable)",
        description="Run the scripted expert and record raw trajectories. Rerunning with the "
        "same options resumes an interrupted simulation. Option defaults shown are the small preset's.",
    )
    parser.add_argument("--preset", choices=sorted(PRESETS), default="small",
                        help="named config: paper (needs SOCIAL_PARTY_DATA), small, procedural")
    parser.add_argument("--out", required=True, help="output folder of the demonstrations")
    add_options(parser, DemoConfig, PRESETS["small"], exclude=("layouts",))
    parser.add_argument("--layouts", nargs="+", metavar="SOURCE[:K]", type=_layout_request, dest="layout_requests",
                        help="layout sources instead of the preset's: a name (procedural, procedural-wide, "
                        "synthetic, coffee_break, cocktail_party) or a folder of features.mat + groundtruth.mat, "
                        "in metres or as FOLDER@UNITS_PER_METRE (FOLDER@100: centimetres; FOLDER@auto: read "
                        "from how far people stand apart); :K takes K layouts evenly spaced (default: all)")
    parser.add_argument("--layouts-per-source", type=int, default=None,
                        help="take this many layouts (evenly spaced) from each of the preset's layout "
                        "sources instead of the preset's counts (a reduced 'paper' set)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_launch_options(parser)  # episodes spread over the launcher
    add_json_option(parser)
    parser.set_defaults(func=run_simulate)


def _layout_request(text: str) -> tuple[str, int | None]:
    """``SOURCE[:K]`` as ``(SOURCE, K)`` (``K`` unset: every layout of the source)."""
    source, sep, count = text.rpartition(":")
    if not sep or not count.isdigit():  # no count (a colon may be part of a path)
        return text, None
    if int(count) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: ask for at least 1 layout, not {count}")
    return source, int(count)


def run_simulate(args: argparse.Namespace) -> int:
    import dataclasses

    from mgpi_agent.demonstrations import PRESETS, load_demonstrations
    from mgpi_agent.grids import simulate_spread
    from mgpi_agent.launch import launch_config

    config = from_args(args, PRESETS[args.preset])
    if args.layout_requests is not None:
        config = dataclasses.replace(config, layouts=tuple(args.layout_requests))
    if args.layouts_per_source is not None:
        config = dataclasses.replace(
            config, layouts=tuple((source, args.layouts_per_source) for source, _ in config.layouts))
    out = simulate_spread(config, args.out, launch_config(args), progress=not args.no_progress)
    demo_set = load_demonstrations(out)
    print(f"{len(demo_set)} episodes, {demo_set.n_samples:,} samples in {out}")
    report_json(args, {"out": str(out), "episodes": len(demo_set), "samples": demo_set.n_samples,
                       "config": config.to_manifest()})
    return 0


# --------------------------------------------------------------------------- train


def add_train(subparsers: argparse._SubParsersAction) -> None:
    from mgpi_agent.config import PAPER, TRAIN_PRESETS, TrainConfig

    parser = subparsers.add_parser(
        "train", formatter_class=Formatter, help="behaviour-clone the expert (resumable)",
        description="Train one network on demonstrations; rerunning with the same --out resumes. "
        "Option defaults shown are the paper preset's.",
    )
    parser.add_argument("--demos", required=True, help="demonstration folder (from `mgpi simulate`)")
    parser.add_argument("--preset", choices=sorted(TRAIN_PRESETS), default="paper",
                        help="named option values (paper, small, tiny); options given replace them")
    parser.add_argument("--fold", type=int, choices=(0, 1), default=None,
                        help="train on this fold of the two-fold split by layout and test on the other "
                        "(default: train on everything)")
    add_options(parser, TrainConfig, PAPER, required=("out_dir",))
    parser.add_argument("--distributed", action="store_true",
                        help="one run over the processes torchrun starts (DistributedDataParallel; "
                        "gloo on cpu, nccl on cuda); --batch-size is the global batch")
    add_threads_option(parser)
    add_json_option(parser)
    parser.set_defaults(func=run_train)


def run_train(args: argparse.Namespace) -> int:
    import dataclasses

    from mgpi_agent.config import TRAIN_PRESETS
    from mgpi_agent.train import result_summary, train

    apply_threads(args)
    config = from_args(args, TRAIN_PRESETS[args.preset])
    if args.distributed:  # one run over the processes torchrun started
        from mgpi_agent.distributed import session

        with session(config.device) as (device, main):
            local = dataclasses.replace(config, device=str(device), progress=config.progress and main)
            result = train(local, args.demos, fold=args.fold)
        if not main:
            return 0
    else:
        result = train(config, args.demos, fold=args.fold)
    if result.test_metrics is not None:
        m = result.test_metrics
        print(f"test: mAP {m['map']:.4f}  CE {m['cross_entropy']:.4f}  acc {m['accuracy']:.4f}  "
              f"expert CE {m['expert_cross_entropy']:.4f} (gap {m['gap_to_expert']:.4f})")
    report_json(args, result_summary(result))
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
    parser.add_argument("--layout-source", default=None,
                        help="only the episodes of this layout source (a table cell trained on one: --fold needs it)")
    parser.add_argument("--device", default="auto", help="torch device; auto = cuda if available, else cpu")
    parser.add_argument("--confusion-png", default=None, help="save the confusion matrix as this figure (.png, .pdf or .svg)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_json_option(parser)
    parser.set_defaults(func=run_evaluate)


def run_evaluate(args: argparse.Namespace) -> int:
    from mgpi_agent.experiments import evaluate_checkpoint

    if args.batch_size < 1:
        raise ValueError(f"--batch-size must be >= 1, got {args.batch_size}")
    if args.confusion_png is not None:  # before the evaluation, not after it
        check_figure_path(args.confusion_png, "--confusion-png")

    metrics = evaluate_checkpoint(
        args.checkpoint, args.demos, fold=args.fold, n_neighbours=args.neighbours,
        history=args.history, batch_size=args.batch_size, device=args.device, layout_source=args.layout_source,
        confusion_png=args.confusion_png, progress=not args.no_progress,
    )
    print(f"{metrics['architecture']} on {metrics['n_samples']:,} {metrics['scenario']} samples: "
          f"mAP {metrics['map']:.4f}  CE {metrics['cross_entropy']:.4f}  acc {metrics['accuracy']:.4f}  "
          f"expert CE {metrics['expert_cross_entropy']:.4f} (gap {metrics['gap_to_expert']:.4f})")
    report_json(args, metrics)
    return 0


# --------------------------------------------------------------------------- tables


def add_tables(subparsers: argparse._SubParsersAction) -> None:
    from mgpi_agent.experiments import PER_CELL, TablesConfig
    from mgpi_agent.launch import add_launch_options

    parser = subparsers.add_parser(
        "tables", formatter_class=Formatter, help="regenerate the paper's Tables 1, 2 and A1, A2",
        description="Two-fold cross-validated action prediction over models x J (x H), as "
        "Markdown. Runs are stored under --out and resumed/reused.",
    )
    parser.add_argument("--demos", required=True, help="demonstration folder (both scenarios)")
    parser.add_argument("--out", required=True, help="folder of the runs, tables.md and tables.json")
    add_options(parser, TablesConfig, TablesConfig(), exclude=PER_CELL)
    add_launch_options(parser)  # cells run through the launcher
    add_json_option(parser)
    parser.set_defaults(func=run_tables)


def run_tables(args: argparse.Namespace) -> int:
    from mgpi_agent.experiments import TablesConfig
    from mgpi_agent.grids import run_tables as run_table_cells
    from mgpi_agent.launch import GridError, launch_config

    try:
        payload = run_table_cells(args.demos, from_args(args, TablesConfig()), args.out, launch_config(args))
    except GridError as error:  # the finished cells' tables still printed and saved, then the failures
        if error.payload is not None:
            print(error.payload["markdown"])
            report_json(args, error.payload)
        raise
    print(payload["markdown"])
    report_json(args, payload)
    return 0


def add_kpm_map(subparsers: argparse._SubParsersAction) -> None:
    from mgpi_agent.kpm_map import add_kpm_map as add

    add(subparsers)


def add_rollout(subparsers: argparse._SubParsersAction) -> None:
    from mgpi_agent.rollout import add_rollout as add

    add(subparsers)


def add_dagger(subparsers: argparse._SubParsersAction) -> None:
    from mgpi_agent.dagger import add_dagger as add

    add(subparsers)


def add_run(subparsers: argparse._SubParsersAction) -> None:
    from mgpi_agent.quickstart import add_run as add

    add(subparsers)


def add_groups(subparsers: argparse._SubParsersAction) -> None:
    from mgpi_agent.groups.commands import add_groups as add

    add(subparsers)


#: Subcommand name -> builder. Adding a subcommand: write ``add_x`` (which sets ``func``), register it here.
SUBCOMMANDS: dict[str, Callable[[argparse._SubParsersAction], None]] = {
    "simulate": add_simulate,
    "train": add_train,
    "evaluate": add_evaluate,
    "tables": add_tables,
    "kpm-map": add_kpm_map,
    "groups": add_groups,
    "rollout": add_rollout,
    "dagger": add_dagger,
    "run": add_run,
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``mgpi`` parser; with ``command`` (a name of :data:`SUBCOMMANDS`) only that
    subcommand is built, so that ``mgpi groups ...`` does not import torch to say what it does."""
    parser = argparse.ArgumentParser(
        prog="mgpi", formatter_class=Formatter,
        description="MGpi (AAMAS 2020): expert demonstrations, behaviour cloning, evaluation.",
    )
    parser.add_argument("--debug", action="store_true",
                        help="show the Python traceback of an error instead of one line")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, add in SUBCOMMANDS.items():
        if command is None or name == command:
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
_MESSAGE_CHARS = 1200


def describe_error(error: BaseException) -> str:
    """One line that says what is wrong and with which file or option (a message of several
    lines is joined into one, so that none of its details is lost)."""
    text = _cli.with_flags(_describe(error))
    lines = [line.strip() for line in text.splitlines() if line.strip()] or [type(error).__name__]
    joined = lines[0]
    for line in lines[1:]:
        joined += (" " if joined.endswith((":", ",", "(")) else "; ") + line
    if len(joined) > _MESSAGE_CHARS:
        joined = joined[: _MESSAGE_CHARS - 3].rstrip() + "..."
    return joined


def _describe(error: BaseException) -> str:
    where = _file_in_traceback(error)
    if isinstance(error, OSError) and error.filename:
        hints = {
            PermissionError: "check its permissions, or write somewhere else",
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


def _check_json_path(args: argparse.Namespace) -> None:
    """Refuse a ``--json`` file (or an ``--out`` that names a file, ``out_is_file``) that
    cannot be written before the work, not after it."""
    path = getattr(args, "json", None)
    if path:
        check_writable_file(path, "--json")
    out = getattr(args, "out", None)
    if getattr(args, "out_is_file", False) and out:
        check_writable_file(out, "--out")


def _check_device(args: argparse.Namespace) -> None:
    """Refuse an unusable ``--device`` (or ``--rollout-device``) before any data is loaded, in
    every command that takes one (``tables`` and ``dagger`` keep it as ``train.device``)."""
    for dest, flag in (("device", "--device"), ("train.device", "--device"), ("rollout_device", "--rollout-device")):
        device = getattr(args, dest, None)
        if isinstance(device, str):
            from mgpi_agent.devices import (  # torch: only for commands with a device
                DeviceError,
                resolve_device,
            )

            try:
                resolve_device(device)
            except DeviceError as error:
                raise DeviceError(str(error).replace("--device", flag, 1)) from None


def _check_folders(args: argparse.Namespace) -> None:
    """An empty ``--out`` (``--out ""``) would write a job's folders into the current one."""
    for dest in ("out", "out_dir", "work"):
        value = getattr(args, dest, None)
        if isinstance(value, str | os.PathLike) and not os.fspath(value).strip():
            raise ValueError(f"--{dest.replace('_', '-')}: an empty path; give a folder")


def main(argv: Sequence[str] | None = None) -> int:
    """Run one ``mgpi`` command; a user's mistake prints one line to stderr and returns 2.

    ``mgpi --debug ...`` (the flag may stand anywhere) re-raises instead, with the traceback.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    rest = [a for a in argv if a != "--debug"]  # a global flag, also accepted after the command
    command = rest[0] if rest and rest[0] in SUBCOMMANDS else None  # else: the whole parser's help or error
    try:  # building the parser imports the command's modules: seconds in which Ctrl-C may come
        args = build_parser(command).parse_args(["--debug", *rest] if debug else rest)
    except KeyboardInterrupt:
        if debug:
            raise
        print(f"mgpi {command}: interrupted" if command else "mgpi: interrupted", file=sys.stderr)
        return 130
    previous = _terminate_as_interrupt()
    try:
        _check_device(args)
        _check_folders(args)
        _check_json_path(args)
        return int(args.func(args) or 0)
    except (KeyboardInterrupt, Terminated) as stop:
        if debug:
            raise
        terminated = isinstance(stop, Terminated)
        print(f"{_command_name(args)}: {'terminated' if terminated else 'interrupted'}", file=sys.stderr)
        return 143 if terminated else 130
    except USER_ERRORS as error:
        if debug:
            raise
        print(f"{_command_name(args)}: error: {describe_error(error)} (mgpi --debug shows the traceback)",
              file=sys.stderr)
        return 2
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _command_name(args: argparse.Namespace) -> str:
    """``mgpi COMMAND`` (``mgpi groups ACTION`` for the groups' actions), as argparse names it."""
    action = getattr(args, "action", None) if args.command == "groups" else None
    return f"mgpi {args.command}" + (f" {action}" if isinstance(action, str) else "")


class Terminated(BaseException):
    """SIGTERM (``kill``, a scheduler's time limit) raised where the command is, so that it
    unwinds as Ctrl-C does: temporary files removed, a grid's workers stopped, one line said."""


def _terminate_as_interrupt() -> Any:
    """Make SIGTERM raise :class:`Terminated`; the previous handler (``None`` off the main thread)."""
    def stop(_signum: int, _frame: Any) -> None:
        raise Terminated

    try:
        return signal.signal(signal.SIGTERM, stop)
    except ValueError:  # not the main thread: leave signals alone
        return None


if __name__ == "__main__":
    sys.exit(main())
