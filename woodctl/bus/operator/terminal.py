"""Terminal keys for a running stream, and its one-line live status (only when stdin is a terminal).

Space holds or resumes, ``+`` / ``-`` change the feed override by 10 % (of
the planned feed, within [0, 1.2]), ``q`` stops along the path.  A reader
thread (normal priority, blocked in ``select`` between keys) turns each key
into an :class:`~woodctl.bus.operator.controls.OperatorControls` command and redraws
``tau  r  state`` on stderr five times a second.  The terminal is put in
cbreak mode (no echo, keys without Enter) and restored on exit.  Nothing
happens when stdin is not a terminal (scripts, tests): they use SIGUSR1 or
the API.
"""

from __future__ import annotations

import os
import select
import sys
import threading
from typing import Any, TextIO

from ..motion.pathclock import MAX_OVERRIDE
from .controls import OperatorControls

__all__ = ["KeyControls", "OVERRIDE_STEP", "apply_key"]

#: change of the override per + / - key
OVERRIDE_STEP = 0.1
#: status redraws per second
STATUS_HZ = 5.0


def apply_key(ch: str, controls: OperatorControls, override: float) -> float:
    """One key: queue its command; returns the override now requested."""
    if ch == " ":
        controls.toggle()
    elif ch in "+=":
        override = min(MAX_OVERRIDE, round(override + OVERRIDE_STEP, 6))
        controls.set_override(override)
    elif ch in "-_":
        override = max(0.0, round(override - OVERRIDE_STEP, 6))
        controls.set_override(override)
    elif ch in "qQ":
        controls.stop()
    return override


class KeyControls:
    """Context manager: the key reader and the live status while a stream runs (a no-op without a TTY).

    Parameters
    ----------
    controls : OperatorControls
    override : float
        The override at the start.
    stdin, stderr : file objects, optional
        Default ``sys.stdin`` / ``sys.stderr``.
    """

    def __init__(
        self, controls: OperatorControls, override: float = 1.0, stdin: Any = None, stderr: TextIO | None = None
    ):
        self.controls = controls
        self.override = float(override)
        self.stdin = sys.stdin if stdin is None else stdin
        self.stderr = sys.stderr if stderr is None else stderr
        self.active = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._saved: Any = None

    def __enter__(self) -> KeyControls:
        try:
            tty = self.stdin.isatty()
            fd = self.stdin.fileno()
        except (AttributeError, ValueError, OSError):
            return self
        if not tty:
            return self
        import termios
        import tty as ttymod

        try:
            self._saved = termios.tcgetattr(fd)
            ttymod.setcbreak(fd)
        except termios.error:
            return self
        self.active = True
        self.stderr.write("keys: space hold/resume, + / - override 10 %, q stop along the path\n")
        self._thread = threading.Thread(target=self._run, args=(fd,), name="woodctl-keys", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if not self.active:
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)
        import termios

        try:
            termios.tcsetattr(self.stdin.fileno(), termios.TCSADRAIN, self._saved)
        except (termios.error, ValueError, OSError):
            pass
        self.stderr.write("\n")
        self.stderr.flush()

    def _run(self, fd: int) -> None:
        period = 1.0 / STATUS_HZ
        while not self._stop.is_set():
            ready, _, _ = select.select([fd], [], [], period)
            if ready:
                data = os.read(fd, 32).decode(errors="ignore")
                for ch in data:
                    self.override = apply_key(ch, self.controls, self.override)
            self._status()

    def _status(self) -> None:
        s = self.controls.status()
        self.stderr.write(
            f"\r\x1b[Ktau {s.tau:7.3f} s  r {s.rate:5.3f}  override {self.override:4.2f}  {s.state:<8}  {s.phase}"
        )
        self.stderr.flush()
