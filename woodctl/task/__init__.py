"""Task files (docs/design.md, section 4.1): loading and every input check.

A task is a robot (MDH joints with ranges and drive limits), a list of path
points (joint space, or poses turned into joint space by IK), segment-time
bounds, optional optimizer settings and optional CAN executor settings.

Every problem with a file raises :class:`~woodctl.errors.TaskError` (exit 2)
whose one-line message names the file, the field and the value.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..base.inputs import TOML_STRINGS, check_nesting, read_capped
from ..errors import TaskError, one_line
from ..robot import MDHJoint, ik_woodworking
from .drive import parse_drive_keys
from .homing import HomingConfig, parse_homing
from .motion import check_can_numbers, parse_can_motion

__all__ = [
    "Joint",
    "Task",
    "CanConfig",
    "OptimizerConfig",
    "load_task",
    "task_from_dict",
    "DEFAULT_TASK",
    "MAX_PARTICLES",
    "MAX_ITERATIONS",
]

#: The embedded default task (the paper's), shipped inside the package.
DEFAULT_TASK = Path(__file__).parent.parent / "data" / "paper.toml"

JOINT_TYPES = ("prismatic", "revolute")
#: Largest swarm population (``[optimizer] particles``, ``--particles``).
MAX_PARTICLES = 100_000
#: Largest swarm iteration count (``[optimizer] iterations``, ``--iterations``).
MAX_ITERATIONS = 10_000_000
#: Default patience of the swarm's stopping rule (``[optimizer] patience``; docs/timing.md).
DEFAULT_PATIENCE = 30
#: Largest task file read, bytes (docs/inputs.md).
MAX_TASK_BYTES = 4 << 20
#: Deepest nesting of arrays and inline tables in a task file (a pose list is 3 deep).
MAX_TASK_NESTING = 32
#: Largest executor cycle ``[can] cycle_ms``, ms.
MAX_CYCLE_MS = 1000.0


@dataclass(frozen=True)
class Joint:
    """One joint: MDH parameters, range and drive limits (SI units).

    ``v_max`` in m/s or rad/s, ``a_max`` in m/s² or rad/s², ``j_max`` in
    m/s³ or rad/s³ (``None`` when the task gives none).
    """

    name: str
    type: str
    theta: float
    d: float
    alpha: float
    a: float
    range: tuple[float, float]
    v_max: float
    a_max: float
    j_max: float | None = None

    @property
    def mdh(self) -> MDHJoint:
        """The joint's MDH parameters."""
        return MDHJoint(self.type, self.theta, self.d, self.alpha, self.a)

    @property
    def unit(self) -> str:
        """``"m"`` for prismatic, ``"rad"`` for revolute joints."""
        return "m" if self.type == "prismatic" else "rad"


@dataclass(frozen=True)
class OptimizerConfig:
    """Swarm settings: population size, iterations, seed, and the stopping rule's patience (0: off)."""

    particles: int = 50
    iterations: int = 300
    seed: int = 1
    patience: int = DEFAULT_PATIENCE


@dataclass(frozen=True)
class CanConfig:
    """Executor settings from the ``[can]`` table (all optional).

    Attributes
    ----------
    interface, channel : str
        python-can interface and channel (``"virtual"``/``"woodctl"`` by default).
    bitrate : int
        Bus bitrate, bit/s (used for the bus-load estimate).
    nodes : tuple of int
        CANopen node id per joint (default 1..J).
    cycle_ms : float
        Cycle period, ms.
    counts_per_unit : tuple of float
        Encoder counts per m or rad, per joint.
    heartbeat_ms : int
        Heartbeat producer time of the drives and of the executor, ms.
    heartbeat_timeout_ms : int
        Consumer timeout for heartbeats, ms (both directions).
    following_error : tuple of float
        Following-error window per joint, m or rad (0x6065 in counts).
    start_tolerance : tuple of float
        Largest allowed distance between the plan's first point and the
        axis' actual position at bring-up, per joint, m or rad.
    eds : str or None
        Path of the drives' EDS file (default: the simulated drive's).
    brake_delay_ms : int
        The end sequence holds SWITCHED_ON (transition 5, brake engaged) this long before disable voltage, ms.
    park : tuple of float or None
        The joint position ``woodctl move --park`` moves to (m or rad per joint), None when not given.
    homing : HomingConfig or None
        ``[can.homing]`` (:mod:`woodctl.task.homing`); None: no joint needs homing.
    enable_timeout_s, mode_timeout_s, quick_stop_options, emcy_warnings, identity, heartbeat_node, fault_reset
        The keys for real drives (:mod:`woodctl.task.drive`, docs/inputs.md): enable and mode-display
        time limits, s; 0x605A preference list; EMCY warning patterns ``(value, mask)``; expected
        0x1018 (vendor, product, revision), None entries unchecked; the executor's heartbeat node id;
        whether a drive in FAULT at bring-up is reset.
    """

    interface: str = "virtual"
    channel: str = "woodctl"
    bitrate: int = 1_000_000
    nodes: tuple[int, ...] = ()
    cycle_ms: float = 2.0
    counts_per_unit: tuple[float, ...] = ()
    heartbeat_ms: int = 50
    heartbeat_timeout_ms: int = 150
    following_error: tuple[float, ...] = ()
    start_tolerance: tuple[float, ...] = ()
    eds: str | None = None
    brake_delay_ms: int = 100
    park: tuple[float, ...] | None = None
    homing: HomingConfig | None = None
    enable_timeout_s: float = 5.0
    mode_timeout_s: float = 0.5
    quick_stop_options: tuple[int, ...] = (6, 5, 2, 1)
    emcy_warnings: tuple[tuple[int, int], ...] = ()
    identity: tuple[int | None, int | None, int | None] | None = None
    heartbeat_node: int = 0x7F
    fault_reset: bool = False


@dataclass(frozen=True)
class Task:
    """A planning task: robot, path points, bounds and settings.

    Attributes
    ----------
    joints : tuple of Joint, length J
    waypoints : ndarray, shape (P, J)
        Path points in joint space (m or rad).
    segment_time_bounds : (float, float)
        Bounds on every segment duration, s.
    """

    name: str
    joints: tuple[Joint, ...]
    waypoints: np.ndarray
    segment_time_bounds: tuple[float, float] = (1.0, 5.0)
    tool_offset: float = 0.0
    base_offset: float = 0.0
    optimizer: OptimizerConfig = field(default_factory=OptimizerConfig)
    can: CanConfig = field(default_factory=CanConfig)
    source: str = "<task>"

    @property
    def n_joints(self) -> int:
        """Number of joints ``J``."""
        return len(self.joints)

    @property
    def v_max(self) -> np.ndarray:
        """Velocity limits, shape (J,)."""
        return np.array([j.v_max for j in self.joints])

    @property
    def a_max(self) -> np.ndarray:
        """Acceleration limits, shape (J,)."""
        return np.array([j.a_max for j in self.joints])

    @property
    def j_max(self) -> np.ndarray | None:
        """Jerk limits, shape (J,), or None when any joint has none."""
        if any(j.j_max is None for j in self.joints):
            return None
        return np.array([j.j_max for j in self.joints], dtype=float)

    @property
    def chain(self) -> tuple[MDHJoint, ...]:
        """The MDH chain."""
        return tuple(j.mdh for j in self.joints)

    def with_jerk_scale(self, scale: float) -> Task:
        """A copy with ``j_max = scale * a_max`` for every joint."""
        return replace(self, joints=tuple(replace(j, j_max=scale * j.a_max) for j in self.joints))


# ---------------------------------------------------------------------------
# validation helpers
# ---------------------------------------------------------------------------


class _Ctx:
    def __init__(self, source: str):
        self.source = source

    def fail(self, field_name: str, msg: str) -> TaskError:
        return TaskError(f"{self.source}: {field_name}: {msg}")

    def number(
        self,
        tbl: Mapping[str, Any],
        key: str,
        where: str,
        *,
        default: Any = ...,
        positive: bool = False,
        nonneg: bool = False,
    ) -> float:
        name = f"{where}.{key}" if where else key
        if key not in tbl:
            if default is ...:
                raise self.fail(name, "missing")
            return default
        v = tbl[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(name, f"must be a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.fail(name, f"must be finite, got {v!r}")
        if positive and v <= 0:
            raise self.fail(name, f"must be > 0, got {v!r}")
        if nonneg and v < 0:
            raise self.fail(name, f"must be >= 0, got {v!r}")
        return v

    def integer(
        self, tbl: Mapping[str, Any], key: str, where: str, default: int, lo: int = 1, hi: int | None = None
    ) -> int:
        name = f"{where}.{key}"
        if key not in tbl:
            return default
        v = tbl[key]
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(name, f"must be an integer, got {v!r}")
        if v < lo or (hi is not None and v > hi):
            raise self.fail(name, f"must be in [{lo}, {hi if hi is not None else 'inf'}], got {v!r}")
        return v

    def string(self, tbl: Mapping[str, Any], key: str, where: str, default: Any = ...) -> str:
        name = f"{where}.{key}"
        if key not in tbl:
            if default is ...:
                raise self.fail(name, "missing")
            return default
        v = tbl[key]
        if not isinstance(v, str):
            raise self.fail(name, f"must be a string, got {v!r}")
        return v

    def matrix(self, v: Any, name: str, ncols: int | None = None) -> np.ndarray:
        if not isinstance(v, list) or not v or not all(isinstance(r, list) for r in v):
            raise self.fail(name, f"must be a non-empty list of rows, got {_short(v)}")
        widths = {len(r) for r in v}
        if len(widths) != 1:
            raise self.fail(name, f"rows have different lengths {sorted(widths)}")
        for i, r in enumerate(v):
            for k, x in enumerate(r):
                if isinstance(x, bool) or not isinstance(x, (int, float)):
                    raise self.fail(f"{name}[{i}][{k}]", f"must be a number, got {x!r}")
                if not math.isfinite(float(x)):
                    raise self.fail(f"{name}[{i}][{k}]", f"must be finite, got {x!r}")
        m = np.asarray(v, dtype=float)
        if ncols is not None and m.shape[1] != ncols:
            raise self.fail(name, f"rows must have {ncols} values (one per joint), got {m.shape[1]}")
        return m

    def per_joint(
        self, tbl: Mapping[str, Any], key: str, where: str, n: int, default: Sequence[float], positive: bool = True
    ) -> tuple[float, ...]:
        name = f"{where}.{key}"
        if key not in tbl:
            return tuple(float(x) for x in default)
        v = tbl[key]
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            v = [v] * n
        if not isinstance(v, list) or len(v) != n:
            raise self.fail(name, f"must be a number or a list of {n} numbers (one per joint), got {_short(v)}")
        out = []
        for i, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
                raise self.fail(f"{name}[{i}]", f"must be a finite number, got {x!r}")
            if positive and x <= 0:
                raise self.fail(f"{name}[{i}]", f"must be > 0, got {x!r}")
            out.append(float(x))
        return tuple(out)


def _short(v: Any) -> str:
    s = repr(v)
    return s if len(s) <= 60 else s[:57] + "..."


def _check_keys(ctx: _Ctx, tbl: Mapping[str, Any], allowed: set[str], where: str) -> None:
    for k in tbl:
        if k not in allowed:
            raise ctx.fail(f"{where}.{k}" if where else k, f"unknown field (allowed: {', '.join(sorted(allowed))})")


def _parse_joint(ctx: _Ctx, tbl: Any, i: int) -> Joint:
    where = f"robot.joints[{i}]"
    if not isinstance(tbl, dict):
        raise ctx.fail(where, f"must be a table, got {_short(tbl)}")
    _check_keys(ctx, tbl, {"name", "type", "theta", "d", "alpha", "a", "range", "v_max", "a_max", "j_max"}, where)
    name = ctx.string(tbl, "name", where, default=f"J{i + 1}")
    typ = ctx.string(tbl, "type", where)
    if typ not in JOINT_TYPES:
        raise ctx.fail(f"{where}.type", f"must be 'prismatic' or 'revolute', got {typ!r}")
    rng = tbl.get("range")
    if rng is None:
        raise ctx.fail(f"{where}.range", "missing")
    if (
        not isinstance(rng, list)
        or len(rng) != 2
        or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)) for x in rng)
    ):
        raise ctx.fail(f"{where}.range", f"must be [lower, upper] with finite numbers, got {_short(rng)}")
    if not rng[0] < rng[1]:
        raise ctx.fail(f"{where}.range", f"lower must be < upper, got {rng!r}")
    j_max = tbl.get("j_max")
    return Joint(
        name=name,
        type=typ,
        theta=ctx.number(tbl, "theta", where, default=0.0),
        d=ctx.number(tbl, "d", where, default=0.0),
        alpha=ctx.number(tbl, "alpha", where, default=0.0),
        a=ctx.number(tbl, "a", where, default=0.0),
        range=(float(rng[0]), float(rng[1])),
        v_max=ctx.number(tbl, "v_max", where, positive=True),
        a_max=ctx.number(tbl, "a_max", where, positive=True),
        j_max=None if j_max is None else ctx.number(tbl, "j_max", where, positive=True),
    )


def _eds_path(ctx: _Ctx, eds: Any, base_dir: Path | None) -> str | None:
    """``[can] eds`` resolved against the task file's folder; it must be an existing regular file."""
    if eds is None:
        return None
    if not isinstance(eds, str) or not eds.strip():
        raise ctx.fail("can.eds", f"must be a path string, got {_short(eds)}")
    p = Path(eds).expanduser()
    if not p.is_absolute():
        p = (base_dir or Path.cwd()) / p
    if not p.exists():
        raise ctx.fail("can.eds", f"{str(p)!r} does not exist (a relative path is taken from the task file's folder)")
    if not p.is_file():
        raise ctx.fail("can.eds", f"{str(p)!r} is not a regular file")
    return str(p)


def _parse_can(ctx: _Ctx, tbl: Any, joints: Sequence[Joint], base_dir: Path | None = None) -> CanConfig:
    where = "can"
    if not isinstance(tbl, dict):
        raise ctx.fail(where, f"must be a table, got {_short(tbl)}")
    _check_keys(ctx, tbl, {f.name for f in CanConfig.__dataclass_fields__.values()}, where)
    n = len(joints)
    nodes = tbl.get("nodes", list(range(1, n + 1)))
    if (
        not isinstance(nodes, list)
        or len(nodes) != n
        or any(isinstance(x, bool) or not isinstance(x, int) or not 1 <= x <= 127 for x in nodes)
    ):
        raise ctx.fail("can.nodes", f"must be {n} node ids in 1..127 (one per joint), got {_short(nodes)}")
    if len(set(nodes)) != n:
        raise ctx.fail("can.nodes", f"node ids must be distinct, got {nodes!r}")
    cycle = ctx.number(tbl, "cycle_ms", where, default=2.0, positive=True)
    if cycle > MAX_CYCLE_MS:
        raise ctx.fail("can.cycle_ms", f"must be at most {MAX_CYCLE_MS:g} ms, got {cycle:.6g}")
    default_cpu = [1e6 if j.type == "prismatic" else 2**20 / (2 * math.pi) for j in joints]
    default_fe = [0.01 if j.type == "prismatic" else 0.02 for j in joints]
    default_tol = [1e-3 if j.type == "prismatic" else 2e-3 for j in joints]
    hb = ctx.integer(tbl, "heartbeat_ms", where, 50, lo=1, hi=65535)
    hbt = ctx.integer(tbl, "heartbeat_timeout_ms", where, 3 * hb, lo=1, hi=65535)
    if hbt <= hb:
        raise ctx.fail("can.heartbeat_timeout_ms", f"must be > heartbeat_ms ({hb}), got {hbt}")
    eds = _eds_path(ctx, tbl.get("eds"), base_dir)
    drive = parse_drive_keys(ctx, tbl)
    if drive["heartbeat_node"] in nodes:
        hb_node = drive["heartbeat_node"]
        raise ctx.fail("can.heartbeat_node", f"must differ from every drive's node id {nodes!r}, got {hb_node}")
    cfg = CanConfig(
        interface=ctx.string(tbl, "interface", where, default="virtual"),
        channel=str(tbl.get("channel", "woodctl")),
        bitrate=ctx.integer(tbl, "bitrate", where, 1_000_000, lo=10_000, hi=1_000_000),
        nodes=tuple(nodes),
        cycle_ms=cycle,
        counts_per_unit=ctx.per_joint(tbl, "counts_per_unit", where, n, default_cpu),
        heartbeat_ms=hb,
        heartbeat_timeout_ms=hbt,
        following_error=ctx.per_joint(tbl, "following_error", where, n, default_fe),
        start_tolerance=ctx.per_joint(tbl, "start_tolerance", where, n, default_tol),
        eds=eds,
        **parse_can_motion(ctx, tbl, joints),
        homing=parse_homing(ctx, tbl.get("homing"), [j.name for j in joints]),
        **drive,
    )
    check_can_numbers(ctx, cfg)
    return cfg


def _parse_waypoints(
    ctx: _Ctx, tsk: Mapping[str, Any], joints: Sequence[Joint], base: float, tool: float
) -> np.ndarray:
    """``task.waypoints`` (or ``task.waypoints_pose`` through the IK), checked against the joints' ranges."""
    n = len(joints)
    if "waypoints" in tsk and "waypoints_pose" in tsk:
        raise ctx.fail("task.waypoints_pose", "give either waypoints or waypoints_pose, not both")
    if "waypoints" in tsk:
        wp = ctx.matrix(tsk["waypoints"], "task.waypoints", ncols=n)
    elif "waypoints_pose" in tsk:
        poses = tsk["waypoints_pose"]
        if not isinstance(poses, list) or not poses:
            raise ctx.fail("task.waypoints_pose", f"must be a list of 4x4 matrices, got {_short(poses)}")
        if n != 4 or [j.type for j in joints] != ["prismatic", "prismatic", "revolute", "revolute"]:
            raise ctx.fail(
                "task.waypoints_pose", "analytic IK exists only for the 4-axis woodworking chain (P, P, R, R)"
            )
        rows = []
        for i, P in enumerate(poses):
            M = ctx.matrix(P, f"task.waypoints_pose[{i}]", ncols=4)
            if M.shape != (4, 4):
                raise ctx.fail(f"task.waypoints_pose[{i}]", f"must be 4x4, got {M.shape[0]}x{M.shape[1]}")
            rows.append(
                ik_woodworking(
                    M,
                    [j.mdh for j in joints],
                    base,
                    tool,
                    [j.range for j in joints],
                    label=f"{ctx.source}: task.waypoints_pose[{i}] (waypoint {i + 1})",
                )
            )
        wp = np.array(rows)
    else:
        raise ctx.fail("task.waypoints", "missing (or give waypoints_pose)")
    if wp.shape[0] < 2:
        raise ctx.fail("task.waypoints", f"needs at least 2 path points, got {wp.shape[0]}")
    for i in range(wp.shape[0]):
        for k, jt in enumerate(joints):
            lo, hi = jt.range
            if not lo <= wp[i, k] <= hi:
                raise ctx.fail(
                    f"task.waypoints[{i}][{k}]",
                    f"joint {jt.name} value {wp[i, k]:g} outside its range [{lo:g}, {hi:g}]",
                )
    return wp


def _parse_optimizer(ctx: _Ctx, opt_raw: Any) -> OptimizerConfig:
    """The ``[optimizer]`` table (all optional)."""
    if not isinstance(opt_raw, dict):
        raise ctx.fail("optimizer", f"must be a table, got {_short(opt_raw)}")
    _check_keys(ctx, opt_raw, {"particles", "iterations", "seed", "patience"}, "optimizer")
    return OptimizerConfig(
        particles=ctx.integer(opt_raw, "particles", "optimizer", 50, lo=2, hi=MAX_PARTICLES),
        iterations=ctx.integer(opt_raw, "iterations", "optimizer", 300, lo=1, hi=MAX_ITERATIONS),
        seed=ctx.integer(opt_raw, "seed", "optimizer", 1, lo=0, hi=2**63 - 1),
        patience=ctx.integer(opt_raw, "patience", "optimizer", DEFAULT_PATIENCE, lo=0, hi=MAX_ITERATIONS),
    )


def task_from_dict(data: Mapping[str, Any], source: str = "<task>", base_dir: str | Path | None = None) -> Task:
    """Validate a parsed TOML document and build a :class:`Task`.

    Parameters
    ----------
    data : mapping
        The parsed document.
    source : str
        Names the file in messages.
    base_dir : path-like, optional
        Folder that relative paths in the document (``[can] eds``) are taken
        from: the task file's (default: the working directory).

    Raises
    ------
    TaskError
        Naming ``source``, the field and the value, for any problem.
    """
    ctx = _Ctx(source)
    _check_keys(ctx, data, {"robot", "task", "optimizer", "can"}, "")
    robot = data.get("robot")
    if not isinstance(robot, dict):
        raise ctx.fail("robot", "missing table [robot]")
    _check_keys(ctx, robot, {"name", "tool_offset", "base_offset", "joints"}, "robot")
    joints_raw = robot.get("joints")
    if not isinstance(joints_raw, list) or not joints_raw:
        raise ctx.fail("robot.joints", "missing: give one [[robot.joints]] table per joint")
    joints = tuple(_parse_joint(ctx, t, i) for i, t in enumerate(joints_raw))
    tool = ctx.number(robot, "tool_offset", "robot", default=0.0)
    base = ctx.number(robot, "base_offset", "robot", default=0.0)

    tsk = data.get("task")
    if not isinstance(tsk, dict):
        raise ctx.fail("task", "missing table [task]")
    _check_keys(ctx, tsk, {"waypoints", "waypoints_pose", "segment_time_bounds"}, "task")
    wp = _parse_waypoints(ctx, tsk, joints, base, tool)
    b = tsk.get("segment_time_bounds", [1.0, 5.0])
    if (
        not isinstance(b, list)
        or len(b) != 2
        or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)) for x in b)
    ):
        raise ctx.fail("task.segment_time_bounds", f"must be [lower, upper] with finite numbers, got {_short(b)}")
    if not 0 < b[0] < b[1]:
        raise ctx.fail("task.segment_time_bounds", f"must satisfy 0 < lower < upper, got {b!r}")

    opt = _parse_optimizer(ctx, data.get("optimizer", {}))
    can = _parse_can(ctx, data.get("can", {}), joints, None if base_dir is None else Path(base_dir))
    return Task(
        name=str(robot.get("name", "robot")),
        joints=joints,
        waypoints=wp,
        segment_time_bounds=(float(b[0]), float(b[1])),
        tool_offset=tool,
        base_offset=base,
        optimizer=opt,
        can=can,
        source=source,
    )


def load_task(path: str | Path | None = None) -> Task:
    """Load and validate a task file (the embedded paper task when ``path`` is None).

    Parameters
    ----------
    path : str or Path, optional
        TOML file (docs/design.md, section 4.1).

    Returns
    -------
    Task

    Raises
    ------
    TaskError
        Missing or unreadable file, longer than ``MAX_TASK_BYTES`` or nested
        deeper than ``MAX_TASK_NESTING``, malformed TOML, or any invalid field.
    """
    p = Path(path) if path is not None else DEFAULT_TASK
    raw = read_capped(p, MAX_TASK_BYTES, "task file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise TaskError(f"{p}: not a UTF-8 text file") from None
    check_nesting(text, TOML_STRINGS, MAX_TASK_NESTING, str(p))
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TaskError(f"{p}: malformed TOML ({one_line(exc)})") from None
    except RecursionError:
        raise TaskError(f"{p}: malformed TOML (nested too deeply)") from None
    return task_from_dict(data, source=str(p), base_dir=p.parent)
