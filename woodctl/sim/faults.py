"""Injection specs (``--inject``), shared by the simulated drives and the executor.

A spec is ``KIND:key=value:key=value``; :data:`KINDS` lists them and
``docs/sim.md`` describes what each does and what ``at`` counts from (drive
kinds: seconds after that drive first entered OPERATION_ENABLED, counted in
SYNCs x cycle; executor kinds: seconds after streaming starts).

Drive side: ``heartbeat-loss``, ``emcy`` (optional ``code=0xNNNN``, a CiA
301/402 error code, and ``fault=0``: a warning EMCY, the drive stays
enabled), ``stall``, ``tpdo-drop`` (``k`` frames), ``sync-loss``.
Executor side: ``sigint``, ``master-stall`` (``ms``: the executor loop
freezes), and the operator controls ``hold``, ``resume``, ``override``
(``r``: feed-rate factor in [0, 1.2]).

Only the standard library is imported here: the executor parses ``--inject``
without loading canopen or python-control.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from ..errors import UsageError

__all__ = [
    "Injection",
    "KINDS",
    "DRIVE_KINDS",
    "EXECUTOR_KINDS",
    "REFERENCE",
    "EMCY_DEFAULT_CODE",
    "OVERRIDE_MAX",
    "MASTER_STALL_MAX_MS",
    "parse_inject",
    "parse_injects",
    "check_times",
    "emcy_code_problem",
]

#: kinds the simulated drives implement
DRIVE_KINDS = ("heartbeat-loss", "emcy", "stall", "tpdo-drop", "sync-loss")
#: kinds the executor implements
EXECUTOR_KINDS = ("sigint", "master-stall", "hold", "resume", "override")
KINDS = DRIVE_KINDS + EXECUTOR_KINDS

#: what ``Injection.at`` is measured from, per side
REFERENCE = {
    "drive": "seconds after the drive first entered OPERATION_ENABLED (SYNCs received since then x cycle)",
    "executor": "seconds after streaming starts (executor's clock)",
}

#: error code of an ``emcy`` injection without ``code=`` (CiA 301 "generic error")
EMCY_DEFAULT_CODE = 0x1000
#: largest feed-rate override factor
OVERRIDE_MAX = 1.2
#: longest executor freeze a ``master-stall`` may ask for, ms
MASTER_STALL_MAX_MS = 60_000.0

#: required and optional keys per kind
_KEYS: dict[str, tuple[frozenset[str], frozenset[str]]] = {
    "heartbeat-loss": (frozenset({"node", "at"}), frozenset()),
    "emcy": (frozenset({"node", "at"}), frozenset({"code", "fault"})),
    "stall": (frozenset({"node", "at"}), frozenset()),
    "tpdo-drop": (frozenset({"node", "at"}), frozenset({"k"})),
    "sync-loss": (frozenset({"node", "at"}), frozenset()),
    "sigint": (frozenset({"at"}), frozenset()),
    "master-stall": (frozenset({"at", "ms"}), frozenset()),
    "hold": (frozenset({"at"}), frozenset()),
    "resume": (frozenset({"at"}), frozenset()),
    "override": (frozenset({"at", "r"}), frozenset()),
}

#: CiA 301 / CiA 402 error-code classes: high nibble -> (first, last) allowed high byte
_EMCY_CLASSES = {
    0x1: (0x10, 0x10, "generic"),
    0x2: (0x20, 0x23, "current"),
    0x3: (0x30, 0x33, "voltage"),
    0x4: (0x40, 0x43, "temperature"),
    0x5: (0x50, 0x55, "device hardware"),
    0x6: (0x60, 0x63, "device software"),
    0x7: (0x70, 0x7F, "additional modules"),
    0x8: (0x80, 0x8A, "monitoring"),
    0x9: (0x90, 0x90, "external error"),
    0xF: (0xF0, 0xFF, "additional functions / device specific"),
}


@dataclass(frozen=True)
class Injection:
    """One injected condition (a fault, a signal, an executor stall or an operator control).

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    at : float
        Time of injection, s (see the module docstring for the reference).
    node : int or None
        Drive node id 1..127 for the drive kinds; None for the executor kinds.
    k : int
        Frames for ``tpdo-drop`` (1 for the other kinds).
    code : int or None
        EMCY error code for ``emcy`` (None: :data:`EMCY_DEFAULT_CODE`).
    ms : float or None
        Freeze length of ``master-stall``, ms.
    r : float or None
        Feed-rate factor of ``override``, 0..1.2.
    fault : bool
        ``emcy`` only: False sends the EMCY as a warning (the drive stays in its state, as real drives
        do for warnings); True (default) puts the drive into FAULT.
    """

    kind: str
    at: float
    node: int | None = None
    k: int = 1
    code: int | None = None
    ms: float | None = None
    r: float | None = None
    fault: bool = True

    @property
    def on_drive(self) -> bool:
        """True when the simulated drive implements this injection."""
        return self.kind in DRIVE_KINDS

    @property
    def emcy_code(self) -> int:
        """The EMCY error code an ``emcy`` injection sends."""
        return EMCY_DEFAULT_CODE if self.code is None else self.code

    def spec(self) -> str:
        """The canonical spec string (``parse_inject(i.spec()) == i``)."""
        parts = [self.kind]
        if self.node is not None:
            parts.append(f"node={self.node}")
        parts.append(f"at={self.at:g}")
        if self.kind == "tpdo-drop":
            parts.append(f"k={self.k}")
        if self.code is not None:
            parts.append(f"code=0x{self.code:04X}")
        if self.ms is not None:
            parts.append(f"ms={self.ms:g}")
        if self.r is not None:
            parts.append(f"r={self.r:g}")
        if not self.fault:
            parts.append("fault=0")
        return ":".join(parts)

    def __str__(self) -> str:
        return self.spec()


def _bad(spec: str, why: str) -> UsageError:
    return UsageError(f"--inject: bad value {spec!r}: {why}")


def emcy_code_problem(code: int) -> str | None:
    """Why ``code`` is not a CiA 301/402 error code (None when it is one)."""
    if not 0 <= code <= 0xFFFF:
        return f"code=0x{code:X} must be a 16-bit error code 0x0001..0xFFFF"
    if code == 0:
        return "code=0x0000 means 'no error' (error reset), not an error"
    cls = _EMCY_CLASSES.get(code >> 12)
    if cls is None or not cls[0] <= code >> 8 <= cls[1]:
        classes = ", ".join(
            f"{lo:02X}xx-{hi:02X}xx {name}" if lo != hi else f"{lo:02X}xx {name}"
            for lo, hi, name in _EMCY_CLASSES.values()
        )
        return f"code=0x{code:04X} is not a CiA 301/402 error code (classes: {classes})"
    return None


def _split(spec: str, kind: str) -> dict[str, str]:
    required, optional = _KEYS[kind]
    values: dict[str, str] = {}
    for item in spec.strip().split(":")[1:]:
        key, sep, value = item.partition("=")
        key, value = key.strip().lower(), value.strip()
        if not sep or not key or not value:
            raise _bad(spec, f"expected key=value, got {item!r}")
        if key not in required | optional:
            raise _bad(spec, f"unknown key {key!r} for {kind}; allowed: {', '.join(sorted(required | optional))}")
        if key in values:
            raise _bad(spec, f"key {key!r} given twice")
        values[key] = value
    missing = sorted(required - values.keys())
    if missing:
        raise _bad(spec, f"missing {', '.join(missing)} for {kind}")
    return values


def _float(spec: str, key: str, value: str, what: str) -> float:
    try:
        x = float(value)
    except ValueError:
        raise _bad(spec, f"{key}={value!r} is not a number ({what})") from None
    if not math.isfinite(x):
        raise _bad(spec, f"{key}={value} must be finite ({what})")
    return x


def _int(spec: str, key: str, value: str) -> int:
    try:
        return int(value, 0)
    except ValueError:
        raise _bad(spec, f"{key}={value!r} is not an integer") from None


def parse_inject(spec: str) -> Injection:
    """Parse one ``--inject`` value.

    Parameters
    ----------
    spec : str
        ``KIND:key=value...``, e.g. ``tpdo-drop:node=4:at=1.0:k=5``.

    Returns
    -------
    Injection

    Raises
    ------
    woodctl.errors.UsageError
        Unknown kind, unknown/missing/duplicate key, a bad number or an
        out-of-range value; the message names ``--inject`` and the value.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise _bad(str(spec), f"empty; expected KIND:key=value..., KIND one of {', '.join(KINDS)}")
    kind = spec.strip().split(":")[0].strip().lower()
    if kind not in _KEYS:
        raise _bad(spec, f"unknown kind {kind!r}; expected one of {', '.join(KINDS)}")
    v = _split(spec, kind)
    at = _float(spec, "at", v["at"], "seconds")
    if at < 0:
        raise _bad(spec, f"at={v['at']} must be a time >= 0 s")
    out: dict = {}
    if "node" in v:
        out["node"] = _int(spec, "node", v["node"])
        if not 1 <= out["node"] <= 127:
            raise _bad(spec, f"node={out['node']} must be a CANopen node id 1..127")
    if "k" in v:
        out["k"] = _int(spec, "k", v["k"])
        if out["k"] < 1:
            raise _bad(spec, f"k={out['k']} must be >= 1 (frames to drop)")
    if "code" in v:
        out["code"] = _int(spec, "code", v["code"])
        why = emcy_code_problem(out["code"])
        if why:
            raise _bad(spec, why)
    if "fault" in v:
        if v["fault"] not in ("0", "1"):
            raise _bad(spec, f"fault={v['fault']!r} must be 0 (a warning: the drive stays enabled) or 1 (FAULT)")
        out["fault"] = v["fault"] == "1"
    if "ms" in v:
        out["ms"] = _float(spec, "ms", v["ms"], "milliseconds")
        if not 0 < out["ms"] <= MASTER_STALL_MAX_MS:
            raise _bad(spec, f"ms={v['ms']} must be in (0, {MASTER_STALL_MAX_MS:g}] ms")
    if "r" in v:
        out["r"] = _float(spec, "r", v["r"], "feed-rate factor")
        if not 0.0 <= out["r"] <= OVERRIDE_MAX:
            raise _bad(spec, f"r={v['r']} must be in [0, {OVERRIDE_MAX:g}]")
    return Injection(kind=kind, at=at, **out)


def parse_injects(specs: str | Sequence[str] | None) -> list[Injection]:
    """Parse several ``--inject`` values (a list, or one string with ``,`` between specs)."""
    if specs is None:
        return []
    if isinstance(specs, str):
        specs = [s for s in specs.split(",") if s.strip()]
    return [parse_inject(s) for s in specs]


def check_times(injections: Iterable[Injection], plan_end_s: float) -> None:
    """Refuse an injection that would never fire: ``at`` after the plan's end.

    Parameters
    ----------
    injections : iterable of Injection
    plan_end_s : float
        Time after the start of streaming at which the plan ends, s.

    Raises
    ------
    woodctl.errors.UsageError
        (exit 2) naming ``--inject``, the spec and the plan's end.
    """
    for inj in injections:
        if inj.at > plan_end_s:
            raise _bad(
                inj.spec(), f"at={inj.at:g} s is after the plan's end ({plan_end_s:g} s), so it would never happen"
            )


def split_injections(specs: Sequence[str]) -> tuple[list[Injection], list[tuple[float, float]]]:
    """(every injection, the master stalls as ``(at_s, ms)``) from the ``--inject`` values (exit 2 when bad)."""
    injections = parse_injects(list(specs))
    return injections, [(i.at, float(i.ms or 0.0)) for i in injections if i.kind == "master-stall"]
