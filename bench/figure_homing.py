"""The figure of a homing run: ``docs/figures/homing.png`` (this script; matplotlib only here).

    .venv/bin/python bench/figure_homing.py [--out docs/figures/homing.png] [--method 1] [--seed 3]

One simulated axis (``woodctl.sim.axis.Axis`` in lock-step, 2 ms cycle, no bus), 1 mm index period, a
negative limit switch at -10 mm and a home switch at +40 mm, a random power-on offset of the encoder
(seeded).  Homing method 1 by default (negative limit switch, then the first index mark to its right),
switch search 50 mm/s, zero search 5 mm/s, 0.5 m/s^2, home offset 0.  Top: the physical position and the
encoder's reading against time, the switch edge and the home position; bottom: the limit switch and the
home switch inputs (0x60FD bits 0 and 2) and the index marks crossed (bit 16).
"""

from __future__ import annotations

import argparse
import io
import random
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from woodctl.base.outputs import write_bytes  # noqa: E402
from woodctl.cia402 import profile as c4  # noqa: E402
from woodctl.sim.axis import Axis  # noqa: E402
from woodctl.sim.homing import SW_HOMING_ATTAINED, SW_HOMING_ERROR  # noqa: E402
from woodctl.sim.servo import ServoParams  # noqa: E402
from woodctl.sim.switches import DI_HOME, DI_INDEX, DI_NEG_LIMIT, SwitchConfig  # noqa: E402

CPU = 1e6  # counts per m
DT = 0.002


def homing_run(method: int, seed: int) -> dict[str, list[float]]:
    """Time series of one homing run (s, m, input bits), until homing attained (or an error)."""
    rng = random.Random(seed)
    offset = rng.uniform(-0.05, 0.05) * CPU
    cfg = SwitchConfig(
        home=0.040 * CPU,
        limit_neg=-0.010 * CPU,
        limit_pos=0.2 * CPU,
        index_period=0.001 * CPU,
        index_phase=0.00037 * CPU,
        power_on_offset=offset,
    )
    t = [0.0]
    start = rng.uniform(0.01, 0.03) * CPU  # physical
    a = Axis(ServoParams(), DT, start - offset, clock=lambda: t[0], switches=cfg)
    a.boot()
    s = a.settings
    s.mode, s.home_method, s.home_offset = c4.MODE_HOMING, method, 0
    s.home_speed_switch, s.home_speed_zero, s.home_accel = 0.05 * CPU, 0.005 * CPU, 0.5 * CPU
    for cw in (0x06, 0x07, 0x0F, 0x1F):
        a.controlword(cw)
    out: dict[str, list[float]] = {k: [] for k in ("t", "phys", "enc", "neg", "home", "index")}
    for _ in range(20_000):
        t[0] += DT
        a.sync(t[0])
        di = a.switches.inputs(a.switches.physical(a.model.position))
        out["t"].append(t[0])
        out["phys"].append(a.switches.physical(a.model.position) / CPU)
        out["enc"].append(a.position_counts / CPU)
        out["neg"].append(float(bool(di & DI_NEG_LIMIT)))
        out["home"].append(float(bool(di & DI_HOME)))
        out["index"].append(float(bool(di & DI_INDEX)))
        if a.statusword() & (SW_HOMING_ATTAINED | SW_HOMING_ERROR):
            break
    h = a.homing
    assert h is not None and h.event is not None and a.statusword() & SW_HOMING_ATTAINED, "homing did not attain"
    out["event"] = [h.event / CPU]
    return out


def figure(run: dict[str, list[float]], method: int) -> bytes:
    """PNG bytes of the figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, gridspec_kw={"height_ratios": [3, 1.4]})
    t = run["t"]
    ax.plot(t, [1e3 * p for p in run["phys"]], label="physical position")
    ax.plot(t, [1e3 * p for p in run["enc"]], "--", label="0x6064 position actual (encoder)")
    ax.axhline(-10.0, color="C3", lw=0.8, ls=":", label="negative limit switch edge")
    ax.axhline(1e3 * run["event"][0], color="C2", lw=0.8, ls="-.", label="home position (index mark)")
    idx = [ti for ti, v in zip(t, run["index"], strict=True) if v]
    ax.plot(
        idx,
        [1e3 * p for p, v in zip(run["phys"], run["index"], strict=True) if v],
        "k|",
        ms=8,
        label="index mark crossed",
    )
    ax.set_ylabel("position, mm")
    ax.set_title(f"CiA 402 homing method {method} on a simulated drive (2 ms cycle)")
    ax.legend(fontsize=8, loc="upper right")
    bx.step(t, [v + 2.4 for v in run["neg"]], where="post", label="0x60FD bit 0 negative limit")
    bx.step(t, [v + 1.2 for v in run["home"]], where="post", label="bit 2 home switch")
    bx.step(t, run["index"], where="post", label="bit 16 index")
    bx.set_yticks([])
    bx.set_ylim(-0.2, 5.2)
    bx.set_xlabel("time, s")
    bx.legend(fontsize=7, loc="upper left", ncol=3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=110)
    plt.close(fig)
    return buf.getvalue()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=str(ROOT / "docs" / "figures" / "homing.png"))
    p.add_argument("--method", type=int, default=1)
    p.add_argument("--seed", type=int, default=3)
    ns = p.parse_args(argv)
    run = homing_run(ns.method, ns.seed)
    write_bytes(ns.out, figure(run, ns.method), "--out")
    print(f"wrote {ns.out}: {len(run['t'])} cycles, home position {1e3 * run['event'][0]:.3f} mm (physical)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
