"""UC-FAS with the disturbance observer: the combined closed loop is the designed UC-FAS loop plus
the observer's own poles. Checked in continuous time with the plant: the nonlinear rigid body (NED/FRD,
Z-Y-X Euler angles), the controller's law evaluated at the observer's estimate, and the continuous
observer of ucfas_mav.control.observer, linearised by central differences at a hover."""

from __future__ import annotations

import math

import numpy as np

from ucfas_mav.control.observer import DisturbanceObserver, continuous_gains
from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core.gains import UCFASGains
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.types import ReferenceSample, VehicleState

P = VehicleParams.paper()
TRANS = (-11.0, -13.0, -17.0)
ROT = (-19.0, -23.0, -29.0)


def _rot(phi: float, th: float, psi: float) -> np.ndarray:
    cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(th), math.sin(th)
    cs, ss = math.cos(psi), math.sin(psi)
    return np.array([
        [ct * cs, sf * st * cs - cf * ss, cf * st * cs + sf * ss],
        [ct * ss, sf * st * ss + cf * cs, cf * st * ss - sf * cs],
        [-st, sf * ct, cf * ct],
    ])


def _loop(ctl: UCFASController, ref: ReferenceSample, gains_t: tuple, gains_r: tuple,
          force_accel: np.ndarray = np.zeros(3), torque_accel: np.ndarray = np.zeros(3)):  # noqa: B008
    m, g = P.mass_kg, P.gravity_mps2
    jv = np.array(P.inertia_kgm2)

    def model_accel(x: np.ndarray, thrust: float, torque: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        phi, th, psi = x[6:9]
        om = x[9:12]
        a = np.array([0.0, 0.0, g]) - thrust / m * _rot(phi, th, psi)[:, 2]
        w = (torque - np.cross(om, jv * om)) / jv
        return a, w

    def f(x: np.ndarray) -> np.ndarray:
        pos, vel, eul, om = x[0:3], x[3:6], x[6:9], x[9:12]
        vh, d, d1, wh, dw, dw1 = x[12:15], x[15:18], x[18:21], x[21:24], x[24:27], x[27:30]
        ctl._obs_inject = (*d, *d1, *dw)
        try:
            out = ctl._compute(VehicleState(0.0, tuple(pos), tuple(vel), tuple(eul), tuple(om)), ref)
        finally:
            ctl._obs_inject = None
        assert int(out.limits) == 0
        thrust, torque = out.command.thrust_n, np.array(out.command.torque_frd_nm)
        a, w = model_accel(x, thrust, torque)
        phi, th, _ = eul
        p, q, r = om
        eul_dot = np.array([
            p + math.tan(th) * (math.sin(phi) * q + math.cos(phi) * r),
            math.cos(phi) * q - math.sin(phi) * r,
            (math.sin(phi) * q + math.cos(phi) * r) / math.cos(th),
        ])
        k0, k1, k2 = gains_t
        c0, c1, c2 = gains_r
        ev, ew = vel - vh, om - wh
        return np.concatenate([
            vel, a + force_accel, eul_dot, w + torque_accel,  # the plant, with the disturbance
            a + d + k2 * ev, d1 + k1 * ev, k0 * ev,  # translational observer
            w + dw + c2 * ew, dw1 + c1 * ew, c0 * ew,  # rotational observer
        ])

    return f


def test_combined_loop_eigenvalues_are_ucfas_poles_plus_observer_poles() -> None:
    gains = UCFASGains.from_poles(z=[-4, -5], yaw=[-3, -6], x=[-5, -6, -7, -8], y=[-2, -3.5, -4.5, -9])
    ctl = UCFASController(P, gains, observer=DisturbanceObserver(translation_poles=TRANS, rotation_poles=ROT))
    ref = ReferenceSample(0.0, (1.0, -2.0, -3.0), yaw_rad=0.4)
    x0 = np.zeros(30)
    x0[0:3] = ref.position_ned_m
    x0[8] = ref.yaw_rad
    f = _loop(ctl, ref, continuous_gains(TRANS), continuous_gains(ROT))
    assert np.max(np.abs(f(x0))) < 1e-9  # an equilibrium
    eps = 1e-6
    jac = np.empty((30, 30))
    for i in range(30):
        dx = np.zeros(30)
        dx[i] = eps
        jac[:, i] = (f(x0 + dx) - f(x0 - dx)) / (2 * eps)
    got = np.sort(np.linalg.eigvals(jac).real)
    designed = [-4, -5, -3, -6, -5, -6, -7, -8, -2, -3.5, -4.5, -9, *TRANS * 3, *ROT * 3]
    assert np.allclose(np.linalg.eigvals(jac).imag, 0.0, atol=1e-4)
    assert np.allclose(got, np.sort(designed), rtol=1e-5, atol=1e-5)


def test_observer_poles_change_only_the_observer_eigenvalues() -> None:
    ctl = UCFASController(P, observer=DisturbanceObserver(translation_poles=(-7, -8, -9), rotation_poles=ROT))
    ref = ReferenceSample(0.0, (0.0, 0.0, -2.0))
    x0 = np.zeros(30)
    x0[0:3] = ref.position_ned_m
    f = _loop(ctl, ref, continuous_gains((-7, -8, -9)), continuous_gains(ROT))
    eps = 1e-6
    jac = np.column_stack([(f(x0 + eps * e) - f(x0 - eps * e)) / (2 * eps) for e in np.eye(30)])
    got = np.sort(np.linalg.eigvals(jac).real)
    paper = [-4, -5, -4, -5, *([-5, -6, -7, -8] * 2)]
    assert np.allclose(got, np.sort([*paper, *(-7, -8, -9) * 3, *ROT * 3]), rtol=1e-5, atol=1e-5)


def test_constant_force_and_torque_leave_an_equilibrium_on_the_reference() -> None:
    """With a constant unknown force and torque, the loop's equilibrium tracks the reference exactly
    (the estimate equals the disturbance and the law cancels it), and its poles are still the design's."""
    from scipy.optimize import fsolve

    ctl = UCFASController(P, observer=DisturbanceObserver(translation_poles=TRANS, rotation_poles=ROT))
    ref = ReferenceSample(0.0, (0.5, 0.5, -2.0), yaw_rad=-0.7)
    fa, ta = np.array([0.8, -0.5, 0.6]), np.array([3.0, -2.0, 1.5])
    f = _loop(ctl, ref, continuous_gains(TRANS), continuous_gains(ROT), fa, ta)
    guess = np.zeros(30)
    guess[0:3] = ref.position_ned_m
    guess[8] = ref.yaw_rad
    x_eq = fsolve(f, guess, xtol=1e-13)
    assert np.max(np.abs(f(x_eq))) < 1e-9
    assert np.allclose(x_eq[0:3], ref.position_ned_m, atol=1e-9)
    assert abs(x_eq[8] - ref.yaw_rad) < 1e-9
    assert np.allclose(x_eq[15:18], fa, atol=1e-9) and np.allclose(x_eq[24:27], ta, atol=1e-9)
    assert abs(x_eq[6]) > 0.01 and abs(x_eq[7]) > 0.01  # tilted against the force
    eps = 1e-6
    jac = np.column_stack([(f(x_eq + eps * e) - f(x_eq - eps * e)) / (2 * eps) for e in np.eye(30)])
    paper = [-4, -5, -4, -5, *([-5, -6, -7, -8] * 2)]
    got = np.sort(np.linalg.eigvals(jac).real)
    assert np.allclose(got, np.sort([*paper, *TRANS * 3, *ROT * 3]), rtol=1e-4, atol=1e-4)
