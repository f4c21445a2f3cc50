"""The SCHED_FIFO order of the executor's threads and the simulated drives (the docstrings name no number).

The loop above its receive thread above the drives' process (its own process beside the executor), and
drives inside the executor's process below the receive thread: a drive thread that holds the GIL at a
priority above the receive thread could delay the feedback the loop waits for.
"""

from woodctl.bus.host.realtime import HELPER_PRIORITY_BELOW, LOOP_PRIORITY
from woodctl.commands.demo import IN_PROCESS_DRIVES_FIFO_BELOW
from woodctl.sim.rtthreads import DRIVES_RT_PRIORITY


def test_the_loop_is_above_its_receive_thread_above_the_drives():
    assert HELPER_PRIORITY_BELOW is not None and HELPER_PRIORITY_BELOW > 0
    receive = LOOP_PRIORITY - HELPER_PRIORITY_BELOW
    assert 1 <= DRIVES_RT_PRIORITY < receive < LOOP_PRIORITY <= 99
    assert 1 <= LOOP_PRIORITY - IN_PROCESS_DRIVES_FIFO_BELOW < receive
