"""Names of the planning methods, modes and options, defined once (standard library only).

The planner, the plan file, the swarm package and the command line all take
their choices from here.
"""

from __future__ import annotations

__all__ = ["SWARM_METHODS", "METHODS", "MODES", "PLAN_MODES", "CONSTRAINTS", "COORDS"]

#: The swarm optimizers of the paper (one module each in :mod:`woodctl.swarm`).
SWARM_METHODS: tuple[str, ...] = ("goldspso", "pso", "spso", "cfpso", "goldsa")
#: Every planning method: the swarms on the 3-5-3 timing problem, the exact IPOPT reference, the
#: jerk-limited planner, and given segment times.
METHODS: tuple[str, ...] = SWARM_METHODS + ("ipopt", "jerk", "fixed")
#: Timing modes of the 3-5-3 methods: one set of segment times for all joints, or the paper's per-joint way.
MODES: tuple[str, ...] = ("sync", "per-joint")
#: Modes a plan file may record (``fixed``: the times were given).
PLAN_MODES: tuple[str, ...] = MODES + ("fixed",)
#: Constraint handling of the swarm objectives (see ``docs/timing.md``).
CONSTRAINTS: tuple[str, ...] = ("scale", "penalty")
#: Coordinates the swarm update runs in (see ``docs/swarm.md``).
COORDS: tuple[str, ...] = ("centered", "native")
