"""The attribution's one-line text (hostwatch.Stall.describe): what a missed-cycles fault message ends with."""

from __future__ import annotations

from woodctl.bus.host.hostwatch import Stall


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

    from woodctl.bus.host.hostwatch import FreezeProbe

    code = (
        "import struct, sys\n"
        "sys.stdout.buffer.write(b''.join(struct.pack('<qqqq', k * 1_000_000, k * 100_000, 9_000, 9_000)"
        " for k in range(1, 11)))\n"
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


def test_slowed_work_samples_are_kept_apart_from_late_wake_ups():
    """Records of a probe with ``record_ns`` 0.25 ms: a late wake-up, a slowed sample woken on time, one both, a
    late wake-up whose work took 1.5 x (not slowed).  ``slow_factor`` finds a sample by its [wake-up, + work]."""
    import os
    import struct

    from woodctl.bus.host.hostwatch import FreezeProbe

    r, w = os.pipe()
    recs = [
        (1_000_000, 300_000, 20_000, 20_000),  # late, work normal
        (2_000_000, 10_000, 400_000, 20_000),  # on time, work 20 x
        (3_000_000, 600_000, 200_000, 20_000),  # late and 10 x
        (4_000_000, 260_000, 30_000, 20_000),  # late, 1.5 x
    ]
    os.write(w, b"".join(struct.pack("<qqqq", *x) for x in recs))
    os.close(w)
    probe = FreezeProbe(1, None, r, record_ns=250_000)
    probe.poll()
    os.close(r)
    assert probe.stalls == [(1_000_000, 300_000), (3_000_000, 600_000), (4_000_000, 260_000)]
    assert probe.slowed == [(2_010_000, 400_000, 20_000), (3_600_000, 200_000, 20_000)]
    assert probe.slow_factor(2_300_000, 2_500_000) == 20.0
    assert probe.slow_factor(2_300_000, 3_700_000) == 20.0  # [2.01, 2.41] and [3.6, 3.8] ms: the larger
    assert probe.slow_factor(3_700_000, 3_900_000) == 10.0
    assert probe.slow_factor(2_500_000, 3_500_000) == 0.0
    assert probe.slow_factor(0, 1_900_000) == 0.0


def test_is_slowed_needs_the_factor_and_the_margin():
    from woodctl.bus.host.hostwatch import SLOW_FACTOR, SLOW_MIN_NS, is_slowed

    assert is_slowed(400_000, 20_000)
    assert not is_slowed(int(SLOW_FACTOR * 20_000) - 1, 20_000)  # under the factor
    assert not is_slowed(int(SLOW_FACTOR * 5_000), 5_000)  # 5 x of 5 us: under the margin
    assert is_slowed(5_000 + SLOW_MIN_NS, 5_000)
    assert not is_slowed(400_000, 0)  # no fastest sample yet


def test_a_stall_the_host_slowed_says_so():
    text = Stall(2.0, 2.3, cause="host", slowed=18.4).describe()
    assert text.startswith("host slowed its CPU: 2.3 ms late") and "18 x its fastest" in text


def _slowed_probe(at_ns: int, factor: int, period_ns: int = 2_000_000):
    import os
    import struct

    from woodctl.bus.host.hostwatch import FreezeProbe

    r, w = os.pipe()
    os.write(w, struct.pack("<qqqq", at_ns, 10_000, factor * 20_000, 20_000))
    os.close(w)
    probe = FreezeProbe(1, None, r, period_ns=period_ns, record_ns=250_000)
    probe.poll()
    os.close(r)
    return probe


def test_a_slowed_sample_explains_only_the_cycle_after_it_and_no_longer_a_miss():
    """A sample 20 x slowed half a cycle (2 ms) before a deadline explains a miss of up to 20 cycles; not one
    of 123 ms (an injected stall with such a sample inside it), nor a deadline two cycles later."""
    from woodctl.bus.host.hostwatch import HostWatch, slowed_before

    cyc, dl = 2_000_000, 100_000_000
    probe = _slowed_probe(dl - cyc // 2, 20)
    assert slowed_before(probe, dl, dl + 2_300_000, cyc) == 20.0
    assert slowed_before(probe, dl, dl + 20 * cyc, cyc) == 20.0
    assert slowed_before(probe, dl, dl + 123_000_000, cyc) == 0.0
    assert slowed_before(probe, dl + 2 * cyc, dl + 2 * cyc + 2_300_000, cyc) == 0.0
    hw = HostWatch.__new__(HostWatch)
    hw.probes, hw.loop_cpu = [probe], 1
    inside = _slowed_probe(dl + 60_000_000, 19)        # the 123 ms stall: a slowed sample in the middle
    for p, ms, cause in ((probe, 2.3, "host"), (inside, 123.0, "own")):
        hw.probes = [p]
        st = Stall(1.0, ms)
        hw.attribute(st, dl, dl + round(ms * 1e6), [0.0, 0.0], [0.0, 0.0])
        assert st.cause == cause, (ms, st)
