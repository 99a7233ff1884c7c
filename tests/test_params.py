"""Vehicle parameters: the paper's preset, TOML round trip, clear errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from ucfas_mav.core.params import ParamsError, VehicleParams


def test_paper_preset() -> None:
    p = VehicleParams.paper()
    assert p.mass_kg == 0.625 and p.gravity_mps2 == 9.8
    assert p.inertia_kgm2 == (0.0019005, 0.0019536, 0.0036894)
    assert (p.thrust_min_n, p.thrust_max_n) == (-100.0, 100.0)
    assert p.torque_max_nm == (0.5, 0.5, 0.5)


def test_toml_round_trip(tmp_path: Path) -> None:
    p = VehicleParams.paper().with_(mass_kg=0.7, thrust_min_n=0.0, thrust_max_n=16.0)
    f = tmp_path / "v.toml"
    p.save_toml(f)
    assert VehicleParams.load_toml(f) == p
    f.write_text("[vehicle]\n" + f.read_text())
    assert VehicleParams.load_toml(f) == p


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"mass_kg": -1.0}, "mass_kg"),
        ({"mass_kg": float("nan")}, "mass_kg"),
        ({"inertia_kgm2": (0.1, 0.0, 0.1)}, "inertia"),
        ({"torque_max_nm": (0.1, float("inf"), 0.1)}, "torque_max"),
        ({"thrust_min_n": 200.0}, "thrust_max_n"),
        ({"thrust_max_n": 5.0}, "weight"),
        ({"mass_kg": True}, "mass_kg"),
        ({"inertia_kgm2": (0.001, 0.001, 0.003)}, "triangle"),
        ({"inertia_kgm2": (0.001, True, 0.001)}, "inertia"),
        ({"torque_max_nm": "abc"}, "torque_max"),
    ],
)
def test_bad_values_are_refused(change: dict, message: str) -> None:
    with pytest.raises(ParamsError, match=message):
        VehicleParams.paper().with_(**change)


def test_bad_files(tmp_path: Path) -> None:
    with pytest.raises(ParamsError, match="no such"):
        VehicleParams.load_toml(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("mass_kg = [")
    with pytest.raises(ParamsError, match="not valid TOML"):
        VehicleParams.load_toml(bad)
    extra = tmp_path / "extra.toml"
    extra.write_text('mass_kg = 1.0\ncolour = "red"\n')
    with pytest.raises(ParamsError, match="unknown"):
        VehicleParams.load_toml(extra)
    missing = tmp_path / "missing_keys.toml"
    missing.write_text("mass_kg = 1.0\n")
    with pytest.raises(ParamsError, match="missing"):
        VehicleParams.load_toml(missing)
