"""Home switch, limit switches and encoder index of one simulated axis, its inputs 0x60FD, and their flags.

Positions here are *physical* counts: where the carriage really is, which a drive with an incremental
encoder does not know after power-on.  The encoder reads ``physical - shift`` (:attr:`Switches.shift`);
at power-on ``shift`` is the configured power-on offset (arbitrary, or random from a seed), and homing
(:mod:`woodctl.sim.homing`) sets it so that the home event reads the home offset 0x607C.  0x60FD (CiA
402): bit 0 negative limit switch, bit 1 positive, bit 2 home switch; bit 16 (manufacturer range) the
encoder index, high in the SYNC cycle in which a mark was crossed.  ``docs/sim.md`` has the picture.
The ``python -m woodctl.sim`` flags (:func:`add_arguments`, :func:`configs`; task units)::

    --home-switch H[,H...]        home switch edge (active above it; --home-switch-below: below it)
    --limit-switches LO:HI[,...]  limit switches (active at and beyond LO and HI)
    --index-period P[,P...]       one index mark every P (encoder revolution or lead), marks at k*P
    --power-on-offset O[,O...]    the encoder reads physical - O after power-on
    --power-on-seed S             O drawn uniformly from [-0.1, 0.1] units per axis (seeded)
    --homing-max-travel T         a homing search gives up after T (default 10 units)
"""

from __future__ import annotations

import argparse
import math
import random
from collections.abc import Sequence
from dataclasses import dataclass

from ..errors import UsageError

__all__ = [
    "SwitchConfig",
    "Switches",
    "DI_NEG_LIMIT",
    "DI_POS_LIMIT",
    "DI_HOME",
    "DI_INDEX",
    "clamp_target",
    "add_arguments",
    "configs",
]

DI_NEG_LIMIT = 1 << 0
DI_POS_LIMIT = 1 << 1
DI_HOME = 1 << 2
#: manufacturer-specific 0x60FD bit of the simulated drive: an index mark crossed in the last cycle
DI_INDEX = 1 << 16


@dataclass(frozen=True)
class SwitchConfig:
    """The switches of one axis, physical counts (None: not fitted).

    Attributes
    ----------
    home : float or None
        Home switch edge.  Active for positions >= ``home`` (a *positive* home switch, CiA 402
        methods 3, 4, 19, 20), or <= ``home`` with ``home_below`` (a negative one: 5, 6, 21, 22).
    limit_neg, limit_pos : float or None
        Limit switches: active at positions <= ``limit_neg`` and >= ``limit_pos``.
    index_period : float or None
        Encoder index marks at ``index_phase + k * index_period`` (one per revolution or lead), counts.
    power_on_offset : float
        ``shift`` at power-on: the encoder reads ``physical - power_on_offset``, counts.
    max_travel : float or None
        A homing search that moves farther than this gives up (homing error); None: 10**7 counts.
    """

    home: float | None = None
    home_below: bool = False
    limit_neg: float | None = None
    limit_pos: float | None = None
    index_period: float | None = None
    index_phase: float = 0.0
    power_on_offset: float = 0.0
    max_travel: float | None = None


class Switches:
    """Switch states of one axis at a physical position, and the encoder shift."""

    def __init__(self, cfg: SwitchConfig | None = None) -> None:
        self.cfg = cfg if cfg is not None else SwitchConfig()
        self.shift = float(self.cfg.power_on_offset)
        self.index_seen = False

    def physical(self, encoder: float) -> float:
        """Physical position of an encoder reading, counts."""
        return encoder + self.shift

    def neg(self, p: float) -> bool:
        """Negative limit switch active at physical ``p``."""
        lo = self.cfg.limit_neg
        return lo is not None and p <= lo

    def pos(self, p: float) -> bool:
        """Positive limit switch active at physical ``p``."""
        hi = self.cfg.limit_pos
        return hi is not None and p >= hi

    def home(self, p: float) -> bool:
        """Home switch active at physical ``p``."""
        h = self.cfg.home
        if h is None:
            return False
        return p <= h if self.cfg.home_below else p >= h

    def signal(self, name: str, p: float) -> bool:
        """``"neg"``, ``"pos"`` or ``"home"`` at ``p``."""
        return {"neg": self.neg, "pos": self.pos, "home": self.home}[name](p)

    def edge(self, name: str) -> float | None:
        """Where signal ``name`` changes state (physical counts), None when not fitted."""
        c = self.cfg
        return {"neg": c.limit_neg, "pos": c.limit_pos, "home": c.home}[name]

    def index_between(self, p0: float, p1: float) -> float | None:
        """The first index mark passed moving from ``p0`` to ``p1`` (``p0`` excluded, ``p1`` included)."""
        period = self.cfg.index_period
        if not period or p0 == p1:
            return None
        ph = self.cfg.index_phase
        if p1 > p0:
            m = ph + math.floor((p0 - ph) / period + 1.0) * period
            return m if m <= p1 else None
        m = ph + math.ceil((p0 - ph) / period - 1.0) * period
        return m if m >= p1 else None

    def inputs(self, p: float) -> int:
        """Digital inputs 0x60FD at physical ``p``."""
        v = DI_NEG_LIMIT if self.neg(p) else 0
        v |= DI_POS_LIMIT if self.pos(p) else 0
        v |= DI_HOME if self.home(p) else 0
        return v | (DI_INDEX if self.index_seen else 0)


def clamp_target(target: float, lo: int, hi: int) -> tuple[float, bool]:
    """``target`` clamped to the software position limits 0x607D (off when ``lo >= hi``); and whether it was."""
    if lo >= hi:
        return target, False
    if target < lo:
        return float(lo), True
    if target > hi:
        return float(hi), True
    return target, False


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
