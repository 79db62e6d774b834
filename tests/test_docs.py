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


def _documented_commands(text: str) -> list[list[str]]:
    """The ``mgpi`` command lines of a page's fenced code blocks, as argument lists: line
    continuations joined, ``$ `` prompts, comments, environment prefixes, redirections and
    shell chaining stripped, ``$NAME`` replaced by a literal ``NAME=value`` of the same block.
    A line with a placeholder (``...``, ``[--option X]``, an unresolved ``$NAME``) is left
    out; the pages write their other placeholders in brackets."""
    import re
    import shlex

    found = []
    for block in re.findall(r"```[a-z]*\n(.*?)```", text, flags=re.S):
        block = re.sub(r"\\\n\s*", " ", block)
        values = dict(re.findall(r"^\s*([A-Z][A-Z0-9_]*)=([^\s$;]+)\s*(?:#.*)?$", block, flags=re.M))
        for line in block.splitlines():
            line = line.strip().removeprefix("$ ")
            for part in re.split(r"\s*(?:&&|;|\|\|?)\s*", line):
                part = re.sub(r"^(?:(?:do|then|time|nohup|nice -n \d+|[A-Z_]+=\S+)\s+)+", "", part.strip())
                if not part.startswith("mgpi "):
                    continue
                part = re.sub(r"\s#.*$", "", part)
                part = re.sub(r"\$\{?([A-Z][A-Z0-9_]*)\}?", lambda m, known=values: known.get(m.group(1), m.group(0)),
                              part)
                if "..." in part or "[" in part or "$" in part:
                    continue
                words = shlex.split(part)[1:]
                cut = next((i for i, w in enumerate(words) if w.startswith((">", "2>", "&"))), len(words))
                found.append(words[:cut])
    return found


def test_every_documented_mgpi_command_parses() -> None:
    """Each ``mgpi`` command in a code block of the README and docs/ is accepted by the
    command's parser as written (options renamed or removed since the page was written
    fail here, not for the reader)."""
    import contextlib
    import io

    from mgpi_agent.cli import SUBCOMMANDS, build_parser

    pages = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
    parsed, refused = 0, []
    for page in pages:
        for words in _documented_commands(page.read_text()):
            if not words or words[0] not in SUBCOMMANDS:
                refused.append(f"{page.name}: mgpi {' '.join(words)} (no such command)")
                continue
            said = io.StringIO()
            try:
                with contextlib.redirect_stderr(said), contextlib.redirect_stdout(io.StringIO()):
                    build_parser(words[0]).parse_args(words)
                parsed += 1
            except SystemExit as stop:
                if stop.code:
                    refused.append(f"{page.name}: mgpi {' '.join(words)}\n    {said.getvalue().strip().splitlines()[-1]}")
                else:
                    parsed += 1  # --help
    assert not refused, "documented commands the parser refuses:\n" + "\n".join(refused)
    assert parsed >= 40, f"only {parsed} documented commands found: the extraction is out of date"
