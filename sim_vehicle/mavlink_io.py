"""MAVLink 2 link of the bundled vehicle: transports, parsing, packing, signing, counters.

Two transports:

* :class:`UdpTransport`: a raw non-blocking UDP socket (PX4 SITL convention: bind
  ``0.0.0.0:14580``, send to ``127.0.0.1:14540`` until someone writes, then answer
  whoever wrote last).
* :class:`PymavlinkTransport`: any pymavlink connection string (``udpin:``, ``udpout:``,
  ``tcp:``, ``tcpin:``, serial ...), used only as a byte pipe.

Both feed one :class:`MavEndpoint`, which parses with a pymavlink ``MAVLink`` object
(dialect ``ardupilotmega``, a superset of ``common``; robust parsing) and packs with the
same object, so sequence numbers and signing are handled in one place. Every datagram is
parsed on its own: bytes left over at the end of a UDP datagram are a truncated frame,
counted and dropped (they never corrupt the next datagram).

Nothing here ever raises on bad input: malformed, truncated, bad-CRC, unknown, unsigned
and wrongly signed traffic is counted in :class:`LinkCounters` and dropped.
"""

from __future__ import annotations

import os
import select
import socket
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field

os.environ.setdefault("MAVLINK20", "1")

import contextlib

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

#: Tap signature: (is_tx, raw frame bytes, host time [ns since epoch], decoded message).
Tap = Callable[[bool, bytes, int, object], None]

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

    def accept_peer(self, addr: object) -> None:
        """A datagram from ``addr`` held well-formed MAVLink: answer that address from now on.

        (Garbage from elsewhere never takes the link over.)
        """
        if addr is None:
            return
        a = (addr[0], addr[1])  # type: ignore[index]
        if not self.peer_seen or a != self.remote:
            self.remote = a
            self.peer_seen = True
            self.peer_generation += 1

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

    def accept_peer(self, addr: object) -> None:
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


def load_signing_key(path: str) -> bytes:
    """Read a MAVLink 2 signing key: a file of exactly 32 raw bytes or 64 hex digits.

    Raises:
        ValueError: unreadable file or any other content (message names the file).
    """
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as exc:
        raise ValueError(f"cannot read signing key {path}: {exc.strerror}") from exc
    text = data.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(data) == 32:
        return data
    raise ValueError(f"signing key {path} must hold 32 raw bytes or 64 hex digits (got {len(data)} bytes)")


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

    # ------------------------------------------------------------------ receive
    def receive(self) -> list[mavlink2.MAVLink_message]:
        """Every well-formed message waiting on the transport (never blocks, never raises)."""
        datagrams = self.transport.recv_all()
        if not datagrams:
            return []
        out: list[mavlink2.MAVLink_message] = []
        c = self.counters
        mav = self.mav
        tap = self.tap
        per_datagram = self.transport.datagram
        for data, addr in datagrams:
            c.rx_datagrams += 1
            c.rx_bytes += len(data)
            try:
                msgs = mav.parse_buffer(data)
            except Exception:  # robust parsing should not raise; never let a packet crash us
                msgs = None
                c.malformed += 1
                self._reset_parser()
            if msgs:
                now_ns = time.time_ns() if tap is not None else 0
                good = len(out)
                for m in msgs:
                    mid = m.get_msgId()
                    if mid == mavlink2.MAVLINK_MSG_ID_BAD_DATA:
                        self._count_bad(m)
                        continue
                    if mid == mavlink2.MAVLINK_MSG_ID_UNKNOWN:
                        c.unknown += 1
                        continue
                    c.rx_messages += 1
                    if tap is not None:
                        tap(False, bytes(m.get_msgbuf()), now_ns, m)
                    out.append(m)
                if len(out) > good:
                    self.transport.accept_peer(addr)
            if per_datagram and mav.buf_len() > 0:
                c.truncated += 1
                self._reset_parser()
        return out

    def _reset_parser(self) -> None:
        mav = self.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2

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
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        return buf

    def send(self, msg: mavlink2.MAVLink_message) -> None:
        """Pack and send one message (one datagram)."""
        buf = self.pack(msg)
        self.transport.send(buf)
        self.counters.tx_messages += 1
        if self.tap is not None:
            self.tap(True, buf, time.time_ns(), msg)

    def close(self) -> None:
        self.transport.close()
