"""The one parser of numbers from the command line (standard library only).

Every numeric flag goes through :func:`parse_number` (or its argparse form
:func:`number_type`) and every list flag through :func:`parse_numbers`, so a
number is refused in one way everywhere (exit 2, one line naming the flag and
the value): too long to be a number (more than ``MAX_NUMBER_CHARS``
characters: Python's int-string limit and a 5000-digit literal never reach
``int``), not a number, not finite, out of ``[lo, hi]``, not an integer where
one is needed, an empty item in a list (``1,,2``).  New flags (``home``,
``move``, ``jog`` ...) should use these.  The caps of the size flags and the
cycle floor: docs/inputs.md ("Numbers: one parser, caps and floors").
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

from ..errors import UsageError

__all__ = ["MAX_NUMBER_CHARS", "MIN_CYCLE_MS", "MAX_CYCLE_MS", "parse_number", "number_type", "parse_numbers"]

#: Longest text accepted as one number (``1e-308`` and ``2147483647`` fit easily).
MAX_NUMBER_CHARS = 40
#: Shortest executor cycle, ms: the loop's CPU time per cycle reaches 0.33 ms at p99 (docs/results.md), and a
#: cycle must leave it room; 0x60C2 (interpolation period) could express far less, the loop cannot serve it.
MIN_CYCLE_MS = 0.5
#: Longest executor cycle, ms (as ``[can] cycle_ms``).
MAX_CYCLE_MS = 1000.0


def _range_text(lo: float | None, hi: float | None, lo_open: bool) -> str:
    left = "(" if lo_open else "["
    return f"{left}{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}]"


def parse_number(
    text: str,
    flag: str,
    lo: float | None = None,
    hi: float | None = None,
    *,
    integer: bool = False,
    lo_open: bool = False,
    unit: str = "",
) -> float:
    """One number from ``text``, checked: finite, in range, an integer when asked.

    Parameters
    ----------
    text : str
        The flag's value.
    flag : str
        The flag, for the message (``--cycle-ms``).
    lo, hi : float, optional
        Bounds (inclusive; ``lo`` exclusive when ``lo_open``).
    integer : bool
        Require an integer (``"10"``, ``"1e3"`` is refused); the result is then an ``int``.
    unit : str
        Unit named in the message (``"ms"``).

    Returns
    -------
    float or int

    Raises
    ------
    UsageError
        (exit 2) one line naming ``flag`` and the value.
    """
    t = str(text).strip()
    rng = _range_text(lo, hi, lo_open)
    what = "an integer" if integer else "a number"
    u = f" {unit}" if unit else ""
    if len(t) > MAX_NUMBER_CHARS:
        raise UsageError(f"{flag}: must be {what} in {rng}{u}, got {t[:20]!r}... ({len(t)} characters)")
    try:
        v: float = int(t) if integer else float(t)
    except ValueError:
        raise UsageError(f"{flag}: must be {what} in {rng}{u}, got {text!r}") from None
    if not math.isfinite(v):
        raise UsageError(f"{flag}: must be a finite number in {rng}{u}, got {text!r}")
    below = lo is not None and (v <= lo if lo_open else v < lo)
    if below or (hi is not None and v > hi):
        raise UsageError(f"{flag}: must be in {rng}{u}, got {t}")
    return v


def number_type(flag: str, lo: float | None = None, hi: float | None = None, **kw: object) -> Callable[[str], float]:
    """The argparse ``type=`` of :func:`parse_number` (argparse prints the one line, exit 2)."""

    def conv(text: str) -> float:
        try:
            return parse_number(text, flag, lo, hi, **kw)  # type: ignore[arg-type]
        except UsageError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    conv.__name__ = flag.lstrip("-").replace("-", "_")
    return conv


def parse_numbers(
    text: str, flag: str, n: int | None = None, lo: float | None = None, hi: float | None = None, **kw: object
) -> list[float]:
    """A comma-separated list, each item through :func:`parse_number`; an empty item is bad input (exit 2).

    Parameters
    ----------
    text : str
        ``"a,b,c"``.
    flag : str
    n : int, optional
        Required count.
    lo, hi : float, optional
        Bounds of every item.

    Raises
    ------
    UsageError
        (exit 2) naming the flag and the text.
    """
    items = str(text).split(",")
    if any(x.strip() == "" for x in items):
        raise UsageError(f"{flag}: empty item in {text!r} (expected comma-separated numbers)")
    if n is not None and len(items) != n:
        raise UsageError(f"{flag}: expected {n} numbers, got {len(items)} in {text!r}")
    out = []
    for x in items:
        try:
            out.append(parse_number(x, flag, lo, hi, **kw))  # type: ignore[arg-type]
        except UsageError:
            raise UsageError(f"{flag}: expected comma-separated finite numbers, got {text!r}") from None
    return out
