"""``bench_demo_series.py --wrapper`` script: ``woodctl`` with the loop's deadlines on the grid k x cycle.

The A/B of docs/results.md section 4 ("Deadlines off the scheduler tick"): phase 0 puts every deadline on the
CLOCK_MONOTONIC grid the kernel's tick fires on; the shipped phase is ``hostwatch.DEADLINE_PHASE_NS``.
"""

import sys

import woodctl.bus.host.hostwatch as hostwatch

hostwatch.DEADLINE_PHASE_NS = 0

from woodctl.cli import main  # noqa: E402

sys.exit(main(sys.argv[1:]))
