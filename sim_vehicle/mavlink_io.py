"""MAVLink 2 link of the bundled vehicle: transports, parsing, packing, signing, counters.

Two transports:

* :class:`UdpTransport`: a raw non-blocking UDP socket (PX4 SITL convention: bind
  ``0.0.0.0:14580``, send to ``127.0.0.1:14540`` until someone writes, then answer
  whoever last sent a well-formed MAVLink frame; garbage never takes the link over).
* :class:`PymavlinkTransport`: any pymavlink connection string (``udpin:``, ``udpout:``,
  ``tcp:``, ``tcpin:``, serial ...), used only as a byte pipe.

Both feed one :class:`MavEndpoint`, which parses with a pymavlink ``MAVLink`` object
(the codec's dialect, pymavlink's ``all``: ``common`` and ``ardupilotmega`` among others;
robust parsing) and packs with the
same object, so sequence numbers and signing are handled in one place. Every datagram is
parsed on its own: bytes left over at the end of a UDP datagram are a truncated frame,
counted and dropped (they never corrupt the next datagram).

Nothing here ever raises on bad input: malformed, truncated, bad-CRC, unknown, unsigned
and wrongly signed traffic is counted in :class:`LinkCounters` and dropped.

Speed (what lets lockstep pass 3,000 control periods per second; measured, then fixed):
pymavlink's own pack (~15 us) and ``parse_buffer`` (~40 us per datagram here) dominated a
period. The project's codec (:mod:`ucfas_mav.mavlink.codec`) packs the same bytes as
``msg.pack(mav)`` (~3.5 us) and decodes a datagram that is exactly one unsigned, CRC-good
MAVLink 2 frame into its record (a few us); anything else (several frames, signed, bad,
unknown) goes through the pymavlink parser, whose messages become the codec's records
too. Both are checked byte for byte against pymavlink in the tests. With signing on,
pymavlink packs and parses everything. :meth:`MavEndpoint.begin_batch` / :meth:`flush`
put all frames of one loop iteration into one datagram (PX4 does the same), so a lockstep
period costs one ``sendto``.
"""

from __future__ import annotations

import os
import select
import socket
import struct
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field

os.environ.setdefault("MAVLINK20", "1")

import contextlib

from sim_vehicle.link_impairment import ImpairedQueue, LinkImpairment
from ucfas_mav.core import clock
from ucfas_mav.mavlink import codec
from ucfas_mav.mavlink.codec import Message
from ucfas_mav.mavlink.signing import install_signature_check

mavlink2 = codec.mavlink  # the codec's dialect: one dialect on both sides of the link

#: Tap signature: (is_tx, raw frame bytes, host time [ns since epoch], message): the record
#: received, the pymavlink message sent, or pymavlink's BAD_DATA for rejected bytes.
Tap = Callable[[bool, bytes, int, object], None]

#: The client streamed a setpoint this recently [s]: another address cannot take the link
#: over (PX4's COM_OF_LOSS_T default, the age at which PX4 considers offboard lost).
PEER_HOLD_S = 1.0
#: Largest datagram a send batch grows to [bytes] (fits an Ethernet MTU with IP/UDP headers).
MAX_DATAGRAM_BYTES = 1400
#: pymavlink's 2015-01-01 epoch of MAVLink 2 signing timestamps [s since 1970].
_SIGNING_EPOCH_S = 1420070400


@dataclass(slots=True)
class LinkCounters:
    """Counts of what the vehicle saw and refused on its link (all since start).

    Attributes:
        rx_datagrams, rx_bytes: datagrams (or stream chunks) and bytes received.
        rx_messages: well-formed messages decoded and handed to the vehicle.
        tx_messages: messages sent.
        malformed: garbage (bad start byte, impossible header or length).
        truncated: frames cut short at the end of a datagram.
        bad_crc: frames with a wrong checksum (or from another dialect's CRC extra).
        unknown: well-formed frames with a message id outside the dialect.
        unsigned_refused: unsigned setpoints/commands refused while signing is on.
        bad_signature_refused: setpoints/commands with a wrong signature (or replayed
            timestamp) refused while signing is on.
        non_finite_refused: setpoints/commands/params with NaN or Inf, refused whole.
        clamped: setpoints with a value out of range, clamped to the range.
        wrong_target: messages addressed to another system or component, ignored.
        unhandled: well-formed messages the vehicle has no use for (ignored silently).
        send_errors: sends the operating system refused (e.g. nobody listening).
        pack_errors: messages that could not be encoded (a value outside its field's
            range): dropped, counted, the first one logged.
        handler_errors: messages whose handling raised: dropped, counted, the first logged.
        foreign_senders: datagrams from another address while the client streamed setpoints
            (handled, but the telemetry stays with the client).
    """

    rx_datagrams: int = 0
    rx_bytes: int = 0
    rx_messages: int = 0
    tx_messages: int = 0
    malformed: int = 0
    truncated: int = 0
    bad_crc: int = 0
    unknown: int = 0
    unsigned_refused: int = 0
    bad_signature_refused: int = 0
    non_finite_refused: int = 0
    clamped: int = 0
    wrong_target: int = 0
    unhandled: int = 0
    send_errors: int = 0
    pack_errors: int = 0
    handler_errors: int = 0
    foreign_senders: int = 0

    def as_dict(self) -> dict[str, int]:
        """The counters as a JSON-ready dict."""
        return asdict(self)


class UdpTransport:
    """Non-blocking UDP socket that answers whoever wrote last (PX4 SITL convention).

    Args:
        bind_host, bind_port: local address to bind (port 0 = any free port).
        remote_host, remote_port: where to send until a peer writes to us.
    """

    datagram = True

    def __init__(
        self,
        bind_host: str = "0.0.0.0",
        bind_port: int = 14580,
        remote_host: str = "127.0.0.1",
        remote_port: int = 14540,
    ) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            self.sock.bind((bind_host, bind_port))
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
        self.remote: tuple[str, int] = (remote_host, remote_port)
        #: True once a peer has written well-formed MAVLink to us (then ``remote`` is that peer).
        self.peer_seen = False
        #: Bumped whenever the peer changes (first client, or a new client address).
        self.peer_generation = 0
        self.send_errors = 0
        #: Datagrams from another address while the client streamed setpoints (not answered).
        self.foreign_senders = 0
        self._peer_setpoint_s = -1e9

    @property
    def local_address(self) -> tuple[str, int]:
        """The bound (host, port)."""
        host, port = self.sock.getsockname()[:2]
        return host, port

    def describe(self) -> str:
        """``udp HOST:PORT, sending to HOST:PORT`` (the line the CLI prints)."""
        host, port = self.local_address
        return f"udp {host}:{port}, sending to {self.remote[0]}:{self.remote[1]}"

    def fileno(self) -> int:
        return self.sock.fileno()

    def recv_all(self, limit: int = 256) -> list[tuple[bytes, object]]:
        """Every datagram waiting (up to ``limit``) with its source address, never blocking."""
        out: list[tuple[bytes, object]] = []
        recvfrom = self.sock.recvfrom
        while len(out) < limit:
            try:
                data, addr = recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # ICMP port unreachable from an earlier send
                continue
            except OSError:
                break
            out.append((data, addr))
        return out

    def accept_peer(self, addr: object, setpoint: bool = False) -> None:
        """A datagram from ``addr`` held well-formed MAVLink (``setpoint``: a setpoint among it).

        The first client is answered (PX4's UDP link locks onto its first partner,
        mavlink_receiver.cpp). Another address takes over only when the current client is
        not streaming setpoints (none for :data:`PEER_HOLD_S`): a stray ground station can
        never steal an active offboard link's telemetry (counted in ``foreign_senders``),
        while a new client after the old one stopped (a new bridge run) is answered.
        Garbage never takes the link over.
        """
        if addr is None:
            return
        a = (addr[0], addr[1])  # type: ignore[index]
        now = time.monotonic()
        if not self.peer_seen or a != self.remote:
            if self.peer_seen and now - self._peer_setpoint_s < PEER_HOLD_S:
                self.foreign_senders += 1
                return
            self.remote = a
            self.peer_seen = True
            self.peer_generation += 1
        if setpoint:
            self._peer_setpoint_s = now

    def send(self, data: bytes) -> None:
        """Send one datagram to the current remote; errors are counted, never raised."""
        try:
            self.sock.sendto(data, self.remote)
        except OSError:
            self.send_errors += 1

    def wait(self, timeout_s: float) -> bool:
        """Block until data is readable or ``timeout_s`` passed; True if readable."""
        if timeout_s <= 0.0:
            timeout_s = 0.0
        try:
            r, _, _ = select.select((self.sock,), (), (), timeout_s)
        except InterruptedError:
            return False
        return bool(r)

    def close(self) -> None:
        self.sock.close()


class PymavlinkTransport:
    """Any pymavlink connection string used as a byte pipe (``--connection URL``).

    UDP connections keep datagram boundaries (a truncated frame is dropped at the end of
    its datagram); TCP and serial links are byte streams (frames may span reads).
    """

    def __init__(self, url: str) -> None:
        from pymavlink import mavutil

        self.url = url
        self.conn = mavutil.mavlink_connection(url, source_system=1, source_component=1)
        self.datagram = url.startswith(("udp", "udpin", "udpout", "udpbcast"))
        self.send_errors = 0
        self.peer_seen = False
        self.peer_generation = 0

    def accept_peer(self, addr: object, setpoint: bool = False) -> None:
        if not self.peer_seen:
            self.peer_seen = True
            self.peer_generation += 1

    def describe(self) -> str:
        return f"connection {self.url}"

    def fileno(self) -> int | None:
        fd = getattr(self.conn, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    def recv_all(self, limit: int = 256) -> list[tuple[bytes, object]]:
        out: list[tuple[bytes, object]] = []
        while len(out) < limit:
            try:
                data = self.conn.recv(65535)
            except OSError:
                break
            if not data:
                break
            if isinstance(data, str):
                data = data.encode("latin-1")
            out.append((bytes(data), None))
        return out

    def send(self, data: bytes) -> None:
        try:
            self.conn.write(data)
        except OSError:
            self.send_errors += 1

    def wait(self, timeout_s: float) -> bool:
        fd = self.fileno()
        if fd is None:
            time.sleep(min(max(timeout_s, 0.0), 0.001))
            return True
        try:
            r, _, _ = select.select((fd,), (), (), max(timeout_s, 0.0))
        except (InterruptedError, ValueError, OSError):
            return False
        return bool(r)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.close()


#: Messages paced by the wall clock (drawn from their own impairment stream, see link_impairment).
_WALL_PACED_IDS = frozenset(
    {mavlink2.MAVLINK_MSG_ID_HEARTBEAT, mavlink2.MAVLINK_MSG_ID_TIMESYNC, mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME}
)
#: Client messages that answer a state group in lockstep (one control period each).
_SETPOINT_IDS = frozenset(
    {mavlink2.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET, mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET}
)


def frame_ids(data: bytes, *, check_crc: bool = False) -> list[tuple[int, int, int]] | None:
    """(message id, payload start, payload length) of every MAVLink 2 frame of a datagram.

    None when the datagram is not a clean sequence of MAVLink 2 frames (or, with
    ``check_crc``, a frame of a known message has a wrong checksum). Never raises.
    """
    out: list[tuple[int, int, int]] = []
    i, n = 0, len(data)
    while i < n:
        if n - i < 12 or data[i] != 0xFD:
            return None
        plen = data[i + 1]
        end = i + 12 + plen + (13 if data[i + 2] & 1 else 0)
        if end > n:
            return None
        mid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
        if check_crc:
            cls = mavlink2.mavlink_map.get(mid)
            if cls is None:
                return None
            crc_at = i + 10 + plen
            crc = data[crc_at] | (data[crc_at + 1] << 8)
            if codec.crc16(data[i + 1 : crc_at] + bytes((cls.crc_extra,))) != crc:
                return None
        out.append((mid, i + 10, plen))
        i = end
    return out


class ImpairedTransport:
    """A transport behind a seeded lossy link (:mod:`sim_vehicle.link_impairment`).

    Sends go into the vehicle->client queue and leave when due (:meth:`release`, also
    called on every send); datagrams read from the socket go into the client->vehicle
    queue and are returned by :meth:`recv_all` when due. The link clock [us] is the
    callable :attr:`clock_us` (the server sets it: vehicle time in lockstep, wall time
    otherwise). Everything else is the wrapped transport's.

    Lockstep bookkeeping for the server: :attr:`newest_state_ms` is the newest ATTITUDE
    time released to the client and :attr:`newest_state_due_us` its due time;
    :meth:`take_response` says whether a setpoint datagram was read since the last call.
    """

    def __init__(self, inner: UdpTransport | PymavlinkTransport, impairment: LinkImpairment) -> None:
        self.inner = inner
        self.datagram = inner.datagram
        self.impairment = impairment
        self.down = ImpairedQueue(impairment.down, impairment.seed, "down")
        self.up = ImpairedQueue(impairment.up, impairment.seed, "up")
        self.clock_us: Callable[[], int] = lambda: time.monotonic_ns() // 1000
        #: The link clock runs with the wall clock (waiting lets datagrams fall due).
        self.clock_is_wall = True
        #: Read the socket on every :meth:`recv_all` (the server turns it off while it runs ahead).
        self.auto_pull = True
        #: Where delays of client datagrams count from (lockstep: when the client got its state).
        self.up_sent_us: int | None = None
        self.newest_state_ms = -1
        self.newest_state_due_us = 0
        self._response = False
        #: Pass traffic through unimpaired (lockstep before the first setpoint: no vehicle
        #: time to delay on yet).
        self.bypass = False

    def __getattr__(self, name: str) -> object:
        return getattr(self.inner, name)

    @staticmethod
    def _wall_paced(ids: list[tuple[int, int, int]] | None) -> bool:
        return ids is not None and bool(ids) and all(mid in _WALL_PACED_IDS for mid, _, _ in ids)

    def send(self, data: bytes) -> None:
        if self.bypass:
            self.inner.send(data)
            return
        now = self.clock_us()
        ids = frame_ids(data)
        state_ms = -1
        for mid, start, plen in ids or ():
            if mid == mavlink2.MAVLINK_MSG_ID_ATTITUDE:
                head = data[start : start + min(plen, 4)] + bytes(4 - min(plen, 4))
                state_ms = struct.unpack("<I", head)[0]
        self.down.push(now, (data, state_ms), wall_paced=self._wall_paced(ids))
        self.release()

    def release(self) -> None:
        """Send every vehicle->client datagram due now."""
        q = self.down
        nxt = q.next_due_us()
        if nxt is None:
            return
        now = self.clock_us()
        if nxt > now:
            return
        for due, (data, state_ms) in q.pop_due(now):
            if state_ms > self.newest_state_ms:
                self.newest_state_ms = state_ms
                self.newest_state_due_us = due
            self.inner.send(data)

    def pull(self) -> None:
        """Read the socket into the client->vehicle queue."""
        now = self.clock_us()
        for data, addr in self.inner.recv_all():
            ids = frame_ids(data, check_crc=True)
            if ids and any(mid in _SETPOINT_IDS for mid, _, _ in ids):
                self._response = True
            self.up.push(now, (data, addr), wall_paced=self._wall_paced(ids), sent_us=self.up_sent_us)

    def take_response(self) -> bool:
        """True once per setpoint datagram batch read since the last call."""
        r = self._response
        self._response = False
        return r

    def recv_all(self, limit: int = 256) -> list[tuple[bytes, object]]:
        if self.bypass:
            return self.inner.recv_all(limit)
        if self.auto_pull:
            self.pull()
        if self.up.next_due_us() is None:
            return []
        return [item for _, item in self.up.pop_due(self.clock_us())]

    def next_due_us(self) -> int | None:
        """The link time of the next datagram due in either direction [us], or None."""
        a, b = self.down.next_due_us(), self.up.next_due_us()
        if a is None:
            return b
        return a if b is None else min(a, b)

    def wait(self, timeout_s: float) -> bool:
        """Wait for the socket or the next due datagram (whichever first); True if either."""
        nxt = self.next_due_us() if self.clock_is_wall else None
        if nxt is not None:
            left_s = (nxt - self.clock_us()) * 1e-6
            if left_s <= 0.0:
                return True
            if left_s < timeout_s:
                self.inner.wait(left_s)
                return True
        return self.inner.wait(timeout_s)

    def counters_dict(self) -> dict[str, dict[str, int]]:
        """The counters of both directions (``down``: vehicle->client, ``up``: client->vehicle)."""
        return {"down": self.down.counters.as_dict(), "up": self.up.counters.as_dict()}

    def close(self) -> None:
        self.inner.close()


def _stderr_line(text: str) -> None:
    print(f"sim-vehicle: {text}", file=sys.stderr, flush=True)


@dataclass(slots=True)
class _SigningPolicy:
    protected_ids: frozenset[int]
    counters: LinkCounters
    refused_ids: list[int] = field(default_factory=list)

    def allow_unsigned(self, _mav: object, msg_id: int) -> bool:
        return msg_id not in self.protected_ids


class MavEndpoint:
    """Parse and pack MAVLink 2 for the vehicle over a transport.

    Args:
        transport: a :class:`UdpTransport` or :class:`PymavlinkTransport`.
        counters: where link errors are counted.
        system_id, component_id: the vehicle's ids (1, 1).
        signing_key: 32-byte key; when given, outgoing frames are signed and the message
            ids in ``protected_ids`` must arrive correctly signed (others may be unsigned).
        protected_ids: message ids refused unless correctly signed.
        tap: called for every frame in and out (recording).
    """

    def __init__(
        self,
        transport: UdpTransport | PymavlinkTransport,
        counters: LinkCounters,
        *,
        system_id: int = 1,
        component_id: int = 1,
        signing_key: bytes | None = None,
        protected_ids: Iterable[int] = (),
        tap: Tap | None = None,
    ) -> None:
        self.transport = transport
        self.counters = counters
        self.mav = mavlink2.MAVLink(None, system_id, component_id)
        self.mav.robust_parsing = True
        self.tap = tap
        #: Where the first pack error is reported (stderr by default).
        self.log_error: Callable[[str], None] = _stderr_line
        self._batch: list[bytes] | None = None
        self._batch_len = 0
        self.signing = signing_key is not None
        if signing_key is not None:
            if len(signing_key) != 32:
                raise ValueError("signing key must be 32 bytes")
            policy = _SigningPolicy(frozenset(protected_ids), counters)
            sg = self.mav.signing
            sg.secret_key = signing_key
            sg.sign_outgoing = True
            sg.allow_unsigned_callback = policy.allow_unsigned
            sg.link_id = 0
            sg.timestamp = int((max(time.time(), _SIGNING_EPOCH_S) - _SIGNING_EPOCH_S) * 100_000)
            # pymavlink stores a stream's timestamp before checking the signature (one forged
            # far-future frame would lock the client out): the shared safe check instead.
            install_signature_check(self.mav)

    # ------------------------------------------------------------------ receive
    def receive(self) -> list[Message]:
        """Every well-formed message waiting on the transport as the codec's records (with
        receive time and sender); never blocks, never raises."""
        datagrams = self.transport.recv_all()
        if not datagrams:
            return []
        out: list[Message] = []
        c = self.counters
        mav = self.mav
        tap = self.tap
        per_datagram = self.transport.datagram
        known = mavlink2.mavlink_map
        fast_ok = per_datagram and not self.signing
        for data, addr in datagrams:
            c.rx_datagrams += 1
            c.rx_bytes += len(data)
            now_ns = clock.host_time_ns()
            n = len(data)
            fast = None
            if (
                fast_ok
                and n >= 12
                and data[0] == 0xFD
                and data[2] == 0
                and n == data[1] + 12
                and (data[7] | (data[8] << 8) | (data[9] << 16)) in known
            ):
                fast = codec.decode(data, now_ns, src_addr=addr)  # None: bad CRC, the parser says so
            good = len(out)
            if fast is not None:
                c.rx_messages += 1
                if tap is not None:
                    tap(False, data, now_ns, fast)
                out.append(fast)
            else:
                try:
                    msgs = mav.parse_buffer(data)
                except Exception:  # robust parsing should not raise; never let a packet crash us
                    msgs = None
                    c.malformed += 1
                    self._reset_parser()
                for m in msgs or ():
                    mid = m.get_msgId()
                    if mid == mavlink2.MAVLINK_MSG_ID_BAD_DATA:
                        self._count_bad(m)
                        if tap is not None:  # recorded on /mavlink/rejected, byte-exact
                            tap(False, bytes(m.data), now_ns, m)
                        continue
                    if mid == mavlink2.MAVLINK_MSG_ID_UNKNOWN:
                        c.unknown += 1
                        continue
                    raw = bytes(m.get_msgbuf())
                    # pymavlink checked the CRC and (with signing) the signature: its verdict,
                    # read from the message it built, travels on the record
                    rec = codec.decode(
                        raw, now_ns, signed=bool(m.get_signed()), src_addr=addr, check_crc=False
                    )
                    if rec is None:  # not in the codec's dialect
                        c.unknown += 1
                        continue
                    c.rx_messages += 1
                    if tap is not None:
                        tap(False, raw, now_ns, rec)
                    out.append(rec)
            # With signing only a correctly signed frame makes its sender the client (a
            # wrongly signed HEARTBEAT passes as "unsigned allowed", but proves nothing).
            if len(out) > good and (not self.signing or any(m.signed for m in out[good:])):
                sp = any(m.msgid in _SETPOINT_IDS for m in out[good:])
                self.transport.accept_peer(addr, sp)
            if per_datagram and mav.buf_len() > 0:
                c.truncated += 1
                self._reset_parser()
        return out

    def _reset_parser(self) -> None:
        self.mav = codec.reset_parser(self.mav)

    def _count_bad(self, m: mavlink2.MAVLink_bad_data) -> None:
        c = self.counters
        reason = str(getattr(m, "reason", ""))
        if "CRC" in reason:
            c.bad_crc += 1
        elif "signature" in reason:
            data = m.data
            signed = (
                len(data) > 2
                and data[0] == mavlink2.PROTOCOL_MARKER_V2
                and (data[2] & mavlink2.MAVLINK_IFLAG_SIGNED)
            )
            if signed:
                c.bad_signature_refused += 1
            else:
                c.unsigned_refused += 1
        else:
            c.malformed += 1

    # --------------------------------------------------------------------- send
    def pack(self, msg: mavlink2.MAVLink_message) -> bytes:
        """Pack ``msg`` with the vehicle's ids and next sequence number (signed if on)."""
        mav = self.mav
        buf = msg.pack(mav) if self.signing else codec.pack(msg, mav.seq, mav.srcSystem, mav.srcComponent)
        mav.seq = (mav.seq + 1) & 0xFF
        return buf

    def send(self, msg: mavlink2.MAVLink_message) -> None:
        """Pack and send one message: one datagram, or appended to the open batch.

        A message that cannot be encoded (a field outside its wire type's range) is dropped
        and counted in ``pack_errors`` (the first one is logged): the send boundary is where
        no value taken from the wire may end the process.
        """
        try:
            buf = self.pack(msg)
        except (struct.error, ValueError, OverflowError, TypeError, AttributeError, IndexError) as exc:
            c = self.counters
            c.pack_errors += 1
            if c.pack_errors == 1:
                self.log_error(f"cannot encode {type(msg).__name__}: {exc} (dropped; further ones counted)")
            return
        self.counters.tx_messages += 1
        if self.tap is not None:
            self.tap(True, buf, clock.host_time_ns(), msg)
        if self._batch is None:
            self.transport.send(buf)
            return
        if self._batch_len + len(buf) > MAX_DATAGRAM_BYTES and self._batch:
            self.transport.send(b"".join(self._batch))
            self._batch.clear()
            self._batch_len = 0
        self._batch.append(buf)
        self._batch_len += len(buf)

    def begin_batch(self) -> None:
        """Collect what is sent until :meth:`flush` into as few datagrams as fit.

        PX4 does the same (one network buffer per loop iteration): several whole MAVLink
        frames per UDP datagram, never a frame split across two. Any MAVLink parser
        (pymavlink ``parse_buffer``, ``mavutil``, MAVSDK) reads them in order.
        """
        if self._batch is None:
            self._batch = []
            self._batch_len = 0

    def flush(self) -> None:
        """Send the open batch (if any) and close it."""
        batch = self._batch
        self._batch = None
        if batch:
            self.transport.send(b"".join(batch))
        self._batch_len = 0

    def close(self) -> None:
        self.flush()
        self.transport.close()
