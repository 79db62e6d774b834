"""Where an env's layouts come from: an indexable collection of :class:`Layout`."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from social_party_env.layouts.layout import Layout


@runtime_checkable
class LayoutSource(Protocol):
    """A finite, indexable collection of layouts.

    ``source[k]`` is deterministic (the same layout every time), ``len(source)``
    is the number of layouts, and ``max_agents`` bounds ``source[k].n_agents``
    for every ``k``: the env sizes ``possible_agents`` from it.
    """

    name: str

    def __len__(self) -> int: ...

    def __getitem__(self, index: int) -> Layout: ...

    @property
    def max_agents(self) -> int: ...


class InMemoryLayouts:
    """Layouts the user brings as objects: a sequence of :class:`Layout`."""

    def __init__(self, layouts: Sequence[Layout], name: str = "custom") -> None:
        self._layouts = list(layouts)
        if not self._layouts:
            raise ValueError("a layout source needs at least one layout, got an empty sequence")
        for i, layout in enumerate(self._layouts):
            if not isinstance(layout, Layout):
                raise TypeError(
                    f"layouts[{i}] is a {type(layout).__name__}, expected social_party_env.Layout"
                )
            if (layout.source, layout.index) == ("custom", 0):  # no provenance given: its place here
                self._layouts[i] = dataclasses.replace(layout, source=name, index=i)
        self.name = name

    def __len__(self) -> int:
        return len(self._layouts)

    def __getitem__(self, index: int) -> Layout:
        index = int(index)
        if not 0 <= index < len(self._layouts):
            raise IndexError(
                f"layout index {index} out of range for {self.name!r} ({len(self)} layouts)"
            )
        return self._layouts[index]

    @property
    def max_agents(self) -> int:
        return max(layout.n_agents for layout in self._layouts)


def sample_index(source: LayoutSource, rng: np.random.Generator) -> int:
    """Draw a layout index uniformly with the env's generator."""
    return int(rng.integers(len(source)))
