"""Per-frame cost and send->receive latency of the ``localcan`` interface against python-can's ``virtual`` bus.

    woodctl-quiet .venv/bin/python bench/bench_localcan.py [--frames 20000] [--latency 3000]

Also the round trip the executor sees (SYNC to the fourth TPDO of four drives, 1 ms cycles).
Cost: CPU time per ``send`` (one receiver) and per ``recv`` of a frame that
is already queued.  Latency: a sender paced at 1 ms puts ``perf_counter_ns``
(CLOCK_MONOTONIC, one clock for every process) in the frame; the receiver,
blocked in ``recv`` as python-can's Notifier thread is, subtracts it on
arrival.  Measured for the virtual bus (two threads, one process), localcan
between two threads of one process, and localcan between two processes (what
the demo's separate drives process uses).  Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import atexit
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any

import can

STAMP = struct.Struct("<q")

#: arguments of ``bench/run_all.py --quick`` (bench/README.md)
QUICK_ARGS = "--frames 2000 --latency 300 --round-trip-s 2"


def _bus(kind: str, channel: str) -> can.BusABC:
    if kind == "fastvirtual":  # the executor's virtual bus (cheap copy per receiver)
        from woodctl.canbus.vbus import FastVirtualBus

        return FastVirtualBus(channel=channel)
    return can.Bus(interface=kind, channel=channel)


def cost(kind: str, n: int) -> tuple[float, float]:
    """(µs per send with one receiver, µs per recv of a queued frame), in batches that fit the queue."""
    chan = f"bench-cost-{os.getpid()}"
    tx, rx = _bus(kind, chan), _bus(kind, chan)
    msg = can.Message(arbitration_id=0x181, data=b"\x27\x00\x10\x20\x30\x40", is_extended_id=False)
    batch = 200
    t_send = t_recv = 0.0
    try:
        for _ in range(max(1, n // batch)):
            t0 = time.perf_counter()
            for _ in range(batch):
                tx.send(msg)
            t1 = time.perf_counter()
            for _ in range(batch):
                assert rx.recv(1.0) is not None
            t_send += t1 - t0
            t_recv += time.perf_counter() - t1
    finally:
        tx.shutdown()
        rx.shutdown()
    k = max(1, n // batch) * batch
    return t_send / k * 1e6, t_recv / k * 1e6


def _receive(bus: can.BusABC, n: int, out: list[int]) -> None:
    while len(out) < n:
        m = bus.recv(2.0)
        if m is None:
            return
        out.append(time.perf_counter_ns() - STAMP.unpack_from(m.data)[0])


def _send_paced(bus: can.BusABC, n: int, period_s: float = 1e-3) -> None:
    t = time.perf_counter()
    for _ in range(n):
        t += period_s
        while time.perf_counter() < t:
            time.sleep(max(0.0, t - time.perf_counter() - 2e-4))
        bus.send(can.Message(arbitration_id=0x80, data=STAMP.pack(time.perf_counter_ns()), is_extended_id=False))


def latency_threads(kind: str, n: int) -> list[int]:
    """Latencies (ns) between two threads of this process."""
    chan = f"bench-lat-{os.getpid()}"
    tx, rx = _bus(kind, chan), _bus(kind, chan)
    out: list[int] = []
    th = threading.Thread(target=_receive, args=(rx, n, out))
    th.start()
    try:
        time.sleep(0.05)
        _send_paced(tx, n)
        th.join(5)
    finally:
        tx.shutdown()
        rx.shutdown()
    return out


def latency_processes(n: int) -> list[int]:
    """Latencies (ns) from this process to a receiver in another process (localcan only)."""
    chan = f"bench-proc-{os.getpid()}"
    code = (
        "import sys, struct, time, can\n"
        "bus = can.Bus(interface='localcan', channel=sys.argv[1]); S = struct.Struct('<q'); out = []\n"
        "print('ready', flush=True)\n"
        "while len(out) < int(sys.argv[2]):\n"
        "    m = bus.recv(5.0)\n"
        "    if m is None: break\n"
        "    out.append(time.perf_counter_ns() - S.unpack_from(m.data)[0])\n"
        "print(' '.join(map(str, out)), flush=True); bus.shutdown()\n"
    )
    tx = _bus("localcan", chan)
    p = subprocess.Popen([sys.executable, "-c", code, chan, str(n)], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout is not None and p.stdout.readline() == "ready\n"
        time.sleep(0.05)
        _send_paced(tx, n)
        out, _ = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
        tx.shutdown()
    return [int(x) for x in out.split()]


def round_trip(kind: str, seconds: float, rt_priority: int = 0) -> tuple[list[float], int]:
    """SYNC + four RPDOs every 1 ms to four simulated drives; µs from each SYNC to its fourth TPDO.

    ``kind`` "virtual": the drives in this process; "localcan": in their own (``DrivesProcess``).
    Returns the round trips and the number of cycles whose TPDOs came after the next SYNC.
    """
    from woodctl.cia402 import profile as c4

    chan = f"bench-rtt-{os.getpid()}-{kind}"
    if kind == "localcan":
        from woodctl.sim.rig import DrivesProcess

        drives: Any = DrivesProcess(
            "localcan", chan, [1, 2, 3, 4], 1e-3, heartbeat_ms=0, sync_timeout_factor=100, rt_priority=rt_priority
        )
    else:
        from woodctl.sim.rig import start_drives

        drives = start_drives(
            {"interface": "virtual", "channel": chan}, [1, 2, 3, 4], 1e-3, heartbeat_ms=0, sync_timeout_factor=100
        )
    bus = _bus(kind, chan)
    current, sent, done = [0], {}, {}
    stop = threading.Event()

    def rx() -> None:
        count: dict[int, int] = {}
        while not stop.is_set():
            m = bus.recv(0.05)
            if m is not None and 0x181 <= m.arbitration_id <= 0x184:
                k = current[0]
                count[k] = count.get(k, 0) + 1
                if count[k] == 4:
                    done[k] = time.perf_counter_ns()

    frames = [can.Message(arbitration_id=0x80, is_extended_id=False)] + [
        can.Message(arbitration_id=0x200 + n, data=c4.pack_rpdo(0, 0), is_extended_id=False) for n in (1, 2, 3, 4)
    ]
    try:
        bus.send(can.Message(arbitration_id=0, data=[1, 0], is_extended_id=False))  # NMT start
        time.sleep(0.2)
        th = threading.Thread(target=rx, daemon=True)
        th.start()
        n = int(seconds * 1000)
        t = time.perf_counter_ns()
        for k in range(n):
            t += 1_000_000
            while (left := t - time.perf_counter_ns()) > 200_000:
                time.sleep((left - 200_000) * 1e-9)
            while time.perf_counter_ns() < t:
                pass
            current[0] = k
            sent[k] = time.perf_counter_ns()
            for f in frames:
                bus.send(f)
        time.sleep(0.1)
        stop.set()
        th.join()
    finally:
        drives.stop()
        bus.shutdown()
    return [(done[k] - sent[k]) / 1e3 for k in done], n - len(done)


def _pct(values: list[int]) -> str:
    v = sorted(values)
    if not v:
        return "- | - | -"
    q = lambda f: v[min(len(v) - 1, int(f * (len(v) - 1)))] / 1e3  # noqa: E731
    return f"{q(0.5):.1f} | {q(0.99):.1f} | {v[-1] / 1e3:.1f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20000, help="frames for the cost figures")
    ap.add_argument("--latency", type=int, default=3000, help="frames (1 ms apart) for the latency figures")
    ap.add_argument("--round-trip-s", type=float, default=20.0, help="seconds of 1 ms cycles per round-trip row")
    ns = ap.parse_args()
    if "WOODCTL_LOCALCAN_DIR" not in os.environ:
        os.environ["WOODCTL_LOCALCAN_DIR"] = tempfile.mkdtemp(prefix="lcb")
        atexit.register(shutil.rmtree, os.environ["WOODCTL_LOCALCAN_DIR"], True)
    print("| bus | send, µs/frame | recv, µs/frame | latency p50 | p99 | max (µs) |")
    print("|---|---|---|---|---|---|")
    for kind, label in (
        ("virtual", "python-can virtual (threads)"),
        ("fastvirtual", "woodctl FastVirtualBus (threads)"),
        ("localcan", "localcan (threads)"),
    ):
        s, r = cost(kind, ns.frames)
        print(f"| {label} | {s:.2f} | {r:.2f} | {_pct(latency_threads(kind, ns.latency))} |")
    print(f"| localcan (two processes) | | | {_pct(latency_processes(ns.latency))} |")
    print()
    print("| drives | SYNC -> 4th TPDO p50 | p99 | max (µs) | cycles whose TPDOs came after the next SYNC |")
    print("|---|---|---|---|---|")
    for kind, prio, label in (
        ("virtual", 0, "same process, virtual"),
        ("localcan", 0, "own process, localcan"),
        ("localcan", 30, "own process, localcan, SCHED_FIFO 30"),
    ):
        rtt, late = round_trip(kind, ns.round_trip_s, prio)
        print(f"| {label} | {_pct([int(x * 1e3) for x in rtt])} | {late} of {int(ns.round_trip_s * 1000)} |")


if __name__ == "__main__":
    main()
