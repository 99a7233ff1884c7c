"""Who is at the other end, and the handshake that hands it to the bridge.

* :meth:`Autopilot.wait_heartbeat`: the vehicle's first HEARTBEAT (timeout: a clear
  :class:`HandshakeError`); its system/component ids become the setpoints' target.
* :meth:`Autopilot.identify`: PX4 or ArduPilot from the HEARTBEAT's autopilot id, and
  the bundled vehicle from AUTOPILOT_VERSION (requested with REQUEST_MESSAGE) vendor
  0x5543 / product 0x4653.
* :meth:`Autopilot.set_message_interval`, :meth:`Autopilot.read_params`: streams at
  the control rate, parameters over the PARAM protocol (REAL32; PX4's byte-wise
  integer encoding and ArduPilot's cast encoding decoded).
* :meth:`Autopilot.request`: COMMAND_LONG as a :class:`CommandRequest`, a state machine with
  every COMMAND_ACK checked: resent (confirmation + 1) when no ACK arrives, retried after
  TEMPORARILY_REJECTED, both within limits; DENIED / FAILED / UNSUPPORTED end in
  :class:`HandshakeError` quoting the vehicle's last STATUSTEXT. The request never receives
  and never calls back: whoever owns the receive loop hands each batch to
  :meth:`Autopilot.handle` (:meth:`Autopilot.pump`) and then calls
  :meth:`CommandRequest.poll`, so the bridge keeps streaming setpoints from its one loop
  while a command is under way (PX4 needs the stream before and during the OFFBOARD
  request; the lockstep vehicle needs it to advance time). :meth:`Autopilot.command` and
  :meth:`Autopilot.complete` wait for a request where no loop runs (the set-up before the
  bridge).
* Mode requests: PX4 OFFBOARD (DO_SET_MODE main 6), ArduPilot GUIDED (4) or
  GUIDED_NOGPS (20), arm / disarm (400), land (21), and the HEARTBEAT that confirms the
  armed state (:class:`HeartbeatRequest`).

Progress, resends and the vehicle's STATUSTEXTs go to this module's logger (``logging``).
"""

from __future__ import annotations

import enum
import logging
import math
import struct
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ucfas_mav.core.errors import UcfasError
from ucfas_mav.mavlink.codec import Message
from ucfas_mav.mavlink.heartbeat_gate import HeartbeatGate, HeartbeatReport
from ucfas_mav.mavlink.link import MavLink, mavlink
from ucfas_mav.mavlink.modes import ARDUCOPTER_MODES, PX4_AUTO_SUB_MODES, PX4_MAIN_MODES

_LOG = logging.getLogger(__name__)

BUNDLED_VENDOR_ID = 0x5543
BUNDLED_PRODUCT_ID = 0x4653

PX4_OFFBOARD_MAIN = 6
ARDUPILOT_GUIDED = 4
ARDUPILOT_GUIDED_NOGPS = 20
#: PARAM_ID of ArduPilot's guided-mode options; bit 3: SET_ATTITUDE_TARGET thrust is thrust.
GUID_OPTIONS_THRUST_BIT = 1 << 3
_RESULT_NAMES = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
}
_NON_VEHICLE_TYPES = {mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER}


class HandshakeError(UcfasError, RuntimeError):
    """The vehicle did not answer, or refused a step of the handshake (message says which)."""


class Flavor(str, enum.Enum):
    """Which MAVLink dialect of modes and parameters the vehicle speaks."""

    PX4 = "px4"
    ARDUPILOT = "ardupilot"


@dataclass(frozen=True, slots=True)
class VehicleIdentity:
    """What the vehicle said about itself.

    Attributes:
        system_id, component_id: its MAVLink ids (targets of setpoints and commands).
        flavor: PX4 or ArduPilot mode/parameter conventions (HEARTBEAT autopilot id).
        bundled: True for the bundled ``sim_vehicle`` (AUTOPILOT_VERSION vendor/product).
        heartbeat_autopilot, heartbeat_type: MAV_AUTOPILOT and MAV_TYPE from HEARTBEAT.
        vendor_id, product_id, flight_sw_version, capabilities: from AUTOPILOT_VERSION
            (None when the vehicle did not send one).
    """

    system_id: int
    component_id: int
    flavor: Flavor
    bundled: bool
    heartbeat_autopilot: int
    heartbeat_type: int
    vendor_id: int | None = None
    product_id: int | None = None
    flight_sw_version: int | None = None
    capabilities: int | None = None

    @property
    def name(self) -> str:
        """``bundled``, ``px4`` or ``ardupilot``."""
        return "bundled" if self.bundled else self.flavor.value


@dataclass(slots=True)
class VehicleStatus:
    """Live status from the vehicle's HEARTBEATs: the first (the one that chose the vehicle),
    then only those :class:`~ucfas_mav.mavlink.heartbeat_gate.HeartbeatGate` believes
    (updated by :meth:`Autopilot.handle`; a spoofed heartbeat with the vehicle's ids changes
    nothing here).

    Attributes:
        armed: MAV_MODE_FLAG_SAFETY_ARMED set.
        custom_mode, base_mode, system_status: the HEARTBEAT fields.
        heartbeat_mono: host monotonic time the last believed heartbeat was taken in [s]
            (0: none yet).
        heartbeats: number believed.
    """

    armed: bool = False
    custom_mode: int = 0
    base_mode: int = 0
    system_status: int = 0
    heartbeat_mono: float = 0.0
    heartbeats: int = 0


@dataclass(frozen=True, slots=True)
class CommandResult:
    """The final COMMAND_ACK of a command: result code and attempts used."""

    command: int
    result: int
    attempts: int

    @property
    def accepted(self) -> bool:
        return self.result == mavlink.MAV_RESULT_ACCEPTED


def result_name(result: int) -> str:
    """MAV_RESULT code to its name."""
    return _RESULT_NAMES.get(result, str(result))


def px4_mode_name(custom_mode: int) -> str:
    """PX4 custom_mode (main << 16 | sub << 24) to e.g. ``OFFBOARD`` or ``AUTO.LOITER``."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    name = PX4_MAIN_MODES.get(main, f"MODE{main}")
    if main == 4:
        name += "." + PX4_AUTO_SUB_MODES.get(sub, str(sub))
    return name


def float32_param(value: float) -> float:
    """A REAL32 parameter as the number a user wrote (shortest decimal that round-trips).

    0.0019005 travels as float32 0.00190050003...; this returns 0.0019005 exactly, so a
    vehicle parameter read over MAVLink equals the one in its configuration file.
    """
    f = np.float32(value)
    if not np.isfinite(f):
        return float(f)
    return float(np.format_float_positional(f, unique=True, trim="-")) if f != 0 else 0.0


def _is_signed_frame(msg: Message) -> bool:
    """The received message came in a signed MAVLink 2 frame (incompat flag 0x01)."""
    buf = msg.raw
    return len(buf) > 2 and buf[0] == 0xFD and bool(buf[2] & mavlink.MAVLINK_IFLAG_SIGNED)


class CommandRequest:
    """One COMMAND_LONG under way, advanced by :meth:`poll` after each received batch.

    Made (and sent at once) by :meth:`Autopilot.request`. Waits for the command's final
    COMMAND_ACK (IN_PROGRESS extends the wait), resends with confirmation + 1 after
    ``ack_timeout_s`` up to ``max_attempts`` sends, and after TEMPORARILY_REJECTED resends
    ``temp_retry_s`` later (at most ``max_temp_rejections`` times, the attempts counted
    afresh). It reads only the ACKs :meth:`Autopilot.handle` stored; it never receives.
    """

    def __init__(self, ap: Autopilot, command: int, params: Sequence[float], what: str,
                 require_accepted: bool, temp_retry_s: float) -> None:
        self._ap = ap
        self.command = command
        self.params = tuple(params)
        self.what = what or f"command {command}"
        self.require_accepted = require_accepted
        self.temp_retry_s = temp_retry_s
        self.started_mono = time.monotonic()
        self.attempts = 0
        self.temp_rejections = 0
        self._confirmation = 0
        self._deadline = 0.0
        self._retry_at: float | None = None
        self._result: CommandResult | None = None
        self._error: HandshakeError | None = None
        self._send()

    def _send(self) -> None:
        self._ap._acks.pop(self.command, None)
        self._ap._send_command(self.command, self.params, self._confirmation)
        self.attempts += 1
        self._deadline = time.monotonic() + self._ap.ack_timeout_s

    def arrived(self) -> bool:
        """A COMMAND_ACK of the command is waiting for :meth:`poll` (no side effects): the
        receive loop stops handling there (:meth:`Autopilot.pump` ``until``), so what follows
        the ACK is handled after it whatever datagram it came in."""
        return self.command in self._ap._acks

    @property
    def done(self) -> bool:
        """The request has its outcome (a result or an error)."""
        return self._result is not None or self._error is not None

    def wait_s(self, cap_s: float = 0.05) -> float:
        """How long the receive loop may block before this request needs :meth:`poll` [s]."""
        if self.done:
            return 0.0
        due = self._retry_at if self._retry_at is not None else self._deadline
        return max(0.0, min(cap_s, due - time.monotonic()))

    def poll(self) -> bool:
        """Advance on the ACKs received so far and the clock; True once done."""
        if self.done:
            return True
        ap = self._ap
        now = time.monotonic()
        if self._retry_at is not None:
            if now < self._retry_at:
                return False
            self._retry_at = None
            self._send()
            return False
        ack = ap._acks.pop(self.command, None)
        if ack is not None and ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
            self._deadline = now + ap.ack_timeout_s  # wait on for the final ACK
            return False
        if ack is None:
            if now < self._deadline:
                return False
            if self.attempts >= ap.max_attempts:
                self._error = HandshakeError(
                    f"vehicle did not acknowledge '{self.what}' after {self.attempts} attempts"
                )
                return True
            self._confirmation = min(self._confirmation + 1, 255)
            _LOG.warning("no COMMAND_ACK for '%s', resending (%s/%s)", self.what, self.attempts,
                         ap.max_attempts)
            self._send()
            return False
        temporary = ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        if temporary and self.temp_rejections < ap.max_temp_rejections:
            self.temp_rejections += 1
            _LOG.info("'%s' temporarily rejected, retrying in %g s", self.what, self.temp_retry_s)
            self.attempts = 0
            self._retry_at = now + self.temp_retry_s
            return False
        result = CommandResult(self.command, ack.result, self.attempts)
        if self.require_accepted and not result.accepted:
            why = ap.recent_statustext(self.started_mono)
            self._error = HandshakeError(
                f"vehicle refused to {self.what}: {result_name(ack.result)}" + (f" ({why})" if why else "")
            )
        else:
            self._result = result
        return True

    def result(self) -> CommandResult:
        """The final COMMAND_ACK's result (call once :attr:`done`).

        Raises:
            HandshakeError: no ACK within the limits, or a refusal with ``require_accepted``.
        """
        if self._error is not None:
            raise self._error
        if self._result is None:
            raise HandshakeError(f"'{self.what}' is still waiting for its COMMAND_ACK")
        return self._result


class HeartbeatRequest:
    """Waits for a HEARTBEAT, received after it was made, showing ``armed`` (REQUEST_MESSAGE 0
    sent at once); advanced by :meth:`poll` like :class:`CommandRequest`. Its result is True
    when seen, False after ``timeout_s``."""

    def __init__(self, ap: Autopilot, armed: bool, timeout_s: float) -> None:
        self._ap = ap
        self.armed = armed
        self._seen = ap.status.heartbeats
        self._deadline = time.monotonic() + timeout_s
        self._outcome: bool | None = None
        ap._send_command(mavlink.MAV_CMD_REQUEST_MESSAGE, (mavlink.MAVLINK_MSG_ID_HEARTBEAT,), 0)

    def arrived(self) -> bool:
        """The heartbeat waited for was handled (no side effects; see :meth:`CommandRequest.arrived`)."""
        st = self._ap.status
        return st.heartbeats > self._seen and st.armed == self.armed

    @property
    def done(self) -> bool:
        return self._outcome is not None

    def wait_s(self, cap_s: float = 0.05) -> float:
        return 0.0 if self.done else max(0.0, min(cap_s, self._deadline - time.monotonic()))

    def poll(self) -> bool:
        if self._outcome is None:
            if self.arrived():
                self._outcome = True
            elif time.monotonic() >= self._deadline:
                self._outcome = False
        return self._outcome is not None

    def result(self) -> bool:
        return bool(self._outcome)


class Autopilot:
    """The vehicle side of the link: identity, status, commands, parameters.

    Args:
        link: an open :class:`~ucfas_mav.mavlink.link.MavLink`.
        ack_timeout_s: wait for a COMMAND_ACK before resending [s].
        max_attempts: sends of one command without an ACK before giving up.
        max_temp_rejections: TEMPORARILY_REJECTED answers tolerated (0.5 s apart).
    """

    def __init__(
        self,
        link: MavLink,
        *,
        ack_timeout_s: float = 1.0,
        max_attempts: int = 3,
        max_temp_rejections: int = 6,
    ) -> None:
        self.link = link
        self.ack_timeout_s = ack_timeout_s
        self.max_attempts = max_attempts
        self.max_temp_rejections = max_temp_rejections
        self.identity: VehicleIdentity | None = None
        self.status = VehicleStatus()
        self.target_system = 0
        self.target_component = 0
        self._acks: dict[int, Any] = {}
        self._params: dict[str, tuple[float, int]] = {}
        self._autopilot_version: Any | None = None
        self.statustexts: deque[tuple[float, int, str]] = deque(maxlen=20)
        #: the one judge of which heartbeats with the vehicle's ids are the vehicle's
        self.heartbeat_gate = HeartbeatGate()
        #: called with :attr:`status` after each heartbeat the gate believes
        self.on_heartbeat: Callable[[VehicleStatus], None] | None = None
        #: called with each heartbeat the status takes (the first, then those the gate
        #: believes), before :attr:`on_heartbeat`: what a log records of the gate's verdicts
        self.on_believed: Callable[[HeartbeatReport], None] | None = None
        #: > 0 while a blocking wait of this autopilot receives (:meth:`complete`, the set-up's
        #: waits): no control loop may run then (the bridge checks it).
        self.waiting = 0
        self._deferred: list[Any] = []

    # -- receiving ------------------------------------------------------------------

    def handle(self, msg: Any) -> None:
        """Update status/ACKs/params from one received message (a codec record) of the target
        system. A HEARTBEAT of the vehicle's ids goes to :attr:`heartbeat_gate`, and the status
        follows the heartbeats it believes; every other frame of those ids is the vehicle's
        sequence stream the gate checks them against."""
        mtype = msg.msgname
        ts = self.target_system
        ours = ts != 0 and msg.sysid == ts and msg.compid == self.target_component
        if mtype == "HEARTBEAT":
            if not ours:
                return
            base = msg.base_mode
            hb = self.heartbeat_gate.heartbeat(
                msg.frame_seq, bool(base & mavlink.MAV_MODE_FLAG_SAFETY_ARMED), msg.custom_mode,
                msg.rx_ns * 1e-9, base_mode=base, system_status=msg.system_status, rx_ns=msg.rx_ns,
            )
            if hb is not None:
                self._believe(hb)
            return
        if ts and msg.sysid != ts:
            return
        if ours:
            for hb in self.heartbeat_gate.frame(msg.frame_seq):
                self._believe(hb)
        if mtype == "COMMAND_ACK":
            self._acks[msg.command] = msg
        elif mtype == "PARAM_VALUE":
            self._params[msg.param_id] = (msg.param_value, msg.param_type)
        elif mtype == "AUTOPILOT_VERSION":
            self._autopilot_version = msg
        elif mtype == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("utf-8", "replace")
            text = text.rstrip("\x00")
            self.statustexts.append((time.monotonic(), msg.severity, text))
            _LOG.log(logging.WARNING if msg.severity <= mavlink.MAV_SEVERITY_WARNING else logging.INFO,
                     "vehicle: %s", text)

    def _believe(self, hb: HeartbeatReport) -> None:
        """A heartbeat of the vehicle (the first, or one the gate believes): the status."""
        st = self.status
        st.armed = hb.armed
        st.custom_mode = hb.custom_mode
        st.base_mode = hb.base_mode
        st.system_status = hb.system_status
        st.heartbeat_mono = time.monotonic()
        st.heartbeats += 1
        if self.on_believed is not None:
            self.on_believed(hb)
        if self.on_heartbeat is not None:
            self.on_heartbeat(st)

    def pump(self, timeout_s: float, until: Callable[[], bool] | None = None) -> list[Any]:
        """Receive for up to ``timeout_s`` and handle the messages in arrival order; return
        those handled.

        With ``until``, handling stops at the first message after which ``until()`` holds;
        the rest wait, unhandled, for the next call (which returns them at once). A wait
        thus ends at a point of the message stream, not of the datagram or read batch it
        came in: whether an ACK and the next state share one datagram, or one read, then
        changes nothing the caller does (in lockstep that decides the step at which a flight
        starts)."""
        if self._deferred:
            msgs, self._deferred = self._deferred, []
        else:
            msgs = self.link.recv(timeout_s)
        for i, m in enumerate(msgs):
            self.handle(m)
            if until is not None and until():
                if i + 1 < len(msgs):
                    self._deferred = msgs[i + 1 :]
                    return msgs[: i + 1]
                break
        return msgs

    def _wait(self, done: Callable[[], bool], timeout_s: float, slice_s: float = 0.05) -> bool:
        """Receive and handle until ``done()`` or ``timeout_s`` (only where no loop runs: the set-up)."""
        deadline = time.monotonic() + timeout_s
        self.waiting += 1
        try:
            while True:
                if done():
                    return True
                left = deadline - time.monotonic()
                if left <= 0:
                    return done()
                self.pump(min(slice_s, left), done)
        finally:
            self.waiting -= 1

    def recent_statustext(self, since_mono: float) -> str:
        """The vehicle's STATUSTEXTs since ``since_mono``, joined (for error messages)."""
        texts = [t for (ts, _sev, t) in self.statustexts if ts >= since_mono - 0.2]
        return "; ".join(texts[-3:])

    # -- identification ---------------------------------------------------------------

    def wait_heartbeat(
        self, timeout_s: float = 10.0, *, abort: Callable[[], str | None] | None = None
    ) -> tuple[int, int, Any]:
        """Wait for the first HEARTBEAT of an autopilot; set the targets from it.

        Args:
            timeout_s: how long to wait [s].
            abort: polled while waiting; a returned message ends the wait at once (e.g. the
                vehicle process exited).

        Raises:
            HandshakeError: none within ``timeout_s``, or ``abort`` said why.
        """
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if abort is not None and (why := abort()):
                raise HandshakeError(why)
            for m in self.link.recv(min(0.1, max(deadline - time.monotonic(), 0.0))):
                if (
                    m.msgname == "HEARTBEAT"
                    and m.autopilot != mavlink.MAV_AUTOPILOT_INVALID
                    and m.type not in _NON_VEHICLE_TYPES
                ):
                    self.target_system = m.sysid
                    self.target_component = m.compid
                    # udpin: from here on only the vehicle's address is heard and answered.
                    self.link.lock_peer(m.src_addr)
                    # The heartbeat that chose the vehicle is its status and the start of
                    # its sequence stream; later ones pass the gate.
                    self.heartbeat_gate.frame(m.frame_seq)
                    self._believe(HeartbeatReport(
                        bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED), m.custom_mode, "first",
                        m.base_mode, m.system_status, m.frame_seq, m.rx_ns,
                    ))
                    return self.target_system, self.target_component, m
        extra = ""
        c = self.link.counters
        if c.rx_bad_signature:
            extra = f" ({c.rx_bad_signature} frames failed the signature check: same key on both sides?)"
        elif c.rx_frames:
            extra = f" ({c.rx_frames} frames received, none a vehicle heartbeat)"
        raise HandshakeError(f"no heartbeat from a vehicle on {self.link.url} within {timeout_s:g} s{extra}")

    def identify(self, heartbeat: Any, *, timeout_s: float = 1.5) -> VehicleIdentity:
        """PX4 / ArduPilot from the heartbeat; bundled vehicle from AUTOPILOT_VERSION."""
        if heartbeat.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            flavor = Flavor.ARDUPILOT
        elif heartbeat.autopilot == mavlink.MAV_AUTOPILOT_PX4:
            flavor = Flavor.PX4
        else:
            raise HandshakeError(
                f"unsupported autopilot (HEARTBEAT autopilot id {heartbeat.autopilot}); "
                "the bridge speaks to PX4, ArduPilot and the bundled vehicle"
            )
        self._autopilot_version = None
        for _ in range(2):
            self._send_command(
                mavlink.MAV_CMD_REQUEST_MESSAGE, (mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,), 0
            )
            if self._wait(lambda: self._autopilot_version is not None, timeout_s / 2):
                break
        if self._autopilot_version is None:  # older firmware: the legacy request
            self._send_command(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,), 0)
            self._wait(lambda: self._autopilot_version is not None, timeout_s / 2)
        av = self._autopilot_version
        if av is None and not self.link.signing and _is_signed_frame(heartbeat):
            raise HandshakeError(
                "the vehicle signs its MAVLink 2 messages and does not answer unsigned requests: "
                "pass --signing-key FILE with the vehicle's key"
            )
        bundled = bool(
            av is not None and av.vendor_id == BUNDLED_VENDOR_ID and av.product_id == BUNDLED_PRODUCT_ID
        )
        self.identity = VehicleIdentity(
            system_id=self.target_system,
            component_id=self.target_component,
            flavor=flavor,
            bundled=bundled,
            heartbeat_autopilot=heartbeat.autopilot,
            heartbeat_type=heartbeat.type,
            vendor_id=None if av is None else av.vendor_id,
            product_id=None if av is None else av.product_id,
            flight_sw_version=None if av is None else av.flight_sw_version,
            capabilities=None if av is None else av.capabilities,
        )
        return self.identity

    # -- commands -------------------------------------------------------------------

    def _send_command(self, command: int, params: Sequence[float], confirmation: int) -> None:
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.link.send(
            self.link.mav.command_long_encode(
                self.target_system, self.target_component, command, confirmation, *p
            )
        )

    def request(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        what: str = "",
        require_accepted: bool = True,
        temp_retry_s: float = 0.5,
    ) -> CommandRequest:
        """Send COMMAND_LONG now; the returned request waits for its final COMMAND_ACK as the
        caller's receive loop advances it (:meth:`CommandRequest.poll`).

        Args:
            command: MAV_CMD id; params: up to 7 parameters.
            what: a human name for error messages (e.g. ``"switch to OFFBOARD"``).
            require_accepted: the result raises :class:`HandshakeError` unless ACCEPTED.
            temp_retry_s: wait before retrying after TEMPORARILY_REJECTED [s].
        """
        return CommandRequest(self, command, params, what, require_accepted, temp_retry_s)

    def complete(self, req: CommandRequest | HeartbeatRequest) -> Any:
        """Receive and handle until ``req`` is done; its result (where no other loop runs).

        Raises:
            HandshakeError: as the request's result does.
        """
        self.waiting += 1
        try:
            while not req.poll():
                self.pump(req.wait_s(), req.arrived)
        finally:
            self.waiting -= 1
        return req.result()

    def command(self, command: int, params: Sequence[float] = (), *, what: str = "") -> CommandResult:
        """:meth:`request` (ACCEPTED required) and wait for it (:meth:`complete`): the final
        COMMAND_ACK's result. Other options: ``complete(request(...))``.

        Raises:
            HandshakeError: no ACK after ``max_attempts`` sends, or a refusal.
        """
        return self.complete(self.request(command, params, what=what))

    def set_message_interval(self, msg_id: int, interval_us: int, *, name: str = "") -> None:
        """SET_MESSAGE_INTERVAL for one stream; must be ACCEPTED."""
        self.command(
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
            (msg_id, interval_us),
            what=f"stream {name or msg_id} every {interval_us} us",
        )

    def request_message(self, msg_id: int) -> None:
        """REQUEST_MESSAGE without waiting for its ACK (used to re-poll the state)."""
        self._send_command(mavlink.MAV_CMD_REQUEST_MESSAGE, (msg_id,), 0)

    # -- parameters -----------------------------------------------------------------

    def _decode_param(self, value: float, ptype: int) -> float:
        if ptype in (mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_REAL64):
            return float32_param(value)
        ident = self.identity
        bytewise = ident is not None and ident.flavor is Flavor.PX4  # the bundled vehicle too
        if bytewise:  # PX4 sends integer params as their bytes reinterpreted as float
            raw = struct.pack("<f", value)
            fmt = {
                mavlink.MAV_PARAM_TYPE_UINT8: "<B3x",
                mavlink.MAV_PARAM_TYPE_INT8: "<b3x",
                mavlink.MAV_PARAM_TYPE_UINT16: "<H2x",
                mavlink.MAV_PARAM_TYPE_INT16: "<h2x",
                mavlink.MAV_PARAM_TYPE_UINT32: "<I",
                mavlink.MAV_PARAM_TYPE_INT32: "<i",
            }.get(ptype, "<i")
            return float(struct.unpack(fmt, raw)[0])
        return float(value)  # ArduPilot: the integer cast to float

    def read_params(
        self, names: Iterable[str], *, optional: Iterable[str] = (), timeout_s: float = 0.6, attempts: int = 3
    ) -> dict[str, float]:
        """Read parameters by name (PARAM_REQUEST_READ); ``names`` are required.

        Raises:
            HandshakeError: a required parameter did not arrive after ``attempts`` requests.
        """
        names = list(names)
        optional = list(optional)
        out: dict[str, float] = {}
        for name in names + optional:
            for _ in range(attempts if name in names else 1):
                self._params.pop(name, None)
                self.link.send(
                    self.link.mav.param_request_read_encode(
                        self.target_system, self.target_component, name.encode("ascii"), -1
                    )
                )
                if self._wait(lambda n=name: n in self._params, timeout_s):
                    value, ptype = self._params[name]
                    decoded = self._decode_param(value, ptype)
                    if not math.isfinite(decoded):
                        raise HandshakeError(f"parameter {name} is not a finite number ({decoded})")
                    out[name] = decoded
                    break
            else:
                if name in names:
                    raise HandshakeError(f"vehicle did not send parameter {name} (PARAM_REQUEST_READ)")
        return out

    # -- modes ------------------------------------------------------------------------

    def in_control_mode(self, custom_mode: int | None = None) -> bool:
        """True when the heartbeat (or the given ``custom_mode``) shows the mode the bridge
        flies in (OFFBOARD / GUIDED)."""
        if self.identity is None:
            return False
        mode = self.status.custom_mode if custom_mode is None else custom_mode
        if self.identity.flavor is Flavor.PX4:
            return (mode >> 16) & 0xFF == PX4_OFFBOARD_MAIN
        return mode in (ARDUPILOT_GUIDED, ARDUPILOT_GUIDED_NOGPS)

    def mode_name(self, custom_mode: int | None = None) -> str:
        """The vehicle's current mode (or the given ``custom_mode``) as text."""
        mode = self.status.custom_mode if custom_mode is None else custom_mode
        if self.identity is not None and self.identity.flavor is Flavor.ARDUPILOT:
            return ARDUCOPTER_MODES.get(mode, f"MODE{mode}")
        return px4_mode_name(mode)

    def control_mode_name(self, *, guided_nogps: bool = False) -> str:
        """The mode the bridge flies in: OFFBOARD (PX4), GUIDED or GUIDED_NOGPS (ArduPilot)."""
        if self.identity is not None and self.identity.flavor is Flavor.ARDUPILOT:
            return "GUIDED_NOGPS" if guided_nogps else "GUIDED"
        return "OFFBOARD"

    def request_control_mode(self, *, guided_nogps: bool = False) -> CommandRequest:
        """PX4: OFFBOARD (stream first!); ArduPilot: GUIDED or GUIDED_NOGPS."""
        assert self.identity is not None
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.identity.flavor is Flavor.PX4:
            return self.request(mavlink.MAV_CMD_DO_SET_MODE, (base, PX4_OFFBOARD_MAIN, 0),
                                what="switch to OFFBOARD")
        mode = ARDUPILOT_GUIDED_NOGPS if guided_nogps else ARDUPILOT_GUIDED
        return self.request(mavlink.MAV_CMD_DO_SET_MODE, (base, mode),
                            what=f"switch to {ARDUCOPTER_MODES[mode]}")

    def request_arm(self) -> CommandRequest:
        """COMPONENT_ARM_DISARM(1), never forced."""
        return self.request(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1, 0), what="arm")

    def request_disarm(self, *, force: bool = False, require_accepted: bool = True) -> CommandRequest:
        """COMPONENT_ARM_DISARM(0); ``force`` adds the 21196 magic (only on the ground)."""
        return self.request(
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
            (0, 21196 if force else 0),
            what="disarm",
            require_accepted=require_accepted,
        )

    def request_armed_state(self, armed: bool, *, timeout_s: float = 1.5) -> HeartbeatRequest:
        """Wait for a HEARTBEAT showing ``armed`` (asked for at once with REQUEST_MESSAGE 0).

        A COMMAND_ACK says the vehicle took the command; the HEARTBEAT is the state it is in
        (and what a log's mode timeline is built from). Vehicles that do not answer the
        request still send their 1 Hz heartbeat, hence the default timeout. The result is
        True when a heartbeat received after the call shows the wanted state.
        """
        return HeartbeatRequest(self, armed, timeout_s)

    def request_land(self) -> CommandRequest:
        """NAV_LAND (21) at the current position; the result is returned, not raised."""
        return self.request(
            mavlink.MAV_CMD_NAV_LAND,
            (0, 0, 0, float("nan"), float("nan"), float("nan"), float("nan")),
            what="land",
            require_accepted=False,
        )


@dataclass(frozen=True, slots=True)
class VehicleSetup:
    """Everything the bridge learnt in the handshake before streaming.

    Attributes:
        identity: who the vehicle is.
        params: the parameters read (name -> value, REAL32 shown as written).
        lockstep: the vehicle runs in lockstep (bundled ``SIM_LOCKSTEP`` = 1).
        period_us: the control period requested for ATTITUDE/LOCAL_POSITION_NED [us].
    """

    identity: VehicleIdentity
    params: dict[str, float] = field(default_factory=dict)
    lockstep: bool = False
    period_us: int = 4000
