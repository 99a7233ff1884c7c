"""``RigidBodyState.vehicle_state``: what a controller is given of a body's state."""

from __future__ import annotations

import math

import pytest

from ucfas_mav.core.frames import euler_zyx_to_quat
from ucfas_mav.core.rigid_body import RigidBodyState
from ucfas_mav.core.types import VehicleState


def test_vehicle_state_carries_the_state_with_euler_angles() -> None:
    q = euler_zyx_to_quat(0.2, -0.3, 2.9)
    body = RigidBodyState((1.0, 2.0, -3.0), (0.1, -0.2, 0.3), q, (0.4, 0.5, -0.6))
    s = body.vehicle_state(12.5)
    assert isinstance(s, VehicleState)
    assert s.time_s == 12.5
    assert s.position_ned_m == (1.0, 2.0, -3.0) and s.velocity_ned_mps == (0.1, -0.2, 0.3)
    assert s.rates_frd_radps == (0.4, 0.5, -0.6)
    assert s.euler_rad == pytest.approx((0.2, -0.3, 2.9), abs=1e-12)
    # past +-pi the yaw comes back wrapped
    body.quat_frd_to_ned = euler_zyx_to_quat(0.0, 0.0, 3.5)
    assert body.vehicle_state(0.0).euler_rad[2] == pytest.approx(3.5 - 2.0 * math.pi, abs=1e-12)
