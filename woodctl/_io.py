"""Output files: checked before the work, written atomically (standard library only).

Every file woodctl writes (plan, report, frame log, figures, bench tables) goes
through :func:`atomic_output`: the data goes to a temporary file in the same
folder, is flushed and fsync'ed, and only then renamed over the target.  A
failure (full disk, permission, an interrupt) leaves the old file or none,
never a partial one.  :func:`check_writable` is called for every output path
before any planning or bus traffic, so a bad path is refused up front (exit 2)
instead of after the work.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from .errors import UsageError

__all__ = ["check_writable", "atomic_output", "write_text", "write_bytes"]


def check_writable(path: str | os.PathLike[str], flag: str) -> Path:
    """Refuse an output path that cannot be written, before any work is done.

    Parameters
    ----------
    path : path-like
        The file to be written later (it need not exist).
    flag : str
        The flag or field that holds the path, for the message (``--out``).

    Returns
    -------
    Path

    Raises
    ------
    UsageError
        (exit 2) the path is a directory, its folder does not exist or is not
        a folder, or the folder is not writable.
    """
    p = Path(path)
    if str(path) == "":
        raise UsageError(f"{flag}: empty path")
    if p.is_dir():
        raise UsageError(f"{flag}: {str(p)!r} is a directory, not a file")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.exists():
        raise UsageError(f"{flag}: folder {str(parent)!r} of {str(p)!r} does not exist")
    if not parent.is_dir():
        raise UsageError(f"{flag}: {str(parent)!r} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"{flag}: folder {str(parent)!r} is not writable")
    if p.exists() and not os.access(p, os.W_OK):
        raise UsageError(f"{flag}: {str(p)!r} is not writable")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".check", dir=parent)
    except OSError as exc:
        raise UsageError(f"{flag}: cannot create a file in {str(parent)!r} ({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(tmp)
    return p


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike[str], flag: str, binary: bool = False) -> Iterator[IO[Any]]:
    """A file object whose contents replace ``path`` only when the block completes.

    Parameters
    ----------
    path : path-like
        The target file.
    flag : str
        Flag or field naming the path, for the error message.
    binary : bool
        Open the temporary file in binary mode.

    Raises
    ------
    UsageError
        (exit 2) the temporary file cannot be created, written, flushed or
        renamed (full disk, permissions); nothing is left behind.  Any other
        exception from the block (an interrupt included) also removes the
        temporary file and propagates unchanged.
    """
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=parent)
    except OSError as exc:
        raise UsageError(f"{flag}: cannot write {str(p)!r} ({exc.strerror or exc})") from None
    done = False
    try:
        with os.fdopen(fd, "wb" if binary else "w") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, p)
        done = True
    except OSError as exc:
        raise UsageError(f"{flag}: cannot write {str(p)!r} ({exc.strerror or exc}); nothing was written") from None
    finally:
        if not done:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def write_text(path: str | os.PathLike[str], text: str, flag: str) -> None:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_output`)."""
    with atomic_output(path, flag) as fh:
        fh.write(text)


def write_bytes(path: str | os.PathLike[str], data: bytes, flag: str) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_output`)."""
    with atomic_output(path, flag, binary=True) as fh:
        fh.write(data)
