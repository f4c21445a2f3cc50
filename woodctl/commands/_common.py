"""Helpers shared by the planning sub-commands (argument parsing, tables)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence


def parse_floats(text: str, flag: str, n: int | None = None) -> list[float]:
    """Parse ``"a,b,c"`` into finite floats (:func:`woodctl.numbers.parse_numbers`: an empty item is bad input).

    :class:`UsageError` (exit 2) names the flag and value.
    """
    from ..numbers import parse_numbers

    return parse_numbers(text, flag, n)


def bounded_int(flag: str, lo: int, hi: int | None = None):
    """argparse type: an integer in ``[lo, hi]`` (argparse turns the error into one line naming the flag, exit 2)."""

    def conv(text: str) -> int:
        t = text.strip()
        if len(t) > 30:
            raise argparse.ArgumentTypeError(
                f"{flag} must be an integer in [{lo}, {hi if hi is not None else 'inf'}], "
                f"got {t[:20]!r}... ({len(t)} characters)"
            )
        try:
            v = int(t)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} must be an integer, got {text!r}") from None
        if v < lo or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"{flag} must be in [{lo}, {hi if hi is not None else 'inf'}], got {v}")
        return v

    return conv


def positive_int(flag: str, hi: int | None = None):
    """argparse type: an integer >= 1 (and <= ``hi``)."""
    return bounded_int(flag, 1, hi)


def nonneg_int(flag: str, hi: int | None = None):
    """argparse type: an integer >= 0 (and <= ``hi``)."""
    return bounded_int(flag, 0, hi)


def table(rows: Sequence[Sequence[object]], header: Sequence[str]) -> str:
    """A plain fixed-width text table."""
    cells = [[str(h) for h in header]] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    line = lambda r: "  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True)))  # noqa: E731
    out = [line(cells[0]), "  ".join("-" * w for w in widths)]
    out += [line(r) for r in cells[1:]]
    return "\n".join(out)
