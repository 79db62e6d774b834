from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

REPO = Path(__file__).resolve().parents[1]


def data_dir() -> str | None:
    """The real data sets' folder, from SOCIAL_PARTY_DATA, or None."""
    path = os.environ.get("SOCIAL_PARTY_DATA")
    return path if path and Path(path).is_dir() else None


@pytest.fixture
def datasets_dir() -> str:
    path = data_dir()
    if path is None:
        pytest.skip("set SOCIAL_PARTY_DATA to the data sets folder to run this test")
    return path
