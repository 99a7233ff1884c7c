"""The aerodynamic model (ucfas_mav.core.aerodynamics) and its use in both plants."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from sim_vehicle.config import VehicleConfig
from sim_vehicle.plant import Plant
from sim_vehicle.rotors import QuadXRotors
from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core.aerodynamics import (
    AeroCoefficients,
    Aerodynamics,
    QuadXGeometry,
    ground_effect_factor,
)
from ucfas_mav.core.frames import quat_rotate
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.reference.trajectories import Hover
from ucfas_mav.simulation import Scenario, simulate

GEOM = QuadXGeometry()
COEF = AeroCoefficients(
    rotor_drag_coeff_kgprad=7.47e-5,
    rotor_inflow_coeff_kgprad=1.46e-4,
    translational_lift_coeff_kgpm=4.5e-4,
    parasitic_drag_coeff_kgpm=(0.005, 0.006, 0.01),
)
AERO = Aerodynamics(GEOM, COEF)
A = 0.17 / math.sqrt(2.0)
AERO_FIELDS = dict(
    rotor_drag_coeff_kgprad=7.47e-5,
    rotor_inflow_coeff_kgprad=1.46e-4,
    translational_lift_coeff_kgpm=4.5e-4,
    parasitic_drag_coeff_kgpm=(0.005, 0.005, 0.01),
)


def _rotorpy_flu(v_flu, w_flu, speeds, coef: AeroCoefficients, geom: QuadXGeometry):
    """RotorPy's compute_body_wrench (aero part, no flapping) in its own FLU frame, with numpy."""
    kd, kz = coef.rotor_drag_coeff_kgprad, coef.rotor_inflow_coeff_kgprad
    kh = coef.translational_lift_coeff_kgpm
    v = np.asarray(v_flu, float)
    w = np.asarray(w_flu, float)
    force = -np.linalg.norm(v) * np.diag(coef.parasitic_drag_coeff_kgpm) @ v
    moment = np.zeros(3)
    for r_frd, wi in zip(geom.rotor_positions_frd_m, speeds):
        r = np.array([r_frd[0], -r_frd[1], -r_frd[2]])  # FRD -> FLU
        local = v + np.cross(w, r)
        h = -wi * np.diag([kd, kd, kz]) @ local
        lift = np.array([0.0, 0.0, kh * (local[0] ** 2 + local[1] ** 2)])
        force = force + h + lift
        moment = moment + np.cross(r, h + lift)
    return force, moment


def _flu(v):
    return (v[0], -v[1], -v[2])


def test_zero_airspeed_and_rates_give_the_ideal_model_exactly() -> None:
    assert AERO.wrench((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (700.0, 710.0, 690.0, 705.0)) == (
        (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    ideal = Aerodynamics(GEOM, AeroCoefficients())
    assert ideal.is_ideal
    zero = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert ideal.wrench((3.0, -2.0, 1.0), (1.0, 2.0, 3.0), (700.0,) * 4, 0.01) == zero


def test_hand_computed_forward_flight() -> None:
    """2 m/s airspeed along FRD x, no rotation, rotors at 700, 710, 690, 705 rad/s."""
    speeds = (700.0, 710.0, 690.0, 705.0)
    kd, kh = COEF.rotor_drag_coeff_kgprad, COEF.translational_lift_coeff_kgpm
    (fx, fy, fz), (mx, my, mz) = AERO.wrench((2.0, 0.0, 0.0), (0.0, 0.0, 0.0), speeds)
    assert fx == pytest.approx(-kd * sum(speeds) * 2.0 - 0.005 * 2.0 * 2.0, rel=1e-14)
    assert fy == 0.0
    # translational lift: 4 rotors x k_h V^2 upward (-z FRD); no inflow term without axial airspeed
    assert fz == pytest.approx(-4.0 * kh * 4.0, rel=1e-14)
    # equal lift on every rotor: no roll/pitch moment; yaw from the H-forces: sum(-y_i H_xi)
    assert mx == pytest.approx(0.0, abs=1e-18) and my == pytest.approx(0.0, abs=1e-18)
    ys = (A, -A, -A, A)
    assert mz == pytest.approx(sum(-y * (-kd * w * 2.0) for y, w in zip(ys, speeds)), rel=1e-12)


def test_roll_rate_is_damped_by_the_inflow() -> None:
    """p > 0 moves the right rotors down (axial airspeed +p y_i): they gain thrust, the left ones
    lose it, dM_x/dp = -k_z a^2 sum(w_i)."""
    speeds = (700.0, 710.0, 690.0, 705.0)
    _, (mx, my, mz) = AERO.wrench((0.0, 0.0, 0.0), (0.5, 0.0, 0.0), speeds)
    kz, kh = COEF.rotor_inflow_coeff_kgprad, COEF.translational_lift_coeff_kgpm
    assert mx == pytest.approx(-kz * A * A * sum(speeds) * 0.5, rel=1e-12)
    # pitch: -x_i times the same forces; no in-plane local airspeed from p, so no lift and no yaw
    xs = (A, -A, A, -A)
    ys = (A, -A, -A, A)
    assert my == pytest.approx(sum(x * kz * w * y * 0.5 for x, y, w in zip(xs, ys, speeds)), rel=1e-12)
    assert mz == 0.0
    assert kh > 0


def test_matches_rotorpy_in_its_flu_frame() -> None:
    rng = random.Random(4)
    coef = AeroCoefficients(7e-5, 1.5e-4, 4e-4, (0.004, 0.006, 0.011))
    aero = Aerodynamics(GEOM, coef)
    for _ in range(50):
        v = tuple(rng.uniform(-6.0, 6.0) for _ in range(3))
        w = tuple(rng.uniform(-4.0, 4.0) for _ in range(3))
        speeds = tuple(rng.uniform(100.0, 1100.0) for _ in range(4))
        f, m = aero.wrench(v, w, speeds)
        f_ref, m_ref = _rotorpy_flu(_flu(v), _flu(w), speeds, coef, GEOM)
        assert _flu(f) == pytest.approx(tuple(f_ref), rel=1e-10, abs=1e-15)
        assert _flu(m) == pytest.approx(tuple(m_ref), rel=1e-10, abs=1e-15)


def test_jacobians_against_finite_differences() -> None:
    """Around hover (no frame drag: |v| v is not differentiable at 0), d F / d v = -sum w_i diag(k_d, k_d,
    k_z) and d M / d w = -sum w_i a^2 diag(k_z, k_z, 2 k_d); away from it the full Jacobian."""
    aero = Aerodynamics(GEOM, AeroCoefficients(7.47e-5, 1.46e-4, 4.5e-4))
    w0 = 714.0
    speeds = (w0,) * 4
    kd, kz = 7.47e-5, 1.46e-4
    eps = 1e-6
    jac_v = np.zeros((3, 3))
    jac_w = np.zeros((3, 3))
    for j in range(3):
        d = [0.0, 0.0, 0.0]
        d[j] = eps
        fp, _ = aero.wrench(tuple(d), (0.0, 0.0, 0.0), speeds)
        fm, _ = aero.wrench(tuple(-x for x in d), (0.0, 0.0, 0.0), speeds)
        jac_v[:, j] = (np.array(fp) - np.array(fm)) / (2 * eps)
        _, mp = aero.wrench((0.0, 0.0, 0.0), tuple(d), speeds)
        _, mm = aero.wrench((0.0, 0.0, 0.0), tuple(-x for x in d), speeds)
        jac_w[:, j] = (np.array(mp) - np.array(mm)) / (2 * eps)
    np.testing.assert_allclose(jac_v, -4 * w0 * np.diag([kd, kd, kz]), rtol=1e-6, atol=1e-12)
    # roll/pitch: inflow damping; yaw: the tangential H-forces, each at distance sqrt(2) a
    np.testing.assert_allclose(jac_w, -4 * w0 * A * A * np.diag([kz, kz, 2 * kd]), rtol=1e-6, atol=1e-12)
    # Away from zero the frame drag is differentiable: compare the full Jacobian with a numerical one
    # of the independent FLU implementation.
    v0 = np.array([2.0, -1.0, 0.5])
    speeds2 = (650.0, 720.0, 700.0, 760.0)
    for j in range(3):
        d = np.zeros(3)
        d[j] = eps
        fp, _ = AERO.wrench(tuple(v0 + d), (0.3, -0.2, 0.1), speeds2)
        fm, _ = AERO.wrench(tuple(v0 - d), (0.3, -0.2, 0.1), speeds2)
        num = (np.array(fp) - np.array(fm)) / (2 * eps)
        speed = np.linalg.norm(v0)
        c = np.array(COEF.parasitic_drag_coeff_kgpm)
        drag_jac = -(c[:, None] * (speed * np.eye(3) + np.outer(v0, v0) / speed))
        lu = v0[0] - 0.1 * np.array([A, -A, -A, A])
        lv = v0[1] + 0.1 * np.array([A, -A, A, -A])
        lift_jac = np.zeros(3)
        lift_jac[0] = -2 * COEF.translational_lift_coeff_kgpm * lu.sum()
        lift_jac[1] = -2 * COEF.translational_lift_coeff_kgpm * lv.sum()
        k_diag = [COEF.rotor_drag_coeff_kgprad] * 2 + [COEF.rotor_inflow_coeff_kgprad]
        ana = -sum(speeds2) * np.diag(k_diag)[:, j]
        ana = ana + drag_jac[:, j]
        ana[2] += lift_jac[j]
        np.testing.assert_allclose(num, ana, rtol=1e-6, atol=1e-10)


def test_ground_effect_factor() -> None:
    r = 0.1
    assert ground_effect_factor(math.inf, r) == 1.0
    assert ground_effect_factor(0.3, 0.0) == 1.0
    assert ground_effect_factor(r, r) == pytest.approx(1.0 / (1.0 - 1.0 / 16.0), rel=1e-15)
    assert ground_effect_factor(2.0, r) == pytest.approx(1.0 / (1.0 - (0.1 / 8.0) ** 2), rel=1e-15)
    cap = 4.0 / 3.0
    for h in (0.05, 0.02, 0.0, -1.0):
        assert ground_effect_factor(h, r) == pytest.approx(cap, rel=1e-15)
    assert ground_effect_factor(0.05 + 1e-9, r) == pytest.approx(cap, rel=1e-7)
    aero = Aerodynamics(GEOM, AeroCoefficients(ground_effect_rotor_radius_m=r))
    f, m = aero.wrench((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (700.0,) * 4, r)
    assert f[2] == pytest.approx(-(16.0 / 15.0 - 1.0) * 4 * 3e-6 * 700.0**2, rel=1e-12)
    assert f[:2] == (0.0, 0.0) and m == (0.0, 0.0, 0.0)


def test_inverse_mix_matches_the_vehicle_allocation() -> None:
    rotors = QuadXRotors(VehicleConfig())
    rng = random.Random(1)
    for _ in range(20):
        cmd = (rng.uniform(4.0, 9.0), rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2),
               rng.uniform(-0.03, 0.03))
        alloc = rotors.allocate(*cmd)
        assert rotors.last_saturation == 0
        assert GEOM.rotor_thrusts_n(cmd[0], cmd[1:]) == pytest.approx(alloc, rel=1e-12)
        speeds = GEOM.rotor_speeds_radps(cmd[0], cmd[1:])
        assert rotors.wrench(tuple(3e-6 * w * w for w in speeds)) == pytest.approx(cmd, rel=1e-9, abs=1e-12)


# --- the bundled vehicle's plant ----------------------------------------------------------------


def _hover_plant(cfg: VehicleConfig) -> Plant:
    p = Plant(cfg)
    p.reset((0.0, 0.0, -5.0))
    return p


def test_plant_without_airspeed_is_the_ideal_plant() -> None:
    cfg = VehicleConfig().with_(**AERO_FIELDS)
    aero, ideal = _hover_plant(cfg), _hover_plant(VehicleConfig())
    for _ in range(2000):
        aero.step(0.001, cfg.weight_n, (0.0, 0.0, 0.0))
        ideal.step(0.001, cfg.weight_n, (0.0, 0.0, 0.0))
    assert aero.state().position_ned_m == pytest.approx(ideal.state().position_ned_m, abs=1e-12)
    assert aero.state().quat_frd_to_ned == pytest.approx(ideal.state().quat_frd_to_ned, abs=1e-12)
    assert max(abs(f) for f in aero.aero_force_ned_n) < 1e-12


def test_plant_aero_force_is_the_model_at_the_airspeed_and_blows_downwind() -> None:
    cfg = VehicleConfig().with_(wind_ned_mps=(2.0, 0.0, 0.0), **AERO_FIELDS)
    p = _hover_plant(cfg)
    p.reset((0.0, 0.0, -5.0), yaw_rad=0.7)
    p.step(0.001, cfg.weight_n, (0.0, 0.0, 0.0))
    # Evaluated at the start of the step: at rest, level, yaw 0.7, rotors at the hover speed.
    q = (math.cos(0.35), 0.0, 0.0, math.sin(0.35))
    air_frd = quat_rotate((q[0], 0.0, 0.0, -q[3]), (-2.0, 0.0, 0.0))
    f_frd, m_frd = Aerodynamics(cfg.rotor_geometry(), cfg.aero_coefficients()).wrench(
        air_frd, (0.0, 0.0, 0.0), p.rotor_speeds_radps)
    assert p.aero_force_ned_n == pytest.approx(quat_rotate(q, f_frd), rel=1e-12)
    assert p.aero_moment_frd_nm == pytest.approx(m_frd, abs=1e-15)
    assert p.aero_force_ned_n[0] > 0.4 * 2.0 * 0.2  # ~0.21 N/(m/s) of rotor drag, downwind
    for _ in range(500):
        p.step(0.001, cfg.weight_n, (0.0, 0.0, 0.0))
    assert p.velocity_ned_mps[0] > 0.1
    # The accelerometer sees the aerodynamic force.
    assert p.specific_force_frd_mps2 != pytest.approx(_hover_plant(VehicleConfig()).specific_force_frd_mps2)


def test_ground_effect_lifts_a_hovering_vehicle_near_the_ground() -> None:
    cfg = VehicleConfig().with_(ground_effect_rotor_radius_m=0.1)
    p = Plant(cfg)
    p.reset((0.0, 0.0, -0.1))
    p.step(0.001, cfg.weight_n, (0.0, 0.0, 0.0))
    assert p.aero_force_ned_n[2] == pytest.approx(-(16.0 / 15.0 - 1.0) * cfg.weight_n, rel=1e-9)
    high = Plant(cfg)
    high.reset((0.0, 0.0, -10.0))
    high.step(0.001, cfg.weight_n, (0.0, 0.0, 0.0))
    assert abs(high.aero_force_ned_n[2]) < 1e-4 * cfg.weight_n


def test_default_and_realistic_profiles() -> None:
    assert Plant(VehicleConfig.profile("default"))._aero is None
    r = VehicleConfig.profile("realistic")
    assert not r.aero_coefficients().is_ideal and r.ground_effect_rotor_radius_m > 0


# --- the in-process plant --------------------------------------------------------------------


def _hover_run(scenario: Scenario):
    params = VehicleParams.paper()
    return simulate(UCFASController(params), Hover(position_ned_m=(0.0, 0.0, -2.0), duration_s=6.0), params,
                    scenario=scenario)


def test_in_process_plant_without_airspeed_is_ideal() -> None:
    ideal = _hover_run(Scenario())
    aero = _hover_run(Scenario(**AERO_FIELDS))
    np.testing.assert_allclose(aero.position_ned_m, ideal.position_ned_m, atol=1e-12)
    np.testing.assert_allclose(aero.euler_rad, ideal.euler_rad, atol=1e-12)


def test_in_process_wind_through_the_aerodynamics_pushes_downwind() -> None:
    run = _hover_run(Scenario(wind_ned_mps=(0.0, 2.0, 0.0), **AERO_FIELDS))
    assert not run.divergence
    err = run.position_error_ned_m[-1]
    # the UC-FAS steady error lies downwind (east), a few centimetres
    assert err[1] > 1e-3 and abs(err[0]) < 0.2 * err[1]
    with pytest.raises(ValueError, match="aerodynamic"):
        Scenario(wind_ned_mps=(1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="parasitic"):
        Scenario(parasitic_drag_coeff_kgpm=(0.0, -1.0, 0.0))
