"""The bundled vehicle in a subprocess and a pymavlink client over UDP, for the vehicle MAVLink tests.

``vehicle`` (a fixture factory, registered in ``conftest.py``) starts both and always stops them.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import struct
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: N812

from support.ports import free_udp_port
from ucfas_mav.flight.session import BundledVehicle

PX4_OFFBOARD = 6 << 16
PX4_LOITER = (4 << 16) | (3 << 24)
PX4_LAND = (4 << 16) | (6 << 24)
PX4_TAKEOFF = (4 << 16) | (2 << 24)


class VehicleProcess(BundledVehicle):
    """``python -m sim_vehicle`` on free ports, started by the session's launcher
    (:class:`ucfas_mav.flight.session.BundledVehicle`), which waits for its listening line;
    always stop it (context manager).

    Args:
        args: ``sim_vehicle`` arguments (``--lockstep`` gets a 5 s ``--lockstep-timeout``
            unless one is given).
        remote_port: where the vehicle sends (default: a free port).
        stats: ``--stats-json`` file, read back by :meth:`stats`.
    """

    def __init__(self, *args: str, remote_port: int | None = None, stats: Path | None = None) -> None:
        self.remote_port = remote_port or free_udp_port()
        if "--lockstep" in args and "--lockstep-timeout" not in args:
            # A loaded test machine can stall a client for half a second: do not free-run then.
            args = (*args, "--lockstep-timeout", "5")
        if stats is not None:
            args = (*args, "--stats-json", str(stats))
        self.stats_path = stats
        super().__init__(self.remote_port, lockstep=False, extra_args=args, listen_timeout_s=20.0)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 10.0, *, sig: int = signal.SIGTERM) -> int | None:
        """``sig`` (SIGTERM), SIGKILL after ``timeout_s``; the exit code."""
        return super().stop(timeout_s, sig=sig)

    def stats(self) -> dict:
        assert self.stats_path is not None
        return json.loads(self.stats_path.read_text())

    def __enter__(self) -> VehicleProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop(5.0, sig=signal.SIGKILL)


def start_vehicle(remote_port: int, *args: str) -> VehicleProcess:
    """The bundled vehicle sending to ``remote_port`` (127.0.0.1), for a test that runs the
    bridge against it with ``--connect``; stop it with :meth:`VehicleProcess.stop`."""
    return VehicleProcess(*args, remote_port=remote_port)


class Client:
    """A pymavlink client on ``udpin:127.0.0.1:PORT`` (the vehicle's remote port)."""

    def __init__(
        self,
        port: int,
        *,
        source_system: int = 255,
        source_component: int = 190,
        signing_key: bytes | None = None,
    ) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}",
            source_system=source_system,
            source_component=source_component,
            dialect="ardupilotmega",
        )
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True)
        self.mav = self.conn.mav
        self.log: list[M.MAVLink_message] = []
        #: Integer parameters arrive byte-wise (PX4); set False for the ArduPilot profile (C-cast).
        self.bytewise = True

    def close(self) -> None:
        self.conn.close()

    def recv(self, timeout_s: float = 0.05) -> M.MAVLink_message | None:
        deadline = time.monotonic() + timeout_s
        while True:
            m = self.conn.recv_msg()
            if m is not None:
                if m.get_type() != "BAD_DATA":
                    self.log.append(m)
                    return m
                continue
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self.conn.select(min(left, 0.01))

    def wait(
        self,
        mtype: str | tuple[str, ...],
        timeout_s: float = 5.0,
        cond: Callable[[M.MAVLink_message], bool] | None = None,
    ) -> M.MAVLink_message:
        types = (mtype,) if isinstance(mtype, str) else mtype
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.recv(deadline - time.monotonic())
            if m is not None and m.get_type() in types and (cond is None or cond(m)):
                return m
        raise TimeoutError(f"no {types} within {timeout_s} s")

    def collect(self, duration_s: float) -> list[M.MAVLink_message]:
        out = []
        deadline = time.monotonic() + duration_s
        while time.monotonic() < deadline:
            m = self.recv(deadline - time.monotonic())
            if m is not None:
                out.append(m)
        return out

    def hello(self, timeout_s: float = 10.0) -> M.MAVLink_message:
        """Wait for the vehicle's first HEARTBEAT, then write one so it answers us."""
        hb = self.wait("HEARTBEAT", timeout_s)
        self.heartbeat()
        return hb

    def heartbeat(self) -> None:
        self.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def command(
        self,
        command: int,
        *params: float,
        target_system: int = 1,
        target_component: int = 1,
        timeout_s: float = 3.0,
    ) -> M.MAVLink_message:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.mav.command_long_send(target_system, target_component, command, 0, *p)
        return self.wait("COMMAND_ACK", timeout_s, cond=lambda m: m.command == command)

    def command_int(
        self,
        command: int,
        p1: float = 0,
        p2: float = 0,
        p3: float = 0,
        p4: float = 0,
        x: int = 0,
        y: int = 0,
        z: float = 0,
    ) -> M.MAVLink_message:
        self.mav.command_int_send(1, 1, 0, command, 0, 0, p1, p2, p3, p4, x, y, z)
        return self.wait("COMMAND_ACK", 3.0, cond=lambda m: m.command == command)

    def heartbeat_now(self) -> M.MAVLink_message:
        """REQUEST_MESSAGE(HEARTBEAT): the vehicle's state right now (no waiting for the 1 Hz one)."""
        ack = self.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HEARTBEAT)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        return self.wait("HEARTBEAT", 2.0)

    def set_mode_px4(self, custom_mode: int) -> int:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        return self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub).result

    def arm(self, arm: bool = True, force: bool = False) -> int:
        return self.command(
            M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0, 21196.0 if force else 0.0
        ).result

    def actuator(
        self,
        roll: float,
        pitch: float,
        yaw: float,
        throttle: float,
        *,
        target_system: int = 1,
        target_component: int = 1,
    ) -> None:
        self.mav.set_actuator_control_target_send(
            0, 0, target_system, target_component, [roll, pitch, yaw, throttle, 0.0, 0.0, 0.0, 0.0]
        )

    def rates(self, p: float, q: float, r: float, thrust: float, type_mask: int = 128) -> None:
        self.mav.set_attitude_target_send(0, 1, 1, type_mask, [1.0, 0.0, 0.0, 0.0], p, q, r, thrust)

    def value(self, name: str, timeout_s: float = 3.0) -> float:
        """A parameter's value, integers decoded (PX4 byte-wise, ArduPilot C-cast)."""
        return decoded(self.param(name, timeout_s), bytewise=self.bytewise)

    def param(self, name: str, timeout_s: float = 3.0) -> M.MAVLink_message:
        self.mav.param_request_read_send(1, 1, name.encode(), -1)
        return self.wait("PARAM_VALUE", timeout_s, cond=lambda m: m.param_id == name)

    def set_param(self, name: str, value: float, timeout_s: float = 3.0) -> M.MAVLink_message:
        self.mav.param_set_send(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
        return self.wait("PARAM_VALUE", timeout_s, cond=lambda m: m.param_id == name)

    def stream_actuator_for(self, duration_s: float, throttle: float = 0.0, rate_hz: float = 50.0) -> None:
        """Stream actuator setpoints in real time (proof of life) for ``duration_s``."""
        end = time.monotonic() + duration_s
        period = 1.0 / rate_hz
        while time.monotonic() < end:
            self.actuator(0.0, 0.0, 0.0, throttle)
            self.collect(period)

    def raw(self, data: bytes) -> None:
        """Send raw bytes from the client's socket to the vehicle."""
        self.conn.write(data)


class Lockstep:
    """Drive a ``--lockstep`` vehicle: one setpoint, then wait for the state group it answers with."""

    def __init__(self, client: Client, period_ms: int = 4) -> None:
        self.c = client
        self.period_ms = period_ms
        self.t_ms: int | None = None
        #: Every message received while stepping (in order).
        self.received: list[M.MAVLink_message] = []

    def _group(self, t_ms: int | None, timeout_s: float = 3.0) -> tuple[M.MAVLink_message, M.MAVLink_message]:
        att = lpn = None
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.c.recv(deadline - time.monotonic())
            if m is None:
                continue
            self.received.append(m)
            typ = m.get_type()
            if typ == "ATTITUDE" and (t_ms is None or m.time_boot_ms == t_ms):
                att = m
            elif typ == "LOCAL_POSITION_NED" and (t_ms is None or m.time_boot_ms == t_ms):
                lpn = m
            if att is not None and lpn is not None and att.time_boot_ms == lpn.time_boot_ms:
                self.t_ms = att.time_boot_ms
                return att, lpn
        raise TimeoutError(f"no state group for t={t_ms} ms")

    def start(self) -> tuple[M.MAVLink_message, M.MAVLink_message]:
        """Say hello, ask for LOCAL_POSITION_NED every period, return the initial state group."""
        self.c.hello()
        att, lpn = self._group(0)
        ack = self.c.command(
            M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, self.period_ms * 1000
        )
        assert ack.result == M.MAV_RESULT_ACCEPTED
        return att, lpn

    def step(self, send: Callable[[], None]) -> tuple[M.MAVLink_message, M.MAVLink_message]:
        assert self.t_ms is not None, "start() first"
        send()
        return self._group(self.t_ms + self.period_ms)

    def actuator(self, roll: float, pitch: float, yaw: float, throttle: float):
        return self.step(lambda: self.c.actuator(roll, pitch, yaw, throttle))

    def run(self, n: int, roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0, throttle: float = 0.0):
        """``n`` actuator periods; returns the list of state groups."""
        return [self.actuator(roll, pitch, yaw, throttle) for _ in range(n)]

    def offboard_and_arm(self) -> None:
        """Stream 1.04 s of idle setpoints, switch to OFFBOARD, arm (asserting each ACK)."""
        self.run(260)
        assert self.c.set_mode_px4(PX4_OFFBOARD) == M.MAV_RESULT_ACCEPTED
        assert self.c.arm() == M.MAV_RESULT_ACCEPTED


def finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


_INT_CODES = {M.MAV_PARAM_TYPE_INT32: "<i", M.MAV_PARAM_TYPE_INT16: "<h", M.MAV_PARAM_TYPE_UINT8: "<B"}


def decoded(msg: M.MAVLink_message, bytewise: bool = True) -> float:
    """A PARAM_VALUE's value: REAL32 as is, integers byte-wise (PX4) or C-cast (ArduPilot)."""
    code = _INT_CODES.get(msg.param_type)
    if code is None or not bytewise:
        return float(msg.param_value)
    raw = struct.pack("<f", msg.param_value)[: struct.calcsize(code)]
    return float(struct.unpack(code, raw)[0])


@pytest.fixture
def vehicle(tmp_path: Path) -> Iterator[Callable[..., tuple[VehicleProcess, Client]]]:
    """Factory: ``vehicle(*cli_args)`` starts a vehicle and a client; both are always stopped."""
    started: list[tuple[VehicleProcess, Client]] = []

    def start(
        *args: str, signing_key: bytes | None = None, stats: bool = True
    ) -> tuple[VehicleProcess, Client]:
        port = free_udp_port()
        client = Client(port, signing_key=signing_key)
        stats_path = tmp_path / f"stats{len(started)}.json" if stats else None
        try:
            proc = VehicleProcess(*args, remote_port=port, stats=stats_path)
        except Exception:
            client.close()
            raise
        started.append((proc, client))
        return proc, client

    try:
        yield start
    finally:
        for proc, client in started:
            with contextlib.suppress(Exception):
                proc.stop(5.0)
            client.close()
