"""The position-consistent velocity (ucfas_mav.control.state_filter) and its controller wrapper."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sim_vehicle.config import VehicleConfig
from sim_vehicle.plant import Plant
from ucfas_mav.control.factory import ControllerChoiceError, make_controller
from ucfas_mav.control.state_filter import (
    ConsistentVelocity,
    ConsistentVelocityFilter,
    StateFilterError,
    VelocityFilteredController,
)
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.types import ReferenceSample, VehicleState
from ucfas_mav.reference.trajectories import make_trajectory

H = 0.004
PARAMS = VehicleParams.paper()


def test_the_filter_pole_is_exp_pole_h_exactly():
    # a constant velocity error the position does not share: c -> -b at exactly exp(pole h) per step
    f = ConsistentVelocityFilter(ConsistentVelocity(pole_radps=-10.0))
    b = (0.02, -0.01, 0.005)
    r = math.exp(-10.0 * H)
    for k in range(200):
        out = f.update(k * H, (1.0, 2.0, -3.0), b)
        if k >= 1:  # moves from the second step on
            for i in range(3):
                expected = -b[i] * (1.0 - r ** (k - 1))
                assert f.correction_ned_mps[i] == pytest.approx(expected, rel=1e-9, abs=1e-15)
                assert out[i] == pytest.approx(b[i] + f.correction_ned_mps[i], abs=1e-15)
    assert max(abs(x) for x in out) < 1e-3 * max(abs(x) for x in b)  # the biased velocity is removed


def test_a_consistent_state_passes_unchanged():
    # Simpson is exact up to a quartic position: the filter adds nothing to an exact state
    f = ConsistentVelocityFilter()
    c = np.array([[0.3, -0.2, 0.1, 0.05, 0.01], [1.0, 0.5, -0.3, 0.02, -0.004],
                  [-2.0, 0.1, 0.2, -0.03, 0.002]])
    for k in range(300):
        t = k * H
        p = tuple(float(np.polyval(row[::-1], t)) for row in c)
        v = tuple(float(np.polyval(np.polyder(row[::-1]), t)) for row in c)
        out = f.update(t, p, v)
        assert np.allclose(out, v, rtol=0, atol=1e-11)
    assert max(abs(x) for x in f.correction_ned_mps) < 1e-11


def test_the_bundled_spiral_keeps_its_nominal_accuracy_with_the_filter():
    from ucfas_mav.simulation import simulate

    traj = make_trajectory("spiral", duration_s=20.0)
    plain = simulate(make_controller("ucfas-dob", PARAMS), traj, PARAMS).metrics(settle_s=5.0).position_rms_m
    filt = make_controller("ucfas-dob", PARAMS, poles_text="velocity-filter=-10")
    filtered = simulate(filt, traj, PARAMS).metrics(settle_s=5.0).position_rms_m
    assert filtered <= 5e-8
    assert abs(filtered - plain) <= 1e-3 * plain


def test_jumps_gaps_and_bad_input_are_bounded():
    cfg = ConsistentVelocity(pole_radps=-10.0, max_inconsistency_mps=1.0, max_correction_mps=0.5)
    f = ConsistentVelocityFilter(cfg)
    alpha = 1.0 - math.exp(-10.0 * H)
    for k in range(2):
        f.update(k * H, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    f.update(2 * H, (0.5, 0.0, 0.0), (0.0, 0.0, 0.0))  # a navigation-filter position reset: 0.5 m in a step
    assert 0.0 < f.correction_ned_mps[0] <= alpha * 1.0 + 1e-15
    for k in range(3, 2000):  # a sustained inconsistency saturates at the correction band
        f.update(k * H, (k * 10.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        assert abs(f.correction_ned_mps[0]) <= 0.5
    assert f.correction_ned_mps[0] == pytest.approx(0.5)
    held = f.correction_ned_mps
    assert f.update(1999 * H, (0.0, 0.0, 0.0), (0.1, 0.0, 0.0)) is not None  # time not advancing: held
    assert f.correction_ned_mps == held
    assert f.update(2000 * H + 5.0, (0.0, 0.0, 0.0), (0.1, 0.0, 0.0)) == pytest.approx((0.6, 0.0, 0.0))  # gap
    assert f.correction_ned_mps == held
    assert f.update(math.nan, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) is None
    assert f.update(3000 * H, (0.0, math.inf, 0.0), (0.0, 0.0, 0.0)) is None
    assert f.correction_ned_mps == held
    f.reset()
    assert f.correction_ned_mps == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("bad", [{"pole_radps": 1.0}, {"pole_radps": 0.0}, {"pole_radps": math.nan},
                                 {"pole_radps": "x"}, {"max_correction_mps": 0.0}, {"max_dt_s": -1.0}])
def test_bad_configurations_are_refused(bad):
    with pytest.raises(StateFilterError):
        ConsistentVelocity(**bad)
    with pytest.raises(StateFilterError):
        ConsistentVelocity.from_dict({"nonsense": 1.0})


@pytest.mark.parametrize("poles", ["velocity-filter=2", "velocity-filter=-1+2j", "velocity-filter=-1,-2"])
def test_fly_poles_for_the_filter_are_checked(poles):
    with pytest.raises(ControllerChoiceError):
        make_controller("ucfas-dob", PARAMS, poles_text=poles)


def _states(n: int) -> list[VehicleState]:
    rng = np.random.default_rng(3)
    out = []
    for k in range(n):
        e = rng.normal(0.0, 1e-3, 12)
        out.append(VehicleState(k * H, (e[0], e[1], -1.0 + e[2]), (e[3] + 0.01, e[4], e[5]),
                                (e[6], e[7], e[8]), (e[9], e[10], e[11])))
    return out


@pytest.mark.parametrize("name", ["ucfas", "ucfas-integral", "ucfas-dob", "geometric", "cascade"])
def test_every_controller_takes_the_filter_and_replays_bit_identically(name):
    c = make_controller(name, PARAMS, poles_text="velocity-filter=-8")
    assert isinstance(c, VelocityFilteredController) and c.config.pole_radps == -8.0
    assert c.name == c.inner.name
    twin = type(c).from_config(json.loads(json.dumps(c.to_config())))
    ref = ReferenceSample(0.0, (0.0, 0.0, -1.0))
    c.reset()
    twin.reset()
    for s in _states(60):
        a, b = c.compute(s, ref), twin.compute(s, ref)
        assert a.command == b.command and a.limits == b.limits
    c.reset()
    bad = VehicleState(1.0, (math.nan, 0.0, -1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    out = c.compute(bad, ref)  # never raises; the inner guard answers
    assert all(math.isfinite(x) for x in (out.command.thrust_n, *out.command.torque_frd_nm))


def test_a_recorded_config_cannot_name_an_arbitrary_class():
    c = make_controller("ucfas", PARAMS, poles_text="velocity-filter=-10")
    cfg = c.to_config()
    with pytest.raises(StateFilterError):
        VelocityFilteredController.from_config({**cfg, "inner_class": "os:system"})
    with pytest.raises(StateFilterError):
        VelocityFilteredController.from_config({**cfg, "extra": 1})


def test_the_gains_file_can_carry_the_filter(tmp_path):
    p = tmp_path / "gains.toml"
    p.write_text("[velocity_filter]\npole_radps = -6.0\n")
    c = make_controller("geometric", PARAMS, gains_path=p)
    assert isinstance(c, VelocityFilteredController) and c.config.pole_radps == -6.0


def _fly_biased_velocity(poles: str | None) -> float:
    """The ideal bundled vehicle's physics, the state published with a slow velocity error
    its position does not share (as a navigation filter's): true position RMS after 5 s [m]."""
    plant = Plant(VehicleConfig())
    traj = make_trajectory("spiral", duration_s=15.0)
    ref0 = traj.sample(0.0)
    plant.reset(ref0.position_ned_m, ref0.yaw_rad)
    ctl = make_controller("ucfas-dob", PARAMS, poles_text=poles)
    err = []
    for k in range(round(15.0 / H)):
        st = plant.state()
        t = k * H
        bias = (0.01 * math.sin(0.6 * t), 0.01 * math.cos(0.4 * t), 0.005)
        v = tuple(st.velocity_ned_mps[i] + bias[i] for i in range(3))
        ref = traj.sample(t)
        out = ctl.compute(VehicleState(t, st.position_ned_m, v, st.euler_rad, st.rates_frd_radps), ref)
        if t >= 5.0:
            err.append(np.subtract(st.position_ned_m, ref.position_ned_m))
        for _ in range(4):
            plant.step(H / 4, out.command.thrust_n, out.command.torque_frd_nm)
    return float(np.sqrt(np.mean(np.sum(np.square(err), axis=1))))


def test_the_filter_removes_a_slow_velocity_error_from_the_tracking():
    unfiltered = _fly_biased_velocity(None)
    filtered = _fly_biased_velocity("velocity-filter=-10")
    assert unfiltered > 1e-3  # the biased velocity costs millimetres
    assert filtered < 0.05 * unfiltered
