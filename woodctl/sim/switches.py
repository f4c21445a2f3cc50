"""Home switch, limit switches and encoder index of one simulated axis, and its digital inputs 0x60FD.

Positions here are *physical* counts: where the carriage really is, which a
drive with an incremental encoder does not know after power-on.  The encoder
reads ``physical - shift`` (:attr:`Switches.shift`); at power-on ``shift`` is
the configured power-on offset (arbitrary, or random from a seed), and homing
(:mod:`woodctl.sim.homing`) sets it so that the home event reads the home
offset 0x607C.  0x60FD bit layout (CiA 402): bit 0 negative limit switch,
bit 1 positive limit switch, bit 2 home switch; bit 16 (manufacturer-specific
range 16..31) the encoder index, high in the SYNC cycle in which an index
mark was crossed.  ``docs/sim.md`` has the picture.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["SwitchConfig", "Switches", "DI_NEG_LIMIT", "DI_POS_LIMIT", "DI_HOME", "DI_INDEX", "clamp_target"]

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
