"""Which of the HEARTBEATs that carry the vehicle's ids are the vehicle's own.

One gate per link, owned by :class:`ucfas_mav.mavlink.autopilot.Autopilot`: the status it
keeps (armed state, mode) follows only the heartbeats the gate believes, and so does
everything that reads it (the bridge's disarm and mode checks, the handshake's waits).
"""

from __future__ import annotations

from dataclasses import dataclass

#: Largest step in the MAVLink sequence number between two of the vehicle's frames that
#: still counts as one stream (frames lost in between).
HEARTBEAT_SEQ_WINDOW = 16
#: A heartbeat content shown by every heartbeat of the vehicle's ids for this long [s] (at
#: least three of them) is believed whatever its sequence numbers: two 1 Hz heartbeats of
#: the real vehicle would have to be lost for a spoofer to get there.
HEARTBEAT_HOLD_S = 2.5


@dataclass(frozen=True, slots=True)
class HeartbeatReport:
    """A vehicle HEARTBEAT the autopilot's status (and so the bridge) may act on.

    Attributes:
        armed: MAV_MODE_FLAG_SAFETY_ARMED of ``base_mode``.
        custom_mode: the autopilot's mode word.
        how: ``"in sequence"`` (it continues the vehicle's frame stream), ``"held"``, or
            ``"first"`` (the heartbeat that chose the vehicle, :meth:`Autopilot.wait_heartbeat`).
        base_mode, system_status: the HEARTBEAT's fields.
        seq: the HEARTBEAT frame's MAVLink sequence number (-1 unknown).
        rx_ns: its host receive time [ns since epoch] (0 unknown): with ``seq`` it names
            the frame in a log.
    """

    armed: bool
    custom_mode: int
    how: str
    base_mode: int = 0
    system_status: int = 0
    seq: int = -1
    rx_ns: int = 0


class HeartbeatGate:
    """Which HEARTBEATs from the vehicle's ids change what the autopilot's status (and so the
    bridge) says about its armed state and mode.

    On an unsigned link anyone who can reach the bridge (or a router that forwards other
    clients' frames) can send a HEARTBEAT with the vehicle's ids showing it disarmed or in
    another mode; acted on at once, one such frame ends a flight. The vehicle's own frames
    share one MAVLink sequence counter per link (PX4: ``mavlink_finalize_message_chan`` with
    the channel's ``current_tx_seq``, ``src/modules/mavlink/mavlink_main.cpp``; ArduPilot: one
    channel per ``GCS_MAVLINK``), so its HEARTBEAT takes the next number of its telemetry
    stream. A heartbeat is believed when

    * **in sequence**: its number follows the vehicle's last other frame and the vehicle's
      next other frame follows it (each step 1..``seq_window``). A frame slipped between
      two consecutive frames of the vehicle cannot satisfy both: it would have to take a
      number the vehicle then uses itself. Nor can one that copies the number of the
      vehicle's own heartbeat before that frame: two heartbeats waiting with one number and
      different contents are both refused (a spoofer can then delay a real change to the
      hold, never make one). Decided at the next frame, one telemetry period later; or
    * **held**: every heartbeat of the vehicle's ids for ``hold_s``, at least three, showed
      the same armed state and mode (a vehicle whose heartbeats do not share the telemetry's
      counter, or a reordering link, still ends the flight, later).

    What it cannot tell apart: a sender that sees the vehicle's traffic and numbers its
    frames to fit (or replaces the stream). Only MAVLink 2 signing excludes that.

    Args:
        seq_window: largest sequence step within the stream.
        hold_s: how long a heartbeat content must be shown by every heartbeat [s].
    """

    def __init__(self, *, seq_window: int = HEARTBEAT_SEQ_WINDOW, hold_s: float = HEARTBEAT_HOLD_S) -> None:
        self.seq_window = seq_window
        self.hold_s = hold_s
        self._prev_seq: int | None = None
        self._pending: list[tuple[int, HeartbeatReport]] = []
        self._run: tuple[bool, int] | None = None
        self._run_start_s = 0.0
        self._run_count = 0
        #: heartbeats whose sequence number did not fit the vehicle's stream
        self.out_of_sequence = 0

    def _follows(self, seq: int, prev: int) -> bool:
        return 1 <= (seq - prev) % 256 <= self.seq_window

    def frame(self, seq: int) -> list[HeartbeatReport]:
        """Another (non-HEARTBEAT) frame of the vehicle's ids with sequence number ``seq``:
        the heartbeats waiting for it that it confirms."""
        self._prev_seq = seq
        if not self._pending:
            return []
        shown: dict[int, set[tuple[bool, int]]] = {}
        for hb_seq, hb in self._pending:
            shown.setdefault(hb_seq, set()).add((hb.armed, hb.custom_mode))
        out = []
        for hb_seq, hb in self._pending:
            if self._follows(seq, hb_seq) and len(shown[hb_seq]) == 1:
                out.append(hb)
            else:
                self.out_of_sequence += 1
        self._pending.clear()
        return out

    def heartbeat(
        self, seq: int, armed: bool, custom_mode: int, rx_s: float, *,
        base_mode: int = 0, system_status: int = 0, rx_ns: int = 0,
    ) -> HeartbeatReport | None:
        """A HEARTBEAT of the vehicle's ids received at host time ``rx_s`` [s] (``rx_ns``
        [ns], carried on its report): a report when it is believed now (held), else None (it
        may be confirmed by the next frame)."""
        content = (armed, custom_mode)
        if content != self._run:
            self._run, self._run_start_s, self._run_count = content, rx_s, 0
        self._run_count += 1
        prev = self._prev_seq
        if prev is not None and self._follows(seq, prev):
            if len(self._pending) >= self.seq_window:  # more than fit the window: a flood
                self._pending.pop(0)
                self.out_of_sequence += 1
            report = HeartbeatReport(armed, custom_mode, "in sequence", base_mode, system_status, seq, rx_ns)
            self._pending.append((seq, report))
        else:
            self.out_of_sequence += 1
        if self._run_count >= 3 and rx_s - self._run_start_s >= self.hold_s:
            return HeartbeatReport(armed, custom_mode, "held", base_mode, system_status, seq, rx_ns)
        return None
