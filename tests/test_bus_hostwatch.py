"""The attribution's one-line text (hostwatch.Stall.describe): what a missed-cycles fault message ends with."""

from __future__ import annotations

from woodctl.bus.hostwatch import Stall


def test_own_stall_names_the_host_slice_its_probe_saw():
    st = Stall(time_s=4.6, ms=3.35, cause="own", probe_ms=0.84, steal_ms=10.0)
    text = st.describe()
    assert "3.4 ms in this process" in text and "freeze probe for 0.8 ms" in text and "steal 10 ms" in text


def test_own_stall_without_probe_stall_says_the_cpu_ran():
    text = Stall(time_s=1.0, ms=50.2, cause="own").describe()
    assert text == "stall of 50 ms in this process (its CPU ran; steal 0 ms)"


def test_host_and_cpu_texts():
    assert Stall(1.0, 120.0, cause="host", cpus=2).describe() == "host freeze of 120 ms (2 CPUs stalled, steal 0 ms)"
    assert "run-queue wait 30 ms" in Stall(1.0, 60.0, cause="cpu", wait_ms=30.0).describe()


def test_probe_records_kept_and_filtered_by_lateness():
    """A process writing 10 records (deadline k ms, lateness 0.1 k ms) into the pipe a probe reads:
    ``keep=8`` keeps the last half when more come; ``late_ms`` takes only records of at least ``min_ns``."""
    import subprocess
    import sys
    import time

    from woodctl.bus.hostwatch import FreezeProbe

    code = (
        "import struct, sys\n"
        "sys.stdout.buffer.write(b''.join(struct.pack('<qq', k * 1_000_000, k * 100_000) for k in range(1, 11)))\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE)
    assert proc.stdout is not None
    probe = FreezeProbe(0, proc, proc.stdout.fileno(), keep=8)
    proc.wait(timeout=30)
    time.sleep(0.05)
    probe.poll()
    probe.close()
    assert [t // 1_000_000 for t, _ in probe.stalls] == [7, 8, 9, 10]  # 10 > 8 came: the last 8 // 2 kept
    assert probe.late_ms(7_000_000, 7_500_000) == 0.7  # [7, 7.7] ms overlaps, [8, 8.8] does not
    assert probe.late_ms(7_000_000, 9_000_000) == 0.9
    assert probe.late_ms(7_000_000, 9_000_000, min_ns=950_000) == 0.0
    assert probe.late_ms(0, 20_000_000, min_ns=950_000) == 1.0
