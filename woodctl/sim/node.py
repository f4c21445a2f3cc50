"""canopen glue of a simulated drive: one ``LocalNode`` with the axis behaviour and the OD store.

canopen 2.4.1 gives the object dictionary, the SDO server, NMT command
handling, the heartbeat producer and the EMCY producer.  This module adds what
``LocalNode`` lacks: the SYNC consumer (each SYNC steps the axis and sends the
valid TPDOs itself with prebuilt ``can.Message`` frames and ``struct``), RPDOs
decoded from the raw frame, NMT gating (PDOs only in OPERATIONAL), the end of
an NMT reset (boot-up frame, then PRE-OPERATIONAL), and the heartbeat
consumer's subscription.  Behaviour: :mod:`woodctl.sim.axis`; values and PDO
rules: :mod:`woodctl.sim.odstore`; timing of a cycle: ``docs/sim.md``.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable
from importlib import resources
from typing import Any

import can
import canopen
from canopen.sdo.exceptions import SdoAbortedError

from ..cia402 import profile
from ..cia402.compat import nmt_state_code, od_object
from ..cia402.profile import State
from ..errors import UsageError
from .axis import Axis, EmcyRecord
from .faults import Injection
from .odstore import ObjectStore
from .quirks import gate_sdo
from .servo import ServoParams
from .switches import SwitchConfig

__all__ = ["SimDrive", "EDS_PATH", "EmcyRecord", "SIM_REQUIRED_OBJECTS", "load_drive_od"]

#: the simulated drive's own EDS (packaged)
EDS_PATH = str(resources.files("woodctl.sim").joinpath("drive.eds"))

#: objects a simulated drive cannot do without: (index, subindex)
SIM_REQUIRED_OBJECTS = (
    (0x6040, 0),
    (0x6041, 0),
    (0x6060, 0),
    (0x6061, 0),
    (0x6064, 0),
    (0x607A, 0),
    (0x1017, 0),
    (0x60C2, 1),
    (0x60C2, 2),
    (0x1400, 1),
    (0x1600, 0),
    (0x1800, 1),
    (0x1A00, 0),
)


def load_drive_od(od: Any, node_id: int, flag: str = "eds") -> Any:
    """The object dictionary of a simulated drive: ``od`` itself, or an EDS path (None: ``EDS_PATH``) parsed.

    Raises
    ------
    woodctl.errors.TaskError
        (exit 2) an EDS that does not parse, or one without an object the
        simulated drive needs; the message names ``flag`` and the path.
    """
    from ..cia402.eds import load_eds

    path = None
    if od is None or isinstance(od, str):
        path = od or EDS_PATH
        od = load_eds(path, node_id, field=flag)
    missing = [f"0x{i:04X}:{s}" for i, s in SIM_REQUIRED_OBJECTS if od_object(od, i, s) is None]
    if missing:
        from ..errors import TaskError

        raise TaskError(
            f"{flag}: {path or 'object dictionary'} lacks objects a simulated drive needs: " + ", ".join(missing)
        )
    return od


def _interp_period(cycle_s: float) -> tuple[int, int]:
    """0x60C2 (value, index) with value * 10**index == cycle_s (µs resolution)."""
    for index in (-3, -4, -5, -6):
        value = cycle_s / 10.0**index
        if abs(value - round(value)) < 1e-6 and 1 <= round(value) <= 255:
            return round(value), index
    raise UsageError(f"drive cycle: {cycle_s!r} s is not representable in 0x60C2 (value 1..255 x 10^-3..-6 s)")


def _check_args(
    node_id: int, cycle_s: float, counts_per_unit: float, quick_stop_decel: float, heartbeat_ms: int
) -> None:
    if not (isinstance(node_id, int) and 1 <= node_id <= 127):
        raise UsageError(f"drive node: must be a node id 1..127, got {node_id!r}")
    if not (math.isfinite(cycle_s) and cycle_s > 0):
        raise UsageError(f"drive cycle: must be > 0 s, got {cycle_s!r}")
    if not (math.isfinite(counts_per_unit) and counts_per_unit > 0):
        raise UsageError(f"drive counts_per_unit: must be > 0, got {counts_per_unit!r}")
    if not (math.isfinite(quick_stop_decel) and quick_stop_decel > 0):
        raise UsageError(f"drive quick_stop_decel: must be > 0 units/s^2, got {quick_stop_decel!r}")
    if not (isinstance(heartbeat_ms, int) and 0 <= heartbeat_ms <= 0xFFFF):
        raise UsageError(f"drive heartbeat_ms: must be an integer 0..65535 ms, got {heartbeat_ms!r}")


class SimDrive:
    """One simulated CiA 402 servo axis (CSP) on a canopen ``LocalNode``.

    Parameters
    ----------
    node_id : int
        CANopen node id, 1..127.
    network : canopen.Network
        Network the node is added to (``network.bus`` is used to transmit).
    cycle_s : float
        Default cycle, s: stored as 0x1006 / 0x60C2 (restored on NMT reset).
    counts_per_unit : float
        Encoder counts per m or rad.
    initial_position : float
        Actual position at power-on, m or rad.
    servo : ServoParams
    quick_stop_decel : float
        Quick-stop / fault-reaction deceleration, units/s^2 (stored as 0x6085 in counts/s^2).
    heartbeat_ms : int
        Producer heartbeat time stored as 0x1017 (0: none).
    following_error_window : float or None
        Stored 0x6065 in units; None keeps the EDS default.
    injections : iterable of Injection
        Injections for this node (others are ignored).
    clock : callable
        Monotonic clock in s (injectable for lock-step tests).
    od : canopen.ObjectDictionary, str or None
        Object dictionary or EDS path (default: ``EDS_PATH``).
    sync_timeout_factor : float
        SYNC watchdog limit in units of 0x1006.
    switches : SwitchConfig, optional
        Home and limit switches, index marks and power-on offset (counts; :mod:`woodctl.sim.switches`).

    Attributes
    ----------
    axis : Axis
        The behaviour (state, model, errors, injections).
    store : ObjectStore
        Object-dictionary callbacks and the compiled PDOs.
    tpdo_sent, send_errors : int
        TPDO frames sent; frames (TPDO, EMCY) whose send failed.
    """

    def __init__(
        self,
        node_id: int,
        network: canopen.Network,
        *,
        cycle_s: float,
        counts_per_unit: float,
        initial_position: float = 0.0,
        servo: ServoParams | None = None,
        quick_stop_decel: float = 5.0,
        heartbeat_ms: int = 100,
        following_error_window: float | None = None,
        injections: Iterable[Injection] = (),
        clock: Callable[[], float] = time.monotonic,
        od: Any = None,
        sync_timeout_factor: float = profile.SYNC_TIMEOUT_FACTOR,
        switches: SwitchConfig | None = None,
    ) -> None:
        _check_args(node_id, cycle_s, counts_per_unit, quick_stop_decel, heartbeat_ms)
        self.id = node_id
        self.cpu = float(counts_per_unit)
        self.clock = clock
        self.lock = threading.RLock()
        self.network = network
        od = load_drive_od(od, node_id)
        self.node = canopen.LocalNode(node_id, od)
        self.tpdo_sent = 0
        self._send_errors = 0
        self._hb_cob: int | None = None
        self._rpdo_cobs: list[int] = []
        self._tpdo_msgs: dict[int, can.Message] = {}
        mine = [i for i in injections if i.on_drive and i.node == node_id]
        self.axis = Axis(
            servo or ServoParams(),
            cycle_s,
            initial_position * self.cpu,
            clock=clock,
            injections=mine,
            sync_timeout_factor=sync_timeout_factor,
            on_emcy=self._send_emcy,
            on_heartbeat_lost=self.node.nmt.stop_heartbeat,
            switches=switches,
        )
        interp_value, interp_index = _interp_period(cycle_s)
        stored = {
            (0x1006, 0): profile.cycle_us(cycle_s),
            (0x1017, 0): int(heartbeat_ms),
            (0x60C2, 1): interp_value,
            (0x60C2, 2): interp_index,
            (0x6085, 0): max(1, round(quick_stop_decel * self.cpu)),
        }
        if following_error_window is not None:
            stored[(0x6065, 0)] = max(0, min(0xFFFFFFFE, round(following_error_window * self.cpu)))
        self.store = ObjectStore(od, self.node.data_store, self.axis, stored, float(cycle_s), self)
        network[node_id] = self.node  # associates SDO server + canopen NMT handler
        gate_sdo(self)  # CiA 301: no SDO in NMT STOPPED
        self._send_lock = network.send_lock
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_write)
        network.subscribe(profile.SYNC_COB_ID, self.on_sync)
        network.subscribe(profile.NMT_COB_ID, self.on_nmt)  # after canopen's own NMT handler
        try:
            self.store.restore(comm_only=False)
        except SdoAbortedError as exc:
            self.close()
            raise UsageError(
                f"eds: the PDO defaults of node {node_id}'s object dictionary cannot be simulated ({exc})"
            ) from None

    # ------------------------------------------------------------------ views of the axis

    @property
    def state(self) -> State:
        """CiA 402 state."""
        return self.axis.state

    @property
    def nmt_state(self) -> str:
        """canopen NMT state name."""
        return self.node.nmt.state

    @property
    def model(self):
        """The servo model (counts)."""
        return self.axis.model

    @property
    def position_counts(self) -> int:
        """Position actual value 0x6064 as last reported, counts."""
        return self.axis.position_counts

    @property
    def position(self) -> float:
        """Model position, m or rad."""
        return self.axis.model.position / self.cpu

    @property
    def velocity(self) -> float:
        """Model velocity, m/s or rad/s."""
        return self.axis.model.velocity / self.cpu

    @property
    def target_counts(self) -> int:
        """Target the model follows, counts."""
        return self.axis.target_counts

    @property
    def cycle_s(self) -> float:
        """Cycle the drive runs at (0x60C2, else 0x1006, else the configured one), s."""
        return self.axis.model.dt

    @property
    def statusword(self) -> int:
        """Current statusword 0x6041."""
        return self.axis.statusword()

    @property
    def emcy(self) -> list[EmcyRecord]:
        """EMCY frames sent (including the 0x0000 error reset)."""
        return self.axis.emcy

    @property
    def injected(self) -> list[tuple[float, Injection]]:
        """(drive clock, injection) of every injection that fired."""
        return self.axis.injected

    @property
    def syncs(self) -> int:
        """SYNCs handled since power-on."""
        return self.axis.syncs

    @property
    def oe_since(self) -> float | None:
        """Drive clock when it first entered OPERATION_ENABLED (the injection reference)."""
        return self.axis.oe_since

    @property
    def error_code(self) -> int:
        """0x603F."""
        return self.axis.error_code

    @property
    def send_errors(self) -> int:
        """Frames whose send failed."""
        return self._send_errors + self.axis.send_errors

    def od_read(self, index: int, subindex: int = 0) -> Any:
        """Read an OD entry as the SDO server would answer (live values included)."""
        obj = od_object(self.node.object_dictionary, index, subindex)
        if obj is None:
            raise SdoAbortedError(0x06020000)
        return obj.decode_raw(self.node.get_data(index, subindex))

    def od_write(self, index: int, subindex: int, value: Any) -> None:
        """Write an OD entry as an SDO download would (checks and side effects included).

        Raises ``canopen.sdo.exceptions.SdoAbortedError`` where the drive would abort.
        """
        obj = od_object(self.node.object_dictionary, index, subindex)
        if obj is None:
            raise SdoAbortedError(0x06020000)
        self.node.set_data(index, subindex, obj.encode_raw(value), check_writable=True)

    def snapshot(self) -> dict[str, Any]:
        """A plain-dict copy of the drive's state (for tests and reports)."""
        with self.lock:
            a = self.axis
            return {
                "node": self.id,
                "state": a.state.name,
                "nmt": self.nmt_state,
                "statusword": a.statusword(),
                "position_counts": a.position_counts,
                "position": self.position,
                "velocity": self.velocity,
                "target_counts": a.target_counts,
                "error_code": a.error_code,
                "error_register": a.error_register,
                "emcy": [tuple(e) for e in a.emcy],
                "tpdo_sent": self.tpdo_sent,
                "syncs": a.syncs,
                "fault_clock_s": a.fault_clock_s,
                "injected": [(t, i.spec()) for t, i in a.injected],
                "brake_engaged": a.brake_engaged,
                "drops": list(a.drops),
            }

    # ------------------------------------------------------------------ store hooks

    def heartbeat_consumer_changed(self, node: int | None) -> None:
        """Subscribe the heartbeat COB-ID of the node 0x1016:1 watches."""
        cob = profile.heartbeat_cob_id(node) if node is not None else None
        if cob != self._hb_cob:
            if self._hb_cob is not None:
                self.network.unsubscribe(self._hb_cob, self.on_heartbeat)
            if cob is not None:
                self.network.subscribe(cob, self.on_heartbeat)
            self._hb_cob = cob

    def heartbeat_producer_written(self) -> None:
        """0x1017 written: canopen restarted the producer; a heartbeat-loss injection keeps it off."""
        if self.axis.hb_lost:
            self.node.nmt.stop_heartbeat()

    def pdos_changed(self) -> None:
        """Subscribe the valid RPDOs' COB-IDs; prebuild a frame per valid TPDO."""
        for cob in self._rpdo_cobs:
            self.network.unsubscribe(cob, self.on_rpdo)
        self._rpdo_cobs = sorted(self.store.rpdos)
        for cob in self._rpdo_cobs:
            self.network.subscribe(cob, self.on_rpdo)
        self._tpdo_msgs = {
            p.cob_id: can.Message(arbitration_id=p.cob_id, data=bytearray(p.codec.size), is_extended_id=False)
            for p in self.store.tpdos
        }

    def _on_read(self, index: int, subindex: int, od: Any) -> Any:
        with self.lock:
            return self.store.on_read(index, subindex, od)

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        with self.lock:
            self.store.on_write(index, subindex, od, data)

    # ------------------------------------------------------------------ boot / NMT

    def boot(self) -> None:
        """Power-on / end of an NMT reset: boot-up frame, PRE-OPERATIONAL, heartbeat on, 402 transition 1."""
        nmt = self.node.nmt
        nmt.stop_heartbeat()
        with self.lock:
            self.axis.boot()
        nmt.send_command(0x81)  # state INITIALISING: sends the boot-up frame 0x700+n [0x00]
        nmt.send_command(0x80)  # INITIALISING -> PRE-OPERATIONAL: starts the heartbeat from 0x1017
        if self.axis.hb_lost:
            nmt.stop_heartbeat()

    def on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """NMT command hook (runs after canopen's): finish the resets canopen leaves half done."""
        if len(data) < 2:
            return
        cmd, target = data[0], data[1]
        if target not in (0, self.id) or cmd not in (0x81, 0x82):
            return
        with self.lock:
            if cmd == 0x81:  # reset node: application + communication
                self.store.restore(comm_only=False)
                self.axis.reset_application()
            else:  # reset communication
                self.store.restore(comm_only=True)
        self.boot()

    # ------------------------------------------------------------------ cyclic path

    def on_rpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """An RPDO frame: kept for the next SYNC (synchronous types) or acted on at once (NMT OPERATIONAL only)."""
        if nmt_state_code(self.node.nmt) != profile.NMT_OPERATIONAL:
            return
        with self.lock:
            pdo = self.store.rpdos.get(can_id)
            if pdo is None or len(data) < pdo.codec.size:
                return
            values = pdo.codec.unpack_from(data)
            cw = None if pdo.cw_at is None else values[pdo.cw_at]
            target = None if pdo.target_at is None else values[pdo.target_at]
            if pdo.synchronous:
                self.axis.rpdo(cw, target)
            else:
                self.axis.apply_rpdo(cw, target)

    def on_sync(self, can_id: int = profile.SYNC_COB_ID, data: bytearray | None = None, timestamp: float = 0.0) -> None:
        """SYNC: step the axis, apply the RPDO kept since the last SYNC, send the TPDOs due."""
        now = self.clock()
        with self.lock:
            if not self.axis.sync(now) or nmt_state_code(self.node.nmt) != profile.NMT_OPERATIONAL:
                return
            due = [p for p in self.store.tpdos if p.due()]
            if not due or not self.axis.take_tpdo():
                return
            msgs = []
            for p in due:
                msg = self._tpdo_msgs[p.cob_id]
                p.codec.pack_into(msg.data, 0, *[g() for g in p.getters])
                msgs.append(msg)
        bus = self.network.bus
        for msg in msgs:
            try:
                with self._send_lock:
                    bus.send(msg)  # type: ignore[union-attr]
                self.tpdo_sent += 1
            except (can.CanError, OSError):
                self._send_errors += 1

    def _send_emcy(self, code: int, register: int) -> bool:
        try:
            self.node.emcy.send(code, register)
            return True
        except (can.CanError, OSError, RuntimeError):
            return False

    # ------------------------------------------------------------------ watchdogs

    def on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """Heartbeat of the node watched through 0x1016: (re)arm the consumer."""
        with self.lock:
            self.axis.heartbeat(self.clock())

    def poll(self, now: float | None = None) -> None:
        """Check the time-based watchdogs and advance a running ramp (call every few ms)."""
        with self.lock:
            self.axis.poll(self.clock() if now is None else now)

    def inject(self, injection: Injection) -> None:
        """Inject now (ignoring ``injection.at``)."""
        with self.lock:
            self.axis.inject(injection)

    def close(self) -> None:
        """Stop the heartbeat and detach from the network."""
        self.node.nmt.stop_heartbeat()
        net = self.network
        subs = [
            (profile.SYNC_COB_ID, self.on_sync),
            (profile.NMT_COB_ID, self.on_nmt),
            (self._hb_cob, self.on_heartbeat),
        ]
        subs += [(cob, self.on_rpdo) for cob in self._rpdo_cobs]
        for cob, cb in subs:
            if cob is not None and cb in net.subscribers.get(cob, ()):
                net.unsubscribe(cob, cb)
        if self.id in net.nodes:
            del net[self.id]
