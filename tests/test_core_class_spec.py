"""Class specs ("module:QualName") in logs: written by one function, imported back only from
allowed packages (a log file must not make the reader import arbitrary code)."""

from __future__ import annotations

import pytest

from ucfas_mav.control.state_filter import StateFilterError, VelocityFilteredController
from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core.class_spec import class_spec, import_controller_class
from ucfas_mav.log.replay import ReplayError, _import_class


class _RefusedError(Exception):
    pass


def test_a_spec_round_trips_to_the_class() -> None:
    spec = class_spec(UCFASController)
    assert spec == "ucfas_mav.control.ucfas:UCFASController"
    assert import_controller_class(spec, ("ucfas_mav.",), _RefusedError) is UCFASController
    assert _import_class(spec) is UCFASController


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("os:system", r"is outside ucfas_mav\.control\."),
        ("ucfas_mav.control.ucfas", "not of the form"),
        (":UCFASController", "not of the form"),
        ("ucfas_mav.control.nonexistent:X", "cannot import"),
        ("ucfas_mav.control.ucfas:NoSuchClass", "cannot import"),
        ("ucfas_mav.control.ucfas:discrete_gains", "not a controller class"),
        ("ucfas_mav.control.observer:DisturbanceObserver", "not a controller class"),
    ],
)
def test_bad_specs_raise_the_callers_error(spec: str, words: str) -> None:
    with pytest.raises(_RefusedError, match=words):
        import_controller_class(spec, ("ucfas_mav.control.",), _RefusedError)


def test_replay_and_the_velocity_filter_refuse_in_their_own_terms() -> None:
    with pytest.raises(ReplayError, match="pass the controller to verify_log instead"):
        _import_class("os.path:join")
    good = _filtered_config(UCFASController(_params()))
    assert good["inner_class"] == "ucfas_mav.control.ucfas:UCFASController"
    assert isinstance(VelocityFilteredController.from_config(good), VelocityFilteredController)
    with pytest.raises(StateFilterError, match=r"is outside ucfas_mav\.control\."):
        VelocityFilteredController.from_config(dict(good, inner_class="ucfas_mav.log.replay:ReplayError"))


def _params():
    from ucfas_mav.core.params import VehicleParams

    return VehicleParams.paper()


def _filtered_config(inner: UCFASController) -> dict:
    from ucfas_mav.control.state_filter import ConsistentVelocity

    return VelocityFilteredController(inner, ConsistentVelocity(pole_radps=-10.0)).to_config()
