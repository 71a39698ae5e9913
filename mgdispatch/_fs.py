"""Atomic file and folder writes: the one place that writes through a temporary and a rename.

Everything mgdispatch writes for a user (workbooks, results, summaries, reports, benchmark JSON,
docs/performance.md) goes through :func:`atomic_write` (one file) or :func:`make_staging` +
:func:`swap_in` (a whole folder), so an interrupted run never leaves a half-written file or
folder where the user's old one was.  Temporary writers create 0600 files; the finished ones
get the permissions of an ordinary file under the user's umask (:func:`file_mode`).

One writer at a time per output folder (a sweep's, an mpc run's) is :class:`FolderLock`'s.
"""
from __future__ import annotations

import errno
import json
import logging
import os
import re
import shutil
import socket
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

log = logging.getLogger(__name__)

#: Name tags of a folder being assembled and of the previous one renamed aside (hidden, beside the target).
TMP_TAG, OLD_TAG = ".tmp-", ".old-"

#: A temporary without a process id in its name (written before names carried one) is removed
#: by :func:`remove_stale` once untouched (mtime and ctime) for this long; a younger one is left
#: (its writer may still be running) and named in a warning.
STALE_AGE_S = 24 * 3600.0

_RANDOM = "[a-z0-9_]{8}"  # tempfile's random part (mkstemp, mkdtemp)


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
    remove_stale(path)
    fd, tmp = tempfile.mkstemp(prefix=_tmp_prefix(path), suffix=suffix, dir=path.parent)
    try:
        os.close(fd)
        write(tmp)
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def atomic_writes(writes: list[tuple[str | os.PathLike, Callable[[str], Any], str]]) -> list[Path]:
    """Several files as one: each ``(path, write, suffix)`` written through ``write(tmp_path)`` into a
    temporary beside its path, and only when every one is written are they renamed into place.  A
    failure (a full disk, an interruption) before that leaves every earlier file as it was, and
    removes the temporaries and the folders this call created for them (no empty folder)."""
    made: list[Path] = []
    tmps: list[tuple[str, Path]] = []
    try:
        for path, write, suffix in writes:
            path = Path(path)
            missing = [p for p in (path.parent, *path.parent.parents) if not p.exists()]
            path.parent.mkdir(parents=True, exist_ok=True)
            made += reversed(missing)
            remove_stale(path)
            fd, tmp = tempfile.mkstemp(prefix=_tmp_prefix(path), suffix=suffix, dir=path.parent)
            os.close(fd)
            tmps.append((tmp, path))
            write(tmp)
            os.chmod(tmp, file_mode())
        for tmp, path in tmps:
            os.replace(tmp, path)
    except BaseException:
        for tmp, _ in tmps:
            if os.path.exists(tmp):
                os.unlink(tmp)
        for d in reversed(made):  # the deepest first; only if empty (a rename above may have landed)
            try:
                d.rmdir()
            except OSError:
                pass
        raise
    return [path for _, path in tmps]


def json_text(data: Any) -> str:
    """``data`` as the indented JSON every summary is written in (numpy numbers as floats)."""
    return json.dumps(data, indent=2, default=float)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """``text`` (UTF-8) into ``path``, atomically."""
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"), suffix=Path(path).suffix)


def write_json(path: str | os.PathLike, data: Any) -> Path:
    """``data`` as indented JSON (numpy numbers as floats) into ``path``, atomically."""
    return write_text(path, json_text(data))


def make_staging(target: Path) -> Path:
    """An empty hidden folder next to ``target`` (same file system, so the final move is a rename).
    Raises OSError when the parent cannot be written (see :func:`why_unwritable`)."""
    parent = target.parent
    parent.mkdir(parents=True, exist_ok=True)
    remove_stale(target)
    tmp = Path(tempfile.mkdtemp(prefix=_tmp_prefix(target), dir=parent))
    os.chmod(tmp, 0o777 & ~umask())  # mkdtemp makes it 0700; the result is an ordinary folder
    return tmp


def unwritable_reason(folder: Path) -> str | None:
    """Why ``folder`` cannot be created or written, in words (which part of the path is a file, or
    lacks write permission), or None when it looks writable.  Checks only, creates nothing."""
    p = Path(folder)
    while not p.exists() and p != p.parent:
        p = p.parent
    if p.exists() and not p.is_dir():
        return f"{p} is a file, not a folder"
    if p.is_dir() and not os.access(p, os.W_OK | os.X_OK):
        return f"no permission to create files in {p}"
    return None


def why_unwritable(folder: Path, exc: OSError) -> str:
    """The reason in words: which part of the path is a file, or lacks write permission."""
    return unwritable_reason(folder) or f"{exc.strerror or exc} ({getattr(exc, 'filename', None) or folder})"


NOTES = "NOTES.txt"


def move_aside(entry: Path, folder: Path, why: str) -> Path:
    """Move ``entry`` (a file, a folder, or a symbolic link itself, never what it points to) into
    ``folder`` (made if missing; not through a link) under a name not taken there (``name``,
    ``name.1``, ...), and add a line saying when and why to ``folder/NOTES.txt``.  Nothing is deleted
    or overwritten.  Returns the new path."""
    if folder.is_symlink() or (os.path.lexists(folder) and not folder.is_dir()):
        raise FileExistsError(errno.EEXIST, "exists and is not a folder (entries are moved aside into it)", str(folder))
    folder.mkdir(parents=True, exist_ok=True)
    new, n = folder / entry.name, 0
    while os.path.lexists(new) or new.name == NOTES:
        n += 1
        new = folder / f"{entry.name}.{n}"
    os.rename(entry, new)  # a rename moves a link, not its target
    notes = folder / NOTES
    old = notes.read_text(encoding="utf-8", errors="replace") if notes.is_file() and not notes.is_symlink() else ""
    stamp = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime())
    write_text(notes, f"{old}{stamp} {entry} -> {new.name}: {why}\n")
    return new


def swap_in(tmp: Path, target: Path) -> None:
    """Rename the old folder aside, the new one in, then delete the old one.  If the second
    rename fails (or is interrupted) the old folder is renamed back."""
    old = None
    try:
        if target.exists():
            old = target.parent / _old_name(tmp, target)
            os.rename(target, old)
        os.rename(tmp, target)
    except BaseException:
        if old is not None and old.exists() and not target.exists():
            os.rename(old, target)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
        if old.exists():
            log.warning("could not delete the previous folder, renamed aside to %s", old)


# ----------------------------------------------------------------------------- one writer per folder


class FolderLock:
    """One live writer per folder: an exclusive ``flock`` on ``folder/name`` held from :meth:`acquire`
    to :meth:`release` (or the end of a ``with`` block); the system releases it when the process ends,
    however it ends.  The file names its holder (host:pid) for the refusal, and stays when released
    (removing it would race a writer waiting for it).  Where flock does not exist (not POSIX) there
    is no lock, and a warning says so."""

    def __init__(self, folder: str | os.PathLike, name: str, what: str):
        self.folder, self.path, self.what = Path(folder), Path(folder) / name, what
        self.fd: int | None = None

    def check(self) -> None:
        """Refuse at once (OutputError) if another process holds the lock; creates nothing."""
        if self.fd is None and self.path.is_file():
            fd = self._open(os.O_RDWR)
            if fd is not None:
                os.close(fd)  # closing releases what _open took

    def acquire(self) -> "FolderLock":
        """Take the lock (creating the folder and the file), or raise OutputError naming the holder."""
        if self.fd is None:
            self.folder.mkdir(parents=True, exist_ok=True)
            self.fd = self._open(os.O_RDWR | os.O_CREAT)
            if self.fd is not None:
                os.ftruncate(self.fd, 0)
                os.pwrite(self.fd, f"{socket.gethostname()}:{os.getpid()}".encode(), 0)
        return self

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None

    def __enter__(self) -> "FolderLock":
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def _open(self, flags: int) -> int | None:
        from .errors import OutputError

        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            log.warning("no file locks on this system; do not run two %ss into %s at once", self.what, self.folder)
            return None
        try:
            fd = os.open(self.path, flags | getattr(os, "O_NOFOLLOW", 0), 0o644)  # never a link's target
        except FileNotFoundError:  # check(): gone meanwhile, so not held
            return None
        except OSError as exc:  # a link (O_NOFOLLOW), a folder, no permission
            why = "it is a symbolic link (never followed)" if self.path.is_symlink() else exc.strerror or str(exc)
            raise OutputError(f"cannot take the lock {self.path}: {why}; remove it or choose another --out") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise OutputError(f"another {self.what} ({holder}) is writing to {self.folder}; wait for it or choose "
                              "another --out") from None
        return fd


# ----------------------------------------------------------------------------- leftovers of killed runs


def _tmp_prefix(target: Path) -> str:
    """``.<name>.tmp-<pid>-``: the start of this process's temporaries for ``target``."""
    return f".{target.name}{TMP_TAG}{os.getpid()}-"


def _old_name(tmp: Path, target: Path) -> str:
    """The name the previous folder is renamed aside to: the staging folder's, ``.old-`` for ``.tmp-``."""
    head = f".{target.name}{TMP_TAG}"
    if tmp.name.startswith(head):
        return f".{target.name}{OLD_TAG}{tmp.name[len(head):]}"
    return tmp.name.replace(TMP_TAG, OLD_TAG, 1)


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this machine (signal 0 probes it; PermissionError: it runs,
    as another user).  Where that cannot be asked (not POSIX), every process counts as running."""
    if pid == os.getpid() or os.name != "posix":
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except (OverflowError, ValueError):  # no such pid can exist
        return False
    except OSError:
        return True
    return True


def _leftovers(target: Path) -> list[tuple[Path, str, int | None]]:
    """(path, tag, owner pid or None for a name from before pids) of every temporary of ``target``."""
    name, tags = re.escape(target.name), f"(?P<tag>{re.escape(TMP_TAG)}|{re.escape(OLD_TAG)})"
    with_pid = re.compile(rf"\.{name}{tags}(?P<pid>[0-9]+)-{_RANDOM}.*", re.S)
    without = re.compile(rf"\.{name}{tags}{_RANDOM}")
    try:
        names = os.listdir(target.parent)
    except OSError:  # no parent (yet), not a folder, not readable: nothing to clean
        return []
    out = []
    for entry in sorted(names):
        m = with_pid.fullmatch(entry) or without.fullmatch(entry)
        if m:
            pid = int(m["pid"]) if "pid" in m.re.groupindex and int(m["pid"]) > 0 else None
            out.append((target.parent / entry, m["tag"], pid))
    return out


def _touched(path: Path) -> float:
    """When ``path`` was last written or renamed (ctime changes on a rename, mtime may not)."""
    st = path.lstat()
    return max(st.st_mtime, st.st_ctime)


def _delete(path: Path) -> bool:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        try:
            path.unlink()
        except FileNotFoundError:
            pass
        except OSError:
            return False
    return not os.path.lexists(path)


def remove_stale(target: str | os.PathLike) -> list[Path]:
    """Clean up what killed runs left beside ``target``; return the entries removed or restored.

    A staging folder or temporary file (``.tmp-``) whose owner process no longer runs is deleted.
    A previous folder renamed aside (``.old-``) by a swap killed between its two renames is renamed
    back to ``target`` when ``target`` is missing (the newest such folder, if several), and deleted
    otherwise.  Temporaries of running processes (another report into the same folder, this
    process's own) are left alone; those of other processes are named in a warning.  A name
    without a pid (from before pids were in the names) counts as stale once untouched for
    :data:`STALE_AGE_S`; a younger one is left and named in a warning.  Each entry removed or
    restored is logged as a warning."""
    target = Path(target)
    if target.name in ("", ".", ".."):
        return []
    stale = []
    for path, tag, pid in _leftovers(target):
        try:
            touched = _touched(path)
        except OSError:  # gone meanwhile (its owner finished, or another run cleaned it)
            continue
        if pid is not None and pid_alive(pid):
            if pid != os.getpid():
                log.warning("%s belongs to process %d, which is still running: left alone "
                            "(if that is another mgdispatch writing %s, the last to finish wins)", path, pid, target)
            continue
        if pid is None:
            age = time.time() - touched
            if age < STALE_AGE_S:
                log.warning("%s was left by an earlier mgdispatch (no process id in its name); it is removed "
                            "once untouched for %g hours, or delete it yourself", path, STALE_AGE_S / 3600)
                continue
            why = f"left by an earlier mgdispatch, untouched for {age / 3600:.0f} hours"
        else:
            why = f"left by process {pid}, which is no longer running"
        stale.append((tag != OLD_TAG, -touched, path, tag, why))
    done = []
    for _, _, path, tag, why in sorted(stale):  # .old- first, newest first: the latest previous folder is restored
        if tag == OLD_TAG and not os.path.lexists(target) and path.is_dir() and not path.is_symlink():
            try:
                os.rename(path, target)
            except OSError as exc:
                log.warning("could not restore %s from %s (%s): %s", target, path, why, exc)
                continue
            log.warning("restored %s from %s, the previous folder renamed aside by an interrupted run (%s)",
                        target, path, why)
            done.append(path)
            continue
        kind = "previous folder" if tag == OLD_TAG else "staging folder" if path.is_dir() else "temporary file"
        if _delete(path):
            log.warning("removed %s, the %s of an interrupted run (%s)", path, kind, why)
        else:
            log.warning("could not remove %s (%s)", path, why)
            continue
        done.append(path)
    return done
