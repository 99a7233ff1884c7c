"""Closed-loop exactness: the UC-FAS tracking errors follow the designed linear system.

With the exact model and full state, the paper's law makes the errors obey
``zbar'' + A0 zbar^(0..1) = 0``, ``psibar'' + A1 psibar^(0..1) = 0`` and
``Xbar'''' + A2 Xbar^(0..3) = 0``, i.e. ``e(t) = expm(Upsilon t) e(0)``.

Plants: a quaternion NED/FRD rigid body (this file's own RK4, with the controller
evaluated at every RK4 stage: a continuous-time closed loop, so the match is at the
integrator's precision), sim_vehicle's RigidBody at 2 kHz with the command held over each
step (sampled-data: the match is to O(dt)), and the paper's printed (a1)-(a3) for the
"as-printed" convention.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core import kinematics as kin
from ucfas_mav.core.frames import euler_ned_to_model, euler_zyx_to_quat, quat_to_euler_zyx
from ucfas_mav.core.gains import UCFASGains, companion_matrix
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.rigid_body import RigidBody, RigidBodyState
from ucfas_mav.core.types import Limit, ReferenceSample, VehicleState

P = VehicleParams.paper()


def helix(t: float) -> ReferenceSample:
    """A climbing helix in NED (radius 1 m, 0.5 rad/s, climbing 0.1 m/s) with a yaw wave."""
    w, rad = 0.5, 1.0
    c, s = math.cos(w * t), math.sin(w * t)
    return ReferenceSample(
        t,
        (rad * c, rad * s, -1.5 - 0.1 * t),
        (-rad * w * s, rad * w * c, -0.1),
        (-rad * w**2 * c, -rad * w**2 * s, 0.0),
        (rad * w**3 * s, -rad * w**3 * c, 0.0),
        (rad * w**4 * c, rad * w**4 * s, 0.0),
        0.3 * math.sin(0.4 * t),
        0.12 * math.cos(0.4 * t),
        -0.048 * math.sin(0.4 * t),
    )


def _deriv(y: list[float], thrust: float, tau: tuple[float, float, float], mass: float) -> list[float]:
    """Quaternion rigid body in NED/FRD (independent of sim_vehicle), y = pos, vel, quat, rates."""
    _, _, _, vx, vy, vz, qw, qx, qy, qz, p, q, r = y
    jx, jy, jz = P.inertia_kgm2
    ax = -thrust * 2.0 * (qx * qz + qw * qy) / mass
    ay = -thrust * 2.0 * (qy * qz - qw * qx) / mass
    az = -thrust * (1.0 - 2.0 * (qx * qx + qy * qy)) / mass + P.gravity_mps2
    return [
        vx,
        vy,
        vz,
        ax,
        ay,
        az,
        0.5 * (-qx * p - qy * q - qz * r),
        0.5 * (qw * p + qy * r - qz * q),
        0.5 * (qw * q - qx * r + qz * p),
        0.5 * (qw * r + qx * q - qy * p),
        (tau[0] - (jz - jy) * q * r) / jx,
        (tau[1] - (jx - jz) * p * r) / jy,
        (tau[2] - (jy - jx) * p * q) / jz,
    ]


def _state(t: float, y: list[float]) -> VehicleState:
    return VehicleState(
        t,
        (y[0], y[1], y[2]),
        (y[3], y[4], y[5]),
        quat_to_euler_zyx((y[6], y[7], y[8], y[9])),
        (y[10], y[11], y[12]),
    )


def _errors(ctrl: UCFASController, t: float, y: list[float], ref) -> dict[str, np.ndarray]:
    """Model-frame error vectors of each loop: z (2), yaw (2), x (4), y (4)."""
    st, rf = _state(t, y), ref(t)
    out = ctrl.compute(st, rf)
    d = out.diagnostics
    phi, th, psi = euler_ned_to_model(st.euler_rad)
    rates_m = (st.rates_frd_radps[0], -st.rates_frd_radps[1], -st.rates_frd_radps[2])
    psid = kin.euler_rates(phi, th, rates_m)[2]
    ezb = -(st.position_ned_m[2] - rf.position_ned_m[2])
    ezbd = -(st.velocity_ned_mps[2] - rf.velocity_ned_mps[2])
    epsi = math.remainder(psi + rf.yaw_rad, 2 * math.pi)
    epsid = psid + rf.yaw_rate_radps
    ex = [
        st.position_ned_m[0] - rf.position_ned_m[0],
        st.velocity_ned_mps[0] - rf.velocity_ned_mps[0],
        d.accel_model_mps2[0] - rf.acceleration_ned_mps2[0],
        d.jerk_model_mps3[0] - rf.jerk_ned_mps3[0],
    ]
    ey = [
        -(st.position_ned_m[1] - rf.position_ned_m[1]),
        -(st.velocity_ned_mps[1] - rf.velocity_ned_mps[1]),
        d.accel_model_mps2[1] + rf.acceleration_ned_mps2[1],
        d.jerk_model_mps3[1] + rf.jerk_ned_mps3[1],
    ]
    return {
        "z": np.array([ezb, ezbd]),
        "yaw": np.array([epsi, epsid]),
        "x": np.array(ex),
        "y": np.array(ey),
        "limits": out.limits,
    }


def _initial(y0_pos=(1.3, 0.25, -1.2), euler=(0.05, -0.04, 0.2), rates=(0.1, -0.1, 0.05)) -> list[float]:
    return [*y0_pos, 0.1, -0.2, 0.05, *euler_zyx_to_quat(*euler), *rates]


def _run_continuous(ctrl, ref, y, t_end: float, dt: float, mass: float = P.mass_kg, sample_every: int = 50):
    """RK4 with the controller evaluated at each stage (the command is a function of the state)."""

    def f(t: float, yy: list[float]) -> list[float]:
        o = ctrl.compute(_state(t, yy), ref(t))
        assert o.limits == Limit.NONE, o.limits
        return _deriv(yy, o.command.thrust_n, o.command.torque_frd_nm, mass)

    samples = [(0.0, list(y))]
    t = 0.0
    n = round(t_end / dt)
    for k in range(1, n + 1):
        k1 = f(t, y)
        k2 = f(t + dt / 2, [a + dt / 2 * b for a, b in zip(y, k1)])
        k3 = f(t + dt / 2, [a + dt / 2 * b for a, b in zip(y, k2)])
        k4 = f(t + dt, [a + dt * b for a, b in zip(y, k3)])
        y = [a + dt / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(y, k1, k2, k3, k4)]
        nq = math.sqrt(sum(v * v for v in y[6:10]))
        y[6:10] = [v / nq for v in y[6:10]]
        t = k * dt
        if k % sample_every == 0:
            samples.append((t, list(y)))
    return samples


def _expected(gains: UCFASGains, e0: dict[str, np.ndarray], t: float) -> dict[str, np.ndarray]:
    out = {}
    for name, row in (("z", gains.z), ("yaw", gains.yaw), ("x", gains.x), ("y", gains.y)):
        ups = companion_matrix(np.array([row]), len(row))
        out[name] = scipy.linalg.expm(ups * t) @ e0[name]
    return out


@pytest.mark.parametrize(
    "gains",
    [
        UCFASGains.paper(),
        UCFASGains.from_poles(z=[-3 + 2j, -3 - 2j], yaw=[-6, -6], x=[-4 + 1j, -4 - 1j, -6, -9]),
    ],
    ids=["paper", "assigned-complex"],
)
def test_errors_follow_the_designed_linear_system_continuous(gains: UCFASGains) -> None:
    ctrl = UCFASController(P, gains)
    y0 = _initial()
    samples = _run_continuous(ctrl, helix, y0, t_end=3.0, dt=1e-3)
    e0 = _errors(ctrl, 0.0, y0, helix)
    assert np.max(np.abs(e0["x"][:2])) > 0.2 and abs(e0["z"][0]) > 0.2 and abs(e0["yaw"][0]) > 0.1
    worst = 0.0
    for t, y in samples[1:]:
        got = _errors(ctrl, t, y, helix)
        want = _expected(gains, e0, t)
        for name in ("z", "yaw", "x", "y"):
            scale = np.maximum(1.0, np.abs(e0[name]))
            worst = max(worst, float(np.max(np.abs(got[name] - want[name]) / scale)))
    assert worst < 1e-8, worst
    # and the errors really decayed (the test is not trivially satisfied)
    final = _errors(ctrl, samples[-1][0], samples[-1][1], helix)
    assert abs(final["x"][0]) < 0.02 * abs(e0["x"][0])


def test_errors_follow_the_designed_linear_system_sampled_2khz() -> None:
    """sim_vehicle's RigidBody, command held over each 0.5 ms step: the match is to O(dt).

    (Measured: the deviation halves with dt; at 2 kHz positions and velocities stay within
    ~3e-4 of the designed response, the model-predicted accelerations and jerks ~4e-2.)
    """
    ctrl = UCFASController(P)
    y0 = _initial()
    e0 = _errors(ctrl, 0.0, y0, helix)
    rb = RigidBody(
        P.mass_kg,
        P.inertia_kgm2,
        P.gravity_mps2,
        RigidBodyState(tuple(y0[0:3]), tuple(y0[3:6]), tuple(y0[6:10]), tuple(y0[10:13])),
    )
    dt = 5e-4
    worst_low = worst_high = 0.0
    for k in range(4001):
        t = k * dt
        st = rb.state
        y = [*st.position_ned_m, *st.velocity_ned_mps, *st.quat_frd_to_ned, *st.rates_frd_radps]
        if k % 200 == 0:
            got = _errors(ctrl, t, y, helix)
            want = _expected(ctrl.gains, e0, t)
            for name in ("z", "yaw", "x", "y"):
                dev = np.abs(got[name] - want[name]) / np.maximum(1.0, np.abs(e0[name]))
                worst_low = max(worst_low, float(np.max(dev[:2])))
                worst_high = max(worst_high, float(np.max(dev[2:], initial=0.0)))
        o = ctrl.compute(_state(t, y), helix(t))
        assert o.limits == Limit.NONE
        rb.step(dt, o.command.thrust_n, o.command.torque_frd_nm)
    assert worst_low < 1e-3, worst_low
    assert worst_high < 6e-2, worst_high
    final = _errors(ctrl, 2.0, y, helix)
    assert abs(final["x"][0]) < 0.05 * abs(e0["x"][0])


def _printed_model_rhs(y: np.ndarray, thrust: float, tau: np.ndarray) -> np.ndarray:
    """(a1)-(a3) exactly as printed, model frame: y = x, y, z, vx, vy, vz, phi, theta, psi, p, q, r."""
    ph, th, ps, p, q, r = y[6:]
    m, g = P.mass_kg, P.gravity_mps2
    jx, jy, jz = P.inertia_kgm2
    sph, cph, sth, cth, sps, cps = (
        math.sin(ph),
        math.cos(ph),
        math.sin(th),
        math.cos(th),
        math.sin(ps),
        math.cos(ps),
    )
    return np.array(
        [
            y[3],
            y[4],
            y[5],
            thrust / m * (cph * sth * cps + sph * sps),
            thrust / m * (cph * sth * sps - sph * cps),
            thrust / m * cph * cth - g,
            p + q * sph * math.tan(th) - r * cph * math.tan(th),
            q * cph + r * sph,
            -q * sph / cth + r * cph / cth,
            (jy - jz) / jx * q * r + tau[0] / jx,
            (jz - jx) / jy * p * r + tau[1] / jy,
            (jx - jy) / jz * p * q + tau[2] / jz,
        ]
    )


def test_as_printed_convention_is_exact_on_the_printed_model() -> None:
    """The "as-printed" controller closes the designed loops exactly on the paper's printed equations."""
    ctrl = UCFASController(P, kinematics="as-printed")

    def to_state(t: float, y: np.ndarray) -> VehicleState:
        return VehicleState(
            t, (y[0], -y[1], -y[2]), (y[3], -y[4], -y[5]), (y[6], -y[7], -y[8]), (y[9], -y[10], -y[11])
        )

    def f(t: float, y: np.ndarray) -> np.ndarray:
        o = ctrl.compute(to_state(t, y), helix(t))
        assert o.limits == Limit.NONE
        tq = o.command.torque_frd_nm
        return _printed_model_rhs(y, o.command.thrust_n, np.array([tq[0], -tq[1], -tq[2]]))

    y = np.array([1.3, -0.25, 1.2, 0.1, 0.2, -0.05, 0.05, 0.04, -0.2, 0.1, 0.1, -0.05])
    dt, t = 1e-3, 0.0

    def errs(t: float, y: np.ndarray) -> dict[str, np.ndarray]:
        st, rf = to_state(t, y), helix(t)
        d = ctrl.compute(st, rf).diagnostics
        psid = kin.euler_rates(y[6], y[7], tuple(y[9:12]), "as-printed")[2]
        return {
            "z": np.array([y[2] + rf.position_ned_m[2], y[5] + rf.velocity_ned_mps[2]]),
            "yaw": np.array([math.remainder(y[8] + rf.yaw_rad, 2 * math.pi), psid + rf.yaw_rate_radps]),
            "x": np.array(
                [
                    y[0] - rf.position_ned_m[0],
                    y[3] - rf.velocity_ned_mps[0],
                    d.accel_model_mps2[0] - rf.acceleration_ned_mps2[0],
                    d.jerk_model_mps3[0] - rf.jerk_ned_mps3[0],
                ]
            ),
            "y": np.array(
                [
                    y[1] + rf.position_ned_m[1],
                    y[4] + rf.velocity_ned_mps[1],
                    d.accel_model_mps2[1] + rf.acceleration_ned_mps2[1],
                    d.jerk_model_mps3[1] + rf.jerk_ned_mps3[1],
                ]
            ),
        }

    e0 = errs(0.0, y)
    worst = 0.0
    for k in range(1, 2001):
        k1 = f(t, y)
        k2 = f(t + dt / 2, y + dt / 2 * k1)
        k3 = f(t + dt / 2, y + dt / 2 * k2)
        k4 = f(t + dt, y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t = k * dt
        if k % 100 == 0:
            got, want = errs(t, y), _expected(ctrl.gains, e0, t)
            for name in ("z", "yaw", "x", "y"):
                worst = max(
                    worst, float(np.max(np.abs(got[name] - want[name]) / np.maximum(1.0, np.abs(e0[name]))))
                )
    assert worst < 1e-8, worst


def _spiral_rms(kinematics: str, rate_hz: float = 250.0, seconds: float = 30.0) -> float:
    """Position RMS error after 10 s of a spiral flown by sim_vehicle's RigidBody at ``rate_hz``."""
    ctrl = UCFASController(P, kinematics=kinematics)
    y0 = _initial(y0_pos=(1.0, 0.0, -1.5), euler=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0))
    rb = RigidBody(
        P.mass_kg,
        P.inertia_kgm2,
        P.gravity_mps2,
        RigidBodyState(tuple(y0[0:3]), (0.0, 0.0, 0.0), tuple(y0[6:10]), tuple(y0[10:13])),
    )
    dt = 1.0 / rate_hz
    sq, n = 0.0, 0
    for k in range(round(seconds * rate_hz) + 1):
        t = k * dt
        st = rb.state
        s = _state(t, [*st.position_ned_m, *st.velocity_ned_mps, *st.quat_frd_to_ned, *st.rates_frd_radps])
        r = helix(t)
        out = ctrl.compute(s, r)
        assert out.limits == Limit.NONE
        if t >= 10.0:
            sq += sum((a - b) ** 2 for a, b in zip(s.position_ned_m, r.position_ned_m))
            n += 1
        rb.step(dt, out.command.thrust_n, out.command.torque_frd_nm)
    return math.sqrt(sq / n)


def test_spiral_at_250_hz_tracks_below_a_micrometre() -> None:
    """With the correct model, the spiral's position RMS is at the integrator's precision."""
    assert _spiral_rms("zyx") < 1e-6
    # the printed (a2) matrix is not the physical one: on the real rigid body it is visibly worse
    assert _spiral_rms("as-printed", seconds=15.0) > 1e-5
