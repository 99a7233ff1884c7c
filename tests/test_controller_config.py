"""to_config()/from_config(): JSON round trip rebuilds the controller bit-identically; bad configs refused."""

from __future__ import annotations

import json
import math
import random

import pytest

from ucfas_mav.control.ucfas import ControllerConfigError, IntegralAction, UCFASController
from ucfas_mav.core.gains import GainDesignError, UCFASGains
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.types import ReferenceSample, VehicleState

ODD_PARAMS = VehicleParams(
    mass_kg=0.1 + 0.2,  # 0.30000000000000004
    gravity_mps2=9.80665,
    inertia_kgm2=(1 / 3 * 1e-2, 2 / 7 * 1e-2, math.pi * 1e-3),
    thrust_min_n=0.0,
    thrust_max_n=11.1,
    torque_max_nm=(0.123456789, 0.2, 0.3),
)
ODD_GAINS = UCFASGains.from_poles(
    z=[-1 / 3, -7.1], yaw=[-2.2 + 0.7j, -2.2 - 0.7j], x=[-1.1, -2.3, -3.7, -5.9]
)


def _cases(n: int, seed: int):
    rng = random.Random(seed)
    for k in range(n):

        def v(a: float) -> tuple[float, float, float]:
            return (rng.uniform(-a, a), rng.uniform(-a, a), rng.uniform(-a, a))

        st = VehicleState(
            0.004 * k,
            v(0.5),
            v(0.5),
            (rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-3, 3)),
            v(0.5),
        )
        yield st, ReferenceSample(st.time_s, v(0.5), v(0.5), v(0.5), v(0.5), v(0.5), rng.uniform(-3, 3))


@pytest.mark.parametrize(
    "make",
    [
        lambda: UCFASController(VehicleParams.paper()),
        lambda: UCFASController(ODD_PARAMS, ODD_GAINS, kinematics="as-printed"),
        lambda: UCFASController(
            ODD_PARAMS,
            ODD_GAINS,
            integral=IntegralAction.augment(ODD_GAINS, -1 / 3, z_limit_mps2=0.7),
            attitude_limit_rad=1.1,
            u0_floor_mps2=0.3,
            fallback_kp_radps2=10.1,
            fallback_kd_radps=3.3,
        ),
    ],
    ids=["paper", "odd-printed", "odd-integral"],
)
def test_json_round_trip_is_bit_identical(make) -> None:
    a = make()
    text = json.dumps(a.to_config())
    b = UCFASController.from_config(json.loads(text))
    assert b.to_config() == a.to_config()
    assert json.dumps(b.to_config()) == text
    assert b.name == a.name and b.kinematics == a.kinematics
    assert repr(b) == repr(a) and "UCFASController(" in repr(a)
    for st, ref in _cases(300, 4):
        oa, ob = a.compute(st, ref), b.compute(st, ref)
        assert oa.command == ob.command  # exact float equality
        assert oa.limits == ob.limits
        assert oa.diagnostics == ob.diagnostics


def test_config_is_plain_json_data() -> None:
    cfg = UCFASController(ODD_PARAMS, ODD_GAINS, integral=IntegralAction()).to_config()
    assert cfg["type"] == "UCFASController" and cfg["version"] == 1
    assert cfg["params"]["mass_kg"] == 0.1 + 0.2
    assert json.loads(json.dumps(cfg)) == cfg


def _good() -> dict:
    return UCFASController(VehicleParams.paper(), integral=IntegralAction()).to_config()


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda c: c.update(type="Other"), "not a UCFASController"),
        (lambda c: c.update(version=2), "version"),
        (lambda c: c.update(extra=1), "unknown controller config key"),
        (lambda c: c.pop("gains"), "missing controller config key"),
        (lambda c: c["params"].update(mass_kg=-1.0), "mass_kg"),
        (lambda c: c["gains"].update(z=[1.0, -9.0]), "Hurwitz"),
        (lambda c: c["gains"].update(x=[1.0, 2.0]), "4 numbers"),
        (lambda c: c.update(kinematics="xyz"), "kinematics"),
        (lambda c: c.update(attitude_limit_rad=2.0), "below pi/2"),
        (lambda c: c.update(u0_floor_mps2=-1.0), "u0_floor"),
        (lambda c: c.update(fallback_kd_radps="x"), "fallback_kd"),
        (lambda c: c["integral"].update(bogus=1), "unknown integral key"),
        (lambda c: c["integral"].update(max_dt_s=0.0), "max_dt_s"),
        (lambda c: c.update(integral=[1, 2]), "integral must be a mapping"),
    ],
)
def test_bad_configs_are_clear_errors(mutate, match: str) -> None:
    cfg = _good()
    mutate(cfg)
    with pytest.raises(ControllerConfigError, match=match):
        UCFASController.from_config(cfg)


def test_from_config_rejects_non_mapping() -> None:
    with pytest.raises(ControllerConfigError, match="mapping"):
        UCFASController.from_config([1, 2])  # type: ignore[arg-type]


def test_constructor_validation() -> None:
    p = VehicleParams.paper()
    with pytest.raises(ControllerConfigError, match="kinematics"):
        UCFASController(p, kinematics="zxy")  # type: ignore[arg-type]
    with pytest.raises(GainDesignError, match="Hurwitz"):
        UCFASController(p, UCFASGains(z=(20.0, -9.0), yaw=(20, 9), x=(1, 4, 6, 4), y=(1, 4, 6, 4)))
    with pytest.raises(ControllerConfigError, match="VehicleParams"):
        UCFASController({"mass_kg": 1.0})  # type: ignore[arg-type]
    with pytest.raises(ControllerConfigError, match="attitude_limit_rad"):
        UCFASController(p, attitude_limit_rad=math.nan)
    assert UCFASController(p).u0_floor_mps2 == pytest.approx(0.05 * p.gravity_mps2)
