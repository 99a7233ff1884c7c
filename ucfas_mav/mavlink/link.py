"""A MAVLink 2 link over any pymavlink connection string, with every frame tapped.

:class:`MavLink` wraps :func:`pymavlink.mavutil.mavlink_connection` (``udpin:``,
``udpout:``, ``udp:``, ``tcp:``, ``tcpin:``, serial devices) and adds what the bridge
needs on top of it:

* MAVLink 2 framing (``MAVLINK20=1`` is set before mavutil is imported);
* its own HEARTBEAT as ``MAV_TYPE_ONBOARD_CONTROLLER`` at 1 Hz, sent from :meth:`recv`
  and :meth:`send` whenever it is due (no thread);
* received messages as the codec's records (:class:`ucfas_mav.mavlink.codec.Message`),
  each with its host receive time ``rx_ns`` [ns since epoch] and sender;
* a tap called with ``(direction, raw_frame_bytes, host_time_ns, msg)`` for every frame
  sent or received, byte-exact, with the host wall time in ns since the epoch: that is
  what the recorder logs (``msg``: the record received, the pymavlink message sent, or
  pymavlink's ``BAD_DATA`` for rejected bytes);
* blocking reads with a timeout (``select`` on the socket, never a busy loop), draining
  every datagram already queued so the caller always sees the newest telemetry;
* optional MAVLink 2 signing (key files: :func:`ucfas_mav.mavlink.signing.load_signing_key`).
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # must precede the first import of pymavlink.mavutil

import contextlib
import select
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink import mavutil

from ucfas_mav.core import clock
from ucfas_mav.core.errors import UcfasError
from ucfas_mav.core.types import Direction
from ucfas_mav.mavlink import codec
from ucfas_mav.mavlink.codec import Message
from ucfas_mav.mavlink.setpoints import ATTITUDE_IGNORE, ActuatorSetpoint, Setpoint
from ucfas_mav.mavlink.signing import SigningCheckError, install_signature_check

mavlink = mavutil.mavlink

#: MAV_COMP_ID_ONBOARD_COMPUTER: the component id the bridge speaks as.
DEFAULT_COMPONENT = 191
HEARTBEAT_PERIOD_S = 1.0
_READ_CHUNK = 65536
#: One :meth:`MavLink.recv` reads at most this many bytes (a socket buffer's worth,
#: ``net.core.rmem_default``) and stops taking datagrams once it holds this many messages;
#: the rest waits in the kernel's bounded buffer for the next call, which returns at once.
#: Without the bound a flood faster than the parser kept one call reading, and its list of
#: messages growing, for as long as the flood lasted.
RECV_MAX_BYTES = 212_992
RECV_MAX_MESSAGES = 4096
#: udpin before the link locks onto the vehicle: the senders of MAVLink it answers (the
#: most recent ones; a flood from many source ports must not grow the set, nor make every
#: frame the bridge sends go to each of them).
MAX_UDPIN_CLIENTS = 8
_BAD_DATA = mavlink.MAVLINK_MSG_ID_BAD_DATA

TapFn = Callable[[Direction, bytes, int, Any], None]


class LinkError(UcfasError, RuntimeError):
    """The connection could not be opened, or signing cannot be set up."""


@dataclass(slots=True)
class LinkCounters:
    """What the link saw, for the run summary.

    Attributes:
        rx_frames, tx_frames: MAVLink frames received and sent.
        rx_bad: bytes/frames the parser rejected (bad CRC, bad signature, garbage).
        rx_bad_signature: of those, frames refused by signing.
        rx_truncated: datagrams whose last frame was cut short (dropped with the datagram's end).
        rx_foreign: datagrams (udpin, udpout, udp) from another address than the vehicle's,
            once locked.
    """

    rx_frames: int = 0
    tx_frames: int = 0
    rx_bad: int = 0
    rx_bad_signature: int = 0
    rx_truncated: int = 0
    rx_foreign: int = 0


_UNIT_Q = [1.0, 0.0, 0.0, 0.0]


def setpoint_message(sp: Setpoint, target_system: int, target_component: int) -> Any:
    """The MAVLink message of a setpoint record: SET_ACTUATOR_CONTROL_TARGET (group 0) or
    SET_ATTITUDE_TARGET (type_mask ATTITUDE_IGNORE, identity quaternion), addressed to the target."""
    if isinstance(sp, ActuatorSetpoint):
        return mavlink.MAVLink_set_actuator_control_target_message(
            sp.time_us, 0, target_system, target_component, list(sp.controls)
        )
    wx, wy, wz = sp.rates_frd_radps
    return mavlink.MAVLink_set_attitude_target_message(
        sp.time_boot_ms, target_system, target_component, ATTITUDE_IGNORE, _UNIT_Q, wx, wy, wz, sp.thrust
    )


_NETWORK_PREFIXES = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcp:", "tcpin:")


def _check_url(url: str) -> None:
    """A network connection string names a host and a port in 0-65535 (pymavlink raises
    OverflowError or worse otherwise)."""
    if not url.startswith(_NETWORK_PREFIXES):
        return
    rest = url.split(":", 1)[1]
    host, sep, port = rest.rpartition(":")
    if not sep or not host:
        raise LinkError(f"cannot open MAVLink connection {url!r}: expected {url.split(':', 1)[0]}:HOST:PORT")
    if not (port.isdigit() and 0 <= int(port) <= 65535):
        raise LinkError(f"cannot open MAVLink connection {url!r}: port {port!r} is not in 0-65535")


class MavLink:
    """A MAVLink 2 connection whose every frame goes to a tap.

    Args:
        url: pymavlink connection string, e.g. ``udpin:0.0.0.0:14540`` (PX4 SITL),
            ``tcp:127.0.0.1:5760`` or ``udpin:0.0.0.0:14550`` (ArduPilot).
        source_system, source_component: the ids the bridge sends as.
        signing_key: 32-byte MAVLink 2 signing key, or None for no signing. With a key,
            outgoing frames are signed and incoming unsigned or wrongly signed frames
            are dropped (counted in ``counters.rx_bad_signature``).
        tap: called as ``tap(direction, raw, host_time_ns, msg)`` for every frame.
        heartbeat: send our own HEARTBEAT at 1 Hz.

    Raises:
        LinkError: the connection string is malformed or the socket cannot be opened.
    """

    def __init__(
        self,
        url: str,
        *,
        source_system: int = 1,
        source_component: int = DEFAULT_COMPONENT,
        signing_key: bytes | None = None,
        tap: TapFn | None = None,
        heartbeat: bool = True,
    ) -> None:
        self.url = url
        _check_url(url)
        try:
            self._conn = mavutil.mavlink_connection(
                url,
                source_system=source_system,
                source_component=source_component,
                autoreconnect=False,
                robust_parsing=True,
            )
        except ImportError as exc:
            missing = getattr(exc, "name", None) or "a module"
            hint = " (pip install pyserial)" if missing == "serial" else ""
            raise LinkError(
                f"cannot open MAVLink connection {url!r}: it needs the Python package "
                f"'{'pyserial' if missing == 'serial' else missing}', not installed{hint}"
            ) from exc
        except (OSError, ValueError, IndexError, OverflowError) as exc:
            raise LinkError(f"cannot open MAVLink connection {url!r}: {exc}") from exc
        if getattr(self._conn, "port", None) is None and not hasattr(self._conn, "fd"):
            raise LinkError(f"unsupported MAVLink connection {url!r}")
        self.mav = self._conn.mav
        self.mav.robust_parsing = True
        self.tap = tap
        self.counters = LinkCounters()
        self._heartbeat = heartbeat
        self._next_heartbeat = 0.0
        self._closed = False
        if signing_key is not None:
            if len(signing_key) != 32:
                raise LinkError("a MAVLink 2 signing key must be 32 bytes")
            # Only RADIO_STATUS (injected by radios, which cannot sign) passes unsigned.
            self._conn.setup_signing(
                signing_key,
                sign_outgoing=True,
                allow_unsigned_callback=lambda _mav, msgid: msgid == mavlink.MAVLINK_MSG_ID_RADIO_STATUS,
            )
            # pymavlink stores a stream's timestamp before checking the signature: one forged
            # far-future frame would make every genuine one "too old". The shared safe check.
            try:
                install_signature_check(self.mav)
            except SigningCheckError as exc:
                self._conn.close()
                raise LinkError(f"MAVLink signing unavailable with this pymavlink: {exc}") from exc
        self.signing = signing_key is not None
        self._datagram = isinstance(self._conn, mavutil.mavudp)
        self._udpin = self._datagram and bool(getattr(self._conn, "udp_server", False))
        # Datagram links whose sender is visible (not udpbcast, which learns its peer from
        # pymavlink's own recv): each datagram's source address is read and can be locked.
        self._addressed = self._datagram and (self._udpin or not getattr(self._conn, "broadcast", False))
        self._peer: Any = None
        # Datagram transports only (one datagram = whole frames), and never with signing:
        # the codec decodes them; anything else goes through pymavlink's parser.
        self._fast = self._datagram and not self.signing
        self._seq = 0  # unsigned frames are packed here; with signing pymavlink packs and counts

    # -- properties ---------------------------------------------------------------

    @property
    def local_port(self) -> int | None:
        """The local UDP/TCP port (useful with ``udpin:127.0.0.1:0``)."""
        port = getattr(self._conn, "port", None)
        try:
            return int(port.getsockname()[1])  # type: ignore[union-attr]
        except (AttributeError, OSError, TypeError, IndexError):
            return None

    def fileno(self) -> int:
        """The file descriptor select() waits on."""
        port = getattr(self._conn, "port", None)
        if port is not None and hasattr(port, "fileno"):
            return port.fileno()
        return int(self._conn.fd)

    # -- sending ------------------------------------------------------------------

    def send(self, msg: Any) -> int:
        """Encode and send one pymavlink message; tap it; return the host send time [ns since epoch]."""
        t_ns = self._write(msg)
        if self._heartbeat and time.monotonic() >= self._next_heartbeat:
            self._send_heartbeat()
        return t_ns

    def send_setpoint(self, sp: Setpoint, target_system: int, target_component: int) -> int:
        """Pack and send one setpoint record (:func:`setpoint_message`); the host send time [ns]."""
        return self.send(setpoint_message(sp, target_system, target_component))

    def _write(self, msg: Any) -> int:
        if self.signing:
            # pymavlink signs, writes and counts (MAVLink.send); stamped as the call starts
            t_ns = clock.host_time_ns()
            self.mav.send(msg)
            raw = bytes(msg.get_msgbuf())
        else:
            mav = self.mav
            raw = codec.pack(msg, self._seq, mav.srcSystem, mav.srcComponent)
            self._seq = (self._seq + 1) & 0xFF
            # Stamped just before the write: the frame leaves inside the call, and the time
            # spent re-acquiring the GIL after it is not part of the loop's latency.
            t_ns = clock.host_time_ns()
            self._conn.write(raw)
        self.counters.tx_frames += 1
        if self.tap is not None:
            self.tap(Direction.TX, raw, t_ns, msg)
        return t_ns

    def _send_heartbeat(self) -> None:
        if not self.peer_known:
            return  # a udpin link has nobody to send to until the vehicle writes: retry next call
        self._next_heartbeat = time.monotonic() + HEARTBEAT_PERIOD_S
        hb = self.mav.heartbeat_encode(
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
            mavlink.MAV_AUTOPILOT_INVALID,
            0,
            0,
            mavlink.MAV_STATE_ACTIVE,
        )
        self._write(hb)

    @property
    def peer_known(self) -> bool:
        """False for a ``udpin`` link nobody has written to yet (sending goes nowhere)."""
        conn = self._conn
        return not (isinstance(conn, mavutil.mavudp) and conn.udp_server and not conn.clients)

    # -- receiving ----------------------------------------------------------------

    def recv(self, timeout_s: float) -> list[Message]:
        """Wait up to ``timeout_s`` for data, then return every message already queued.

        Blocks in ``select`` (no busy-waiting), then reads the non-blocking socket until it
        is empty, so a burst is handled at once and the newest state wins; at most
        :data:`RECV_MAX_BYTES` bytes and :data:`RECV_MAX_MESSAGES` messages in one call (a
        flood waits in the kernel's buffer for the next call, which returns at once). Returns ``[]``
        on timeout. Each message is the codec's record with its receive time (``rx_ns``)
        and, on udpin, its sender (``src_addr``). Bytes the parser rejects (bad CRC, bad
        signature, garbage) are counted, go to the tap as pymavlink ``BAD_DATA`` messages
        (recorded on ``/mavlink/rejected``), and are not returned.
        """
        if self._heartbeat and time.monotonic() >= self._next_heartbeat:
            self._send_heartbeat()
        fd = self.fileno()
        if timeout_s > 0:
            ready, _, _ = select.select((fd,), (), (), timeout_s)
            if not ready:
                return []
        out: list[Message] = []
        conn = self._conn
        udpin = self._udpin
        addressed = self._addressed
        addr = None
        budget = RECV_MAX_BYTES
        while budget > 0 and len(out) < RECV_MAX_MESSAGES:
            if addressed:
                try:
                    data, addr = conn.port.recvfrom(_READ_CHUNK)
                except OSError:  # nothing waiting (EAGAIN), or an ICMP error from an earlier send
                    data = b""
                budget -= len(data)
                if data and self._peer is not None and addr != self._peer:
                    self.counters.rx_foreign += 1  # locked onto the vehicle: others are ignored
                    continue
                n_before = len(out)
            else:
                try:
                    data = conn.recv(_READ_CHUNK)
                except ConnectionError:
                    data = b""
                budget -= len(data)
            if not data:
                break
            self._drain_datagram(data, out, addr)
            if udpin and len(out) > n_before:
                self._note_sender(addr, out, n_before)
        return out

    def _note_sender(self, addr: Any, out: list[Message], start: int) -> None:
        """udpin: a datagram that held MAVLink makes its sender a client (garbage never does)."""
        if self.signing and not any(m.signed for m in out[start:]):
            return  # with signing, only a correctly signed frame makes its sender a client
        if self._peer is None:
            conn = self._conn
            alive = conn.clients_last_alive
            if addr not in conn.clients and len(conn.clients) >= MAX_UDPIN_CLIENTS:
                oldest = min(conn.clients, key=lambda a: alive.get(a, 0.0))
                conn.clients.discard(oldest)
                alive.pop(oldest, None)
            conn.clients.add(addr)
            alive[addr] = time.time()

    def lock_peer(self, addr: Any) -> None:
        """From now on listen (and on udpin talk) only to ``addr``, the vehicle's address
        learnt from its heartbeat: datagrams from anyone else are ignored and counted
        (``rx_foreign``). On ``udpout``/``udp`` this keeps a stranger writing to the bridge's
        port from posing as the vehicle. No effect on streams (TCP, serial: one peer by
        construction), on ``udpbcast``, or with ``addr`` None."""
        if not self._addressed or addr is None:
            return
        self._peer = addr
        if self._udpin:
            conn = self._conn
            conn.clients = {addr}
            conn.clients_last_alive = {addr: time.time()}

    @property
    def peer_address(self) -> Any:
        """The address the link is locked onto (:meth:`lock_peer`), or None."""
        return self._peer

    def _drain_datagram(self, data: bytes, out: list[Message], addr: Any) -> None:
        """Parse one datagram (or stream chunk) into ``out``."""
        t_ns = clock.host_time_ns()
        if self._fast:
            frames = codec.split(data)
            if frames is not None:
                for start, end, _msgid in frames:
                    frame = data[start:end] if len(frames) > 1 else data
                    m = codec.decode(frame, t_ns, src_addr=addr)
                    if m is not None:
                        self._accept(m, frame, t_ns, out)
                    elif codec.message_spec(_msgid) is None:  # unknown to the dialect: as pymavlink
                        for pm in self.mav.parse_buffer(frame) or ():
                            self._accept_parsed(pm, t_ns, out, addr)
                    else:
                        self._reject(mavlink.MAVLink_bad_data(frame, "invalid MAVLink CRC"), t_ns)
                return
        for pm in self.mav.parse_buffer(data) or ():
            self._accept_parsed(pm, t_ns, out, addr)
        if self._datagram and self.mav.buf_len() > 0:
            # A datagram is a unit: its truncated tail must not swallow the next
            # datagram's first frame (with signing that destroyed genuine frames).
            self._reset_parser()
            self.counters.rx_truncated += 1

    def _reset_parser(self) -> None:
        self.mav = self._conn.mav = codec.reset_parser(self.mav)

    def _accept_parsed(self, pm: Any, t_ns: int, out: list[Message], addr: Any) -> None:
        """One message of pymavlink's parser: rejected bytes to the tap, the rest as records."""
        mid = pm.get_msgId()
        if mid == _BAD_DATA:
            self._reject(pm, t_ns)
            return
        raw = bytes(pm.get_msgbuf())
        # pymavlink checked the CRC and (with signing) the signature: its verdict, read
        # from the message it built, travels on the record
        signed = bool(pm.get_signed())
        m = codec.decode(raw, t_ns, signed=signed, src_addr=addr, check_crc=False)
        if m is None:  # an id unknown to the dialect: recorded as received, nothing to return
            self.counters.rx_frames += 1
            if self.tap is not None:
                self.tap(Direction.RX, raw, t_ns, pm)
            return
        self._accept(m, raw, t_ns, out)

    def _reject(self, bad: Any, t_ns: int) -> None:
        """Bad CRC, bad signature, garbage: counted and recorded, not returned."""
        self.counters.rx_bad += 1
        reason = str(getattr(bad, "reason", ""))
        if "signature" in reason.lower():
            self.counters.rx_bad_signature += 1
        if self.tap is not None:
            self.tap(Direction.RX, bytes(bad.data), t_ns, bad)

    def _accept(self, m: Message, raw: bytes, t_ns: int, out: list[Message]) -> None:
        self.counters.rx_frames += 1
        if self.tap is not None:
            self.tap(Direction.RX, raw, t_ns, m)
        out.append(m)

    def close(self) -> None:
        """Close the socket (idempotent)."""
        if not self._closed:
            self._closed = True
            with contextlib.suppress(OSError):
                self._conn.close()

    def __enter__(self) -> MavLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
