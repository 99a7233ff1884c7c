"""Replay of recorded logs: bit-identical verification of the controller, and re-sending
the recorded vehicle stream over MAVLink.

:func:`verify_log` rebuilds the controller from the log's ``run`` metadata
(``controller_class`` + ``controller_config``: the class's ``from_config``), feeds it the
recorded states and references of ``/ucfas/step`` in order, and compares every command
(thrust, the three torques) and limit flags with the recorded ones bit for bit (the
IEEE-754 bit patterns, so 0.0 and -0.0 differ). Steps the controller did not make are
not fed: PREFLIGHT and FALLBACK steps, and idle steps (no diagnostics and an all-zero
command, which the bridge sends after the plan ends). The controller is reset at the
start and after every FALLBACK stretch, as the bridge does; a step that diverges is also
tried once more after a ``reset()`` (the bridge resets when it rejoins the plan), and
such inferred resets are reported.

:func:`resend_log` re-sends the recorded vehicle-side frames (RX in a bridge log, TX in a
``sim-vehicle --record`` log) byte-exact over any pymavlink connection string, with the
recorded host timing divided by ``speed``.
"""

from __future__ import annotations

import contextlib
import math
import os
import struct
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from ucfas_mav.core.class_spec import import_controller_class
from ucfas_mav.core.errors import UcfasError
from ucfas_mav.core.types import FlightPhase, StepRecord
from ucfas_mav.log.format import Direction, RunMetadata
from ucfas_mav.log.reader import LogError, LogFile

#: Controller classes a log may name (``module:QualName``) are imported only from these packages.
ALLOWED_CONTROLLER_MODULES = ("ucfas_mav.", "sim_vehicle.")
#: ``to_config()["type"]`` of a known controller -> its class, for logs without ``controller_class``.
KNOWN_CONFIG_TYPES = {"UCFASController": "ucfas_mav.control.ucfas:UCFASController"}

_NOT_CONTROLLER_PHASES = (FlightPhase.PREFLIGHT, FlightPhase.FALLBACK)


class ReplayError(UcfasError):
    """The log cannot be replayed (no steps, no controller configuration, bad URL...)."""


@dataclass(frozen=True)
class Divergence:
    """The first replayed command that differs from the recorded one.

    Attributes:
        step: the step counter of the record.
        field: ``thrust_n``, ``torque_frd_nm[i]`` or ``limits``.
        recorded, replayed: the two values.
        phase: the step's flight phase.
    """

    step: int
    field: str
    recorded: float | int
    replayed: float | int
    phase: str

    def describe(self) -> str:
        if isinstance(self.recorded, float):
            delta = self.replayed - self.recorded if isinstance(self.replayed, float) else math.nan
            return (
                f"step {self.step} ({self.phase}): {self.field} recorded {self.recorded!r}, "
                f"replayed {self.replayed!r} (difference {delta:.3e})"
            )
        return (
            f"step {self.step} ({self.phase}): {self.field} recorded {self.recorded!r}, "
            f"replayed {self.replayed!r}"
        )


@dataclass(frozen=True)
class VerifyResult:
    """Outcome of :func:`verify_steps` / :func:`verify_log`.

    Attributes:
        steps: step records read.
        compared: steps replayed and compared (the controller's own steps).
        skipped: steps not made by the controller (preflight, fallback, idle).
        divergence: the first divergence, or None when every compared step is bit-identical.
        inferred_resets: steps before which a controller reset had to be assumed.
        controller: the controller's name.
    """

    steps: int
    compared: int
    skipped: int
    divergence: Divergence | None
    inferred_resets: tuple[int, ...] = field(default_factory=tuple)
    controller: str = ""

    @property
    def ok(self) -> bool:
        return self.divergence is None and self.compared > 0

    def describe(self) -> str:
        if self.divergence is not None:
            return f"DIVERGED after {self.compared} identical steps: {self.divergence.describe()}"
        if self.compared == 0:
            return f"{self.steps} steps, none made by the controller: nothing to verify"
        text = f"{self.compared} steps, bit-identical"
        extras = []
        if self.skipped:
            extras.append(f"{self.skipped} preflight/fallback/idle steps skipped")
        if self.inferred_resets:
            extras.append(f"controller reset before step(s) {', '.join(map(str, self.inferred_resets[:10]))}")
        return text + (f" ({'; '.join(extras)})" if extras else "")


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _first_difference(recorded: StepRecord, replayed: Any) -> tuple[str, float | int, float | int] | None:
    rc, pc = recorded.output.command, replayed.command
    if _bits(rc.thrust_n) != _bits(pc.thrust_n):
        return "thrust_n", rc.thrust_n, pc.thrust_n
    for i in range(3):
        if _bits(rc.torque_frd_nm[i]) != _bits(pc.torque_frd_nm[i]):
            return f"torque_frd_nm[{i}]", rc.torque_frd_nm[i], pc.torque_frd_nm[i]
    if int(recorded.output.limits) != int(replayed.limits):
        return "limits", int(recorded.output.limits), int(replayed.limits)
    return None


def _is_controller_step(record: StepRecord) -> bool:
    if record.phase in _NOT_CONTROLLER_PHASES:
        return False
    out = record.output
    if out.diagnostics is None:
        c = out.command
        if c.thrust_n == 0.0 and c.torque_frd_nm == (0.0, 0.0, 0.0) and int(out.limits) == 0:
            return False  # the bridge's idle setpoint, not the controller's
    return True


def verify_steps(steps: Iterable[StepRecord], controller: Any) -> VerifyResult:
    """Feed the recorded steps to ``controller`` and compare every command bit for bit.

    ``controller`` implements ``compute(state, reference) -> ControlOutput`` and ``reset()``.
    """
    n = compared = skipped = 0
    resets: list[int] = []
    controller.reset()
    previous_phase: FlightPhase | None = None
    for record in steps:
        n += 1
        if not _is_controller_step(record):
            skipped += 1
            previous_phase = record.phase
            continue
        if previous_phase is FlightPhase.FALLBACK:
            controller.reset()  # the bridge resets when it rejoins the plan after a fallback
        previous_phase = record.phase
        out = controller.compute(record.state, record.reference)
        diff = _first_difference(record, out)
        if diff is not None:
            controller.reset()
            retry = controller.compute(record.state, record.reference)
            if _first_difference(record, retry) is None:
                resets.append(record.step)
                diff = None
        if diff is not None:
            name, rec_v, rep_v = diff
            return VerifyResult(
                n,
                compared,
                skipped,
                Divergence(record.step, name, rec_v, rep_v, record.phase.value),
                tuple(resets),
                getattr(controller, "name", type(controller).__name__),
            )
        compared += 1
    return VerifyResult(n, compared, skipped, None, tuple(resets), getattr(controller, "name", ""))


def _import_class(spec: str) -> type:
    return import_controller_class(spec, ALLOWED_CONTROLLER_MODULES, ReplayError,
                                   " from a log file (pass the controller to verify_log instead)")


def controller_from_run(run: RunMetadata | None) -> Any:
    """Rebuild the recorded controller (``controller_class.from_config(controller_config)``).

    Raises:
        ReplayError: no configuration recorded, unknown or disallowed class, bad config.
    """
    if run is None:
        raise ReplayError("the log has no 'run' metadata: the controller cannot be rebuilt")
    config = run.controller_config
    if not isinstance(config, dict):
        raise ReplayError("the log records no controller configuration")
    spec = run.controller_class or KNOWN_CONFIG_TYPES.get(str(config.get("type", "")), "")
    if not spec:
        raise ReplayError("the log does not say which controller class made the commands")
    cls = _import_class(spec)
    try:
        return cls.from_config(config)  # type: ignore[attr-defined]
    except Exception as exc:
        raise ReplayError(f"cannot rebuild {spec} from the recorded config: {exc}") from None


def verify_log(log: LogFile, controller: Any | None = None) -> VerifyResult:
    """Verify a log's commands against its controller (rebuilt from the log unless given).

    Raises:
        ReplayError: no controller can be built; LogError: unreadable steps.
    """
    if controller is None:
        controller = controller_from_run(log.run)
    return verify_steps(log.iter_steps(), controller)


# --- re-sending ---------------------------------------------------------------------


@dataclass(frozen=True)
class ResendResult:
    """Outcome of :func:`resend_log`.

    Attributes:
        frames: frames sent.
        direction: which recorded direction was sent.
        recorded_span_s: recorded time from the first to the last frame sent [s].
        wall_s: wall time the sending took [s].
        late_max_s: the largest lateness of a frame behind its scaled schedule [s].
    """

    frames: int
    direction: Direction
    recorded_span_s: float
    wall_s: float
    late_max_s: float

    def describe(self) -> str:
        return (
            f"sent {self.frames} {self.direction.value} frames: {self.recorded_span_s:.3f} s recorded "
            f"in {self.wall_s:.3f} s (latest frame {self.late_max_s * 1e3:.1f} ms behind schedule)"
        )


def vehicle_direction(log: LogFile) -> Direction:
    """The direction of the vehicle's own frames: TX in a vehicle-side recording, else RX."""
    side = log.run.side if log.run is not None else "bridge"
    return Direction.TX if side == "vehicle" else Direction.RX


#: Accepted ``speed`` range: a 10-minute log takes between 0.06 s and about 7 days.
MIN_SPEED = 1e-3
MAX_SPEED = 1e4


def resend_log(
    log: LogFile,
    url: str,
    *,
    speed: float = 1.0,
    direction: Direction | None = None,
    progress: Callable[[int], None] | None = None,
    connection_factory: Callable[[str], Any] | None = None,
) -> ResendResult:
    """Send the recorded frames of one direction byte-exact to ``url`` with their timing.

    Args:
        log: the log.
        url: a pymavlink connection string (``udpout:127.0.0.1:14550``, ``tcp:HOST:PORT``,
            ``/dev/ttyUSB0,57600``...).
        speed: time scale (2.0: twice as fast), in [``MIN_SPEED``, ``MAX_SPEED``].
        direction: frames to send (default: the vehicle's, :func:`vehicle_direction`).
        progress: called with the number of frames sent, about once a second.
        connection_factory: opens the connection (default ``mavutil.mavlink_connection``).

    Raises:
        ReplayError: bad speed, the connection cannot be opened or written.
    """
    if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0):
        raise ReplayError(f"--speed must be a positive number, got {speed!r}")
    if not MIN_SPEED <= speed <= MAX_SPEED:
        raise ReplayError(f"--speed must be between {MIN_SPEED:g} and {MAX_SPEED:g}, got {speed!r}")
    if url.strip().lower().startswith("udpin:"):
        # pymavlink's udpin only answers a peer that wrote first: every frame would be
        # dropped silently while the replay reported them sent.
        host_port = url.split(":", 1)[1]
        raise ReplayError(
            f"{url!r} listens and cannot send first; to send to a listener (a GCS, a bridge on "
            f"udpin) use udpout:HOST:PORT (e.g. udpout:{host_port.replace('0.0.0.0', '127.0.0.1')})"
        )
    if direction is None:
        direction = vehicle_direction(log)
    if connection_factory is None:
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil

        def connection_factory(u: str) -> Any:
            return mavutil.mavlink_connection(u, autoreconnect=False)

    try:
        conn = connection_factory(url)
    except Exception as exc:
        raise ReplayError(f"cannot open MAVLink connection {url!r}: {exc}") from None
    sent = 0
    first_ns = last_ns = 0
    late_max = 0.0
    start = 0.0
    next_progress = 0.0
    try:
        for frame in log.iter_frames(direction):
            # paced by log time: the flight's own pace (a lockstep log's log times are the
            # vehicle's clock, so it replays at flight speed, not at the pace the host ran it)
            if sent == 0:
                first_ns = frame.log_time_ns
                start = time.perf_counter()
                next_progress = start + 1.0
            due = start + (frame.log_time_ns - first_ns) * 1e-9 / speed
            now = time.perf_counter()
            if due > now:
                time.sleep(due - now)
                now = time.perf_counter()
            late_max = max(late_max, now - due)
            try:
                conn.write(frame.raw)
            except OSError as exc:
                raise ReplayError(f"cannot send to {url!r}: {exc}") from None
            sent += 1
            last_ns = frame.log_time_ns
            if progress is not None and now >= next_progress:
                progress(sent)
                next_progress = now + 1.0
    finally:
        with contextlib.suppress(Exception):
            conn.close()
    wall = time.perf_counter() - start if sent else 0.0
    return ResendResult(sent, direction, max(0, last_ns - first_ns) * 1e-9, wall, late_max)


__all__ = [
    "Divergence",
    "LogError",
    "ReplayError",
    "ResendResult",
    "VerifyResult",
    "controller_from_run",
    "resend_log",
    "vehicle_direction",
    "verify_log",
    "verify_steps",
]
