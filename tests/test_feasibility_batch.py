"""The batched simulation equals the scalar controller and plant, vehicle by vehicle, step by step."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core.frames import quat_to_euler_zyx
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.rigid_body import RigidBody, RigidBodyState
from ucfas_mav.core.types import VehicleState
from ucfas_mav.feasibility.batch import BatchUCFAS, simulate_batch
from ucfas_mav.feasibility.sweep import BUNDLED_VEHICLE as BUNDLED
from ucfas_mav.reference.trajectories import make_trajectory
from ucfas_mav.simulation import Scenario, simulate


def test_one_step_equals_scalar_controller_and_plant():
    """From the same states (random, including guard cases), one control step and one RK4 step agree."""
    rng = np.random.default_rng(5)
    n = 300
    params = [VehicleParams.paper() if i % 2 else BUNDLED for i in range(n)]
    traj = make_trajectory("spiral")
    ref = traj.sample(3.7)
    pos = np.array(ref.position_ned_m) + rng.normal(size=(n, 3)) * 2.0
    vel = rng.normal(size=(n, 3)) * 2.0
    euler = rng.normal(size=(n, 3)) * np.array([0.6, 0.6, 2.0])
    euler[:20, 0] = 1.55  # attitude guard
    rates = rng.normal(size=(n, 3)) * 2.0
    pos[20:30, 2] = ref.position_ned_m[2] - 3.0  # far too high: u0 guard
    batch = BatchUCFAS(params)
    cols = lambda a: tuple(a[:, k] for k in range(3))  # noqa: E731
    thrust, tx, ty, tz, limits = batch.compute(cols(euler), cols(pos), cols(vel), cols(rates), ref, 3.7)
    guards = 0
    for i in range(n):
        out = UCFASController(params[i]).compute(
            VehicleState(3.7, tuple(pos[i]), tuple(vel[i]), tuple(euler[i]), tuple(rates[i])), ref
        )
        c = out.command
        assert thrust[i] == pytest.approx(c.thrust_n, rel=1e-12, abs=1e-12)
        for a, b in zip((tx[i], ty[i], tz[i]), c.torque_frd_nm):
            assert a == pytest.approx(b, rel=1e-12, abs=1e-12)
        assert int(limits[i]) == int(out.limits)
        guards += int(out.limits) >= 32
    assert guards >= 30
    # one plant step through simulate_batch's RK4 against RigidBody.step: run one control period
    sc = [
        Scenario(
            initial_position_error_ned_m=tuple(rng.normal(size=3)),
            initial_rates_error_frd_radps=tuple(rng.normal(size=3)),
        )
        for _ in range(8)
    ]
    res = simulate_batch(traj, params[:8], sc, duration_s=2 / 250, record=True)
    for i in range(8):
        s0 = res.states[0, i]
        body = RigidBody(
            params[i].mass_kg,
            params[i].inertia_kgm2,
            params[i].gravity_mps2,
            RigidBodyState(tuple(s0[0:3]), tuple(s0[3:6]), tuple(s0[6:10]), tuple(s0[10:13])),
        )
        cmd = res.commands[0, i]
        st = body.step(1 / 250, float(cmd[0]), tuple(cmd[1:4]))
        got = res.states[1, i]
        want = np.array([*st.position_ned_m, *st.velocity_ned_mps, *st.quat_frd_to_ned, *st.rates_frd_radps])
        assert np.max(np.abs(got - want)) <= 1e-12


def test_runs_equal_scalar_simulation():
    """Whole runs with per-vehicle parameters, mismatch, lag, wind, gusts and starts follow simulate()."""
    p = VehicleParams.paper()
    traj = make_trajectory("spiral")
    scs = [
        Scenario(),
        Scenario(
            mass_scale=1.1,
            inertia_scale=(1.2, 0.9, 1.0),
            thrust_scale=0.95,
            torque_scale=1.05,
            motor_time_constant_s=0.02,
            drag_nspm=0.1,
            wind_ned_mps=(2.0, -1.0, 0.0),
            gust_std_mps=0.5,
            seed=3,
            initial_position_error_ned_m=(1.0, -0.5, 0.3),
        ),
        Scenario(
            start="rest", initial_position_error_ned_m=(3.0, 0.0, 0.0), initial_euler_error_rad=(0, 0, 1.0)
        ),
        Scenario(initial_euler_error_rad=(1.6, 0.0, 0.0)),
    ]
    pars = [p, BUNDLED, BUNDLED, p]
    res = simulate_batch(traj, pars, scs, duration_s=2.0, record=True, physics_substeps=2)
    for i, sc in enumerate(scs):
        s = simulate(UCFASController(pars[i]), traj, pars[i], duration_s=2.0, scenario=sc, physics_substeps=2)
        n = s.steps
        assert n == res.steps and not s.divergence and not res.diverged[i]
        st = res.states[:n, i]
        eul = np.array([quat_to_euler_zyx(tuple(q)) for q in st[:, 6:10]])
        assert np.max(np.abs(st[:, 0:3] - s.position_ned_m)) < 1e-11
        assert np.max(np.abs(st[:, 3:6] - s.velocity_ned_mps)) < 1e-11
        assert np.max(np.abs(st[:, 10:13] - s.rates_frd_radps)) < 1e-10
        assert np.max(np.abs(np.sin(eul - s.euler_rad))) < 1e-11


def test_divergence_and_metrics():
    traj = make_trajectory("hover")
    scs = [Scenario(), Scenario(initial_position_error_ned_m=(60.0, 0.0, 0.0))]
    res = simulate_batch(traj, [VehicleParams.paper()] * 2, scs, duration_s=1.0, settle_s=0.5)
    assert not res.diverged[0] and res.diverged[1] and res.divergence_time_s[1] == 0.0
    assert res.position_rms_m[0] < 1e-9 and math.isnan(res.position_rms_m[1])
    with pytest.raises(ValueError, match="latency"):
        simulate_batch(traj, [VehicleParams.paper()], [Scenario(latency_steps=1)], duration_s=0.1)
