"""Command-line options made from dataclasses: each option is declared once, as a field.

A config dataclass declares its options as fields with a docstring under each (the
convention of CleanRL's ``Args``); :func:`add_options` turns them into ``argparse``
options (``--field-name``, the docstring as help, the default of a preset shown) and
:func:`from_args` turns the parsed namespace back into the dataclass, starting from a
preset and replacing only the options given. A field's ``metadata`` may set other
flags (``flags=("-J", "--neighbours")``), ``choices``, ``required``, ``metavar`` or
the ``type`` that parses the text (see :func:`cli`). :func:`options_markdown` renders the same declarations for the docs,
so ``--help`` and ``docs/`` cannot drift apart.

This module imports nothing of ``mgpi_agent``: every subcommand module can use it.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import inspect
import re
import textwrap
import types
import typing
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

from social_party_env._io import write_json

__all__ = [
    "Formatter",
    "add_json_option",
    "add_options",
    "cli",
    "csv_ints",
    "csv_strs",
    "distinct",
    "field_docs",
    "seed_list",
    "from_args",
    "options_markdown",
    "report_json",
]


class Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows every option's default, except for required options and unset (``None``) ones."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.required or action.default is None or action.default is argparse.SUPPRESS:
            return action.help or ""
        return super()._get_help_string(action)


def csv_ints(text: str) -> tuple[int, ...]:
    """``"2,4,8"`` -> ``(2, 4, 8)``."""
    try:
        return tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from error


def csv_strs(text: str) -> tuple[str, ...]:
    """``"a, b"`` -> ``("a", "b")``."""
    return tuple(part.strip() for part in text.split(",") if part.strip())


def distinct(parse: Any) -> Any:
    """``parse`` of a comma-separated list whose values must differ (a grid's seeds, Js,
    scenarios: a repeat would count one run twice in a mean and its spread)."""
    def parse_distinct(text: str) -> tuple[Any, ...]:
        values = parse(text)
        repeated = sorted({v for v in values if values.count(v) > 1}, key=str)
        if repeated:
            raise argparse.ArgumentTypeError(f"{', '.join(map(str, repeated))} given more than once in {text!r}")
        return values

    parse_distinct.__name__ = getattr(parse, "__name__", "list")  # argparse names the type in its errors
    return parse_distinct


def seed_list(text: str) -> tuple[int, ...]:
    """``"N"`` -> seeds ``0 .. N-1``; ``"a,b,c"`` -> those seeds (each once)."""
    if "," in text:
        return distinct(csv_ints)(text)
    try:
        count = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seeds N (seeds 0..N-1) or a comma-separated "
                                         f"list of seeds, got {text!r}") from None
    if count < 1:
        raise argparse.ArgumentTypeError(f"expected at least one seed, got {text!r}")
    return tuple(range(count))


def add_threads_option(parser: argparse.ArgumentParser) -> None:
    """``--threads`` (default 1), the torch CPU threads of a command that trains: the weights'
    last bits depend on them (a sum split over other threads rounds otherwise), so one thread,
    the default, gives the same weights run after run, and a run resumes with the threads it
    started with (docs/scale.md)."""
    from social_party_env.scoring import positive_int

    parser.add_argument("--threads", type=positive_int, default=1,
                        help="torch CPU threads (the same threads give the same weights, bit for bit)")


def apply_threads(args: argparse.Namespace) -> None:
    """Set torch's CPU threads to ``args.threads``."""
    import torch

    torch.set_num_threads(args.threads)


def add_json_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", metavar="PATH", default=None,
                        help="also write the reported numbers to this JSON file (atomically)")


def report_json(args: argparse.Namespace, payload: Any) -> None:
    """Write ``payload`` to ``--json`` when it was given."""
    if getattr(args, "json", None):
        write_json(args.json, payload)


def cli(*flags: str, choices: Sequence[Any] | None = None, required: bool = False,
        metavar: str | None = None, type: Any = None) -> dict[str, Any]:  # noqa: A002 (argparse's name)
    """``field(metadata=cli("-J", "--neighbours"))``: how a field appears on the command line.

    ``type``: the function that parses the option's text, when the field's type alone does
    not say (``seed_list``: ``5`` means seeds 0..4).
    """
    return {"cli": {"flags": flags, "choices": choices, "required": required, "metavar": metavar,
                    "type": type}}


# --------------------------------------------------------------------------- declarations


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """The docstring under each field of dataclass ``cls`` (read from its source)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        body = ast.parse(textwrap.dedent(inspect.getsource(klass))).body[0].body
        for statement, following in zip(body, body[1:]):
            if (isinstance(statement, ast.AnnAssign) and isinstance(statement.target, ast.Name)
                    and isinstance(following, ast.Expr) and isinstance(following.value, ast.Constant)
                    and isinstance(following.value.value, str)):
                docs[statement.target.id] = inspect.cleandoc(following.value.value)
    return docs


def _plain(doc: str) -> str:
    """One line of help from a field docstring (``code`` marks and roles dropped)."""
    text = re.sub(r":\w+:`~?([^`]+)`", r"\1", doc)
    return " ".join(text.replace("``", "").split())


@dataclasses.dataclass(frozen=True)
class _Option:
    path: tuple[str, ...]  # field names from the outer dataclass down
    field: dataclasses.Field
    kind: Any  # the resolved type
    doc: str
    owner: str  # the name of the dataclass the field belongs to

    @property
    def dest(self) -> str:
        return ".".join(self.path)

    @property
    def flags(self) -> tuple[str, ...]:
        declared = self.field.metadata.get("cli", {}).get("flags") or ()
        return tuple(declared) or ("--" + self.path[-1].replace("_", "-"),)

    def setting(self, key: str) -> Any:
        return self.field.metadata.get("cli", {}).get(key)


def _options(cls: type, exclude: frozenset[str], prefix: tuple[str, ...] = ()) -> Iterator[_Option]:
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    for item in dataclasses.fields(cls):
        path = (*prefix, item.name)
        if ".".join(path) in exclude or not item.init:
            continue
        kind = hints[item.name]
        if dataclasses.is_dataclass(kind):
            yield from _options(kind, exclude, path)
        else:
            yield _Option(path, item, kind, docs.get(item.name, ""), cls.__name__)


def _value_at(config: Any, path: Sequence[str]) -> Any:
    for name in path:
        config = getattr(config, name)
    return config


def _converter(kind: Any) -> tuple[Any, bool]:
    """(argparse ``type``, whether ``None`` is allowed) of a field type."""
    optional = False
    if isinstance(kind, types.UnionType) or typing.get_origin(kind) is typing.Union:
        members = [k for k in typing.get_args(kind) if k is not type(None)]
        optional = len(members) < len(typing.get_args(kind))
        kind = members[0]
    if typing.get_origin(kind) is tuple:  # a config's lists are sets of values: each given once
        element = typing.get_args(kind)[0]
        return distinct(csv_ints if element is int else csv_strs), optional
    return kind, optional


def _or_none(convert: Any) -> Any:
    def parse(text: str) -> Any:
        return None if text.strip().lower() == "none" else convert(text)

    parse.__name__ = getattr(convert, "__name__", "value")  # argparse names the type in its errors
    return parse


def _shown(value: Any) -> str:
    if isinstance(value, tuple):
        return ",".join(str(v) for v in value) or "''"
    return "unset" if value is None else str(value)


#: ``"TrainConfig.epochs" -> "--epochs"``: the options :func:`add_options` made, so that an
#: error naming a config field can name the option too (:func:`with_flags`).
_FLAGS: dict[str, str] = {}


def with_flags(message: str) -> str:
    """``message`` with each ``SomeConfig.field`` it names followed by its option, e.g.
    ``TrainConfig.epochs (--epochs) must be ...``, for the options built in this process."""
    def named(match: re.Match[str]) -> str:
        flag = _FLAGS.get(match.group(0))
        return f"{match.group(0)} ({flag})" if flag and not message[match.end():].startswith(f" ({flag})") \
            else match.group(0)

    return re.sub(r"\b[A-Z]\w*Config\.\w+\b", named, message)


def add_options(parser: argparse.ArgumentParser, cls: type, defaults: Any,
                exclude: Sequence[str] = (), required: Sequence[str] = ()) -> None:
    """Add an option per field of ``cls`` (nested dataclass fields too, by their own names).

    ``defaults``: the instance whose values ``--help`` shows (a preset). Options left
    out of the command line are absent from the namespace, so :func:`from_args` keeps the
    preset's value. ``exclude``: dotted field paths (``"train.out_dir"``) not offered;
    ``required``: field paths that must be given here.
    """
    for option in _options(cls, frozenset(exclude)):
        _FLAGS[f"{option.owner}.{option.path[-1]}"] = option.flags[-1]
        default = _value_at(defaults, option.path)
        help_text = _plain(option.doc).replace("%", "%%")
        must = bool(option.setting("required")) or option.dest in required
        if not must:
            help_text += f" (default: {_shown(default)})".replace("%", "%%")
        common = {"dest": option.dest, "default": argparse.SUPPRESS, "help": help_text}
        if option.kind is bool:
            parser.add_argument(*option.flags, action=argparse.BooleanOptionalAction, **common)
            continue
        convert, optional = _converter(option.kind)
        convert = option.setting("type") or convert
        if optional:  # an option that may be unset takes 'none' for it (e.g. --fold none: every layout)
            convert = _or_none(convert)
            help_text += " ('none' unsets it)"
        parser.add_argument(*option.flags, type=convert, choices=option.setting("choices"),
                            required=must,
                            metavar=option.setting("metavar") or option.path[-1].upper(), **common)


def from_args(args: argparse.Namespace, base: Any) -> Any:
    """``base`` with the options given on the command line replaced (nested fields too)."""
    return _replace(base, vars(args), ())


def _replace(config: Any, given: Mapping[str, Any], prefix: tuple[str, ...]) -> Any:
    changes: dict[str, Any] = {}
    hints = typing.get_type_hints(type(config))
    for item in dataclasses.fields(config):
        path = (*prefix, item.name)
        if dataclasses.is_dataclass(hints[item.name]):
            inner = _replace(getattr(config, item.name), given, path)
            if inner is not getattr(config, item.name):
                changes[item.name] = inner
        elif ".".join(path) in given:
            changes[item.name] = given[".".join(path)]
    return dataclasses.replace(config, **changes) if changes else config


def options_markdown(cls: type, defaults: Any, exclude: Sequence[str] = ()) -> str:
    """A Markdown table of the options :func:`add_options` makes (for ``docs/``)."""
    lines = ["| option | default | meaning |", "|---|---|---|"]
    for option in _options(cls, frozenset(exclude)):
        flags = option.flags
        if option.kind is bool:
            flags = tuple(f"{f} / --no-{f[2:]}" for f in flags if f.startswith("--"))
        default = "required" if option.setting("required") else f"`{_shown(_value_at(defaults, option.path))}`"
        flag_text = ", ".join(f"`{f}`" for f in flags)
        lines.append(f"| {flag_text} | {default} | {_plain(option.doc)} |")
    return "\n".join(lines)
