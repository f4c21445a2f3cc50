"""A series of ``woodctl demo`` runs beside a control loop that only a host freeze can delay.

For each run the script starts ``woodctl demo --cycle-ms C --json R`` in a
fresh process.  During the whole series a control loop runs in other
processes: one per CPU, pinned to it, at the highest SCHED_FIFO priority,
sleeping 1 ms at a time (no spinning) and recording every wake-up more than
0.5 ms late with its CLOCK_MONOTONIC time.  Nothing but the host (the
hypervisor freezing the virtual machine) or the kernel can delay such a loop.

Per run it prints the exit code, missed cycles, the first fault, the loop's
lateness p99, and the control loop's largest stall in the same window; each
late wake-up of the executor (info.late_events, at least 0.5 ms) is matched
with the control loops' stalls that overlap it: "host" when both CPUs'
control loops were late at the same time, "cpuN" when only one was, "own"
when neither was.  The steal time of /proc/stat over the run is printed too.

``--threads`` also samples ``/proc/PID/task/*/schedstat`` of the demo every
2 ms (run time and run-queue wait per thread, ns) and names, for every missed
deadline, the threads that ran during it.

    python bench/bench_demo_series.py --runs 50 --cycle-ms 2 [--jsonl FILE] [--threads] [--trace] [-- DEMO ARGS]
    python bench/bench_demo_series.py --summary FILE [FILE ...]

Run it under ``woodctl-quiet`` in chunks (``--runs 10 --jsonl F`` appends; ``--summary F`` sums up).
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import pathlib
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: control loop: period and the lateness from which a wake-up is recorded (ns)
CONTROL_PERIOD_NS = 1_000_000
CONTROL_RECORD_NS = 500_000
#: the executor loop sleeps until this long before each deadline (woodctl.bus.loop.cyclic.SPIN_NS), ns
SPIN_NS = 300_000
#: a control-loop stall at least this long is a host freeze that the demo may not ride through (ms)
HOST_FREEZE_LIMIT_MS = 100.0

#: arguments of ``bench/run_all.py --quick`` (bench/README.md)
QUICK_ARGS = "--runs 2 --cycle-ms 2"


# --------------------------------------------------------------------------- control loop (own process)


def control_loop(cpu: int, policy: str = "fifo") -> None:
    """Sleep 1 ms at a time at SCHED_FIFO max on ``cpu``; print ``t_ns late_ns`` for late wake-ups.

    ``policy`` "other" keeps SCHED_OTHER (a loop that the machine's own load can delay, for experiments).
    """
    os.sched_setaffinity(0, {cpu})
    if policy == "fifo":
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(os.sched_get_priority_max(os.SCHED_FIFO)))
    gc.disable()
    out = sys.stdout
    print("ready", flush=True)
    perf = time.perf_counter_ns
    sleep = time.sleep
    t = perf() + CONTROL_PERIOD_NS
    while True:
        rem = t - perf()
        if rem > 0:
            sleep(rem * 1e-9)
        now = perf()
        late = now - t
        if late >= CONTROL_RECORD_NS:
            out.write(f"{t} {late}\n")
            out.flush()
        t = now + CONTROL_PERIOD_NS if late >= CONTROL_PERIOD_NS else t + CONTROL_PERIOD_NS


class ControlLoops:
    """One control-loop process per CPU; ``stalls`` collects (cpu, deadline_ns, late_ns)."""

    def __init__(self, policy: str = "fifo") -> None:
        self.cpus = sorted(os.sched_getaffinity(0))
        self.policy = policy
        self.stalls: list[tuple[int, int, int]] = []
        self._lock = threading.Lock()
        self.procs = []
        for cpu in self.cpus:
            p = subprocess.Popen(
                [sys.executable, __file__, "--control-loop", str(cpu), policy],
                stdout=subprocess.PIPE,
                text=True,
                bufsize=1,
            )
            assert p.stdout is not None
            if p.stdout.readline().strip() != "ready":
                raise SystemExit(f"control loop on CPU {cpu} did not start (SCHED_FIFO needs root)")
            self.procs.append(p)
            threading.Thread(target=self._read, args=(cpu, p), daemon=True).start()

    def _read(self, cpu: int, p: subprocess.Popen) -> None:
        assert p.stdout is not None
        for line in p.stdout:
            t, late = map(int, line.split())
            with self._lock:
                self.stalls.append((cpu, t, late))

    def window(self, a_ns: int, b_ns: int) -> list[tuple[int, int, int]]:
        """Stalls whose interval [deadline, deadline + late] overlaps [a_ns, b_ns]."""
        with self._lock:
            return [s for s in self.stalls if s[1] <= b_ns and s[1] + s[2] >= a_ns]

    def close(self) -> None:
        for p in self.procs:
            p.kill()
            p.wait()


def overlap_class(stalls: list[tuple[int, int, int]], cpus: list[int]) -> str:
    """'host' when every CPU's control loop was late in the window, 'cpuN' for one, 'own' for none."""
    late_cpus = sorted({s[0] for s in stalls})
    if not late_cpus:
        return "own"
    if len(late_cpus) == len(cpus):
        return "host"
    return ",".join(f"cpu{c}" for c in late_cpus)


# --------------------------------------------------------------------------- per-thread sampler


class ThreadSampler:
    """Every 2 ms: (t_ns, {tid: (run_ns, wait_ns)}) of every thread of ``pid`` (/proc/PID/task/*/schedstat)."""

    def __init__(self, pid: int, period_s: float = 0.002):
        self.pid = pid
        self.samples: list[tuple[int, dict[int, tuple[int, int]]]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(period_s,), daemon=True)
        self._thread.start()

    def _run(self, period_s: float) -> None:
        base = f"/proc/{self.pid}/task"
        while not self._stop.is_set():
            t = time.perf_counter_ns()
            snap = {}
            try:
                tids = os.listdir(base)
            except OSError:
                return
            for tid in tids:
                try:
                    with open(f"{base}/{tid}/schedstat") as f:
                        run, wait, _ = f.read().split()
                    snap[int(tid)] = (int(run), int(wait))
                except (OSError, ValueError):
                    pass
            self.samples.append((t, snap))
            time.sleep(period_s)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)

    def between(self, a_ns: int, b_ns: int) -> dict[int, tuple[int, int]]:
        """Run and wait time per thread from the last sample before a_ns to the first after b_ns."""
        before = [s for s in self.samples if s[0] <= a_ns]
        after = [s for s in self.samples if s[0] >= b_ns]
        if not before or not after:
            return {}
        s0, s1 = before[-1][1], after[0][1]
        return {tid: (v[0] - s0.get(tid, (0, 0))[0], v[1] - s0.get(tid, (0, 0))[1]) for tid, v in s1.items()}

    def totals(self) -> dict[int, tuple[int, int]]:
        """The last run and wait time seen of every thread (threads end before the process does)."""
        out: dict[int, tuple[int, int]] = {}
        for _t, snap in self.samples:
            out.update(snap)
        return out


# --------------------------------------------------------------------------- kernel scheduler trace

TRACEFS = pathlib.Path("/sys/kernel/tracing")
_EVENTS = ("sched/sched_switch", "sched/sched_wakeup")
_LINE = re.compile(
    r"^\s*(?P<comm>.*?)-(?P<pid>\d+)\s+\[(?P<cpu>\d+)\]\s+\S+\s+(?P<ts>\d+\.\d+): "
    r"(?P<ev>sched_switch|sched_wakeup): (?P<rest>.*)$"
)
_KV = re.compile(r"(\w+)=(\S*)")


class SchedTrace:
    """ftrace sched_switch / sched_wakeup on every CPU, clock ``mono`` (= perf_counter_ns), one run at a time."""

    def __init__(self) -> None:
        if not (TRACEFS / "trace").exists():
            subprocess.run(["mount", "-t", "tracefs", "nodev", str(TRACEFS)], check=False, capture_output=True)
        self._w("trace_clock", "mono")
        self._w("buffer_size_kb", "30000")

    def _w(self, name: str, value: str) -> None:
        (TRACEFS / name).write_text(value + "\n")

    def start(self) -> None:
        self._w("trace", "")
        for e in _EVENTS:
            self._w(f"events/{e}/enable", "1")
        self._w("tracing_on", "1")

    def stop(self) -> list[tuple[int, int, str, dict]]:
        """Stop and return (t_ns, cpu, event, fields) sorted by time."""
        self._w("tracing_on", "0")
        for e in _EVENTS:
            self._w(f"events/{e}/enable", "0")
        out = []
        keep = os.environ.get("SERIES_KEEP_TRACE")
        if keep:
            import shutil

            self.kept = getattr(self, "kept", 0) + 1
            shutil.copy(TRACEFS / "trace", f"{keep}.{self.kept}")
        with open(TRACEFS / "trace") as f:
            for ln in f:
                m = _LINE.match(ln)
                if m:
                    sec, frac = m["ts"].split(".")
                    t = int(sec) * 1_000_000_000 + int(frac.ljust(9, "0")[:9])
                    out.append((t, int(m["cpu"]), m["ev"], dict(_KV.findall(m["rest"].replace(" ==> ", " ")))))
        self._w("trace", "")
        out.sort(key=lambda e: e[0])
        return out

    def close(self) -> None:
        self._w("tracing_on", "0")
        for e in _EVENTS:
            self._w(f"events/{e}/enable", "0")
        self._w("buffer_size_kb", "7")


def explain(events: list, dl: int, wake: int, loop_tid: int, loop_cpu: int, names: dict[int, str]) -> dict:
    """What the kernel trace shows between a missed deadline ``dl`` and the loop's wake-up ``wake`` (ns)."""
    a, b = dl - 2_000_000, wake + 200_000
    win = [e for e in events if a <= e[0] <= b]
    gaps: dict[int, float] = {}
    last: dict[int, int] = {}
    for t, cpu, _ev, _f in win:
        if dl - 1_000_000 <= t:
            gaps[cpu] = max(gaps.get(cpu, 0.0), (t - last.get(cpu, max(a, dl - 1_000_000))) / 1e6)
        last[cpu] = t
    wk = [e[0] for e in win if e[2] == "sched_wakeup" and int(e[3].get("pid", -1)) == loop_tid and e[0] <= wake]
    t_wk = wk[-1] if wk else None
    # time each pid ran per CPU in [t_wk or dl - 0.3 ms, wake]
    lo = dl - SPIN_NS - 200_000  # from just before the loop should have woken
    ran: dict[tuple[int, int], int] = {}
    cur: dict[int, tuple[int, int]] = {}
    blocked = 0
    t_block = None
    for t, cpu, ev, f in win:
        if ev != "sched_switch":
            continue
        prev, nxt = int(f["prev_pid"]), int(f["next_pid"])
        if cpu in cur:
            pid0, t0 = cur[cpu]
            s, e = max(t0, lo), min(t, wake)
            if e > s:
                ran[(cpu, pid0)] = ran.get((cpu, pid0), 0) + e - s
        cur[cpu] = (nxt, t)
        if prev == loop_tid and f.get("prev_state", "R")[0] in "SD" and lo <= t <= wake:
            t_block = t
        if nxt == loop_tid and t_block is not None:
            blocked += t - t_block
            t_block = None
    for cpu, (pid0, t0) in cur.items():
        s, e = max(t0, lo), wake
        if e > s:
            ran[(cpu, pid0)] = ran.get((cpu, pid0), 0) + e - s
    top = sorted(((v, c, p) for (c, p), v in ran.items() if p != 0), reverse=True)[:5]
    if os.environ.get("SERIES_TRACE_DUMP") and (wake - dl) > 6_000_000:
        with open(os.environ["SERIES_TRACE_DUMP"], "a") as f:
            f.write(f"# event dl={dl} wake={wake} late={(wake - dl) / 1e6:.2f} ms loop_tid={loop_tid}\n")
            for t, cpu, ev, fl in win:
                f.write(f"{(t - dl) / 1e6:9.3f} cpu{cpu} {ev} {fl}\n")
    return {
        "timer_late_ms": None if t_wk is None else round((t_wk - (dl - SPIN_NS)) / 1e6, 2),
        "blocked_ms": round(blocked / 1e6, 2),
        "gap_ms": {f"cpu{c}": round(g, 2) for c, g in sorted(gaps.items())},
        "ran": [[names.get(p, str(p)), c, round(v / 1e6, 2)] for v, c, p in top],
    }


def cpu_time_by_pid(events: list, cpu: int, a: int, b: int) -> dict[int, int]:
    """ns each pid ran on ``cpu`` within [a, b] (from sched_switch)."""
    cur = None
    out: dict[int, int] = {}
    for t, c, ev, f in events:
        if c != cpu or ev != "sched_switch":
            continue
        if cur is not None:
            s, e = max(cur[1], a), min(t, b)
            if e > s:
                out[cur[0]] = out.get(cur[0], 0) + e - s
        cur = (int(f["next_pid"]), t)
        if t > b:
            break
    if cur is not None and cur[1] < b:
        out[cur[0]] = out.get(cur[0], 0) + b - max(cur[1], a)
    return out


# --------------------------------------------------------------------------- one run


def steal_per_cpu() -> list[int]:
    """Steal time per CPU from /proc/stat, jiffies."""
    out = []
    with open("/proc/stat") as f:
        for line in f:
            if line.startswith("cpu") and line[3].isdigit():
                out.append(int(line.split()[8]))
    return out


def one_run(
    i: int,
    cycle_ms: float,
    demo_args: list[str],
    control: ControlLoops,
    sample_threads: bool,
    trace: SchedTrace | None = None,
    wrapper: str | None = None,
) -> dict:
    hz = os.sysconf("SC_CLK_TCK")
    with tempfile.TemporaryDirectory() as d:
        rep = pathlib.Path(d) / "r.json"
        st0 = steal_per_cpu()
        if trace is not None:
            trace.start()
        a = time.perf_counter_ns()
        cmd = [sys.executable, wrapper] if wrapper else [sys.executable, "-m", "woodctl.cli"]
        p = subprocess.Popen(
            [*cmd, "demo", "--cycle-ms", f"{cycle_ms:g}", "--json", str(rep), *demo_args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=ROOT,
        )
        sampler = ThreadSampler(p.pid) if sample_threads else None
        _stdout, stderr = p.communicate()
        b = time.perf_counter_ns()
        tr = trace.stop() if trace is not None else None
        if sampler is not None:
            sampler.close()
        st1 = steal_per_cpu()
        report = json.loads(rep.read_text()) if rep.exists() else None
    rec: dict = {
        "run": i,
        "cycle_ms": cycle_ms,
        "exit": p.returncode,
        "wall_s": (b - a) / 1e9,
        "steal_ms": [(y - x) * 1000 / hz for x, y in zip(st0, st1, strict=True)],
        "demo_args": demo_args,
        "load1": os.getloadavg()[0],
    }
    all_stalls = control.window(a, b)
    rec["control_max_ms"] = {
        f"cpu{c}": max([s[2] / 1e6 for s in all_stalls if s[0] == c], default=0.0) for c in control.cpus
    }
    if report is None:
        rec["error"] = stderr.strip()[-300:]
        return rec
    info = report.get("info", {})
    t0 = info.get("t0_monotonic_ns")
    rec["t0_ns"] = t0
    rec.update(
        missed=report["missed_cycles"],
        tpdo_late=report["tpdo_late"],
        exit_reason=report["exit_reason"],
        lateness_us=report["lateness_us"],
        cpu_us=report["cpu_us_per_cycle"],
        cycles=report["cycles"],
        first_fault=report["faults"][0] if report["faults"] else None,
        host_freezes=report.get("host_freezes"),
        stderr=stderr.strip()[-300:] if p.returncode else "",
    )
    if t0:
        loop_stalls = control.window(t0, b)
        rec["control_max_loop_ms"] = max([s[2] / 1e6 for s in loop_stalls], default=0.0)
        events = []
        for k, t_s, late_us, phase in info.get("late_events", []):
            wake = t0 + int(t_s * 1e9)
            dl = wake - int(late_us * 1e3)
            near = control.window(dl, wake)
            ev = {
                "k": k,
                "t_s": t_s,
                "late_ms": late_us / 1e3,
                "phase": phase,
                "control": overlap_class(near, control.cpus),
                "control_ms": max([s[2] / 1e6 for s in near], default=0.0),
            }
            if sampler is not None and late_us >= cycle_ms * 1e3:
                names = info.get("threads", {})
                per = sampler.between(dl, wake)
                top = sorted(per.items(), key=lambda kv: -kv[1][0])[:4]
                ev["threads"] = [
                    [names.get(str(tid), str(tid)), round(run / 1e6, 2), round(wait / 1e6, 2)]
                    for tid, (run, wait) in top
                    if run > 0 or wait > 0
                ]
            if tr is not None and late_us >= cycle_ms * 1e3:
                names = {int(k): v for k, v in info.get("threads", {}).items()}
                names.update({c.pid: f"control-cpu{cpu}" for cpu, c in zip(control.cpus, control.procs, strict=True)})
                loop_tid = next((int(k) for k, v in info.get("threads", {}).items() if v == "MainThread"), p.pid)
                loop_cpu = (info.get("realtime", {}).get("affinity") or [control.cpus[-1]])[0]
                ev["trace"] = explain(tr, dl, wake, loop_tid, loop_cpu, names)
            events.append(ev)
        rec["late_events"] = events
        if tr is not None:
            names = {int(k): v for k, v in info.get("threads", {}).items()}
            names.update({c.pid: f"control-cpu{cpu}" for cpu, c in zip(control.cpus, control.procs, strict=True)})
            comms = {int(e[3]["next_pid"]): e[3]["next_comm"] for e in tr if e[2] == "sched_switch"}
            cstall = []
            for cpu, t, late in sorted(all_stalls, key=lambda s: -s[2])[:3]:
                if late < 5_000_000:
                    break
                by = cpu_time_by_pid(tr, cpu, t, t + late)
                ranked = sorted(by.items(), key=lambda kv: -kv[1])[:4]
                cstall.append(
                    {
                        "cpu": cpu,
                        "t_s": round((t - (t0 or a)) / 1e9, 3),
                        "ms": round(late / 1e6, 2),
                        "ran": [[names.get(p_, comms.get(p_, str(p_))), round(v / 1e6, 2)] for p_, v in ranked],
                    }
                )
            rec["control_stalls"] = cstall
        ff = rec["first_fault"]
        if ff is not None:
            tf = t0 + int(ff["time_s"] * 1e9)
            near = control.window(tf - 50_000_000, tf)
            rec["fault_control"] = overlap_class(near, control.cpus)
            rec["fault_control_ms"] = max([s[2] / 1e6 for s in near], default=0.0)
    if sampler is not None:
        names = info.get("threads", {})
        rec["thread_cpu_ms"] = {
            names.get(str(tid), str(tid)): round(run / 1e6, 1) for tid, (run, _w) in sampler.totals().items()
        }
    return rec


def line(rec: dict) -> str:
    if "missed" not in rec:
        return f"run {rec['run']:3d}: exit {rec['exit']}, no report: {rec.get('error', '')}"
    lat, cpu = rec["lateness_us"], rec["cpu_us"]
    ff = rec["first_fault"]
    fault = (
        (
            f"{ff['kind']} node {ff['node']} at {ff['time_s']:.3f} s [{rec.get('fault_control', '?')} "
            f"{rec.get('fault_control_ms', 0):.1f} ms]"
        )
        if ff
        else "-"
    )
    ctl = "/".join(f"{v:.1f}" for v in rec["control_max_ms"].values())
    big = [e for e in rec.get("late_events", []) if e["late_ms"] >= rec["cycle_ms"]]
    evs = "; ".join(f"{e['late_ms']:.1f} ms {e['phase']} @{e['t_s']:.2f} {e['control']}" for e in big[:6])
    return (
        f"run {rec['run']:3d}: exit {rec['exit']:3d} missed {rec['missed']:4d} p99 {lat['p99']:8.1f} us "
        f"max {lat['max'] / 1e3:6.1f} ms cpu p50 {cpu['p50']:5.1f} us | control max {ctl} ms, steal "
        f"{sum(rec['steal_ms']):.0f} ms | fault {fault}" + (f" | missed: {evs}" if evs else "")
    )


def summary(recs: list[dict]) -> str:
    out = []
    for cyc in sorted({r["cycle_ms"] for r in recs}, reverse=True):
        rs = [r for r in recs if r["cycle_ms"] == cyc]
        ok = [r for r in rs if r["exit"] == 0]
        bad = [r for r in rs if r["exit"] != 0]
        excused = [r for r in bad if max(r["control_max_ms"].values(), default=0) >= HOST_FREEZE_LIMIT_MS]
        p99 = [r["lateness_us"]["p99"] for r in ok if "lateness_us" in r]
        cpu = [r["cpu_us"]["p50"] for r in ok if "cpu_us" in r]
        ev = [e for r in rs for e in r.get("late_events", []) if e["late_ms"] >= cyc]
        cls: dict[str, int] = {}
        for e in ev:
            cls[e["control"]] = cls.get(e["control"], 0) + 1
        kinds: dict[str, int] = {}
        for r in bad:
            k = r["first_fault"]["kind"] if r.get("first_fault") else f"exit {r['exit']}"
            kinds[k] = kinds.get(k, 0) + 1
        ctl = [max(r["control_max_ms"].values(), default=0) for r in rs]
        out.append(
            f"{cyc:g} ms: {len(rs)} runs, {len(ok)} exit 0, {len(bad)} failed "
            f"({', '.join(f'{k} {v}' for k, v in kinds.items()) or 'none'}), {len(excused)} of them with a "
            f"control-loop stall >= {HOST_FREEZE_LIMIT_MS:g} ms"
        )
        if p99:
            out.append(
                f"  successful runs: median p99 lateness {statistics.median(p99):.1f} us (max {max(p99):.1f}), "
                f"median CPU/cycle p50 {statistics.median(cpu):.1f} us"
            )
        out.append(
            f"  missed-deadline events (>= 1 cycle): {len(ev)}; control loops late at the same time: "
            + (", ".join(f"{k} {v}" for k, v in sorted(cls.items())) or "-")
        )
        own: dict[str, int] = {}
        for e in ev:
            if e["phase"] in ("host", "cpu", "own", "unknown"):  # the executor's own attribution (new reports)
                own[e["phase"]] = own.get(e["phase"], 0) + 1
        if own:
            out.append("  the executor's attribution: " + ", ".join(f"{k} {v}" for k, v in sorted(own.items())))
        out.append(
            f"  control loop largest stall per run: median {statistics.median(ctl):.1f} ms, max "
            f"{max(ctl):.1f} ms; runs with a stall >= 10 ms: {sum(c >= 10 for c in ctl)}"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--control-loop"]:
        control_loop(int(argv[1]), argv[2] if len(argv) > 2 else "fifo")
        return 0
    demo_args: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, demo_args = argv[:i], argv[i + 1 :]
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--cycle-ms", type=float, default=2.0)
    ap.add_argument("--jsonl", default=None, help="append one JSON record per run here")
    ap.add_argument("--threads", action="store_true", help="sample per-thread run time of the demo (2 ms)")
    ap.add_argument(
        "--control-policy",
        choices=("fifo", "other"),
        default="fifo",
        help="scheduling of the control loops (other: SCHED_OTHER, for experiments)",
    )
    ap.add_argument(
        "--wrapper",
        default=None,
        metavar="SCRIPT",
        help="run 'python SCRIPT demo ...' instead of 'python -m woodctl.cli demo ...' (experiments)",
    )
    ap.add_argument("--trace", action="store_true", help="kernel scheduler trace (ftrace) of every run")
    ap.add_argument("--summary", nargs="+", default=None, metavar="FILE", help="summarize JSONL files and exit")
    a = ap.parse_args(argv)
    if a.summary:
        recs = [json.loads(x) for f in a.summary for x in pathlib.Path(f).read_text().splitlines() if x.strip()]
        print(summary(recs))
        return 0
    control = ControlLoops(a.control_policy)
    trace = SchedTrace() if a.trace else None
    recs = []
    try:
        print(
            f"# {a.runs} runs of woodctl demo --cycle-ms {a.cycle_ms:g} {' '.join(demo_args)}; control loops on "
            f"CPUs {control.cpus}; load {os.getloadavg()[0]:.2f}; {time.strftime('%H:%M:%S')}",
            flush=True,
        )
        for i in range(a.runs):
            rec = one_run(i, a.cycle_ms, demo_args, control, a.threads, trace, a.wrapper)
            rec["clock"] = time.strftime("%H:%M:%S")
            recs.append(rec)
            print(line(rec), flush=True)
            if a.jsonl:
                with open(a.jsonl, "a") as f:
                    f.write(json.dumps(rec) + "\n")
    finally:
        control.close()
        if trace is not None:
            trace.close()
    print(summary(recs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
