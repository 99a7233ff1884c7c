"""MAVSDK (PyPI ``mavsdk``, the native MAVSDK library in process) drives the bundled vehicle as its
examples drive PX4: a real ``sim-vehicle`` subprocess on real UDP ports.

``mavsdk`` 4.x binds the C++ MAVSDK through ctypes (no mavsdk_server, no gRPC port); the
vehicle sends to a free UDP port that MAVSDK listens on (``udpin://127.0.0.1:PORT``).
"""

from __future__ import annotations

import asyncio
import subprocess
import sys
from collections.abc import AsyncIterator, Iterator
from contextlib import asynccontextmanager, contextmanager
from typing import Any

import pytest
from conftest import REPO, free_udp_port
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.offboard import AttitudeRate
from mavsdk.plugins.telemetry import FlightMode


@contextmanager
def _vehicle(*args: str) -> Iterator[tuple[int, subprocess.Popen[str]]]:
    port = free_udp_port()
    cmd = [sys.executable, "-m", "sim_vehicle", "--bind-port", "0", "--remote-port", str(port), *args]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and "listening" in proc.stdout.readline()
        yield port, proc
    finally:
        proc.terminate()
        try:
            proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()


@asynccontextmanager
async def _drone(port: int) -> AsyncIterator[dict[str, Any]]:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await mavsdk.first_autopilot(timeout_s=10.0)
        assert system is not None, "MAVSDK found no autopilot"
        yield {
            "telemetry": TelemetryAsync(system),
            "action": ActionAsync(system),
            "offboard": OffboardAsync(system),
            "param": ParamAsync(system),
        }


async def _first(gen: AsyncIterator[Any], cond: Any = None, timeout_s: float = 10.0) -> Any:
    async def take() -> Any:
        async for item in gen:
            if cond is None or cond(item):
                return item
        raise AssertionError("stream ended")

    return await asyncio.wait_for(take(), timeout_s)


def test_mavsdk_telemetry_health_battery_and_params() -> None:
    async def run(port: int) -> None:
        async with _drone(port) as d:
            tel, par = d["telemetry"], d["param"]
            health = await _first(tel.subscribe_health(), lambda h: h.is_armable)
            assert health.is_global_position_ok and health.is_home_position_ok
            bat = await _first(tel.subscribe_battery())
            assert 12.0 < bat.voltage_v < 12.2 and bat.remaining_percent == pytest.approx(100.0, abs=0.5)
            assert await asyncio.wait_for(par.get_param_int("MAV_SYS_ID"), 10) == 1
            assert await asyncio.wait_for(par.get_param_float("COM_OF_LOSS_T"), 10) == 1.0
            await asyncio.wait_for(par.set_param_float("COM_OF_LOSS_T", 0.8), 10)
            assert await asyncio.wait_for(par.get_param_float("COM_OF_LOSS_T"), 10) == pytest.approx(0.8)
            pos = await _first(tel.subscribe_position())
            assert pos.latitude_deg == pytest.approx(47.397742) and pos.relative_altitude_m == 0.0

    with _vehicle("--quiet") as (port, _):
        asyncio.run(asyncio.wait_for(run(port), 60))


@pytest.mark.slow
def test_mavsdk_arm_takeoff_offboard_attitude_rate_land() -> None:
    """MAVSDK's offboard_attitude_rate example flow: arm, takeoff, one set_attitude_rate then
    offboard.start() at once, fly on rates, offboard.stop(), land, disarm after touchdown."""

    async def run(port: int) -> None:
        async with _drone(port) as d:
            tel, act, off = d["telemetry"], d["action"], d["offboard"]
            await _first(tel.subscribe_health(), lambda h: h.is_armable)
            await asyncio.wait_for(act.set_takeoff_altitude(2.0), 10)
            await asyncio.wait_for(act.arm(), 10)
            await asyncio.wait_for(act.takeoff(), 10)
            await _first(tel.subscribe_position(), lambda p: p.relative_altitude_m > 1.9, 20)
            # The example's order: one setpoint, then start (PX4 needs no longer stream).
            await asyncio.wait_for(off.set_attitude_rate(AttitudeRate(0.0, 0.0, 30.0, 0.45)), 10)
            await asyncio.wait_for(off.start(), 10)
            assert await _first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD)
            await asyncio.sleep(0.5)  # the rate loop's transient
            a1 = await _first(tel.subscribe_attitude_euler())
            await asyncio.sleep(1.5)
            att = await _first(tel.subscribe_attitude_euler())
            # Yaw rate from the vehicle's own timestamps (the host may be loaded).
            dt_s = (att.timestamp_us - a1.timestamp_us) * 1e-6
            rate = ((att.yaw_deg - a1.yaw_deg + 180.0) % 360.0 - 180.0) / dt_s
            assert dt_s > 1.0 and rate == pytest.approx(30.0, rel=0.1)
            assert abs(att.roll_deg) < 1.0 and abs(att.pitch_deg) < 1.0
            bat = await _first(tel.subscribe_battery(), timeout_s=5)
            assert 5.0 < bat.current_battery_a < 12.0 and bat.voltage_v < 12.0  # hovering: ~8 A, sag
            await asyncio.wait_for(off.stop(), 10)
            await asyncio.wait_for(act.land(), 10)
            await _first(tel.subscribe_in_air(), lambda a: not a, 30)
            await _first(tel.subscribe_armed(), lambda a: not a, 10)
            # After the landing it can be armed again at once (PX4's mode after disarm).
            await _first(tel.subscribe_health(), lambda h: h.is_armable)
            await asyncio.wait_for(act.arm(), 10)
            await asyncio.wait_for(act.disarm(), 10)

    with _vehicle() as (port, proc):
        asyncio.run(asyncio.wait_for(run(port), 80))
        proc.terminate()
        _, err = proc.communicate(timeout=10)
    events = [line.split(": ", 2)[-1] for line in err.splitlines() if " s: " in line]
    assert "mode OFFBOARD: requested" in events and "disarmed: landed" in events
    assert not any("lost" in e for e in events), events
