"""The rates-thrust conversion for a PID rate loop: torque produced by the vehicle's PX4 loop vs commanded."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_vehicle import rate_control as rc
from sim_vehicle.config import VehicleConfig
from ucfas_mav.mavlink.rate_inversion import (
    RateLoopModel,
    RateSetpointInverter,
    allocation_torque_per_unit,
    lpf2p_coefficients,
)

CFG = VehicleConfig()
J = CFG.inertia_kgm2
FS = 1000.0
LIM = (4 * math.pi,) * 3


def _params(prm: rc.Px4RateParams) -> tuple[dict[str, float], tuple[rc.Rotor, ...]]:
    rotors = rc.quad_x_rotors(CFG.arm_length_m, CFG.rotor_thrust_max_n, CFG.yaw_moment_ratio_m)
    d = dict(prm.as_params())
    for i, r in enumerate(rotors):
        d |= {f"CA_ROTOR{i}_PX": r.px_m, f"CA_ROTOR{i}_PY": r.py_m, f"CA_ROTOR{i}_KM": r.km_m,
              f"CA_ROTOR{i}_CT": r.ct_n}
    return d, rotors


def _fly(prm: rc.Px4RateParams, period_s: float, torque_of, seconds: float, w0=(0.0, 0.0, 0.0)):
    """Run the vehicle's loop on a rigid body with the inverter in front; per-period torques."""
    d, rotors = _params(prm)
    loop = rc.Px4RateLoop(prm, rotors, FS)
    model = RateLoopModel.from_px4_params(d, loop_rate_hz=FS, weight_n=CFG.weight_n,
                                          hover_thrust=CFG.hover_throttle)
    inv = RateSetpointInverter(model, J, LIM)
    scale = loop.allocator.torque_per_unit_nm
    n = round(period_s * FS)
    w = list(w0)
    cmds, got, rates = [], [], []
    for k in range(round(seconds / period_s)):
        tau = torque_of(k * period_s, tuple(w))
        s = inv.rates(tuple(w), tau, period_s)
        acc = [0.0, 0.0, 0.0]
        for _ in range(n):
            loop.step(tuple(w), s, CFG.hover_throttle, False)
            tq = [loop.torque_norm[a] * scale[a] for a in range(3)]
            p, q, r = w
            dw = ((tq[0] - (J[2] - J[1]) * q * r) / J[0], (tq[1] - (J[0] - J[2]) * p * r) / J[1],
                  (tq[2] - (J[1] - J[0]) * p * q) / J[2])
            w = [w[a] + dw[a] / FS for a in range(3)]
            acc = [acc[a] + tq[a] / n for a in range(3)]
        cmds.append(tau)
        got.append(acc)
        rates.append(tuple(w))
    return np.array(cmds), np.array(got), np.array(rates)


def _profile(t: float, _w: tuple[float, float, float]) -> tuple[float, float, float]:
    return (0.03 * math.sin(3.0 * t) + 0.01 * math.sin(11.0 * t), 0.02 * math.cos(2.0 * t),
            0.002 * math.sin(1.5 * t))


def test_model_scale_and_filters_are_the_vehicles() -> None:
    d, rotors = _params(rc.Px4RateParams())
    model = RateLoopModel.from_px4_params(d, loop_rate_hz=FS, weight_n=CFG.weight_n,
                                          hover_thrust=CFG.hover_throttle)
    assert np.allclose(model.torque_per_unit_nm, rc.ControlAllocator(rotors).torque_per_unit_nm, rtol=1e-9)
    ref = rc.LowPassFilter2p(FS, 40.0).coefficients()
    assert lpf2p_coefficients(FS, 40.0) == pytest.approx(ref, rel=1e-14)
    assert lpf2p_coefficients(FS, 600.0) == (1.0, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="CA_ROTOR0_PX"):
        RateLoopModel.from_px4_params({}, loop_rate_hz=FS, weight_n=6.0, hover_thrust=0.4)
    with pytest.raises(ValueError, match="authority"):
        allocation_torque_per_unit([(0.0, 0.0, 0.0, 1.0)] * 4, 1.0)


@pytest.mark.parametrize("period_s", [0.004, 0.01])
def test_mean_torque_through_px4_defaults_is_the_command(period_s: float) -> None:
    cmd, got, _ = _fly(rc.Px4RateParams(thr_mdl_fac=1.0), period_s, _profile, 3.0)
    # Exact but for the gyroscopic term, which the model holds at its start-of-period value (the
    # free body here spins up to several rad/s): measured 2.4e-4 of the amplitude at 100 Hz.
    err = np.abs(got - cmd).max(axis=0)
    assert np.all(err < 5e-4 * np.abs(cmd).max(axis=0)), err


def test_mean_torque_with_feed_forward_k_and_strong_d() -> None:
    prm = rc.Px4RateParams(p=(0.1, 0.2, 0.3), i=(0.3, 0.1, 0.2), d=(0.006, 0.002, 0.001), ff=(0.05, 0.0, 0.1),
                           k=(1.5, 1.0, 0.8), yaw_tq_cutoff_hz=5.0, gyro_cutoff_hz=60.0, dgyro_cutoff_hz=10.0)
    cmd, got, _ = _fly(prm, 0.004, _profile, 2.0)
    assert np.all(np.abs(got - cmd).max(axis=0) < 5e-4 * np.abs(cmd).max(axis=0))


def test_closed_loop_rate_damping_matches_the_ideal_torque_response() -> None:
    k = 8.0  # tau = -k J w: each rate decays as exp(-k t) on the rigid body (small gyroscopic coupling)
    w0 = (0.6, -0.4, 0.3)

    def damping(_t: float, w: tuple[float, float, float]) -> tuple[float, float, float]:
        return (-k * J[0] * w[0], -k * J[1] * w[1], -k * J[2] * w[2])

    _, _, rates = _fly(rc.Px4RateParams(thr_mdl_fac=1.0), 0.004, damping, 1.0, w0)
    # The same command through ideal torque actuation, same discretization.
    w = np.array(w0)
    ideal = []
    for _ in range(len(rates)):
        tau = -k * np.array(J) * w
        for _ in range(4):
            p, q, r = w
            gyro = np.array([(J[2] - J[1]) * q * r, (J[0] - J[2]) * p * r, (J[1] - J[0]) * p * q])
            w = w + (tau - gyro) / np.array(J) / FS
        ideal.append(w.copy())
    assert np.abs(rates - np.array(ideal)).max() < 5e-5 * 0.6  # measured 1.1e-5 rad/s
    assert np.abs(rates[-1]).max() < 1e-3 * 0.6  # and it did decay (stable)


@pytest.mark.parametrize("delay_steps", [8, 22])
def test_setpoints_arriving_late_still_give_the_commanded_torque_over_their_window(delay_steps: int) -> None:
    prm = rc.Px4RateParams(thr_mdl_fac=1.0)
    d, rotors = _params(prm)
    loop = rc.Px4RateLoop(prm, rotors, FS)
    model = RateLoopModel.from_px4_params(d, loop_rate_hz=FS, weight_n=CFG.weight_n,
                                          hover_thrust=CFG.hover_throttle)
    inv = RateSetpointInverter(model, J, LIM)
    scale = loop.allocator.torque_per_unit_nm
    n = 4
    w = [0.0, 0.0, 0.0]
    pending: list[tuple[int, tuple[float, float, float], tuple[float, float, float]]] = []
    active = (0.0, 0.0, 0.0)
    window: dict[int, list[list[float]]] = {}
    cmds: dict[int, tuple[float, float, float]] = {}
    for step in range(3000):
        if step % n == 0:
            # The profile plus rate damping, so the rates stay those of a flight (< 1 rad/s).
            f = _profile(step / FS, tuple(w))  # type: ignore[arg-type]
            tau = tuple(f[a] - 5.0 * J[a] * w[a] for a in range(3))
            s = inv.rates(tuple(w), tau, n / FS, False, step / FS, delay_steps / FS)  # type: ignore[arg-type]
            pending.append((step + delay_steps, s, tau))
        while pending and pending[0][0] <= step:
            first, active, tau_k = pending.pop(0)
            cmds[first] = tau_k
            window[first] = []
        loop.step(tuple(w), active, CFG.hover_throttle, False)  # type: ignore[arg-type]
        tq = [loop.torque_norm[a] * scale[a] for a in range(3)]
        if window:
            window[max(window)].append(tq)
        p, q, r = w
        w = [w[0] + (tq[0] - (J[2] - J[1]) * q * r) / J[0] / FS,
             w[1] + (tq[1] - (J[0] - J[2]) * p * r) / J[1] / FS,
             w[2] + (tq[2] - (J[1] - J[0]) * p * q) / J[2] / FS]
    firsts = sorted(window)[1:-1]
    err = np.array([np.mean(window[f], axis=0) - np.array(cmds[f]) for f in firsts])
    amp = np.abs(np.array([cmds[f] for f in firsts])).max(axis=0)
    # Measured: 1.6e-3 of the amplitude at worst (pitch, 22 steps): the prediction over the delay
    # holds the gyroscopic term and feeds the model's own torques to the body.
    assert np.all(np.abs(err).max(axis=0) < 3e-3 * amp), np.abs(err).max(axis=0)
