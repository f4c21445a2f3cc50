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
