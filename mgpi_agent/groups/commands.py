"""Placeholder: being written."""

from __future__ import annotations

import argparse


def add_groups(subparsers: argparse._SubParsersAction) -> None:  # pragma: no cover - replaced
    pass
