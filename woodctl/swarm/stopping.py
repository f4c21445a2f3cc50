"""The swarm's stopping rule on convergence (numpy only); docs/swarm.md."""

from __future__ import annotations

import numpy as np

__all__ = ["StallRule"]


class StallRule:
    """Stop when no run's best improved by more than ``tol`` for ``patience`` iterations.

    An improvement counts when the best drops more than ``tol`` below the
    best at the run's last counted improvement; the rule fires at the end of
    an iteration in which every run has gone ``patience`` iterations without
    one.  It changes nothing before it fires: the iterations run are those of
    the fixed-count run.
    """

    def __init__(self, patience: int, tol: float):
        self.patience, self.tol = int(patience), float(tol)
        self.ref = np.empty(0)
        self.last = np.empty(0, dtype=np.int64)

    def start(self, Gf: np.ndarray) -> None:
        self.ref = Gf.copy()
        self.last = np.zeros(Gf.size, dtype=np.int64)

    def stalled(self, it: int, Gf: np.ndarray) -> bool:
        """Update with the bests after iteration ``it``; True when every run has stalled."""
        if Gf.size == 1:  # plain floats: cheaper
            if float(Gf[0]) < float(self.ref[0]) - self.tol:
                self.ref[0] = Gf[0]
                self.last[0] = it
            return it - int(self.last[0]) >= self.patience
        imp = Gf < self.ref - self.tol
        if imp.any():
            self.ref[imp] = Gf[imp]
            self.last[imp] = it
        return bool(np.all(it - self.last >= self.patience))
