"""The flight session: open_session starts the bundled vehicle (or opens --connect), identifies it and
configures it the way fly and bench --mavlink both fly it (real subprocess, real UDP)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

from sim_vehicle.config import VehicleConfig
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.flight.session import FlightSession, open_session
from ucfas_mav.mavlink.autopilot import HandshakeError
from ucfas_mav.mavlink.link import LinkError
from ucfas_mav.mavlink.setpoints import OutputMode, ThrustTorqueEncoder


def _f32(v: float) -> float:
    return float(np.float32(v))


def test_bundled_session_reads_the_vehicles_scales_and_takes_the_users_model(tmp_path: Path) -> None:
    """With a user's model (as ``fly --config`` and ``bench --mavlink`` give one), mass and inertia
    are the user's; the actuator scales are the vehicle's own, read over PARAM."""
    nominal = VehicleConfig()
    cfg = nominal.with_(mass_kg=0.7, rotor_thrust_coeff_nps2=nominal.rotor_thrust_coeff_nps2 * 0.9)
    path = tmp_path / "vehicle.toml"
    cfg.save_toml(path)
    user = VehicleParams.paper()
    frames: list[str] = []
    with open_session(vehicle_args=("--config", str(path))) as fs:
        assert isinstance(fs, FlightSession) and fs.vehicle is not None
        assert fs.url == f"udpin:127.0.0.1:{fs.link.local_port}"
        fs.link.tap = lambda direction, raw, t_ns, msg: frames.append(getattr(msg, "msgname", "?"))
        with pytest.raises(HandshakeError, match="before identify"):
            fs.configure(rate_hz=250.0)
        ident = fs.identify(15.0)
        assert ident.bundled and fs.identity is ident
        s = fs.configure(rate_hz=250.0, user_params=user)
        proc = fs.vehicle.proc
    assert proc.poll() is not None  # closing the session stopped the vehicle
    assert "HEARTBEAT" in frames and "PARAM_VALUE" in frames  # the tap saw the handshake from its start
    assert s.mode is OutputMode.THRUST_TORQUE and isinstance(s.encoder, ThrustTorqueEncoder)
    assert s.params.mass_kg == user.mass_kg and s.params.inertia_kgm2 == user.inertia_kgm2
    assert s.params.thrust_max_n == pytest.approx(_f32(cfg.max_thrust_n), rel=1e-7)
    assert s.params.thrust_max_n == pytest.approx(0.9 * VehicleConfig().max_thrust_n, rel=1e-6)
    assert s.params.torque_max_nm == pytest.approx(tuple(_f32(v) for v in cfg.max_torque_nm), rel=1e-7)
    assert s.setup.lockstep and s.setup.period_us == 4000
    assert s.setup.params["UCF_MASS"] == pytest.approx(0.7)


def test_session_errors_are_clear() -> None:
    with pytest.raises(LinkError):
        open_session("udpin:300.0.0.1:1")
    with open_session("udpin:127.0.0.1:0") as fs:
        assert fs.vehicle is None and fs.url == "udpin:127.0.0.1:0"
        with pytest.raises(HandshakeError, match="no heartbeat"):
            fs.identify(0.3)
        with pytest.raises(HandshakeError, match="before configure"):
            fs.bridge(None, None)
