"""A scripted PX4 / bundled vehicle on real UDP (127.0.0.1) for the bridge's handshake and loop tests."""

from __future__ import annotations

import os
import socket
import threading
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

from ucfas_mav.core.frames import quat_to_euler_zyx
from ucfas_mav.core.rigid_body import RigidBody
from ucfas_mav.mavlink.autopilot import (
    BUNDLED_PRODUCT_ID,
    BUNDLED_VENDOR_ID,
)
from ucfas_mav.mavlink.rate_inversion import PX4_DEFAULTS

mavlink = mavutil.mavlink


ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
TEMP = mavlink.MAV_RESULT_TEMPORARILY_REJECTED

PAPER = {
    "UCF_MASS": 0.625,
    "UCF_GRAVITY": 9.8,
    "UCF_IXX": 0.0019005,
    "UCF_IYY": 0.0019536,
    "UCF_IZZ": 0.0036894,
    "UCF_THR_MAX": 12.25,
    "UCF_TRQ_MAX_X": 0.5,
    "UCF_TRQ_MAX_Y": 0.5,
    "UCF_TRQ_MAX_Z": 0.5,
    "SIM_LOCKSTEP": 1.0,
}
PAPER["MPC_THR_HOVER"] = 0.625 * 9.8 / 12.25
#: What a PX4 (v1.14+) reports of its allocation geometry (quad_x, CA_ROTOR*), read for rates-thrust.
PX4_ROTORS = {
    f"CA_ROTOR{i}_{k}": v
    for i, (px, py, km) in enumerate(((0.12, 0.12, 0.05), (-0.12, -0.12, 0.05), (0.12, -0.12, -0.05),
                                      (-0.12, 0.12, -0.05)))
    for k, v in (("PX", px), ("PY", py), ("KM", km), ("CT", 6.5))
} | PX4_DEFAULTS | {"CA_ROTOR_COUNT": 4.0, "IMU_GYRO_RATEMAX": 400.0}


class FakeVehicle:
    """A scripted PX4-like lockstep vehicle (system 1, component 1) on 127.0.0.1.

    Args:
        client_port: where it sends (the bridge's udpin port).
        arm_result / offboard_result: MAV_RESULT to answer, or None to never answer.
        offboard_needs_stream_s: TEMPORARILY_REJECTED until setpoints streamed this long.
        bundled: report the bundled vehicle's AUTOPILOT_VERSION ids.
        stop_after_steps: stop answering (like a killed vehicle) after this many setpoints.
        px4_rate_loop: report PX4 v1.14+'s rate-loop and allocation parameters (else: none, as
            PX4 v1.13 and earlier, whose loop the bridge does not model).
        pause_at_step, pause_s: hang for ``pause_s`` wall seconds at that setpoint.
        pause_every_steps: hang for ``pause_s`` again every this many setpoints after it.
    """

    def __init__(
        self,
        client_port: int,
        *,
        arm_result: int | None = ACCEPTED,
        offboard_result: int | None = ACCEPTED,
        offboard_needs_stream_s: float = 1.0,
        bundled: bool = True,
        stop_after_steps: int | None = None,
        pause_at_step: int | None = None,
        pause_s: float = 0.0,
        pause_every_steps: int | None = None,
        period_s: float = 0.004,
        px4_rate_loop: bool = False,
    ) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.client = ("127.0.0.1", client_port)
        self.mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        self.arm_result = arm_result
        self.offboard_result = offboard_result
        self.needs_stream_s = offboard_needs_stream_s
        self.bundled = bundled
        self.stop_after = stop_after_steps
        self.pause_at = pause_at_step
        self.pause_s = pause_s
        self.pause_every = pause_every_steps
        self.period_s = period_s
        self.params = dict(PAPER) if bundled or not px4_rate_loop else dict(PAPER) | PX4_ROTORS
        self.body = RigidBody(0.625, (0.0019005, 0.0019536, 0.0036894), 9.8)
        self.t_us = 0
        self.steps = 0
        self.armed = False
        self.custom_mode = 0
        self.first_stream_t: float | None = None
        self.commands: list[tuple[int, float]] = []
        self.setpoints: list[tuple[float, ...]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()

    def _send(self, msg: object) -> None:
        self.sock.sendto(msg.pack(self.mav), self.client)  # type: ignore[attr-defined]

    def _heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
        )
        self._send(
            self.mav.heartbeat_encode(
                mavlink.MAV_TYPE_QUADROTOR,
                mavlink.MAV_AUTOPILOT_PX4,
                base,
                self.custom_mode,
                mavlink.MAV_STATE_STANDBY,
            )
        )

    def _state(self) -> None:
        st = self.body.state
        roll, pitch, yaw = quat_to_euler_zyx(st.quat_frd_to_ned)
        ms = self.t_us // 1000
        self._send(self.mav.attitude_encode(ms, roll, pitch, yaw, *st.rates_frd_radps))
        self._send(self.mav.local_position_ned_encode(ms, *st.position_ned_m, *st.velocity_ned_mps))

    def _ack(self, cmd: int, result: int | None) -> None:
        if result is not None:
            self._send(self.mav.command_ack_encode(cmd, result))

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.2
                self._heartbeat()
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            self.client = addr
            for m in self.mav.parse_buffer(data) or []:
                self._handle(m)

    def _handle(self, m: object) -> None:
        t = m.get_type()  # type: ignore[attr-defined]
        if t == "COMMAND_LONG":
            cmd = m.command  # type: ignore[attr-defined]
            self.commands.append((cmd, m.param1))  # type: ignore[attr-defined]
            if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
                self._ack(cmd, ACCEPTED)
                if int(m.param1) == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:  # type: ignore[attr-defined]
                    vendor, product = (BUNDLED_VENDOR_ID, BUNDLED_PRODUCT_ID) if self.bundled else (0, 0)
                    self._send(
                        self.mav.autopilot_version_encode(
                            0, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, vendor, product, 0, [0] * 18
                        )
                    )
                elif int(m.param1) == mavlink.MAVLINK_MSG_ID_ATTITUDE:  # type: ignore[attr-defined]
                    self._state()
            elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                self._ack(cmd, ACCEPTED)
            elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
                streamed = (
                    self.first_stream_t is not None
                    and self.t_us * 1e-6 - self.first_stream_t >= self.needs_stream_s
                )
                result = self.offboard_result if streamed or self.offboard_result != ACCEPTED else TEMP
                if result == ACCEPTED:
                    self.custom_mode = int(m.param2) << 16  # type: ignore[attr-defined]
                self._ack(cmd, result)
            elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                result = self.arm_result if m.param1 == 1 else ACCEPTED  # type: ignore[attr-defined]
                if result == ACCEPTED:
                    self.armed = m.param1 == 1  # type: ignore[attr-defined]
                self._ack(cmd, result)
            else:
                self._ack(cmd, mavlink.MAV_RESULT_UNSUPPORTED)
        elif t == "PARAM_REQUEST_READ":
            name = m.param_id  # type: ignore[attr-defined]
            if name in self.params:
                self._send(
                    self.mav.param_value_encode(
                        name.encode(), self.params[name], mavlink.MAV_PARAM_TYPE_REAL32, len(self.params), 0
                    )
                )
        elif t in ("SET_ACTUATOR_CONTROL_TARGET", "SET_ATTITUDE_TARGET"):
            if self.stop_after is not None and self.steps >= self.stop_after:
                return
            if self.pause_at is not None and self.steps == self.pause_at:
                self.pause_at = self.steps + self.pause_every if self.pause_every else None
                time.sleep(self.pause_s)  # hung: everything queues up meanwhile
            if self.first_stream_t is None:
                self.first_stream_t = self.t_us * 1e-6
            if t == "SET_ACTUATOR_CONTROL_TARGET":
                c = m.controls  # type: ignore[attr-defined]
                self.setpoints.append(tuple(c[:4]))
                thrust = c[3] * self.params["UCF_THR_MAX"]
                torque = tuple(c[i] * 0.5 for i in range(3))
            else:  # ideal rate loop: the torque that reaches the commanded rates in one period
                assert m.type_mask == 128  # type: ignore[attr-defined]
                w_cmd = (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate)  # type: ignore[attr-defined]
                self.setpoints.append((*w_cmd, m.thrust))  # type: ignore[attr-defined]
                thrust = m.thrust * self.params["UCF_THR_MAX"]  # type: ignore[attr-defined]
                p, q, r = self.body.state.rates_frd_radps
                jx, jy, jz = 0.0019005, 0.0019536, 0.0036894
                gyro = ((jz - jy) * q * r, (jx - jz) * p * r, (jy - jx) * p * q)
                torque = tuple(
                    j * (wc - w) / self.period_s + g
                    for j, wc, w, g in zip((jx, jy, jz), w_cmd, (p, q, r), gyro)
                )
            if not self.armed:
                thrust, torque = 0.0, (0.0, 0.0, 0.0)
            for _ in range(4):
                self.body.step(self.period_s / 4, thrust, torque)  # type: ignore[arg-type]
                st = self.body.state
                if st.position_ned_m[2] > 0.0:  # ground
                    st.position_ned_m = (st.position_ned_m[0], st.position_ned_m[1], 0.0)
                    st.velocity_ned_mps = (0.0, 0.0, 0.0)
                    st.rates_frd_radps = (0.0, 0.0, 0.0)
                    st.quat_frd_to_ned = (1.0, 0.0, 0.0, 0.0)
            self.t_us += round(self.period_s * 1e6)
            self.steps += 1
            self._state()
