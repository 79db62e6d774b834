"""Initial layouts of a scene: who stands where, facing which way, in which group.

:func:`make_layout_source` turns what a user asks for into a :class:`LayoutSource`:
procedural scenes (the default), one of the public data sets, the three pooled, a
folder of ``.mat`` files, or layouts the user built in memory. See ``docs/layouts.md``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

from social_party_env.layouts.datasets import (
    AUTO_SCALE,
    DATA_ENV_VAR,
    DATASET_NAMES,
    DATASET_SCALES,
    ConcatLayouts,
    DatasetLayouts,
    _positive_number,
)
from social_party_env.layouts.layout import Layout
from social_party_env.layouts.procedural import ProceduralLayouts, ProceduralParams
from social_party_env.layouts.source import InMemoryLayouts, LayoutSource

__all__ = [
    "DATA_ENV_VAR",
    "DATASET_NAMES",
    "DATASET_SCALES",
    "LAYOUT_NAMES",
    "ConcatLayouts",
    "DatasetLayouts",
    "InMemoryLayouts",
    "Layout",
    "LayoutSource",
    "ProceduralLayouts",
    "ProceduralParams",
    "make_layout_source",
    "split_folder_scale",
]

LAYOUT_NAMES: tuple[str, ...] = ("procedural", "procedural-wide", *DATASET_NAMES, "real")
"""The names :func:`make_layout_source` knows."""


def _looks_like_path(text: str) -> bool:
    return (
        os.sep in text
        or (os.altsep is not None and os.altsep in text)
        or text.startswith(("~", "."))
        or os.path.isdir(text)
    )


def split_folder_scale(source: str) -> tuple[str, float | str | None]:
    """``"PATH@SCALE"`` as ``(PATH, SCALE)``: a folder source string may end in ``@`` and the
    folder's units per metre (``@100`` for centimetres) or ``@auto`` (read from how far people
    stand apart), so that one string -- a command-line argument, a manifest entry, an episode's
    ``layout_source`` -- says both where the layouts are and how to read them. Without it,
    ``(source, None)``: the folder is in metres.

    Raises:
        ValueError: a scale that is neither a positive number nor ``auto``.
    """
    path, sep, scale = source.rpartition("@")
    if os.path.isdir(source) or not sep or not path or os.sep in scale or (os.altsep is not None and os.altsep in scale):
        return source, None  # no "@", or an "@" inside the path itself
    if scale == AUTO_SCALE:
        return path, scale
    try:
        value = float(scale)
    except ValueError:
        value = None
    if not _positive_number(value):  # the rule DatasetLayouts applies to its scale
        raise ValueError(f"layout source {source!r}: after '@' give the folder's units per metre (a positive "
                         f"number, e.g. {path}@100 for centimetres) or 'auto', not {scale!r}")
    return path, value


def make_layout_source(
    layouts: str
    | os.PathLike[str]
    | Sequence[Layout]
    | Layout
    | LayoutSource
    | None = "procedural",
    data_dir: str | os.PathLike[str] | None = None,
    seed: int = 0,
) -> LayoutSource:
    """Resolve ``layouts`` to a :class:`LayoutSource`.

    Args:
        layouts: ``"procedural"`` (default; :class:`ProceduralLayouts` with ``seed``),
            ``"procedural-wide"`` (the same with ``variety="wide"``: each scene draws its
            own density, group sizes, spacing and orientation noise),
            ``"synthetic"``, ``"coffee_break"``, ``"cocktail_party"`` (a public data set,
            :class:`DatasetLayouts`), ``"real"`` (the three pooled in that order, a
            :class:`ConcatLayouts` whose layouts keep their own ``source`` name), a folder
            path (``str`` with a path separator or an existing folder, or any
            ``os.PathLike``) holding ``features.mat`` + ``groundtruth.mat`` in metres, or,
            as ``"PATH@SCALE"``, in SCALE units per metre (``@100``: centimetres; ``@auto``:
            read from the spacing; :func:`split_folder_scale`), a
            sequence of :class:`Layout` (or one), or an object that already satisfies
            :class:`LayoutSource` (returned as is). ``None`` means ``"procedural"``.
        data_dir: folder of the public data sets; else ``$SOCIAL_PARTY_DATA``.
        seed: seed of the procedural scenes.

    Raises:
        ValueError: an unknown name (the message lists the valid ones), an empty sequence.
        TypeError: anything else.
    """
    if layouts is None:
        layouts = "procedural"
    if isinstance(layouts, str):
        if layouts == "procedural":
            return ProceduralLayouts(seed=seed)
        if layouts == "procedural-wide":
            return ProceduralLayouts(seed=seed, variety="wide")
        if layouts in DATASET_NAMES:
            return DatasetLayouts(layouts, data_dir)
        if layouts == "real":
            return ConcatLayouts([DatasetLayouts(n, data_dir) for n in DATASET_NAMES], name="real")
        folder, scale = split_folder_scale(layouts)
        if _looks_like_path(folder):
            return DatasetLayouts(folder, scale=scale)
        raise ValueError(
            f"unknown layout source {layouts!r}: use one of {', '.join(map(repr, LAYOUT_NAMES))}, "
            "a folder path holding features.mat + groundtruth.mat, a sequence of Layout, "
            "or a LayoutSource"
        )
    if isinstance(layouts, os.PathLike):
        return DatasetLayouts(layouts)
    if isinstance(layouts, Layout):
        return InMemoryLayouts([layouts])
    if isinstance(layouts, LayoutSource):
        return layouts
    if isinstance(layouts, Sequence):
        return InMemoryLayouts(layouts)
    raise TypeError(
        f"cannot make a layout source from a {type(layouts).__name__}: pass a name "
        f"({', '.join(LAYOUT_NAMES)}), a folder path, a sequence of Layout or a LayoutSource"
    )
