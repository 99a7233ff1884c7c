"""The derived input box keeps thrust and torques inside the vehicle's limits on its assumption set."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ucfas_mav.core.kinematics import body_rates, thrust_from_u0, torque_from_ubar
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.feasibility.bounds import BoundsError, derive_bounds

BUNDLED = VehicleParams(mass_kg=0.625, gravity_mps2=9.8, inertia_kgm2=(0.0019005, 0.0019536, 0.0036894),
                        thrust_min_n=0.0, thrust_max_n=14.52, torque_max_nm=(0.736, 0.736, 0.098))


@pytest.mark.parametrize("params", [VehicleParams.paper(), BUNDLED], ids=["paper", "bundled"])
def test_box_implies_actuator_limits(params):
    b = derive_bounds(params, tilt_max_rad=math.radians(35.0), euler_rate_max_radps=3.0)
    rng = np.random.default_rng(0)
    worst_t = 0.0
    worst_q = np.zeros(3)
    for k in range(4000):
        # corners of the box are the worst cases: sample them often
        corner = k % 2 == 0
        def pick(lim, corner=corner):
            return lim * (rng.choice([-1.0, 1.0]) if corner else rng.uniform(-1.0, 1.0))
        phi, theta = pick(b.tilt_max_rad), pick(b.tilt_max_rad)
        er = (pick(b.euler_rate_max_radps), pick(b.euler_rate_max_radps), pick(b.euler_rate_max_radps))
        rates = body_rates(phi, theta, er)
        ubar = (pick(b.u2_max_radps2[0]), pick(b.u2_max_radps2[1]), pick(b.u1_max_radps2))
        tau = np.abs(torque_from_ubar(phi, theta, rates, ubar, params.inertia_kgm2))
        worst_q = np.maximum(worst_q, tau / np.asarray(params.torque_max_nm))
        lo, hi = b.u0_min_mps2, b.u0_max_mps2
        u0 = rng.choice([lo, hi]) if corner else rng.uniform(lo, hi)
        t = thrust_from_u0(u0, phi, theta, params.mass_kg)
        assert params.thrust_min_n <= t <= params.thrust_max_n * (1 + 1e-12)
        worst_t = max(worst_t, t / params.thrust_max_n)
    assert np.all(worst_q <= 1.0 + 1e-12)
    # and the box is not absurdly small: the worst corner uses a good part of some axis
    assert worst_q.max() > 0.5
    assert worst_t > 0.99


def test_motor_lag_bounds_and_refusals():
    p = BUNDLED
    ideal = derive_bounds(p)
    assert math.isinf(ideal.u0_dot_max_mps3) and math.isinf(ideal.u0_ddot_max_mps4)
    lag = derive_bounds(p, motor_time_constant_s=0.025, euler_rate_max_radps=2.0)
    assert 0 < lag.u0_dot_max_mps3 < 14.52 / 0.625 / 0.025
    assert lag.u0_ddot_max_mps4 > 0
    with pytest.raises(BoundsError, match="torque budget"):
        derive_bounds(p, euler_rate_max_radps=40.0)
    with pytest.raises(BoundsError, match="tilt"):
        derive_bounds(p.with_(thrust_max_n=7.0), tilt_max_rad=math.radians(60.0))
    with pytest.raises(BoundsError):
        derive_bounds(p, tilt_max_rad=2.0)
    assert ideal.to_dict()["u0_dot_max_mps3"] == "inf"
