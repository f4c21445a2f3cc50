"""Input files read within bounds: a size cap and a nesting-depth cap (standard library only).

A task or plan file is read up to a cap, so ``/dev/zero`` or a huge file ends
in one error line instead of filling the memory; and its bracket nesting is
measured before the parser sees it (strings and comments left out), so arrays
nested thousands deep are refused instead of exhausting the parser's
recursion.  The caps: docs/inputs.md.

Every input file (task, plan, EDS, and any new flag that names a file to read)
must be a regular file: :func:`check_regular` refuses a FIFO, a device, a
socket or a directory from ``stat`` before anything opens it (opening a FIFO
for reading blocks until a writer comes), and :func:`read_capped` opens with
``O_NONBLOCK`` and checks the opened file again (a path swapped in between is
caught, never waited on).  Numbers on the command line go through
:mod:`woodctl.base.numbers`.
"""

from __future__ import annotations

import itertools
import os
import re
import stat
from pathlib import Path

from ..errors import TaskError

__all__ = ["read_capped", "check_regular", "kind_of", "nesting_depth", "check_nesting", "TOML_STRINGS", "JSON_STRINGS"]

#: Strings and comments of a TOML document (multi-line forms first).
TOML_STRINGS = re.compile(r'"""[\s\S]*?"""|\'\'\'[\s\S]*?\'\'\'|"(?:[^"\\\n]|\\.)*"|\'[^\'\n]*\'|#[^\n]*')
#: Strings of a JSON document.
JSON_STRINGS = re.compile(r'"(?:[^"\\]|\\.)*"')
_BRACKETS = re.compile(r"[^\[\]{}]+")
_STEP = {"[": 1, "{": 1, "]": -1, "}": -1}


def read_capped(path: str | Path, cap: int, what: str) -> bytes:
    """The bytes of ``path``, refused when longer than ``cap`` (reading stops there).

    Parameters
    ----------
    path : path-like
    cap : int
        Largest size accepted, bytes.
    what : str
        ``"task file"`` or ``"plan file"``, for the messages.

    Raises
    ------
    TaskError
        (exit 2) missing, not a regular file (checked before it is opened), unreadable, or longer than
        ``cap``; the message names the file.
    """
    p = Path(path)
    check_regular(p, what, cap)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise TaskError(f"{p}: file not found") from None
    except IsADirectoryError:
        raise TaskError(f"{p}: is a directory, expected a {what}") from None
    except OSError as exc:
        raise TaskError(f"{p}: cannot read ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise TaskError(f"{p}: {kind_of(st.st_mode)}, not a regular file; a {what} is a regular file")
        with os.fdopen(fd, "rb") as fh:
            fd = -1
            data = fh.read(cap + 1)
    except OSError as exc:
        raise TaskError(f"{p}: cannot read ({exc.strerror or exc})") from None
    finally:
        if fd >= 0:
            os.close(fd)
    if len(data) > cap:
        raise TaskError(f"{p}: larger than the {_size(cap)} a {what} may have (reading stopped there)")
    return data


def kind_of(mode: int) -> str:
    """``"a FIFO"``, ``"a character device"``, ... for an ``st_mode`` (the messages)."""
    for test, name in (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISREG, "a regular file"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def check_regular(path: str | Path, what: str, cap: int | None = None, exc: type[Exception] = TaskError) -> None:
    """Refuse an input that is not a regular file, from ``stat`` (symlinks followed), before it is opened.

    Parameters
    ----------
    path : path-like
        The input file.
    what : str
        ``"task file"``, ``"plan file"``, ``"EDS"``, ... for the message.
    cap : int, optional
        The size cap, named in the message.
    exc : exception class
        Raised (default TaskError, exit 2; UsageError for a flag).

    Raises
    ------
    TaskError (or ``exc``)
        (exit 2) missing (``file not found``), a directory (``is a directory``), a FIFO, a device or a socket.
    """
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise exc(f"{p}: file not found") from None
    except OSError as e:
        raise exc(f"{p}: cannot read ({e.strerror or e})") from None
    if stat.S_ISDIR(st.st_mode):
        raise exc(f"{p}: is a directory, expected a {what}")
    if not stat.S_ISREG(st.st_mode):
        size = f" of at most {_size(cap)}" if cap is not None else ""
        raise exc(f"{p}: {kind_of(st.st_mode)}, not a regular file; a {what} is a regular file{size}")


def nesting_depth(text: str, strings: re.Pattern[str]) -> int:
    """Deepest nesting of ``[]`` and ``{}`` in ``text``, outside the strings (and comments) ``strings`` matches."""
    brackets = _BRACKETS.sub("", strings.sub("", text))
    return max(itertools.accumulate(map(_STEP.__getitem__, brackets)), default=0)


def check_nesting(text: str, strings: re.Pattern[str], limit: int, source: str) -> None:
    """Refuse a document nested deeper than ``limit`` (exit 2), before any recursive parser sees it."""
    depth = nesting_depth(text, strings)
    if depth > limit:
        raise TaskError(f"{source}: arrays or tables nested {depth} deep (at most {limit} allowed)")


def _size(n: int) -> str:
    return f"{n >> 20} MiB" if n >= 1 << 20 else f"{n} bytes"
