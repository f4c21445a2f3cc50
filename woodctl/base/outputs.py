"""Output files: checked before the work, written atomically (standard library only).

Every file woodctl writes (plan, report, frame log, figures, bench tables) goes
through :func:`atomic_output`: the data goes to a temporary file in the same
folder, is flushed and fsync'ed, and only then renamed over the target.  A
failure (full disk, permission, an interrupt) leaves the old file or none,
never a partial one.  :func:`check_writable` is called for every output path
before any planning or bus traffic, so a bad path is refused up front (exit 2)
instead of after the work; an existing output that is not a regular file (a
device, a FIFO, a socket: ``/dev/null`` must never be replaced by a rename) is
refused there and again just before the rename.

Every command then calls :func:`check_distinct` with all its outputs and inputs
(flag -> path): each is resolved (symlinks followed, hard links by device and
inode), and an output that is an input or another output is refused naming
both flags.  :func:`check_free_space` refuses an output whose folder evidently
has too little room (the frame log and the report, whose sizes can be
estimated), before the bus opens.  Files are written with mode ``0666`` less
the umask, as ``open`` would.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

from ..errors import UsageError

__all__ = [
    "check_writable",
    "check_distinct",
    "check_free_space",
    "atomic_output",
    "write_text",
    "write_bytes",
    "file_mode",
]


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
        (exit 2) the path is a directory or another file that is not a regular
        file (device, FIFO, socket), its folder does not exist or is not a
        folder, or the folder is not writable.
    """
    p = Path(path)
    if str(path) == "":
        raise UsageError(f"{flag}: empty path")
    if p.is_dir():
        raise UsageError(f"{flag}: {str(p)!r} is a directory, not a file")
    _refuse_special(p, flag)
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


def _refuse_special(p: Path, flag: str) -> None:
    """An existing ``p`` (symlinks followed) that is not a regular file: UsageError (exit 2)."""
    from .inputs import kind_of

    try:
        st = os.stat(p)
    except OSError:
        return
    if not stat.S_ISREG(st.st_mode):
        raise UsageError(f"{flag}: {str(p)!r} is {kind_of(st.st_mode)}, not a regular file; refusing to replace it")


def _identity(path: str | os.PathLike[str]) -> tuple[str, tuple[int, int] | None]:
    """The resolved path and, when it exists, (device, inode)."""
    real = os.path.realpath(os.fspath(path))
    try:
        st = os.stat(real)
    except OSError:
        return real, None
    return real, (st.st_dev, st.st_ino)


def check_distinct(
    outputs: Mapping[str, str | os.PathLike[str] | None], inputs: Mapping[str, str | os.PathLike[str] | None]
) -> None:
    """Refuse an output that is one of the inputs or another output (exit 2, naming both flags).

    Parameters
    ----------
    outputs : mapping of str to path or None
        Flag (``--out``, ``--log``, ``--report``, ...) to the path it names; None entries are skipped.
    inputs : mapping of str to path or None
        Argument or field (``TASK``, ``PLAN``, ``can.eds``) to the file read.

    Raises
    ------
    UsageError
        (exit 2) two paths resolve (symlinks followed) to the same file, or are hard links of one.
    """
    seen: list[tuple[str, str, tuple[int, int] | None, bool]] = []
    items = [(n, p, False) for n, p in inputs.items()] + [(n, p, True) for n, p in outputs.items()]
    for name, path, is_out in items:
        if path is None or os.fspath(path) == "":
            continue
        real, ident = _identity(path)
        for other, oreal, oident, o_out in seen:
            if not (is_out or o_out):
                continue
            if real == oreal or (ident is not None and ident == oident):
                raise UsageError(
                    f"{name}: {os.fspath(path)!r} is the same file as {other} ({oreal!r}); "
                    "an output must not overwrite an input or another output"
                )
        seen.append((name, real, ident, is_out))


def check_free_space(path: str | os.PathLike[str], flag: str, need_bytes: float) -> None:
    """Refuse an output whose folder has evidently too little free space for ``need_bytes`` (exit 2).

    Parameters
    ----------
    path : path-like
        The output (its folder is measured; an existing file's own size counts as free, it is replaced).
    flag : str
        For the message.
    need_bytes : float
        Estimated size of the output, bytes.

    Raises
    ------
    UsageError
        (exit 2) the free space (for an unprivileged user) is smaller than ``need_bytes``.
    """
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    try:
        vfs = os.statvfs(parent)
    except OSError:
        return
    free = vfs.f_bavail * vfs.f_frsize
    with contextlib.suppress(OSError):
        free += os.stat(p).st_size
    if free < need_bytes:
        raise UsageError(
            f"{flag}: {str(p)!r}: {free} bytes free in {str(parent)!r}, about {int(need_bytes)} needed; "
            "nothing was started"
        )


def file_mode() -> int:
    """``0o666`` less the process's umask: the mode ``open`` gives a new file."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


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
    _refuse_special(p, flag)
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
        os.chmod(tmp, file_mode())
        _refuse_special(p, flag)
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
