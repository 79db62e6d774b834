"""One way to write a file: :func:`atomic_write`.

Every result file of the project (episodes, manifests, checkpoints, logs, reports,
figures) goes through it, so that each one

- appears whole or not at all (written to a temporary file in the same folder, flushed,
  ``fsync``-ed, then moved over the target with :func:`os.replace`);
- gets the same permissions, ``0644`` (``tempfile.mkstemp`` alone gives ``0600``);
- leaves no temporary file behind when the writing fails;
- and cleans the temporary files a killed run left next to the same target: a
  temporary file's name carries the id of the process that made it
  (``.NAME.PID.RANDOM.tmp``), and one whose process is gone is removed on the next write.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

__all__ = ["FILE_MODE", "atomic_path", "atomic_write", "folder_relative", "remove_stale_temporaries", "write_json",
           "write_text"]

#: Permissions of every file written (owner read/write, everyone read).
FILE_MODE = 0o644
_SUFFIX = ".tmp"


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def remove_stale_temporaries(path: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporary files of ``path`` left by processes that no longer run."""
    path = Path(path)
    removed = []
    if not path.parent.is_dir():
        return removed
    for candidate in path.parent.glob(f".{path.name}.*{_SUFFIX}*"):
        # .NAME.PID.RANDOM.tmp, or .NAME.PID.RANDOM.tmp.SUFFIX from atomic_path
        parts = candidate.name[len(path.name) + 2 :].split(".")
        if len(parts) < 3 or not parts[0].isdigit() or parts[2] != _SUFFIX[1:]:
            continue
        pid = int(parts[0])
        if pid != os.getpid() and not _process_alive(pid):
            candidate.unlink(missing_ok=True)
            removed.append(candidate)
    return removed


def _temporary_for(path: Path, suffix: str = "") -> Path:
    """A new temporary file next to ``path`` (the stale ones of killed runs removed first)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path)
    descriptor, name = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=_SUFFIX + suffix, dir=path.parent)
    os.close(descriptor)
    return Path(name)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path next to ``path`` for writers that want a file name (matplotlib,
    imageio); on a clean exit the file replaces ``path`` (mode 0644), on an exception it
    is removed and ``path`` is left as it was. The temporary name ends with ``path``'s
    suffix, so writers that pick a format from the name still work."""
    path = Path(path)
    temporary = _temporary_for(path, path.suffix)
    try:
        yield temporary
        os.chmod(temporary, FILE_MODE)
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "wb", encoding: str | None = None) -> Iterator[IO[Any]]:
    """Open a temporary file for ``path``; on a clean exit it replaces ``path`` (mode 0644).

    ``mode`` is ``"wb"`` (bytes) or ``"w"`` (text, ``encoding`` default UTF-8). The
    parent folder is created. On an exception the temporary file is removed and
    ``path`` is left as it was.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_write mode must be 'wb' or 'w', got {mode!r}")
    path = Path(path)
    temporary = _temporary_for(path)
    try:
        text = {"encoding": encoding or "utf-8"} if mode == "w" else {}
        with open(temporary, mode, **text) as handle:
            os.fchmod(handle.fileno(), FILE_MODE)
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


def write_text(path: str | os.PathLike[str], text: str) -> Path:
    """``text`` to ``path`` (UTF-8) through :func:`atomic_write`."""
    with atomic_write(path, "w") as handle:
        handle.write(text)
    return Path(path)


def write_json(path: str | os.PathLike[str], payload: Any) -> Path:
    """``payload`` as indented, key-sorted JSON to ``path`` through :func:`atomic_write`."""
    return write_text(path, json.dumps(payload, indent=2, sort_keys=True) + "\n")


def folder_relative(path: str | os.PathLike[str], folder: str | os.PathLike[str]) -> str | None:
    """``path`` relative to ``folder`` (POSIX separators) when it lies inside it, else ``None``:
    how a folder's records name its own files, so that a copied or moved folder names its copies."""
    try:
        return Path(path).resolve().relative_to(Path(folder).resolve()).as_posix()
    except (ValueError, OSError):
        return None


def check_writable_file(path: str | os.PathLike[str], what: str) -> Path:
    """``path`` if a file can be written there (the folders it needs made), else a clear
    error naming ``what`` (e.g. ``"--json"``): checked before the work, not after it."""
    target = Path(os.path.abspath(os.fspath(path)))
    if not os.fspath(path):
        raise ValueError(f"{what}: an empty path; give a file name")
    if target.is_dir():
        raise ValueError(f"{what} {path} names a folder; give a file name")
    folder = target.parent
    while not folder.exists() and folder.parent != folder:
        folder = folder.parent  # the folders a write would create start at the first that exists
    if not folder.is_dir():
        raise ValueError(f"{what} {path}: {folder} is a file, not a folder; choose another path")
    if not os.access(folder, os.W_OK):
        raise ValueError(f"{what} {path}: the folder {folder} is not writable; choose another path")
    return Path(path)


#: The file types a figure is written as, by the path's suffix (matplotlib's own writers).
FIGURE_FORMATS = ("png", "pdf", "svg")


def check_figure_path(path: str | os.PathLike[str], what: str) -> Path:
    """``path`` if a figure can be written there: a writable file whose suffix names one of
    :data:`FIGURE_FORMATS` (a ``.pdf`` written as PNG bytes would open nowhere)."""
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in FIGURE_FORMATS:
        raise ValueError(f"{what} {path}: a figure is written as {', '.join('.' + f for f in FIGURE_FORMATS)} "
                         f"(by its suffix), not {'.' + suffix if suffix else 'a file with no suffix'}")
    return check_writable_file(path, what)


def save_figure(figure: Any, path: str | os.PathLike[str], dpi: int, what: str = "figure") -> Path:
    """Write a matplotlib ``figure`` atomically, in the format its suffix names (:func:`check_figure_path`)."""
    path = check_figure_path(path, what)
    with atomic_write(path) as handle:
        figure.savefig(handle, format=path.suffix.lower().lstrip("."), dpi=dpi)
    return path

