"""HIL on localcan: ``woodctl jog`` scripted through stdin, against simulated drives in their own process.

References: the range ends in counts (no position the drives report, and no setpoint, beyond them), the
deadman time plus the ramp v_jog / a_jog (how long an axis may move after the last key event), the step
increment (the final position), and the CiA 402 end sequence in the frame log.
"""

from __future__ import annotations

import json
import os
import subprocess
import time

from _hil import PY, SHORT_TASK, assert_log_complete, cycle_s
from _hil_motion import RIDE_FLAG, drives, env

from woodctl.cia402 import profile as cia402
from woodctl.bus.drive.brake import end_sequence_problems
from woodctl.bus.operator.jog import END_MARGIN

SPEED = 0.25




def _series(frames, cob):
    """(log time s, position counts) of every frame with this COB-ID (TPDO1 / RPDO1: bytes 2..5)."""
    return [(f.timestamp, int.from_bytes(bytes(f.data[2:6]), "little", signed=True)) for f in frames
            if f.arbitration_id == cob]


def test_jog_script_range_end_deadman_and_step(short_task, tmp_path):
    """Z (range [0, 1.5]) starts 20 mm below its end: held toward it for 1.5 s it stops inside the range;
    X held for 0.4 s in mid-range stops within hold + deadman + ramp; a 1 mm step of X lands 1 mm on."""
    task = short_task
    init = [0.5, 1.48, 3.0, 0.0]
    script = "select 2\nhold +1 1.5\nwait 0.3\nselect 1\nhold +1 0.4\nwait 1.2\nstep 0.001\nwait 0.5\nquit\n"
    chan = f"jog-{os.getpid()}-{time.time_ns()}"
    rep, log = tmp_path / "report.json", tmp_path / "frames.blf"
    with drives(task, cycle_s(2.0), init, chan):
        p = subprocess.run([PY, "-m", "woodctl.cli", "jog", str(SHORT_TASK), "--interface", "localcan", "--channel",
                            chan, "--bitrate", "0", *RIDE_FLAG, "--log", str(log),
                            "--report", str(rep)], input=script, capture_output=True, text=True, timeout=120,
                           env=env())
    assert p.returncode == 0, p.stderr
    assert "jog: " in p.stdout and "stands at X" in p.stdout, p.stdout
    r = json.loads(rep.read_text())
    frames = assert_log_complete(r)
    cpu_z, cpu_x = task.can.counts_per_unit[1], task.can.counts_per_unit[0]
    z_hi = task.joints[1].range[1] * cpu_z
    z_act = _series(frames, cia402.tpdo1_cob_id(2))
    z_set = _series(frames, cia402.rpdo1_cob_id(2))
    assert max(c for _t, c in z_set) <= z_hi - END_MARGIN * cpu_z      # setpoints stop the margin inside
    assert max(c for _t, c in z_act) <= z_hi                            # the drive never beyond the range
    assert max(c for _t, c in z_act) >= z_hi - END_MARGIN * cpu_z - 5   # and it did go to the end
    # X: moving (setpoint changing) from the first to the last change of its setpoint
    x_set = _series(frames, cia402.rpdo1_cob_id(1))
    x0 = round(init[0] * cpu_x)
    moved = [(t, c) for t, c in x_set if c != x0]
    t_first = moved[0][0]
    changes = [t for (t, c), (_t0, c0) in zip(x_set[1:], x_set[:-1]) if c != c0 and t < t_first + 1.5]
    ax = task.joints[0]
    a = SPEED * ax.a_max
    v = min(SPEED * ax.v_max, a * (0.4 + 0.150))                         # it accelerates until the deadman fires
    duration = changes[-1] - t_first
    # host stalls inside the window stretch wall time (the generator steps once per executed cycle)
    syncs = [f.timestamp for f in frames if f.arbitration_id == cia402.SYNC_COB_ID and t_first <= f.timestamp
             <= changes[-1]]
    dt = cycle_s(2.0)
    stalled = sum(g - dt for g in (b - a_ for a_, b in zip(syncs[:-1], syncs[1:])) if g > 1.5 * dt)
    bound = 0.4 + 0.150 + v / a + 0.05 + stalled                        # hold + deadman + ramp + 2.5 key periods
    assert 0.4 - 0.05 <= duration <= bound, (duration, bound, stalled)
    # the step: the final setpoint is 1 mm beyond where the continuous jog stopped
    x_stop = [c for t, c in x_set if t <= changes[-1]][-1]
    assert x_set[-1][1] - x_stop == round(1e-3 * cpu_x)
    assert end_sequence_problems(frames, task.can.nodes, 0.1) == []
