"""The documentation site builds with ``mkdocs build --strict`` (broken links, nav, API pages)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_docs_build_strict(tmp_path: Path) -> None:
    pytest.importorskip("mkdocs", reason="mkdocs is not installed (pip install -e '.[docs]')")
    pytest.importorskip("material", reason="mkdocs-material is not installed (pip install -e '.[docs]')")
    pytest.importorskip("mkdocstrings", reason="mkdocstrings is not installed (pip install -e '.[docs]')")
    site = tmp_path / "site"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    result = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert result.returncode == 0, f"mkdocs build --strict failed:\n{result.stdout}\n{result.stderr}"
    assert (site / "index.html").is_file()
    assert (site / "api" / "index.html").is_file()
    assert (site / "figures" / "party_frame.png").is_file()


def test_every_figure_the_docs_show_is_a_real_image() -> None:
    """Each image embedded in README.md and docs/*.md exists, decodes, and is not blank."""
    import re

    import imageio.v3 as iio
    import numpy as np

    pages = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
    shown = set()
    for page in pages:
        for target in re.findall(r"!\[[^\]]*\]\(([^)\s]+\.png)\)", page.read_text()):
            shown.add((page, (page.parent / target).resolve()))
    assert shown, "no embedded figure found: the pattern is out of date"
    for page, figure in sorted(shown):
        assert figure.is_file(), f"{page.name} shows {figure}, which is missing (python docs/make_figures.py)"
        pixels = iio.imread(figure)
        assert pixels.ndim == 3 and min(pixels.shape[:2]) >= 200, f"{figure.name}: {pixels.shape}"
        assert len(np.unique(pixels.reshape(-1, pixels.shape[-1]), axis=0)) > 16, f"{figure.name} is blank"
