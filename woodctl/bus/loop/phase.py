"""The cyclic loop's phases (what :class:`~woodctl.bus.loop.phases.LoopLogic` is doing in a cycle)."""

from __future__ import annotations

import enum

__all__ = ["Phase", "MOTION_PHASES", "STOP_PHASES", "WATCHED_PHASES"]


class Phase(enum.StrEnum):
    """The loop's phases, in the order of a clean run; after a fault PATH_STOP (along the path) or STOP
    (quick stop), then STOP_DISABLE."""

    START = "start"
    WAIT_FEEDBACK = "wait-feedback"
    ENABLE = "enable"
    PREROLL = "preroll"
    HOMING = "homing"  # CiA 402 homing mode (woodctl.bus.drive.homing), instead of PREROLL .. SETTLE
    STREAM = "stream"
    SETTLE = "settle"
    FINISH = "finish"
    PATH_STOP = "path-stop"
    STOP = "stop"
    STOP_DISABLE = "stop-disable"
    DONE = "done"


MOTION_PHASES = frozenset({Phase.PREROLL, Phase.STREAM, Phase.SETTLE, Phase.PATH_STOP})
STOP_PHASES = frozenset({Phase.STOP, Phase.STOP_DISABLE})
#: phases whose drives must answer every SYNC and stay enabled
WATCHED_PHASES = MOTION_PHASES | {Phase.ENABLE, Phase.HOMING}
