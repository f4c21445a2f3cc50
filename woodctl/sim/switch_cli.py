"""``python -m woodctl.sim`` flags of the switches, the index and the power-on offset (:mod:`woodctl.sim.switches`).

All positions are in task units (m or rad), physical (where the axis really
is), converted with the drive's counts per unit::

    --home-switch H[,H...]        home switch edge (active above it; --home-switch-below: below it)
    --limit-switches LO:HI[,...]  limit switches (active at and beyond LO and HI)
    --index-period P[,P...]       one index mark every P (encoder revolution or lead), marks at k*P
    --power-on-offset O[,O...]    the encoder reads physical - O after power-on
    --power-on-seed S             O drawn uniformly from [-0.1, 0.1] units per axis (seeded)
    --homing-max-travel T         a homing search gives up after T (default 10 units)

Without any of them the drives have no switches and no offset (the earlier behaviour).
"""

from __future__ import annotations

import argparse
import random
from collections.abc import Sequence

from ..errors import UsageError
from .switches import SwitchConfig

__all__ = ["add_arguments", "configs"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the switch flags to the simulator's parser."""
    p.add_argument("--home-switch", default=None, help="home switch edge per axis, m or rad (active above it)")
    p.add_argument("--home-switch-below", action="store_true", help="home switches active below their edge")
    p.add_argument("--limit-switches", default=None, help="limit switches LO:HI per axis, m or rad")
    p.add_argument("--index-period", default=None, help="encoder index period per axis, m or rad")
    p.add_argument("--power-on-offset", default=None, help="encoder = physical - offset at power-on, m or rad")
    p.add_argument("--power-on-seed", type=int, default=None, help="random power-on offsets in +-0.1 units")
    p.add_argument("--homing-max-travel", type=float, default=None, help="homing search limit, m or rad")


def _values(flag: str, text: str | None, n: int) -> list[str] | None:
    if text is None:
        return None
    parts = [t.strip() for t in text.split(",")]
    if len(parts) == 1:
        parts = parts * n
    if len(parts) != n:
        raise UsageError(f"{flag}: bad value {text!r}: expected 1 or {n} values (one per node)")
    return parts


def _num(flag: str, text: str, whole: str) -> float | None:
    if text.lower() in ("", "none", "-"):
        return None
    try:
        return float(text)
    except ValueError:
        raise UsageError(f"{flag}: bad value {whole!r}: expected numbers (or none)") from None


def configs(ns: argparse.Namespace, cpu: Sequence[float]) -> list[SwitchConfig] | None:
    """One :class:`SwitchConfig` per node from the flags (counts), or None when no flag was given."""
    n = len(cpu)
    flags = (ns.home_switch, ns.limit_switches, ns.index_period, ns.power_on_offset, ns.power_on_seed)
    if all(f is None for f in flags) and ns.homing_max_travel is None:
        return None
    home = _values("--home-switch", ns.home_switch, n) or ["none"] * n
    limits = _values("--limit-switches", ns.limit_switches, n) or ["none:none"] * n
    index = _values("--index-period", ns.index_period, n) or ["none"] * n
    offset = _values("--power-on-offset", ns.power_on_offset, n)
    rng = random.Random(ns.power_on_seed)
    travel = ns.homing_max_travel if ns.homing_max_travel is not None else 10.0
    if not travel > 0:
        raise UsageError(f"--homing-max-travel: bad value {ns.homing_max_travel!r}: must be > 0")
    out = []
    for i, c in enumerate(cpu):
        lo_hi = limits[i].split(":")
        if len(lo_hi) != 2:
            raise UsageError(f"--limit-switches: bad value {ns.limit_switches!r}: expected LO:HI per node")
        lo, hi = (_num("--limit-switches", t, ns.limit_switches) for t in lo_hi)
        if lo is not None and hi is not None and not lo < hi:
            raise UsageError(f"--limit-switches: bad value {ns.limit_switches!r}: need LO < HI")
        h = _num("--home-switch", home[i], str(ns.home_switch))
        period = _num("--index-period", index[i], str(ns.index_period))
        if period is not None and not period > 0:
            raise UsageError(f"--index-period: bad value {ns.index_period!r}: must be > 0")
        if offset is not None:
            o = _num("--power-on-offset", offset[i], str(ns.power_on_offset)) or 0.0
        else:
            o = rng.uniform(-0.1, 0.1) if ns.power_on_seed is not None else 0.0
        out.append(
            SwitchConfig(
                home=None if h is None else h * c,
                home_below=bool(ns.home_switch_below),
                limit_neg=None if lo is None else lo * c,
                limit_pos=None if hi is None else hi * c,
                index_period=None if period is None else period * c,
                power_on_offset=o * c,
                max_travel=travel * c,
            )
        )
    return out
