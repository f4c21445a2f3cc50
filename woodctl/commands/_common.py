"""Helpers shared by the sub-commands: argument types (the bus flags among them), tables."""

from __future__ import annotations

import argparse
from collections.abc import Sequence


def parse_floats(text: str, flag: str, n: int | None = None) -> list[float]:
    """Parse ``"a,b,c"`` into finite floats (:func:`woodctl.base.numbers.parse_numbers`: an empty item is bad input).

    :class:`UsageError` (exit 2) names the flag and value.
    """
    from ..base.numbers import parse_numbers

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


def cycle_ms_flag(text: str) -> float:
    """``--cycle-ms``: in [MIN_CYCLE_MS, MAX_CYCLE_MS] (woodctl.base.numbers; the floor is what the loop can serve)."""
    from ..base.numbers import MAX_CYCLE_MS, MIN_CYCLE_MS, number_type

    return number_type("--cycle-ms", MIN_CYCLE_MS, MAX_CYCLE_MS, unit="ms")(text)


def ride_ms_flag(text: str) -> float:
    """``--ride-through-ms``: in (0, 10000] ms (woodctl.base.numbers)."""
    from ..base.numbers import number_type

    return number_type("--ride-through-ms", 0.0, 10_000.0, lo_open=True, unit="ms")(text)


def bitrate_flag(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--bitrate must be an integer bit/s (0 = no bit rate), got {text!r}"
        ) from None
    if v != 0 and not 10_000 <= v <= 1_000_000:
        raise argparse.ArgumentTypeError(f"--bitrate must be 0 or in 10000..1000000 bit/s, got {v}")
    return v


def nodes_flag(text: str) -> tuple[int, ...]:
    try:
        vals = tuple(int(x, 0) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"--nodes must be comma-separated node ids, got {text!r}") from None
    if not vals or not all(1 <= n <= 127 for n in vals) or len(set(vals)) != len(vals):
        raise argparse.ArgumentTypeError(f"--nodes must be distinct node ids in 1..127, got {text!r}")
    return vals
