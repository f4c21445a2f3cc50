"""Input files read within bounds: a size cap and a nesting-depth cap (standard library only).

A task or plan file is read up to a cap, so ``/dev/zero`` or a huge file ends
in one error line instead of filling the memory; and its bracket nesting is
measured before the parser sees it (strings and comments left out), so arrays
nested thousands deep are refused instead of exhausting the parser's
recursion.  The caps: docs/inputs.md.
"""

from __future__ import annotations

import itertools
import re
from pathlib import Path

from .errors import TaskError

__all__ = ["read_capped", "nesting_depth", "check_nesting", "TOML_STRINGS", "JSON_STRINGS"]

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
        (exit 2) missing, a directory, unreadable, or longer than ``cap``; the message names the file.
    """
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            data = fh.read(cap + 1)
    except FileNotFoundError:
        raise TaskError(f"{p}: file not found") from None
    except IsADirectoryError:
        raise TaskError(f"{p}: is a directory, expected a {what}") from None
    except OSError as exc:
        raise TaskError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if len(data) > cap:
        raise TaskError(f"{p}: larger than the {_size(cap)} a {what} may have (reading stopped there)")
    return data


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
