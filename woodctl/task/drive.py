"""The ``[can]`` keys for real drives (issue 19): tolerances a machine builder sets, and what to check.

Parsed by :func:`parse_drive_keys`, called from ``woodctl.task._parse_can``; the defaults and their
reasons are in docs/inputs.md ("Keys for real drives").

* ``enable_timeout_s`` (5.0): the CiA 402 enable sequence may take seconds (brake release,
  commutation search).
* ``mode_timeout_s`` (0.5): 0x6061 is polled until it shows mode 8 (CiA 402 lets it follow 0x6060
  late).
* ``quick_stop_options`` ([6, 5, 2, 1]): 0x605A values tried in order; the first the drive accepts
  is used and reported.
* ``emcy_warnings`` ([]): EMCY codes that are warnings (logged and reported, nothing stops): an
  integer (one code), or a string such as ``"0x3210"`` (one code) or ``"0x32xx"`` / ``"0x3xxx"``
  (a class: the ``x`` digits are any).
* ``identity`` (none): ``{vendor, product, revision}`` (any subset) expected in 0x1018; without it
  the EDS's 0x1018 values are the reference.
* ``heartbeat_node`` (0x7F): node id of the executor's heartbeat (COB-ID 0x700 + id), written into
  each drive's consumer 0x1016:1.
* ``fault_reset`` (false): a drive found in FAULT at bring-up is reset (controlword 0x80); otherwise
  bring-up refuses it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["parse_drive_keys", "parse_emcy_pattern", "DRIVE_KEY_DEFAULTS", "IDENTITY_KEYS"]

#: the defaults of the keys (docs/inputs.md)
DRIVE_KEY_DEFAULTS: dict[str, Any] = {
    "enable_timeout_s": 5.0,
    "mode_timeout_s": 0.5,
    "quick_stop_options": (6, 5, 2, 1),
    "emcy_warnings": (),
    "identity": None,
    "heartbeat_node": 0x7F,
    "fault_reset": False,
}
#: the keys of ``[can.identity]`` in 0x1018 sub-index order
IDENTITY_KEYS = ("vendor", "product", "revision")


def parse_emcy_pattern(v: Any) -> tuple[int, int] | None:
    """One ``emcy_warnings`` entry as ``(value, mask)``: a code matches when ``code & mask == value``.

    Integers are one code; strings are 4 hex digits after ``0x``, where ``x`` digits match any.
    Returns None for anything else (the caller names the field).
    """
    if isinstance(v, bool):
        return None
    if isinstance(v, int):
        return (v, 0xFFFF) if 0 <= v <= 0xFFFF else None
    if not isinstance(v, str):
        return None
    s = v.strip().lower()
    if not s.startswith("0x") or len(s) != 6:
        return None
    value = mask = 0
    for ch in s[2:]:
        value, mask = value << 4, mask << 4
        if ch == "x":
            continue
        if ch not in "0123456789abcdef":
            return None
        value |= int(ch, 16)
        mask |= 0xF
    return (value, mask)


def _number(ctx: Any, tbl: Mapping[str, Any], key: str, lo: float, hi: float) -> float:
    v = ctx.number(tbl, key, "can", default=DRIVE_KEY_DEFAULTS[key], positive=True)
    if not lo <= v <= hi:
        raise ctx.fail(f"can.{key}", f"must be in [{lo:g}, {hi:g}] s, got {v!r}")
    return float(v)


def _qs_options(ctx: Any, tbl: Mapping[str, Any]) -> tuple[int, ...]:
    v = tbl.get("quick_stop_options", list(DRIVE_KEY_DEFAULTS["quick_stop_options"]))
    if isinstance(v, int) and not isinstance(v, bool):
        v = [v]
    ok = isinstance(v, list) and v and all(isinstance(x, int) and not isinstance(x, bool) for x in v)
    if not ok or not all(-32768 <= x <= 32767 for x in v) or len(set(v)) != len(v):
        raise ctx.fail(
            "can.quick_stop_options",
            f"must be a non-empty list of distinct 0x605A option codes (integers), got {v!r}",
        )
    return tuple(v)


def _emcy_warnings(ctx: Any, tbl: Mapping[str, Any]) -> tuple[tuple[int, int], ...]:
    v = tbl.get("emcy_warnings", [])
    if not isinstance(v, list):
        raise ctx.fail("can.emcy_warnings", f"must be a list of EMCY codes or classes, got {v!r}")
    out = []
    for i, x in enumerate(v):
        p = parse_emcy_pattern(x)
        if p is None:
            raise ctx.fail(
                f"can.emcy_warnings[{i}]",
                f'must be an EMCY code 0..0xFFFF or a string like "0x3210" or "0x32xx", got {x!r}',
            )
        if p[0] == 0:
            raise ctx.fail(f"can.emcy_warnings[{i}]", f"0x0000 is the error reset, never a fault: drop {x!r}")
        out.append(p)
    return tuple(out)


def _identity(ctx: Any, tbl: Mapping[str, Any]) -> tuple[int | None, int | None, int | None] | None:
    v = tbl.get("identity")
    if v is None:
        return None
    if not isinstance(v, dict) or not v:
        raise ctx.fail("can.identity", f"must be a table with vendor, product and/or revision, got {v!r}")
    for k in v:
        if k not in IDENTITY_KEYS:
            raise ctx.fail(f"can.identity.{k}", f"unknown key (allowed: {', '.join(IDENTITY_KEYS)})")
    out: list[int | None] = []
    for k in IDENTITY_KEYS:
        x = v.get(k)
        if x is not None and (isinstance(x, bool) or not isinstance(x, int) or not 0 <= x <= 0xFFFFFFFF):
            raise ctx.fail(f"can.identity.{k}", f"must be an integer 0..0xFFFFFFFF, got {x!r}")
        out.append(x)
    return (out[0], out[1], out[2])


def parse_drive_keys(ctx: Any, tbl: Mapping[str, Any]) -> dict[str, Any]:
    """The real-drive keys of ``[can]`` as ``CanConfig`` field values (defaults where absent).

    ``ctx`` is the task parser's context (``number``, ``integer``, ``fail``); errors name ``can.<key>``.
    """
    fr = tbl.get("fault_reset", False)
    if not isinstance(fr, bool):
        raise ctx.fail("can.fault_reset", f"must be true or false, got {fr!r}")
    return {
        "enable_timeout_s": _number(ctx, tbl, "enable_timeout_s", 0.05, 600.0),
        "mode_timeout_s": _number(ctx, tbl, "mode_timeout_s", 0.01, 60.0),
        "quick_stop_options": _qs_options(ctx, tbl),
        "emcy_warnings": _emcy_warnings(ctx, tbl),
        "identity": _identity(ctx, tbl),
        "heartbeat_node": ctx.integer(tbl, "heartbeat_node", "can", DRIVE_KEY_DEFAULTS["heartbeat_node"], 1, 127),
        "fault_reset": fr,
    }
