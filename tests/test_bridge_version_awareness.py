"""thrust-torque is refused, naming rates-thrust, where the autopilot ignores SET_ACTUATOR_CONTROL_TARGET."""

from __future__ import annotations

from ucfas_mav.flight.session import px4_version, thrust_torque_refusal
from ucfas_mav.mavlink.autopilot import Flavor, VehicleIdentity


def _ident(flavor: Flavor, bundled: bool = False, version: int | None = None) -> VehicleIdentity:
    autopilot = 12 if flavor is Flavor.PX4 else 3
    return VehicleIdentity(1, 1, flavor, bundled, autopilot, 2, flight_sw_version=version)


def test_px4_versions_decode_from_flight_sw_version() -> None:
    assert px4_version((1 << 24) | (14 << 16) | (3 << 8) | 0xFF) == (1, 14, 3)
    assert px4_version(0) is None and px4_version(None) is None


def test_refusals_name_rates_thrust() -> None:
    v114 = (1 << 24) | (14 << 16) | 0xFF
    v117 = (1 << 24) | (17 << 16) | (1 << 8) | 0xFF
    v113 = (1 << 24) | (13 << 16) | (3 << 8) | 0xFF
    for ident in (_ident(Flavor.PX4, version=v114), _ident(Flavor.PX4, version=v117), _ident(Flavor.PX4)):
        msg = thrust_torque_refusal(ident)
        assert msg is not None and "PX4 v1.14 and later" in msg and "--output-mode rates-thrust" in msg
    assert "v1.17.1" in (thrust_torque_refusal(_ident(Flavor.PX4, version=v117)) or "")
    ap = thrust_torque_refusal(_ident(Flavor.ARDUPILOT))
    assert ap is not None and "ArduPilot" in ap and "--output-mode rates-thrust" in ap
    old = thrust_torque_refusal(_ident(Flavor.PX4, version=v113))
    assert old is not None and "v1.13" in old and "rates-thrust" in old
    # The bundled vehicle's own identity keeps the thrust/torque path, whatever version it reports.
    assert thrust_torque_refusal(_ident(Flavor.PX4, bundled=True, version=v117)) is None
