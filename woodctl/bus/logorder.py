"""Is a frame log in bus order?  The check the tests apply to every frame log they write.

In bus order (:mod:`woodctl.bus.log`): the stamps never step back; on every node's SDO channel no
response (0x580 + n) comes before its request (0x600 + n) -- at any point of the log, the responses
so far are at most the requests so far (SDO is strictly request/response, segments included); and
no TPDO comes before the SYNC it answers -- at any point, each TPDO COB-ID has been seen at most as
often as the SYNC (a drive answers a SYNC at most once per TPDO; a late or dropped TPDO only lowers
its count).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from ..cia402 import profile as cia402

__all__ = ["order_problems"]


def order_problems(frames: Iterable[Any], limit: int = 5) -> list[str]:
    """What breaks bus order in ``frames`` (``can.Message``-like: ``timestamp``, ``arbitration_id``, ``is_rx``).

    Returns at most ``limit`` one-line descriptions (empty: in bus order).
    """
    out: list[str] = []
    last = None
    requests: dict[int, int] = {}
    responses: dict[int, int] = {}
    syncs = 0
    tpdos: dict[int, int] = {}
    for k, f in enumerate(frames):
        ts, cid = float(f.timestamp), int(f.arbitration_id)
        if last is not None and ts < last:
            out.append(f"frame {k} (0x{cid:03X}) at {ts:.6f} s steps back {1e3 * (last - ts):.3f} ms")
        last = ts if last is None else max(last, ts)
        if cid == cia402.SYNC_COB_ID:
            syncs += 1
        elif 0x601 <= cid <= 0x67F:
            requests[cid - 0x600] = requests.get(cid - 0x600, 0) + 1
        elif 0x581 <= cid <= 0x5FF:
            n = cid - 0x580
            responses[n] = responses.get(n, 0) + 1
            if responses[n] > requests.get(n, 0):
                out.append(f"frame {k}: SDO response of node {n} at {ts:.6f} s before its request")
        elif 0x181 <= cid <= 0x4FF and cid & 0x80 and cid & 0x7F:  # TPDO1..4 (0x180/0x280/0x380/0x480 + n)
            tpdos[cid] = tpdos.get(cid, 0) + 1
            if tpdos[cid] > syncs:
                out.append(f"frame {k}: TPDO 0x{cid:03X} at {ts:.6f} s before the SYNC it answers")
        if len(out) >= limit:
            break
    return out
