"""Old home of the simulated drive, kept so that ``from woodctl.sim.drive import start_drives`` still works.

TO BE REMOVED once ``woodctl/commands/demo.py`` and ``hil/`` import from
:mod:`woodctl.sim.rig` (start_drives, SimulatedDrives) and
:mod:`woodctl.sim.node` (SimDrive, EDS_PATH).
"""

from __future__ import annotations

from .axis import EmcyRecord
from .node import EDS_PATH, SimDrive
from .rig import SimulatedDrives, start_drives

__all__ = ["SimDrive", "SimulatedDrives", "start_drives", "EDS_PATH", "EmcyRecord"]
