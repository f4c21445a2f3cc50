"""The one place that touches private attributes of canopen 2.4.1 and python-can 4.6.1.

Each function names the attribute it reads and what to do when a release
renames it; callers never reach into ``_private`` names themselves.  Only the
standard library is imported here (the libraries' objects are passed in).
"""

from __future__ import annotations

import threading
from typing import Any

__all__ = ["nmt_state_code", "od_object", "notifier_threads"]


def nmt_state_code(nmt: Any) -> int:
    """The NMT state of a canopen ``NmtBase`` as its CiA 301 code (0x05 OPERATIONAL, 0x7F PRE-OPERATIONAL, ...).

    canopen's public ``nmt.state`` is the state's name (a dict lookup per
    call); the per-SYNC path compares the integer ``nmt._state`` instead.
    """
    return nmt._state


def od_object(od: Any, index: int, subindex: int = 0) -> Any:
    """The ``ODVariable`` at ``index:subindex`` of a canopen ``ObjectDictionary``, or None.

    The public equivalent of ``LocalNode._find_object`` (which raises SDO
    aborts instead of returning None).
    """
    if index not in od:
        return None
    obj = od[index]
    if hasattr(obj, "subindices"):  # ODRecord / ODArray
        return obj.get(subindex, None)
    return obj if subindex == 0 else None


def notifier_threads(notifier: Any) -> list[threading.Thread]:
    """The receive threads a python-can ``Notifier`` started (one per bus without an event loop).

    python-can keeps them in ``Notifier._readers`` (threads, or file
    descriptors when it runs on an asyncio loop); there is no public accessor.
    Returns an empty list when the attribute is missing (a future release),
    so a liveness check degrades to ``notifier.exception`` alone.
    """
    readers = getattr(notifier, "_readers", None) or ()
    return [r for r in readers if isinstance(r, threading.Thread)]
