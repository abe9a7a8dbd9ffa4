"""Safe output files: what every vsp command that writes a file goes through (``vsp run``, ``vsp replay --out``,
``vsp recover``, the exports).

The rules (``docs/reliability.md``):

- :func:`check_output` refuses, before any work, what opening would refuse: a path with a NUL byte, a directory,
  something that is not a regular file, an existing file without ``force``, a file another run is writing, a folder
  that cannot be created. Callers run it first, so that a refused command creates and changes nothing.
- :class:`OutputFile` writes into a hidden temporary file next to the target (``.NAME.partial``, same folder, so
  the rename is atomic) and holds an exclusive lock on it (``flock``): a second writer of the same output refuses.
  :meth:`OutputFile.commit` (at the first frame, or when the file is finished) renames it over the target; until
  then an existing file stays intact. :meth:`OutputFile.discard` (a run refused before its first frame) removes it
  and any folder it created: nothing is left behind.
- :func:`default_output` builds ``out/<name>.mcap`` from a scenario name, sanitized so that it stays under ``out/``.

Deliberate exceptions, documented where they are: a sweep resuming into its own results folder appends under a lock,
and ``vsp reproduce`` regenerates the docs it owns (``make figures`` passes ``--force``).
"""

from __future__ import annotations

import errno
import fcntl
import logging
import os
import re
import stat
from pathlib import Path
from typing import IO

log = logging.getLogger(__name__)

__all__ = ["FolderLock", "OutputError", "OutputFile", "check_output", "default_output"]

_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]+")


class OutputError(ValueError):
    """An output a command must not write; the message names the file and why (exit 2)."""


def default_output(name: str, folder: str | Path = "out", suffix: str = ".mcap") -> Path:
    """``folder/<name><suffix>``, the name reduced to letters, digits and ``._+-`` (others become ``_``; no leading
    dot), so that a scenario named ``../../x``, ``/etc/passwd`` or with a NUL byte still writes under ``folder``."""
    safe = _UNSAFE.sub("_", name).lstrip(".")
    return Path(folder) / f"{safe or 'run'}{suffix}"


def _partial(path: Path) -> Path:
    return path.with_name(f".{path.name}.partial")


def _locked_by_other(path: Path) -> bool:
    """True when another process holds the write lock of ``path`` (an output being written)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # releases the probe's own lock
    return False


def check_output(path: str | Path, force: bool = False, option: str = "--out") -> Path:
    """``path`` as a Path when a command may write it, else :class:`OutputError` (one line, naming the file).

    Parameters
    ----------
    force:
        An existing file may be replaced (it stays intact until the new one is committed).
    option:
        How the command line names this output (for the message).
    """
    text = os.fspath(path)
    if "\x00" in text:
        raise OutputError(f"{option} {text!r}: the path contains a NUL byte")
    if not text:
        raise OutputError(f"{option}: empty path")
    p = Path(text)
    try:
        st = p.stat()
    except FileNotFoundError:
        st = None
    except OSError as e:
        raise OutputError(f"{option} {p}: cannot be written ({e.strerror})") from None
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise OutputError(f"{option} {p}: is a directory, not a file")
        if not stat.S_ISREG(st.st_mode):
            raise OutputError(f"{option} {p}: exists and is not a regular file (a device or a pipe); write to a file")
        if _locked_by_other(p) or _locked_by_other(_partial(p)):
            raise OutputError(f"{option} {p}: is being written by another vsp run")
        if not force:
            raise OutputError(f"{option} {p}: exists (pass --force to replace it)")
    elif _locked_by_other(_partial(p)):
        raise OutputError(f"{option} {p}: is being written by another vsp run")
    ancestor = p.parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise OutputError(f"{option} {p}: {ancestor} is not a directory")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise OutputError(f"{option} {p}: the folder {ancestor} is not writable")
    return p


class OutputFile:
    """One output written safely: into a locked temporary file next to it, renamed over it when committed.

    Parameters
    ----------
    path:
        The target.
    force:
        Replace an existing target (at commit; until then it stays as it was).
    option:
        How the command line names it (for messages).
    """

    def __init__(self, path: str | Path, force: bool = False, option: str = "--out") -> None:
        self.path = check_output(path, force, option)
        self.force = force
        self.option = option
        self.partial = _partial(self.path)
        self.committed = False
        self.closed = False
        self._created: list[Path] = []
        self._stream: IO[bytes] | None = None

    def open(self) -> IO[bytes]:
        """The stream to write to (the temporary file, locked)."""
        missing = []
        d = self.path.parent
        while not d.exists():
            missing.append(d)
            d = d.parent
        for folder in reversed(missing):
            folder.mkdir()
            self._created.append(folder)
        try:
            self._stream = self._open_locked()
        except BaseException:
            self._remove_folders()
            raise
        return self._stream

    def _open_locked(self) -> IO[bytes]:
        for _ in range(10):
            fd = os.open(self.partial, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                raise OutputError(f"{self.option} {self.path}: is being written by another vsp run") from None
            try:
                same = os.stat(self.partial).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # renamed away by the run that held it: try the new one
                os.close(fd)
                continue
            if _locked_by_other(self.path):
                os.unlink(self.partial)
                os.close(fd)
                raise OutputError(f"{self.option} {self.path}: is being written by another vsp run")
            os.ftruncate(fd, 0)  # a partial file a killed run left behind
            return os.fdopen(fd, "w+b")
        raise OutputError(f"{self.option} {self.path}: is being written by other vsp runs")

    def commit(self) -> None:
        """Put the file in place (the lock goes with it until :meth:`close`). Without ``force`` an existing file
        is never replaced: :class:`OutputError`."""
        if self.committed:
            return
        if self.force:
            os.replace(self.partial, self.path)
        else:
            try:
                os.link(self.partial, self.path)  # fails, atomically, when the target exists
            except FileExistsError:
                raise OutputError(f"{self.option} {self.path}: exists (pass --force to replace it)") from None
            except OSError as e:
                if e.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.EXDEV):
                    raise
                if self.path.exists():  # no hard links on this file system: check, then rename
                    raise OutputError(f"{self.option} {self.path}: exists (pass --force to replace it)") from None
                os.replace(self.partial, self.path)
            else:
                os.unlink(self.partial)
        self.committed = True

    def close(self) -> None:
        """The file is finished: commit it (if not yet) and release the lock."""
        if self.closed:
            return
        try:
            if self._stream is not None:
                self._stream.flush()
            self.commit()
        finally:
            self._release()

    def discard(self) -> None:
        """Nothing worth keeping was written (the command was refused): remove the temporary file and the folders
        it created; the target, if it existed, is untouched. After :meth:`commit`, the same as :meth:`close`."""
        if self.closed:
            return
        if self.committed:
            self.close()
            return
        try:
            self.partial.unlink(missing_ok=True)
        finally:
            self._release()
            self._remove_folders()

    def _release(self) -> None:
        self.closed = True
        if self._stream is not None:
            self._stream.close()  # closing the descriptor releases the lock

    def _remove_folders(self) -> None:
        for folder in reversed(self._created):
            try:
                folder.rmdir()
            except OSError:  # something else was put there meanwhile: keep it
                break
        self._created = []


class FolderLock:
    """An exclusive lock on a results folder that a command appends to (a sweep resuming into its own folder): a
    second process locking the same folder refuses (:class:`OutputError`); within one process the lock is shared.
    The lock is ``flock`` on ``FOLDER/.vsp-lock`` (released when the process ends, however it ends).

    Parameters
    ----------
    folder:
        The folder (it must exist).
    what:
        What writes there, for the message (e.g. ``"sweep"``).
    """

    _held: dict[str, list[int]] = {}  # folder -> [descriptor, holders] in this process

    def __init__(self, folder: str | Path, what: str) -> None:
        self.key = os.path.realpath(folder)
        self.released = False
        held = FolderLock._held.get(self.key)
        if held is not None:
            held[1] += 1
            return
        fd = os.open(os.path.join(self.key, ".vsp-lock"), os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise OutputError(f"{folder}: another vsp {what} is writing in this folder") from None
        FolderLock._held[self.key] = [fd, 1]

    def release(self) -> None:
        if self.released:
            return
        self.released = True
        held = FolderLock._held[self.key]
        held[1] -= 1
        if held[1] == 0:
            del FolderLock._held[self.key]
            os.close(held[0])
