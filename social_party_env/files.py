"""Writing result files atomically, with the permissions an ordinary ``open()`` would give.

A file is written to a temporary sibling and moved into place with :func:`os.replace`, so
that its path never holds half a file, even when the writer is killed. ``tempfile.mkstemp``
creates its files with mode 0600; :func:`atomic_path` gives the finished file the mode of
a new file under the current umask (0644 under the usual umask 022), as ``open(path, "w")``
does, so that every result file of a run has the same permissions. The temporary file is
removed when writing fails.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


def _new_file_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path next to ``path``; on leaving the block it replaces ``path``.

    Write the file to the yielded path (keeping its suffix, so that writers that pick a
    format from the name still work). The parent folder is created if needed. If the block
    raises, the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    descriptor, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}")
    os.close(descriptor)
    temporary = Path(name)
    try:
        yield temporary
        os.chmod(temporary, _new_file_mode())
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns ``path``."""
    with atomic_path(path) as temporary:
        with open(temporary, "w", encoding="utf-8") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
    return Path(path)
