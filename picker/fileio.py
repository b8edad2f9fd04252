"""Atomic file writes that keep the previous version as a backup."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path


def atomic_write_bytes(path: str | Path, data: bytes, *, backup: bool = False) -> Path | None:
    """Write ``data`` to ``path`` so that readers see the old file or the new one, never half.

    Args:
        path: destination.
        data: the full new contents.
        backup: keep the previous file as ``<path>.bak`` (returned) before replacing it.

    Returns:
        The backup's path when one was made, else None.
    """
    path = Path(path)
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
