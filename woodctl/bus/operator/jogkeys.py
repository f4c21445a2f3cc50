"""Terminal keys of ``woodctl jog`` (the pattern of :mod:`woodctl.bus.operator.terminal`: cbreak mode, a status line).

``1``..``9`` choose the joint, ``+``/``=`` and ``-``/``_`` jog continuously while the key repeats (each
repeat is a key event for the deadman), ``]`` / ``[`` step by the increment, ``i`` cycles the increment
through :data:`woodctl.bus.operator.jog.STEPS`, space stops, ``q`` ends the jog.
"""

from __future__ import annotations

import os
import select
import threading
from typing import Any, TextIO

from .jog import STEPS, Jog

__all__ = ["jog_key", "read_keys"]


def jog_key(ch: str, jog: Jog, step_index: int) -> int:
    """One key applied to ``jog``; returns the increment index now chosen."""
    if ch.isdigit() and 1 <= int(ch) <= jog.n_axes:
        jog.select(int(ch) - 1)
    elif ch in "+=":
        jog.press(+1)
    elif ch in "-_":
        jog.press(-1)
    elif ch == "]":
        jog.step(STEPS[step_index])
    elif ch == "[":
        jog.step(-STEPS[step_index])
    elif ch in "iI":
        step_index = (step_index + 1) % len(STEPS)
    elif ch == " ":
        jog.stop()
    elif ch in "qQ":
        jog.quit()
    return step_index


def read_keys(jog: Jog, stdin: Any, stderr: TextIO, stop: threading.Event) -> None:
    """Read keys from the terminal ``stdin`` until ``stop`` or ``q``; the status on ``stderr`` (5 Hz)."""
    import termios
    import tty

    fd = stdin.fileno()
    saved = termios.tcgetattr(fd)
    tty.setcbreak(fd)
    stderr.write("keys: 1-9 joint, +/- jog (hold), ]/[ step, i increment, space stop, q quit\n")
    k = 1
    try:
        while not stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.2)
            if ready:
                for ch in os.read(fd, 32).decode(errors="ignore"):
                    k = jog_key(ch, jog, k)
                    if ch in "qQ":
                        return
            ax = jog.axes[jog.selected]
            stderr.write(
                f"\r\x1b[Kjoint {jog.selected + 1} ({ax.name}) at {jog.p[jog.selected]:.6f}  "
                f"v {jog.v[jog.selected]:+.4f}  step {STEPS[k]:g}"
            )
            stderr.flush()
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
        stderr.write("\n")
