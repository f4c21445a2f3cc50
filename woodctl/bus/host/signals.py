"""SIGINT, SIGTERM and SIGHUP during a run: remembered, never raised, so the controlled stop can run.

:class:`SignalCatcher` is the one place the executor installs its handlers
(main thread only; elsewhere it does nothing), and SIGUSR1 when asked to
(the operator's hold/resume toggle).  The first signal is kept as
``(kind, perf_counter_ns)``; bring-up checks it between steps
(:meth:`SignalCatcher.check` raises :class:`~woodctl.errors.Interrupted`,
nothing enabled yet), the loop polls it every cycle and stops the axes.
The previous handlers are restored on exit.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable
from typing import Any

from ...errors import Interrupted

__all__ = ["SignalCatcher"]

_KINDS: dict[int, str] = {signal.SIGINT: "sigint", signal.SIGTERM: "sigterm"}
if hasattr(signal, "SIGHUP"):  # a closed terminal or ssh session: the same controlled stop as SIGTERM
    _KINDS[signal.SIGHUP] = "sighup"


class SignalCatcher:
    """Context manager: remember the first SIGINT/SIGTERM (see the module docstring).

    ``on_usr1``: called on SIGUSR1 (the operator's hold/resume toggle for scripts); None leaves SIGUSR1 alone.
    """

    def __init__(self, on_usr1: Callable[[], None] | None = None) -> None:
        self.first: tuple[str, int] | None = None
        self._old: dict[int, Any] = {}
        self._usr1 = on_usr1

    def __enter__(self) -> SignalCatcher:
        if threading.current_thread() is threading.main_thread():
            for s in _KINDS:
                self._old[s] = signal.signal(s, self._on_signal)
            if self._usr1 is not None:
                usr1 = self._usr1
                self._old[signal.SIGUSR1] = signal.signal(signal.SIGUSR1, lambda _s, _f: usr1())
        return self

    def __exit__(self, *exc: object) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old.clear()

    def _on_signal(self, signum: int, frame: Any) -> None:
        if self.first is None:
            kind = _KINDS.get(signum, "sigint")
            self.first = (kind, time.perf_counter_ns())

    def flag(self) -> tuple[str, int] | None:
        """The first signal as ``(kind, ns)``, or None."""
        return self.first

    def check(self, where: str = "bring-up") -> None:
        """Raise Interrupted (exit 130) when a signal came."""
        if self.first is not None:
            raise Interrupted(f"{self.first[0].upper()} during {where}; nothing was enabled")
