"""``CyclicLoop`` records every skipped deadline (its time and how late the loop woke), and the test-only stall hook.

Lock-step rig of ``test_loop.py`` (fake clock).  Reference: the grid ``t0 + m * cycle``: a wake-up ``late``
ns after deadline m skips ``floor(late / cycle)`` deadlines, m, m + 1, ..., each woken ``late - j * cycle``
after it.
"""

from __future__ import annotations

from test_loop import PLAN, rig  # noqa: F401 (fixture)

from woodctl.bus.loop.cyclic import TEST_STALL_ENV, loop_stall_hook


def test_every_skipped_deadline_is_recorded_with_its_lateness(rig):  # noqa: F811
    r = rig(PLAN)
    cyc = r.loop.cycle_ns
    t0 = r.loop.t_next
    for _ in range(30):
        r.cycle()
    assert r.loop.skipped_dl.tolist() == []
    d30 = r.loop.t_next
    r.cycle(late_ns=7 * cyc + 123_456)  # wakes 7 cycles + 0.12 ms after deadline 30: skips 30..36
    for _ in range(10):
        r.cycle(late_ns=cyc // 3)  # late, but less than a cycle: nothing skipped
    d_next = r.loop.t_next
    r.cycle(late_ns=cyc)  # exactly one cycle late: one deadline skipped, woken 1 cycle after it
    res = r.run()
    want = [(d30 + j * cyc, 7 * cyc + 123_456 - j * cyc) for j in range(7)] + [(d_next, cyc)]
    assert res.skipped == want
    assert all((d - t0) % cyc == 0 for d, _ in res.skipped)  # on the grid
    assert res.missed_cycles == len(want)
    # the stalls (one per missed wake-up) agree with the per-deadline records
    assert [round(s.ms * 1e6) for s in res.stalls] == [7 * cyc + 123_456, cyc]


def test_the_test_only_stall_hook_reads_ms_and_every(monkeypatch):
    monkeypatch.delenv(TEST_STALL_ENV, raising=False)
    assert loop_stall_hook() is None  # production: off
    monkeypatch.setenv(TEST_STALL_ENV, "3:100")
    assert loop_stall_hook() == (3.0, 100)
    for bad in ("", "3", "x:100", "3:0", "-1:100", "3:100:1"):
        monkeypatch.setenv(TEST_STALL_ENV, bad)
        assert loop_stall_hook() is None, bad
