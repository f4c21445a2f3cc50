"""Bus-load estimate of the cyclic traffic: the frames the drives and the executor send per cycle.

Per cycle: one SYNC, one RPDO per drive, the TPDOs each drive sends (after bring-up exactly
TPDO1 on every SYNC: :mod:`woodctl.bus.drive.bringup` disables every other PDO), and the
heartbeats of every drive and of the executor averaged over the cycle.  A frame's length is
counted with worst-case bit stuffing (:func:`frame_bits`).  SDO, NMT and EMCY frames are not
cyclic and are left out.  The derivation and worked figures: ``docs/busload.md``.

Only the standard library is imported here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from ..errors import UsageError
from . import profile as cia402

__all__ = [
    "frame_bits",
    "BusLoad",
    "estimate",
    "check",
    "MAX_LOAD",
    "SYNC_BYTES",
    "PDO_BYTES",
    "HEARTBEAT_BYTES",
    "RPDO_BYTES",
    "TPDO_BYTES",
    "BRINGUP_TPDOS",
]

#: Largest accepted bus load (fraction of the bit time).
MAX_LOAD = 0.70
SYNC_BYTES = 0
#: data bytes of the RPDO the executor sends and of the TPDO bring-up leaves on, from their maps
RPDO_BYTES = sum(bits for _i, _s, bits in cia402.RPDO1_MAP) // 8
TPDO_BYTES = sum(bits for _i, _s, bits in cia402.TPDO1_MAP) // 8
PDO_BYTES = RPDO_BYTES
HEARTBEAT_BYTES = 1
#: the TPDOs of one drive after bring-up: (data bytes, sent on every n-th SYNC)
BRINGUP_TPDOS: tuple[tuple[int, int], ...] = ((TPDO_BYTES, cia402.TPDO_TRANSMISSION_TYPE),)


def frame_bits(n_bytes: int, stuffing: bool = True) -> int:
    """Bits on the wire of a standard (11-bit id) data frame with ``n_bytes`` bytes.

    ``47 + 8n`` (including the 3-bit intermission) plus, with ``stuffing``,
    the worst case ``floor((34 + 8n - 1) / 4)`` stuff bits.
    """
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"n_bytes must be in 0..8, got {n_bytes}")
    bits = 47 + 8 * n_bytes
    if stuffing:
        bits += (34 + 8 * n_bytes - 1) // 4
    return bits


@dataclass(frozen=True)
class BusLoad:
    """The estimate for one configuration.

    Attributes
    ----------
    bits_per_cycle : float
        Cyclic bits per cycle (SYNC + PDOs + averaged heartbeats).
    busy_s : float
        Bus time those bits take per cycle at ``bitrate``, s.
    load : float
        ``busy_s / cycle_s`` (fraction; > 1 means the traffic cannot fit).
    min_cycle_s : float
        Shortest cycle at which the load stays <= ``max_load``, s.
    """

    bitrate: int
    cycle_s: float
    drives: int
    heartbeat_s: float
    feedback: bool
    bits_per_cycle: float
    busy_s: float
    load: float
    min_cycle_s: float
    max_load: float = MAX_LOAD

    @property
    def ok(self) -> bool:
        """True when the load is within ``max_load``."""
        return self.load <= self.max_load

    def describe(self) -> str:
        """One line: bits, bus time and load."""
        return (
            f"{self.bits_per_cycle:.1f} bit per {self.cycle_s * 1e3:g} ms cycle = "
            f"{self.busy_s * 1e3:.4g} ms of bus time at {self.bitrate / 1e3:g} kbit/s, "
            f"load {100 * self.load:.1f} %"
        )


def estimate(
    drives: int,
    cycle_s: float,
    bitrate: int,
    heartbeat_s: float,
    feedback: bool = True,
    max_load: float = MAX_LOAD,
    tpdos: Sequence[tuple[int, int]] = BRINGUP_TPDOS,
) -> BusLoad:
    """Bus load of the cyclic traffic (see the module docstring).

    Parameters
    ----------
    drives : int
        Number of drives (one RPDO each, and their TPDOs with ``feedback``).
    cycle_s : float
        Cycle period, s.
    bitrate : int
        Bit/s (> 0).
    heartbeat_s : float
        Heartbeat producer time of each drive and of the executor, s.
    tpdos : sequence of (int, int)
        The TPDOs one drive sends: (data bytes, on every n-th SYNC).  Default:
        what bring-up leaves on (TPDO1, 6 bytes, every SYNC); pass
        ``woodctl.cia402.eds.default_tpdos(od)`` for a drive left at its EDS defaults.
    """
    if bitrate <= 0:
        raise ValueError("bitrate must be > 0 for a bus-load estimate")
    tpdo_bits = sum(frame_bits(n) / every for n, every in tpdos) if feedback else 0.0
    fixed = frame_bits(SYNC_BYTES) + drives * (frame_bits(RPDO_BYTES) + tpdo_bits)
    hb_rate = (drives + 1) * frame_bits(HEARTBEAT_BYTES) / heartbeat_s  # bit/s
    bits = fixed + hb_rate * cycle_s
    busy = bits / bitrate
    room = max_load * bitrate - hb_rate
    min_cycle = fixed / room if room > 0 else math.inf
    return BusLoad(bitrate, cycle_s, drives, heartbeat_s, feedback, bits, busy, busy / cycle_s, min_cycle, max_load)


def check(drives: int, cycle_s: float, bitrate: int, heartbeat_s: float, feedback: bool = True) -> BusLoad | None:
    """Estimate and refuse an overloaded bus.

    ``bitrate == 0`` means a bus without a bit rate (python-can ``virtual``):
    no check, returns None.

    Raises
    ------
    UsageError
        (exit 2) when the load exceeds :data:`MAX_LOAD`, with the figure and
        the shortest cycle that would fit.
    """
    if bitrate == 0:
        return None
    est = estimate(drives, cycle_s, bitrate, heartbeat_s, feedback)
    if not est.ok:
        fit = (
            f"the shortest cycle that fits is {math.ceil(est.min_cycle_s * 1e5) / 1e2:g} ms"
            if math.isfinite(est.min_cycle_s)
            else "no cycle fits (heartbeats alone exceed the limit)"
        )
        raise UsageError(
            f"--cycle-ms: {cycle_s * 1e3:g} ms overloads the bus: {est.describe()} "
            f"(limit {100 * MAX_LOAD:.0f} %); {fit}"
        )
    return est
