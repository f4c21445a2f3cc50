"""The tracking history of a run (for the demo's figure), in preallocated arrays.

One row per cycle from the pre-roll on, through the controlled stop until
the loop ends: stream time (s, negative during the pre-roll), the target
the drive followed (counts), the reported position (counts), the Kalman
estimates of velocity and acceleration (SI), whether the sample was
fresh, and the path time tau and rate r of the target (NaN without a path
clock).  Rows go into ``array`` buffers sized at the start (doubled if a run
is longer), so adding a row allocates nothing that survives the cycle.
"""

from __future__ import annotations

from array import array
from collections.abc import Sequence

import numpy as np

__all__ = ["History"]


class History:
    """Preallocated per-cycle history of ``n_axes`` axes (capacity in rows)."""

    def __init__(self, n_axes: int, capacity: int):
        self.n = n_axes
        self.cap = max(16, int(capacity))
        self.rows = 0
        self._t = array("d", bytes(8 * self.cap))
        self._target = array("d", bytes(8 * self.cap * n_axes))
        self._actual = array("d", bytes(8 * self.cap * n_axes))
        self._v = array("d", bytes(8 * self.cap * n_axes))
        self._a = array("d", bytes(8 * self.cap * n_axes))
        self._fresh = array("b", bytes(self.cap * n_axes))
        self._tau = array("d", bytes(8 * self.cap))
        self._rate = array("d", bytes(8 * self.cap))

    def _grow(self) -> None:
        for name in ("_t", "_target", "_actual", "_v", "_a", "_fresh", "_tau", "_rate"):
            buf = getattr(self, name)
            buf.extend(buf)  # doubles (the old content is overwritten as rows come)
        self.cap *= 2

    def add(
        self,
        t: float,
        target: Sequence[int],
        actual: Sequence[int],
        est: Sequence,
        fresh: Sequence[bool],
        tau: float = float("nan"),
        rate: float = float("nan"),
    ) -> None:
        """One row: ``est[i].v`` / ``est[i].a`` are the estimator states; ``tau`` (s), ``rate`` of the target."""
        if self.rows >= self.cap:
            self._grow()
        r = self.rows
        self._t[r] = t
        self._tau[r] = tau
        self._rate[r] = rate
        base = r * self.n
        for i in range(self.n):
            self._target[base + i] = target[i]
            self._actual[base + i] = actual[i]
            e = est[i]
            self._v[base + i] = e.v
            self._a[base + i] = e.a
            self._fresh[base + i] = 1 if fresh[i] else 0
        self.rows = r + 1

    def arrays(self) -> dict[str, np.ndarray] | None:
        """``t`` (N,), ``target_counts``, ``actual_counts``, ``v_est``, ``a_est``, ``fresh`` (N, J), and ``tau``,
        ``rate`` (N,) when the run had a path clock; None if empty."""
        if not self.rows:
            return None
        n, J = self.rows, self.n

        def mat(buf: array, dtype: type = float) -> np.ndarray:
            return (
                np.frombuffer(buf, dtype=np.float64 if dtype is float else np.int8)[: n * J].reshape(n, J).astype(dtype)
            )

        tau = np.frombuffer(self._tau, dtype=np.float64)[:n].copy()
        rate = np.frombuffer(self._rate, dtype=np.float64)[:n].copy()
        out = {
            "t": np.frombuffer(self._t, dtype=np.float64)[:n].copy(),
            "target_counts": mat(self._target),
            "actual_counts": mat(self._actual),
            "v_est": mat(self._v),
            "a_est": mat(self._a),
            "fresh": mat(self._fresh, bool),
        }
        if not np.isnan(tau).all():  # a run through the path clock
            out["tau"], out["rate"] = tau, rate
        return out
