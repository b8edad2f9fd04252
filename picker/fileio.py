"""Atomic file writes that keep the previous version as a backup, and destination checks.

Writers call :func:`check_destination` before long work starts (a render, an alignment, a
hand-guided calibration), so a bad ``--out`` fails in a second, not after the work; the
write itself goes through :func:`atomic_write_bytes`, so readers see the old file or the new
one, never half. Every OS failure becomes an :class:`~picker.errors.OutputError` naming
the file.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterable
from pathlib import Path

from picker.errors import OutputError

__all__ = ["atomic_write_bytes", "atomic_write_text", "check_destination", "check_folder"]


def _os_problem(e: OSError) -> str:
    return e.strerror or str(e)


def _existing_ancestor(folder: Path) -> Path:
    p = folder
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_destination(
    path: str | Path, suffixes: Iterable[str] | None = None, *, what: str = "output"
) -> Path:
    """Check that ``path`` can be written, before the work that produces it starts.

    The nearest existing folder on the way must be a writable folder (missing folders below
    it are created on write); a trial file is made and removed there, because permission
    bits do not tell (root, read-only mounts).

    Args:
        path: the destination file.
        suffixes: accepted extensions, e.g. ``(".png",)`` (case-insensitive); None: any.
        what: how messages name the destination (``"--out"``).

    Returns:
        ``path`` as a Path.

    Raises:
        OutputError: naming the file and the problem.

    Example:
        >>> check_destination("frame.txt", (".png",), what="--out")
        Traceback (most recent call last):
            ...
        picker.errors.OutputError: --out frame.txt: expected a .png file name
    """
    path = Path(path)
    want = tuple(s.lower() for s in suffixes or ())
    if want and path.suffix.lower() not in want:
        raise OutputError(f"{what} {path}: expected a {' or '.join(want)} file name")
    if path.is_dir():
        raise OutputError(f"{what} {path}: is a folder, not a file")
    folder = _existing_ancestor(path.parent if str(path.parent) else Path("."))
    if not folder.is_dir():
        raise OutputError(f"{what} {path}: {folder} is a file, not a folder")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".picker-check.", dir=folder)
    except OSError as e:
        raise OutputError(f"{what} {path}: cannot write in {folder}: {_os_problem(e)}") from None
    os.close(fd)
    os.unlink(tmp)
    return path


def check_folder(path: str | Path, *, what: str = "output folder") -> Path:
    """Check that files can be written in the folder ``path`` (made on write if missing).

    Raises:
        OutputError: it is a file, or its nearest existing folder is not writable.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{what} {path}: is a file, not a folder")
    check_destination(path / "x", what=what)
    return path


def atomic_write_bytes(path: str | Path, data: bytes, *, backup: bool = False) -> Path | None:
    """Write ``data`` to ``path`` so that readers see the old file or the new one, never half.

    Args:
        path: destination.
        data: the full new contents.
        backup: keep the previous file as ``<path>.bak`` (returned) before replacing it.

    Returns:
        The backup's path when one was made, else None.

    Raises:
        OutputError: the file cannot be written (the previous one is left as it was).
    """
    path = Path(path)
    try:
        return _write(path, data, backup)
    except OSError as e:
        raise OutputError(f"cannot write {path}: {_os_problem(e)}") from e


def _write(path: Path, data: bytes, backup: bool) -> Path | None:
    path.parent.mkdir(parents=True, exist_ok=True)
    bak = None
    if backup and path.exists():
        bak = path.with_name(path.name + ".bak")
        shutil.copy2(path, bak)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    # mkstemp makes 0600 files; give the result the mode a plain open() would (umask).
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return bak


def atomic_write_text(path: str | Path, text: str, *, backup: bool = False) -> Path | None:
    """Text version of :func:`atomic_write_bytes` (UTF-8)."""
    return atomic_write_bytes(path, text.encode("utf-8"), backup=backup)
