"""Atomic file and folder writes: the one place that writes through a temporary and a rename.

Everything mgdispatch writes for a user (workbooks, results, summaries, reports, benchmark JSON,
docs/performance.md) goes through :func:`atomic_write` (one file) or :func:`make_staging` +
:func:`swap_in` (a whole folder), so an interrupted run never leaves a half-written file or
folder where the user's old one was.  Temporary writers create 0600 files; the finished ones
get the permissions of an ordinary file under the user's umask (:func:`file_mode`).
"""
from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Callable

log = logging.getLogger(__name__)

#: Name tags of a folder being assembled and of the previous one renamed aside (hidden, beside the target).
TMP_TAG, OLD_TAG = ".tmp-", ".old-"


def umask() -> int:
    """The process umask (read without changing it for longer than the call)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def file_mode() -> int:
    """Permissions of a new ordinary file under the current umask (mkstemp makes 0600 files)."""
    return 0o666 & ~umask()


def ordinary_permissions(paths) -> None:
    """Give files written through temporaries the permissions of ordinary files."""
    mode = file_mode()
    for p in paths:
        os.chmod(p, mode)


def atomic_write(path: str | os.PathLike, write: Callable[[str], Any], suffix: str = ".tmp") -> Path:
    """Write a file through ``write(tmp_path)`` into a temporary file beside ``path``, then rename
    it into place: an interrupted write never leaves a half-written ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}-", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def write_text(path: str | os.PathLike, text: str) -> Path:
    """``text`` (UTF-8) into ``path``, atomically."""
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"), suffix=Path(path).suffix)


def write_json(path: str | os.PathLike, data: Any) -> Path:
    """``data`` as indented JSON (numpy numbers as floats) into ``path``, atomically."""
    return write_text(path, json.dumps(data, indent=2, default=float))


def make_staging(target: Path) -> Path:
    """An empty hidden folder next to ``target`` (same file system, so the final move is a rename).
    Raises OSError when the parent cannot be written (see :func:`why_unwritable`)."""
    parent = target.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}{TMP_TAG}", dir=parent))
    os.chmod(tmp, 0o777 & ~umask())  # mkdtemp makes it 0700; the result is an ordinary folder
    return tmp


def why_unwritable(folder: Path, exc: OSError) -> str:
    """The reason in words: which part of the path is a file, or lacks write permission."""
    p = folder
    while not p.exists() and p != p.parent:
        p = p.parent
    if p.exists() and not p.is_dir():
        return f"{p} is a file, not a folder"
    if p.is_dir() and not os.access(p, os.W_OK | os.X_OK):
        return f"no permission to create files in {p}"
    return f"{exc.strerror or exc} ({getattr(exc, 'filename', None) or folder})"


def swap_in(tmp: Path, target: Path) -> None:
    """Rename the old folder aside, the new one in, then delete the old one.  If the second
    rename fails the old folder is renamed back."""
    old = None
    if target.exists():
        old = target.parent / tmp.name.replace(TMP_TAG, OLD_TAG, 1)
        os.rename(target, old)
    try:
        os.rename(tmp, target)
    except BaseException:
        if old is not None:
            os.rename(old, target)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
        if old.exists():
            log.warning("could not delete the previous folder, renamed aside to %s", old)
