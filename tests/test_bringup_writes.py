"""What bring-up writes into a drive, read back from a simulated drive's object dictionary over real SDO.

References (restated from the standards, not from ``bringup.py``): CiA 301 0x1016:1 consumer heartbeat time
is ``node id << 16 | time in ms`` (bits 16-23 the producer's node id, bits 0-15 the time), 0x1017 the
producer time in ms, 0x1006 the communication cycle in µs; CiA 402 0x6060 = 8 (cyclic synchronous position),
0x60C2 the interpolation period ``value * 10^index`` s, 0x6065 the following-error window in counts, 0x6066
its time-out in ms.
"""

from __future__ import annotations

import canopen
import pytest
from test_sim_eds import channel, net  # noqa: F401 (fixtures)

from woodctl.cia402 import profile as cia402
from woodctl.bus.drive.bringup import DriveSettings, configure_drive, executor_od
from woodctl.sim.rig import start_drives


@pytest.mark.parametrize("cycle_us", [2000, 250])
def test_the_drive_holds_what_the_standard_says_after_bring_up(channel, net, cycle_us):  # noqa: F811
    s = DriveSettings(
        cycle_us=cycle_us,
        heartbeat_ms=50,
        heartbeat_timeout_ms=137,
        following_error_counts=12_345,
        following_error_timeout_ms=20,
    )
    with start_drives({"interface": "virtual", "channel": channel}, [3], cycle_us * 1e-6, heartbeat_ms=0) as drives:
        node = canopen.RemoteNode(3, executor_od(3))
        net.add_node(node)
        configure_drive(node, s)
        d = drives[3]
        consumer = d.od_read(0x1016, 1)
        assert (consumer >> 16) & 0xFF == 0x7F and consumer & 0xFFFF == 137  # the executor (node 0x7F), 137 ms
        assert consumer >> 24 == 0
        assert d.od_read(0x1017) == 50
        assert d.od_read(0x6060) == 8
        assert d.od_read(0x1006) == cycle_us
        value, index = d.od_read(0x60C2, 1), d.od_read(0x60C2, 2)
        if index > 127:
            index -= 256  # INTEGER8
        assert value * 10.0**index == pytest.approx(cycle_us * 1e-6, rel=1e-12)
        assert d.od_read(0x6065) == 12_345 and d.od_read(0x6066) == 20
        assert cia402.EXECUTOR_NODE_ID == 0x7F
