"""Flight supervision: envelope checks with their persistence times."""

from __future__ import annotations

import math

import pytest

from ucfas_mav.core.types import FlightPhase, ReferenceSample, VehicleState
from ucfas_mav.flight.supervision import FlightEnvelope, FlightSupervisor, on_ground, tilt_rad

ENV = FlightEnvelope()


def _state(t: float, z: float = -3.0, roll: float = 0.0, pitch: float = 0.0, x: float = 0.0) -> VehicleState:
    return VehicleState(t, (x, 0.0, z), (0.0, 0.0, 0.0), (roll, pitch, 0.0), (0.0, 0.0, 0.0))


def _ref(t: float, z: float = -3.0) -> ReferenceSample:
    return ReferenceSample(t, (0.0, 0.0, z))


def test_tilt_is_the_body_z_angle() -> None:
    assert tilt_rad((0.3, 0.0, 1.0)) == pytest.approx(0.3)
    assert tilt_rad((0.0, -0.4, 0.0)) == pytest.approx(0.4)
    assert tilt_rad((math.pi, 0.0, 0.0)) == pytest.approx(math.pi)  # upside down
    assert tilt_rad((0.5, 0.5, 0.0)) == pytest.approx(math.acos(math.cos(0.5) ** 2))


@pytest.mark.parametrize(
    ("state_kw", "ref_z", "phase", "needle"),
    [
        ({"roll": math.radians(70)}, -3.0, FlightPhase.TAKEOFF, "tilt 70 deg"),
        ({"z": -130.0}, -130.0, FlightPhase.TRACK, "altitude 130.0 m"),
        ({"x": 3.5}, -3.0, FlightPhase.HOLD, "tracking error 3.50 m"),
        ({"z": -0.05}, -3.0, FlightPhase.TRACK, "on the ground during TRACK"),
    ],
)
def test_violation_must_persist(state_kw: dict, ref_z: float, phase: FlightPhase, needle: str) -> None:
    sup = FlightSupervisor(ENV, 0.0)
    hold = ENV.ground_s if "ground" in needle else ENV.violation_s
    t = 0.0
    while t < hold - 1e-9:
        assert sup.check(phase, _state(t, **state_kw), _ref(t, ref_z)) is None
        t += 0.004
    why = sup.check(phase, _state(t + 0.004, **state_kw), _ref(t, ref_z))
    assert why is not None and needle in why
    # one good state resets the timer
    sup2 = FlightSupervisor(ENV, 0.0)
    for k in range(200):
        bad = k % 50 != 0
        s = _state(k * 0.004, **state_kw) if bad else _state(k * 0.004)
        assert sup2.check(phase, s, _ref(k * 0.004, ref_z if bad else -3.0)) is None


def test_not_supervised_outside_the_flight_and_nominal_passes() -> None:
    sup = FlightSupervisor(ENV, 0.0)
    for k in range(500):
        assert sup.check(FlightPhase.PREFLIGHT, _state(k * 0.004, roll=3.0), _ref(0.0)) is None
        assert sup.check(FlightPhase.TRACK, _state(k * 0.004, roll=0.5), _ref(k * 0.004)) is None


def test_on_ground_and_bad_envelopes() -> None:
    assert on_ground(_state(0.0, z=0.1, roll=1.5), 0.0)
    assert not on_ground(_state(0.0, z=-1.5), 0.0)
    for bad in ({"max_tilt_rad": 0.0}, {"max_altitude_m": math.nan}, {"max_tilt_rad": 4.0}, {"ground_s": -1}):
        with pytest.raises(ValueError, match="flight envelope"):
            FlightEnvelope(**bad)
