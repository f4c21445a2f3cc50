"""CasADi plumbing shared by the reference solvers: IPOPT options, the solver cache, status codes,
and progress + interrupt for long solves.  This package is the only part of woodctl that imports CasADi.

Use::

    solver = nlpsol("woodctl_x", nlp, opts)        # IPOPT with the shared iteration callback attached
    with interruptible("jerk planner") as mon:     # SIGINT/SIGTERM only set a flag (main thread only)
        mon.stage = "window 3/40"                  # optional, shown in the progress line
        res, stats = ipopt_call(solver, x0=..., lbx=..., ubx=..., lbg=..., ubg=..., p=...)
        mon.check()                                # between solves or in long Python loops
    if stats["return_status"] not in OK_STATUS: ...

``ipopt_call`` raises :class:`woodctl.errors.Interrupted` (exit 130) after a stopped solve, never a
partial result; IPOPT stops at the next iteration (the callback returns nonzero).  Solves longer than
:data:`PROGRESS_AFTER` print one progress line on stderr at most every :data:`PROGRESS_EVERY` (iteration,
objective, primal infeasibility; overwritten on a terminal).  Outside ``interruptible`` each
``ipopt_call`` guards itself.  Details: ``docs/reference.md``.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")  # MUMPS/BLAS threads only load the second core (docs/results.md)

import casadi as ca
import numpy as np

from ..errors import Interrupted

__all__ = [
    "ca",
    "IPOPT_BASE",
    "OK_STATUS",
    "CACHE",
    "nlpsol",
    "interruptible",
    "ipopt_call",
    "SolveMonitor",
    "PROGRESS_AFTER",
    "PROGRESS_EVERY",
]

#: IPOPT options every reference solver starts from.
IPOPT_BASE: dict[str, Any] = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "print_time": False,
    "ipopt.bound_relax_factor": 0.0,
}
#: IPOPT return statuses that are accepted (the exact check decides afterwards).
OK_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: Solvers and grids built once per structure (number of joints, segments, intervals).
CACHE: dict[tuple, Any] = {}
#: A guarded region prints progress once it has run this long, s (environment ``WOODCTL_PROGRESS_AFTER`` overrides).
try:
    PROGRESS_AFTER = max(0.0, float(os.environ.get("WOODCTL_PROGRESS_AFTER", "1.0")))
except ValueError:
    PROGRESS_AFTER = 1.0
#: At most one progress line per this many seconds.
PROGRESS_EVERY = 1.0

_SIGNALS = (signal.SIGINT, signal.SIGTERM) + ((signal.SIGHUP,) if hasattr(signal, "SIGHUP") else ())
_ACTIVE: list[SolveMonitor] = []
_CALLBACKS: list[Any] = []  # keep the Python callback objects alive as long as their solvers


class SolveMonitor:
    """State of one guarded region: the interrupt flag, iteration count and progress output.

    Attributes
    ----------
    label : str
        Shown in progress lines and in the :class:`Interrupted` message.
    stage : str
        Free text shown in the progress line (for example ``"window 3/40"``).
    signum : int or None
        The signal received, if any.
    iterations : int
        IPOPT iterations seen in this region (all solves).
    """

    def __init__(self, label: str):
        self.label = label
        self.stage = ""
        self.signum: int | None = None
        self.iterations = 0
        self.t0 = time.perf_counter()
        self._last = -np.inf
        self._printed = False
        self._tty = bool(getattr(sys.stderr, "isatty", lambda: False)())
        self._bounds: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def interrupted(self) -> bool:
        """True once SIGINT or SIGTERM arrived in this region."""
        return self.signum is not None

    def check(self) -> None:
        """Raise :class:`Interrupted` when a signal arrived (call between solves, in long loops)."""
        if self.signum is not None:
            name = signal.Signals(self.signum).name
            raise Interrupted(
                f"{self.label}: interrupted by {name} after {time.perf_counter() - self.t0:.1f} s "
                f"({self.iterations} IPOPT iterations); nothing written"
            )

    def _iteration(self, f: Any, g: Any) -> int:
        """Called by the IPOPT callback each iteration: 1 = stop the solve, 0 = go on."""
        self.iterations += 1
        now = time.perf_counter()
        if now - self.t0 >= PROGRESS_AFTER and now - self._last >= PROGRESS_EVERY and self.signum is None:
            self._last = now
            self._progress(now, float(f), g)
        return 1 if self.signum is not None else 0

    def step(self, stage: str, objective: float) -> None:
        """Progress from a Python loop (no IPOPT iteration): sets ``stage``, prints as an iteration would."""
        self.stage = stage
        now = time.perf_counter()
        if now - self.t0 >= PROGRESS_AFTER and now - self._last >= PROGRESS_EVERY and self.signum is None:
            self._last = now
            self._progress(now, objective, None)

    def _line(self, now: float, f: float, g: Any) -> str:
        stage = f", {self.stage}" if self.stage else ""
        if g is None:
            return f"woodctl: {self.label}{stage}: {now - self.t0:.1f} s, objective {f:.6g}"
        inf = float("nan")
        if self._bounds is not None:
            gv = np.asarray(g, float).ravel()
            lo, hi = self._bounds
            if gv.size == lo.size:
                inf = float(np.max(np.maximum(lo - gv, gv - hi), initial=0.0))
        return (
            f"woodctl: {self.label}{stage}: {now - self.t0:.1f} s, iteration {self.iterations}, "
            f"objective {f:.6g}, primal infeasibility {inf:.1e}"
        )

    def _progress(self, now: float, f: float, g: Any) -> None:
        line = self._line(now, f, g)
        sys.stderr.write(f"\r{line}\x1b[K" if self._tty else line + "\n")
        sys.stderr.flush()
        self._printed = True

    def _close(self) -> None:
        if self._printed and self._tty:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _on_signal(signum: int, frame: object) -> None:
    """SIGINT/SIGTERM inside a guarded region: only set the flag (CasADi would swallow an exception)."""
    if _ACTIVE:
        _ACTIVE[0].signum = signum


@contextmanager
def interruptible(label: str) -> Iterator[SolveMonitor]:
    """Guard a region of CasADi/IPOPT solves against SIGINT/SIGTERM and show progress on stderr.

    In the main thread, SIGINT and SIGTERM only set the monitor's flag while the region runs (the old
    handlers are restored afterwards); in other threads no handler is installed.  Nested regions share
    the outermost monitor.  Leaving the region with the flag set raises :class:`Interrupted`.

    Parameters
    ----------
    label : str
        What is being solved (``"jerk planner"``), for the progress line and the message.

    Yields
    ------
    SolveMonitor
    """
    if _ACTIVE:
        yield _ACTIVE[0]
        return
    mon = SolveMonitor(label)
    main = threading.current_thread() is threading.main_thread()
    old = {s: signal.signal(s, _on_signal) for s in _SIGNALS} if main else {}
    _ACTIVE.append(mon)
    try:
        yield mon
        mon.check()
    finally:
        _ACTIVE.remove(mon)
        for s, h in old.items():
            signal.signal(s, h)
        mon._close()


class _IterationCallback(ca.Callback):
    """IPOPT ``iteration_callback``: objective and constraints in, 0 (go on) or 1 (stop) out."""

    def __init__(self, name: str, ng: int):
        ca.Callback.__init__(self)
        self._ng = ng
        self.construct(name, {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "stop"

    def get_sparsity_in(self, i: int) -> Any:
        n = ca.nlpsol_out(i)
        if n == "f":
            return ca.Sparsity.dense(1, 1)
        if n == "g":
            return ca.Sparsity.dense(self._ng, 1)
        return ca.Sparsity(0, 0)

    def eval(self, arg: Any) -> list:
        return [_ACTIVE[0]._iteration(arg[1], arg[2]) if _ACTIVE else 0]


def nlpsol(name: str, nlp: dict[str, Any], opts: dict[str, Any]) -> Any:
    """``casadi.nlpsol(name, "ipopt", nlp, opts)`` with the shared iteration callback attached.

    Parameters
    ----------
    name : str
        Solver name.
    nlp : dict
        ``x``, ``f``, ``g`` (and ``p``) expressions.
    opts : dict
        Solver options (start from :data:`IPOPT_BASE`).
    """
    ng = int(nlp["g"].numel()) if "g" in nlp else 0
    cb = _IterationCallback(f"{name}_progress", ng)
    _CALLBACKS.append(cb)
    return ca.nlpsol(name, "ipopt", nlp, {**opts, "iteration_callback": cb})


def ipopt_call(solver: Any, **args: Any) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """One interruptible IPOPT solve of a solver built by :func:`nlpsol`.

    Parameters
    ----------
    solver : casadi.Function
        From :func:`nlpsol`.
    **args
        ``x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0`` as for the CasADi solver.

    Returns
    -------
    result : dict
        The solver's outputs (``x``, ``f``, ``g``, ``lam_x``, ``lam_g``, ``lam_p``) as flat float arrays.
    stats : dict
        ``solver.stats()``: ``return_status``, ``iter_count``, ``success``, timings.

    Raises
    ------
    Interrupted
        SIGINT or SIGTERM arrived before or during the solve (the solve was stopped at its next iteration).
    """
    with interruptible("IPOPT solve") as mon:
        mon.check()
        ng = int(solver.size1_in("lbg"))
        lbg = np.broadcast_to(np.asarray(args.get("lbg", 0.0), float).ravel(), (ng,)) if ng else np.zeros(0)
        ubg = np.broadcast_to(np.asarray(args.get("ubg", 0.0), float).ravel(), (ng,)) if ng else np.zeros(0)
        mon._bounds = (lbg, ubg)
        try:
            r = solver(**args)
        finally:
            mon._bounds = None
        mon.check()
        stats = solver.stats()
        return {k: np.asarray(v, float).ravel() for k, v in r.items()}, stats
