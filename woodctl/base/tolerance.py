"""The tolerances of woodctl's exact checks, defined once (standard library only).

Every module that decides whether a trajectory meets a limit imports these:
the plan verification, the timing problems, the CasADi references and the
executor's setpoint checks.
"""

from __future__ import annotations

__all__ = ["REL_TOL", "RANGE_TOL", "TIME_TOL"]

#: Relative tolerance of the exact limit check: a peak passes when ``peak <= limit * (1 + REL_TOL)``.
REL_TOL = 1e-9
#: Tolerance of the travel-range check, relative to the range's width (at least 1 m or rad): rounding only.
RANGE_TOL = 1e-12
#: Relative tolerance of the segment-time bounds: a time passes when ``lo (1 - TIME_TOL) <= t <= hi (1 + TIME_TOL)``.
TIME_TOL = 1e-12
