from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

REPO = Path(__file__).resolve().parents[1]
DATASET_SOURCES = ("synthetic", "coffee_break", "cocktail_party")
NO_DATA = "set SOCIAL_PARTY_DATA to the data sets folder to run this test"


def data_dir() -> str | None:
    """The real data sets' folder, from SOCIAL_PARTY_DATA, or None."""
    path = os.environ.get("SOCIAL_PARTY_DATA")
    return path if path and Path(path).is_dir() else None


def needs_data(*values: object, id: str | None = None) -> object:
    """A parametrize case that needs the data sets: run with them, else a skip that says why.

    (Leaving such cases out of the list when the data are missing would hide them.)
    """
    return pytest.param(*values, id=id, marks=[pytest.mark.datasets, pytest.mark.skipif(data_dir() is None, reason=NO_DATA)])


def with_dataset_sources(sources: Iterable[str]) -> list[object]:
    """``sources`` followed by the three data-set layout sources, as :func:`needs_data` cases."""
    return [*sources, *(needs_data(name, id=name) for name in DATASET_SOURCES)]


@pytest.fixture
def datasets_dir() -> str:
    path = data_dir()
    if path is None:
        pytest.skip(NO_DATA)
    return path
