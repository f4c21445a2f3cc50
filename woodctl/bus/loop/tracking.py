"""Which SYNC each drive's latest TPDO answers: freshness, owed answers, late TPDOs, CiA 402 states.

At each deadline, before SYNC k goes out, the loop copies the latest TPDO of
every axis (:meth:`TpdoTracker.snapshot`); no answer to SYNC k can be in it.
A TPDO that arrived after SYNC k-1 was sent is *fresh* (age 0).  A drive
answers every SYNC once, in order, so with SYNCs 0..k-1 sent and ``count``
TPDOs received since a baseline, ``owed`` answers are still on their way and
the latest one answers SYNC k-1-owed.  Only ``owed == 0`` is a sample at the
expected instant (:attr:`TpdoTracker.sample`); the estimator skips the others
(a sample one cycle off in time reads as an acceleration spike).  A lost
TPDO would leave ``owed`` at 1 for good: ``REBASE_AFTER`` cycles in a row with
exactly one timely TPDO each re-baseline it.

Everything is preallocated per axis; :meth:`update` allocates nothing.
"""

from __future__ import annotations

from collections.abc import Sequence

from ...cia402 import profile as cia402
from ...cia402.profile import State

__all__ = ["TpdoTracker", "REBASE_AFTER"]

#: cycles in a row with exactly one timely TPDO after which the owed count is re-baselined
REBASE_AFTER = 50


class TpdoTracker:
    """Per-axis TPDO bookkeeping (index i = axis).

    Attributes
    ----------
    sw, pos, sync, count : list of int
        The snapshot: statusword, position (counts), SYNC index current at arrival (-1: none), TPDO count.
    age : list of int
        ``(k - 1) - sync``: 0 for a TPDO answering the previous SYNC (or later).
    fresh : list of bool
        A TPDO at least as new as the previous SYNC.
    sample : list of bool
        Fresh, new since the last cycle and nothing owed: a position sample at the expected instant.
    states : list of State or None
        Decoded from the statusword (None: none yet, or no valid state).
    late : int
        Cycles x axes without a fresh TPDO while counting (motion and enable phases).
    """

    def __init__(self, n_axes: int):
        n = n_axes
        self.n = n
        self.sw = [0] * n
        self.pos = [0] * n
        self.sync = [-1] * n
        self.count = [0] * n
        self.age = [0] * n
        self.fresh = [False] * n
        self.sample = [False] * n
        self.states: list[State | None] = [None] * n
        self.late = 0
        self._last_count = [0] * n
        self._base: list[int | None] = [None] * n
        self._steady = [0] * n

    def snapshot(self, latest: Sequence[tuple[int, int, int, int]]) -> None:
        """Copy the receive thread's latest TPDOs (at the deadline, before SYNC k is sent)."""
        sw, pos, sync, count = self.sw, self.pos, self.sync, self.count
        for i in range(self.n):
            sw[i], pos[i], sync[i], count[i] = latest[i]

    def update(self, k: int, counting: bool) -> None:
        """Ages, freshness, owed answers and states for cycle ``k`` (after :meth:`snapshot`).

        ``counting``: add the axes without a fresh TPDO to :attr:`late`.
        """
        for i in range(self.n):
            s = self.sync[i]
            age = (k - 1) - s
            self.age[i] = age
            c = self.count[i]
            new = c - self._last_count[i]
            self._last_count[i] = c
            seen = s >= 0
            if seen and age <= 0 and self._base[i] is None:
                self._base[i] = k - c
            owed = 0
            base = self._base[i]
            if base is not None:
                owed = k - base - c
                self._steady[i] = self._steady[i] + 1 if (new == 1 and age <= 0) else 0
                if owed < 0 or (owed > 0 and self._steady[i] >= REBASE_AFTER):
                    self._base[i] = k - c
                    owed = 0
            fresh = seen and age <= 0
            self.fresh[i] = fresh
            self.sample[i] = fresh and new >= 1 and owed == 0
            if seen:
                try:
                    self.states[i] = cia402.decode_statusword(self.sw[i])
                except cia402.InvalidStatusword:
                    self.states[i] = None
            if counting and not fresh:
                self.late += 1

    def set_state(self, i: int, sw: int) -> None:
        """State of axis ``i`` from a statusword read another way (SDO), when its TPDOs stopped."""
        if not self.fresh[i]:
            self.sw[i] = sw
            try:
                self.states[i] = cia402.decode_statusword(sw)
            except cia402.InvalidStatusword:
                pass

    def all_fresh(self) -> bool:
        """Every axis has a fresh TPDO."""
        return all(self.fresh)
