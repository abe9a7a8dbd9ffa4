"""Output-file rules of the exporters: an existing output is refused unless ``force``; nothing appears at the output
path until the export has succeeded.

The export writes a hidden temporary file next to the output (same directory, same suffix, so that writers that
choose the container from the suffix still do), and publishes it at the end: with ``force`` by an atomic rename
over the old file, else by a hard link, which fails if the output appeared meanwhile (an exclusive create). Any
failure, an interrupt included, removes the temporary file, so a failed export leaves no file created or changed.
"""

from __future__ import annotations

import contextlib
import logging
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

log = logging.getLogger(__name__)


class OutputError(ValueError):
    """The output path cannot be written; the message names it and says why."""


def check_output(out: Path, force: bool, inputs: tuple[Path, ...] = ()) -> None:
    """Refuse an output that exists (unless ``force``), is a directory, is one of ``inputs``, or whose directory
    does not exist."""
    for src in inputs:
        if out.exists() and src.exists() and out.resolve() == src.resolve():
            raise OutputError(f"{out}: the output is the input file; choose another output")
    if out.is_dir():
        raise OutputError(f"{out}: is a directory; give a file name")
    if out.exists() and not force:
        raise OutputError(f"{out}: exists; remove it or pass --force to overwrite it")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        what = "is not a directory" if parent.exists() else "does not exist"
        raise OutputError(f"{out}: cannot write: the directory {parent} {what}")


@contextlib.contextmanager
def atomic_output(out: Path, force: bool = False, inputs: tuple[Path, ...] = ()) -> Iterator[Path]:
    """Yield a temporary path to write; on success it becomes ``out``, on any exception it is removed.

    Raises
    ------
    OutputError
        ``out`` is refused (see :func:`check_output`) or cannot be created.
    """
    check_output(out, force, inputs)
    parent = out.parent if str(out.parent) else Path(".")
    try:
        fd, name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=f".tmp{out.suffix}", dir=parent)
    except OSError as e:
        raise OutputError(f"{out}: cannot write ({e.strerror or e})") from None
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        if not tmp.is_file() or tmp.stat().st_size == 0:
            raise OutputError(f"{out}: nothing was written")
        if force:
            os.replace(tmp, out)
        else:
            try:
                os.link(tmp, out)
            except FileExistsError:
                raise OutputError(f"{out}: appeared while exporting; not overwritten (pass --force)") from None
            except OSError as e:  # a file system without hard links: exclusive create by other means
                log.debug("hard link refused (%s); falling back to an exclusive rename", e)
                if out.exists():
                    raise OutputError(f"{out}: appeared while exporting; not overwritten (pass --force)") from None
                os.rename(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
