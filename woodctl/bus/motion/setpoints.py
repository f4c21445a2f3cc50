"""Setpoint table: a plan sampled at the drive cycle, in encoder counts.

The plan is sampled every cycle, converted to int32 counts per axis with
``counts_per_unit``, followed by ``hold`` copies of the final setpoint, and
checked against v_max and a_max "beyond rounding" (one count per first
difference, two per second difference; docs/executor.md explains why a plan
that passes the exact verification always passes).  The size is checked
before anything is allocated (:func:`check_table_size`).

The streaming phase takes its setpoints from a :class:`TableSetpoints`: one
row per SYNC sent (not per deadline: after a stall the next row follows, no
row is skipped, so the drive never sees a doubled step).  The source is the
one place a path clock (setpoint = plan at a scaled time) plugs in.  Only
numpy is imported here.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ...errors import TaskError, VerificationError

__all__ = ["SetpointTable", "TableSetpoints", "build_table", "check_table_size", "INT32_MAX", "MAX_ROWS"]

INT32_MAX = 2**31 - 1
#: Most setpoint rows per axis the executor builds (66.7 min at 2 ms; sampling takes about 3 x 8 bytes per
#: row and axis while the table is built).
MAX_ROWS = 2_000_000


def check_table_size(total_time: float, cycle_s: float, hold: int = 0, where: str = "plan") -> int:
    """Rows the table of a plan will have; refuses (exit 2) a table over MAX_ROWS before anything is allocated."""
    if not math.isfinite(total_time) or total_time < 0:
        raise TaskError(f"{where}: total time must be a finite number >= 0 s, got {total_time!r}")
    rows = max(1, math.ceil(total_time / cycle_s - 1e-9)) + 1 + hold
    if rows > MAX_ROWS:
        raise TaskError(
            f"{where}: {total_time:.6g} s at {cycle_s * 1e3:g} ms is {rows:.3g} setpoints per axis; "
            f"the executor holds at most {MAX_ROWS} ({MAX_ROWS * cycle_s / 60:.3g} min at this cycle)"
        )
    return rows


@dataclass(frozen=True)
class SetpointTable:
    """Target positions per cycle.

    Attributes
    ----------
    counts : ndarray of int32, shape (N, J)
        Target position per cycle and axis, counts; rows ``n_plan ..`` hold
        the final setpoint.
    counts_per_unit : ndarray, shape (J,)
        Counts per m or rad.
    cycle_s : float
    n_plan : int
        Rows that sample the plan (``K + 1``); the rest is the hold.
    max_step : ndarray, shape (J,)
        Largest |first difference|, counts per cycle.
    max_step2 : ndarray, shape (J,)
        Largest |second difference|, counts per cycle².
    """

    counts: np.ndarray
    counts_per_unit: np.ndarray
    cycle_s: float
    n_plan: int
    max_step: np.ndarray
    max_step2: np.ndarray

    def __len__(self) -> int:
        return int(self.counts.shape[0])

    @property
    def n_axes(self) -> int:
        """Number of axes J."""
        return int(self.counts.shape[1])

    @property
    def duration_s(self) -> float:
        """Streamed time of the table including the hold, s."""
        return len(self) * self.cycle_s

    def positions(self) -> np.ndarray:
        """Setpoints in m or rad, shape (N, J)."""
        return self.counts / self.counts_per_unit

    def rows(self) -> list[list[int]]:
        """The table as Python ints."""
        return self.counts.tolist()


class TableSetpoints:
    """The streaming phase's setpoints: the rows of a :class:`SetpointTable`, one per SYNC.

    The table is held as one flat int32 array (4 bytes per value); :meth:`advance` writes the next row into
    a caller's list and allocates nothing.
    """

    def __init__(self, table: SetpointTable):
        self.n_axes = table.n_axes
        self.n_rows = len(table)
        self.flat = array("i", table.counts.astype(np.int32, copy=False).tobytes())
        self.index = 0

    def first(self, out: list[int]) -> None:
        """The plan's first point (counts) into ``out``."""
        self._row(0, out)

    def start(self) -> None:
        """Streaming starts: the next :meth:`advance` gives row 1 (row 0 is where the axes stand)."""
        self.index = 0

    def advance(self, out: list[int]) -> bool:
        """The setpoint for the next SYNC into ``out``; True while rows remain after it."""
        i = self.index + 1
        if i >= self.n_rows - 1:
            i = self.n_rows - 1
        self.index = i
        self._row(i, out)
        return i < self.n_rows - 1

    def final(self, out: list[int]) -> None:
        """The last row (the held final setpoint) into ``out``."""
        self._row(self.n_rows - 1, out)

    def _row(self, i: int, out: list[int]) -> None:
        base = i * self.n_axes
        flat = self.flat
        for j in range(self.n_axes):
            out[j] = flat[base + j]


def build_table(
    plan, cycle_s: float, counts_per_unit: Sequence[float], hold: int = 0, names: Sequence[str] | None = None
) -> SetpointTable:
    """Sample ``plan`` every ``cycle_s`` into counts and check the steps.

    Parameters
    ----------
    plan : Plan
        Anything with ``sample(t) -> (q, qd, qdd)`` ((N, J) arrays),
        ``total_time`` and ``joints[i].v_max / .a_max / .name``.
    cycle_s : float
        Cycle period, s (> 0).
    counts_per_unit : sequence of float, length J
        Encoder counts per m (prismatic) or rad (revolute).
    hold : int
        Extra rows holding the final setpoint.

    Returns
    -------
    SetpointTable

    Raises
    ------
    VerificationError
        (exit 1) when a sampled step exceeds v_max or a_max beyond rounding.
    TaskError
        (exit 2) when a setpoint does not fit in int32 counts.
    """
    if not cycle_s > 0 or not math.isfinite(cycle_s):
        raise TaskError(f"cycle: must be a finite number > 0 s, got {cycle_s!r}")
    cpu = np.asarray(counts_per_unit, dtype=float)
    J = len(plan.joints)
    if cpu.shape != (J,):
        raise TaskError(f"can.counts_per_unit: need {J} values (one per joint), got {cpu.size}")
    names = list(names) if names is not None else [j.name for j in plan.joints]
    T = float(plan.total_time)
    check_table_size(T, cycle_s, hold)
    K = max(1, math.ceil(T / cycle_s - 1e-9))
    t = np.minimum(np.arange(K + 1) * cycle_s, T)
    q = np.atleast_2d(plan.sample(t)[0]).reshape(K + 1, J)
    scaled = np.rint(q * cpu)
    big = np.abs(scaled) > INT32_MAX
    if big.any():
        k, j = map(int, np.argwhere(big)[0])
        raise TaskError(
            f"can.counts_per_unit[{j}]: joint {names[j]} setpoint {q[k, j]:g} at t = {t[k]:g} s is "
            f"{scaled[k, j]:.0f} counts, outside int32"
        )
    counts = scaled.astype(np.int32)
    if hold > 0:
        counts = np.vstack([counts, np.repeat(counts[-1:], hold, axis=0)])
    c = counts.astype(np.int64)
    # the drives stand at the first setpoint before it (a plan starts at rest), and the hold continues the
    # table at rest (at least one more row for the check): a plan that starts or ends moving shows as a step
    ext = np.vstack([c[:1], c, c[-1:]])
    d1 = np.diff(ext, axis=0)[1:]
    d2 = np.diff(ext, 2, axis=0)
    max1 = np.abs(d1).max(axis=0)
    max2 = np.abs(d2).max(axis=0) if d2.shape[0] else np.zeros(J, dtype=np.int64)
    for j, jt in enumerate(plan.joints):
        lim1 = jt.v_max * cpu[j] * cycle_s + 1.0
        lim2 = jt.a_max * cpu[j] * cycle_s**2 + 2.0
        if max1[j] > lim1:
            k = int(np.argmax(np.abs(d1[:, j])))
            v = d1[k, j] / cpu[j] / cycle_s
            raise VerificationError(
                f"setpoint table: joint {j + 1} ({names[j]}) step {k} -> {k + 1} (t = {k * cycle_s:.6g} s) is "
                f"{d1[k, j]} counts per {cycle_s * 1e3:g} ms cycle = {v:.6g} /s, over v_max {jt.v_max:g} /s "
                f"beyond rounding"
            )
        if max2[j] > lim2:
            k = int(np.argmax(np.abs(d2[:, j])))
            a = d2[k, j] / cpu[j] / cycle_s**2
            raise VerificationError(
                f"setpoint table: joint {j + 1} ({names[j]}) second difference at step {k} (t = {k * cycle_s:.6g} s) "
                f"is {d2[k, j]} counts = {a:.6g} /s^2, over a_max {jt.a_max:g} /s^2 beyond rounding"
            )
    return SetpointTable(counts, cpu, float(cycle_s), K + 1, max1, max2)
