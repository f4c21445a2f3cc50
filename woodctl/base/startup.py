"""Signals from the first instruction, and a stdout that may be closed (standard library only).

:func:`install_early_handlers` is the first thing the ``woodctl`` console
script does (``woodctl.cli`` imports this module before anything else): until
the command's own handlers are in place, SIGINT, SIGTERM and SIGHUP end the
process with one line on stderr and exit 130, never a ``KeyboardInterrupt``
traceback out of an import.  Nothing has been written then (outputs are
written atomically, later).  :func:`install_run_handlers` then turns the three
into ``KeyboardInterrupt`` (``finally`` blocks run, the CLI prints one line,
exit 130); the executor and the IPOPT guard install their own while they run
(SIGHUP, a closed terminal or ssh session, is handled like SIGTERM there too).

:class:`PipeSafeStdout` replaces ``sys.stdout`` for the console script: a
reader that goes away (``woodctl demo | head -1``) makes the status and summary
lines stop being written, nothing else: no ``BrokenPipeError`` reaches the
motion or changes the exit code, and stderr still gets its one line.
"""

from __future__ import annotations

import os
import signal
import sys

TYPE_CHECKING = False  # typing costs ~25 ms of start-up; mypy reads the block below
if TYPE_CHECKING:
    from typing import TextIO

__all__ = ["install_early_handlers", "install_run_handlers", "PipeSafeStdout", "SIGNAL_NAMES", "last_signal"]

SIGNAL_NAMES: dict[int, str] = {signal.SIGINT: "SIGINT", signal.SIGTERM: "SIGTERM"}
if hasattr(signal, "SIGHUP"):
    SIGNAL_NAMES[signal.SIGHUP] = "SIGHUP"

_last: list[int] = []


def last_signal() -> str | None:
    """Name of the latest signal turned into ``KeyboardInterrupt`` (``"SIGHUP"``), or None."""
    return SIGNAL_NAMES.get(_last[-1]) if _last else None


def _early(signum: int, frame: object) -> None:
    name = SIGNAL_NAMES.get(signum, str(signum))
    os.write(2, f"woodctl: interrupted ({name} during start-up); nothing was done\n".encode())
    os._exit(130)


def _raise(signum: int, frame: object) -> None:
    _last.append(signum)
    raise KeyboardInterrupt


def install_early_handlers() -> bool:
    """Exit 130 with one line on SIGINT/SIGTERM/SIGHUP (main thread only); True when installed."""
    try:
        for s in SIGNAL_NAMES:
            signal.signal(s, _early)
    except ValueError:  # not the main thread
        return False
    return True


def install_run_handlers() -> None:
    """SIGINT/SIGTERM/SIGHUP raise ``KeyboardInterrupt`` (the CLI prints one line, exit 130)."""
    try:
        for s in SIGNAL_NAMES:
            signal.signal(s, _raise)
    except ValueError:  # not the main thread
        return


class PipeSafeStdout:
    """A text stream around ``sys.stdout`` that stops writing, silently, once the reader has gone."""

    def __init__(self, inner: TextIO) -> None:
        self._inner = inner
        self.broken = False

    def _gone(self) -> None:
        self.broken = True
        try:  # the interpreter's final flush must not fail either
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._inner.fileno())
            os.close(devnull)
        except (OSError, ValueError, AttributeError):
            pass

    def write(self, text: str) -> int:
        """Write ``text`` unless the reader has gone; returns its length either way."""
        if not self.broken:
            try:
                self._inner.write(text)
            except (BrokenPipeError, ConnectionResetError):
                self._gone()
            except OSError as exc:
                if exc.errno != 32:
                    raise
                self._gone()
        return len(text)

    def flush(self) -> None:
        """Flush unless the reader has gone."""
        if self.broken:
            return
        try:
            self._inner.flush()
        except (BrokenPipeError, ConnectionResetError):
            self._gone()

    def __getattr__(self, name: str):
        return getattr(self._inner, name)


def protect_stdout() -> None:
    """Replace ``sys.stdout`` by a :class:`PipeSafeStdout` (console script only)."""
    if not isinstance(sys.stdout, PipeSafeStdout) and sys.stdout is not None:
        sys.stdout = PipeSafeStdout(sys.stdout)  # type: ignore[assignment,unused-ignore]


def is_console_script() -> bool:
    """True when this process is the ``woodctl`` console script (not a test or a library caller)."""
    return bool(sys.argv) and os.path.basename(sys.argv[0]) == "woodctl"
