"""Simulated CiA 402 servo drives (used by ``woodctl demo`` and the HIL suite).

``import woodctl.sim`` is light; the parts load on first use:

* :mod:`woodctl.sim.faults` -- ``parse_inject`` / ``Injection`` (standard library only;
  the executor imports it to parse ``--inject``).
* :mod:`woodctl.sim.axis` -- the behaviour of one axis (no canopen);
  :mod:`woodctl.sim.odstore` -- its object dictionary; :mod:`woodctl.sim.node` --
  the canopen ``LocalNode`` glue (``SimDrive``).
* :mod:`woodctl.sim.rig` -- ``start_drives`` (drives in this process) and
  ``DrivesProcess`` (``python -m woodctl.sim`` as its own process).
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "start_drives",
    "SimulatedDrives",
    "SimDrive",
    "ServoParams",
    "Injection",
    "parse_inject",
    "parse_injects",
    "EDS_PATH",
    "DrivesProcess",
    "sim_sync_timeout_factor",
]

_WHERE = {
    "start_drives": "rig",
    "SimulatedDrives": "rig",
    "DrivesProcess": "rig",
    "sim_sync_timeout_factor": "rig",
    "SimDrive": "node",
    "EDS_PATH": "node",
    "ServoParams": "servo",
    "Injection": "faults",
    "parse_inject": "faults",
    "parse_injects": "faults",
}


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'woodctl.sim' has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)
