"""In-process simulation: plant integrator, scenario knobs (each with its intended effect), guards."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from ucfas_mav.core.frames import euler_zyx_to_quat, quat_rotate, wrap_pi
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.rigid_body import RigidBody, RigidBodyState
from ucfas_mav.core.types import Command, ControlOutput, Limit, ReferenceSample, VehicleState
from ucfas_mav.reference.flatness import reference_attitude
from ucfas_mav.reference.trajectories import FigureEight, Hover, MinimumSnap, PaperSpiral, Trajectory
from ucfas_mav.simulation import Scenario, SimulationResult, simulate

PARAMS = VehicleParams.paper()
HOVER = Hover((0.0, 0.0, -1.5), yaw_rad=0.2, duration_s=4.0)


class PDController:
    """Position PD + attitude PD with acceleration feed-forward (test double, NED/FRD)."""

    name = "pd-test"

    def __init__(
        self,
        params: VehicleParams,
        kp: float = 4.0,
        kd: float = 3.2,
        katt: float = 100.0,
        krate: float = 18.0,
    ) -> None:
        self.p, self.kp, self.kd, self.katt, self.krate = params, kp, kd, katt, krate
        self.seen: list[VehicleState] = []

    def reset(self) -> None:
        self.seen = []

    def compute(self, state: VehicleState, ref: ReferenceSample) -> ControlOutput:
        self.seen.append(state)
        m, g = self.p.mass_kg, self.p.gravity_mps2
        a = tuple(
            ref.acceleration_ned_mps2[i]
            - self.kp * (state.position_ned_m[i] - ref.position_ned_m[i])
            - self.kd * (state.velocity_ned_mps[i] - ref.velocity_ned_mps[i])
            for i in range(3)
        )
        thrust = m * math.sqrt(a[0] ** 2 + a[1] ** 2 + (a[2] - g) ** 2)
        (rd, pd, yd), _ = reference_attitude(
            ReferenceSample(0.0, (0, 0, 0), acceleration_ned_mps2=a, yaw_rad=ref.yaw_rad), g
        )
        e = (rd - state.euler_rad[0], pd - state.euler_rad[1], wrap_pi(yd - state.euler_rad[2]))
        j = self.p.inertia_kgm2
        torque = tuple(j[i] * (self.katt * e[i] - self.krate * state.rates_frd_radps[i]) for i in range(3))
        return ControlOutput(Command(thrust, torque), Limit.NONE, None)


@dataclass
class ConstDiag:
    level: float
    pair: tuple[float, float]
    label: str


class ConstantController:
    """Always the same command (open loop), with a small diagnostics dataclass."""

    name = "constant"

    def __init__(
        self,
        thrust_n: float,
        torque_frd_nm: tuple[float, float, float] = (0.0, 0.0, 0.0),
        limits: Limit = Limit.NONE,
    ) -> None:
        self.cmd = Command(thrust_n, torque_frd_nm)
        self.limits = limits
        self.calls = 0

    def reset(self) -> None:
        self.calls = 0

    def compute(self, state: VehicleState, ref: ReferenceSample) -> ControlOutput:
        self.calls += 1
        return ControlOutput(self.cmd, self.limits, ConstDiag(float(self.calls), (1.0, -2.0), "x"))


def run(controller: object, traj: Trajectory = HOVER, **kw: object) -> SimulationResult:
    return simulate(controller, traj, PARAMS, **kw)  # type: ignore[arg-type]


# --- plant ---------------------------------------------------------------------------


@pytest.mark.parametrize("substeps", [1, 3])
def test_plant_is_the_rigid_body_with_a_held_command(substeps: int) -> None:
    """The flight equals RigidBody.step driven by hand with the command held per period."""
    thrust, torque = 6.4, (2e-4, -1e-4, 5e-5)
    spiral = PaperSpiral()
    r = run(
        ConstantController(thrust, torque),
        spiral,
        duration_s=0.4,
        physics_substeps=substeps,
        scenario=Scenario(mass_scale=1.05, inertia_scale=(1.1, 0.9, 1.2)),
    )
    ref0 = spiral.sample(0.0)
    euler0, rates0 = reference_attitude(ref0, PARAMS.gravity_mps2)
    j = PARAMS.inertia_kgm2
    body = RigidBody(
        PARAMS.mass_kg * 1.05,
        (j[0] * 1.1, j[1] * 0.9, j[2] * 1.2),
        PARAMS.gravity_mps2,
        RigidBodyState(ref0.position_ned_m, ref0.velocity_ned_mps, euler_zyx_to_quat(*euler0), rates0),
    )
    for k in range(r.steps):
        st = body.state
        assert tuple(r.position_ned_m[k]) == st.position_ned_m
        assert tuple(r.velocity_ned_mps[k]) == st.velocity_ned_mps
        assert tuple(r.rates_frd_radps[k]) == st.rates_frd_radps
        for _ in range(substeps):
            body.step(0.004 / substeps, thrust, torque)
    assert r.rates_frd_radps[-1, 0] > 0.01  # the torque did act


def test_reference_attitude_flies_the_acceleration_and_matches_euler_rates() -> None:
    g = 9.8
    trajs = [
        PaperSpiral(),
        FigureEight(amplitude_north_m=3.0, period_s=6.0, yaw_amplitude_rad=0.5, yaw_frequency_hz=0.3),
        MinimumSnap([(0, 0, -1), (4, 2, -3), (1, -3, -2)], segment_times_s=[3.0, 2.5], yaw_rad=[0, 2, -1]),
    ]
    h = 1e-5
    for traj in trajs:
        for t in np.linspace(0.3, traj.duration_s - 0.3, 11):
            ref = traj.sample(float(t))
            euler, rates = reference_attitude(ref, g)
            # thrust along body -z produces the reference acceleration with gravity
            b3 = quat_rotate(euler_zyx_to_quat(*euler), (0.0, 0.0, 1.0))
            f = np.array([0.0, 0.0, g]) - np.array(ref.acceleration_ned_mps2)
            np.testing.assert_allclose(b3, f / np.linalg.norm(f), atol=1e-12)
            assert euler[2] == ref.yaw_rad
            # body rates from the Euler angle rates (Z-Y-X kinematics), by central differences
            e_p = np.array(reference_attitude(traj.sample(float(t) + h), g)[0])
            e_m = np.array(reference_attitude(traj.sample(float(t) - h), g)[0])
            dr, dp, dy = (e_p - e_m) / (2 * h)
            phi, th = euler[0], euler[1]
            want = (
                dr - math.sin(th) * dy,
                math.cos(phi) * dp + math.sin(phi) * math.cos(th) * dy,
                -math.sin(phi) * dp + math.cos(phi) * math.cos(th) * dy,
            )
            np.testing.assert_allclose(rates, want, atol=1e-7)
    with pytest.raises(ValueError, match="upright thrust"):
        reference_attitude(ReferenceSample(0.0, (0, 0, 0), acceleration_ned_mps2=(0.0, 0.0, 9.8)), g)


def test_start_from_reference_or_rest_and_initial_errors() -> None:
    spiral = PaperSpiral()
    r = run(ConstantController(PARAMS.weight_n), spiral, duration_s=0.02)
    ref0 = spiral.sample(0.0)
    euler0, rates0 = reference_attitude(ref0, PARAMS.gravity_mps2)
    np.testing.assert_allclose(r.position_ned_m[0], ref0.position_ned_m)
    np.testing.assert_allclose(r.velocity_ned_mps[0], ref0.velocity_ned_mps)
    np.testing.assert_allclose(r.euler_rad[0], euler0, atol=1e-15)
    np.testing.assert_allclose(r.rates_frd_radps[0], rates0, atol=1e-15)
    sc = Scenario(
        start="rest",
        initial_position_error_ned_m=(0.1, -0.2, 0.3),
        initial_velocity_error_ned_mps=(0.5, 0.0, -0.5),
        initial_euler_error_rad=(0.05, -0.04, 0.3),
        initial_rates_error_frd_radps=(0.1, 0.2, -0.3),
    )
    r = run(ConstantController(PARAMS.weight_n), spiral, duration_s=0.02, scenario=sc)
    np.testing.assert_allclose(r.position_ned_m[0], np.add(ref0.position_ned_m, (0.1, -0.2, 0.3)))
    np.testing.assert_allclose(r.velocity_ned_mps[0], (0.5, 0.0, -0.5))
    np.testing.assert_allclose(r.euler_rad[0], (0.05, -0.04, ref0.yaw_rad + 0.3), atol=1e-12)
    np.testing.assert_allclose(r.rates_frd_radps[0], (0.1, 0.2, -0.3))


# --- plant vs. controller mismatch: exact open-loop responses -----------------------------


@pytest.mark.parametrize(("mass_scale", "thrust_scale"), [(1.2, 1.0), (1.0, 0.9), (0.8, 1.1)])
def test_mass_and_thrust_scale_change_the_vertical_acceleration(
    mass_scale: float, thrust_scale: float
) -> None:
    sc = Scenario(start="rest", mass_scale=mass_scale, thrust_scale=thrust_scale)
    r = run(ConstantController(PARAMS.weight_n), duration_s=1.0, scenario=sc)
    az = PARAMS.gravity_mps2 * (1.0 - thrust_scale / mass_scale)  # NED: positive = sinking
    t = r.time_s
    np.testing.assert_allclose(r.velocity_ned_mps[:, 2], az * t, atol=1e-12)
    np.testing.assert_allclose(r.position_ned_m[:, 2], -1.5 + 0.5 * az * t**2, atol=1e-12)
    np.testing.assert_allclose(r.applied_thrust_n, thrust_scale * PARAMS.weight_n)


@pytest.mark.parametrize(("inertia_scale", "torque_scale"), [((2.0, 1.0, 1.0), 1.0), (1.0, 0.5), (3.0, 1.5)])
def test_inertia_and_torque_scale_change_the_angular_acceleration(
    inertia_scale: object, torque_scale: float
) -> None:
    torque = (0.002, 0.0, 0.0)  # about x only: no gyroscopic coupling, p' constant
    sc = Scenario(start="rest", inertia_scale=inertia_scale, torque_scale=torque_scale)
    r = run(ConstantController(PARAMS.weight_n, torque), Hover(yaw_rad=0.0), duration_s=0.5, scenario=sc)
    sx = inertia_scale[0] if isinstance(inertia_scale, tuple) else inertia_scale
    p_dot = torque_scale * torque[0] / (PARAMS.inertia_kgm2[0] * sx)
    np.testing.assert_allclose(r.rates_frd_radps[:, 0], p_dot * r.time_s, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(r.euler_rad[:, 0], 0.5 * p_dot * r.time_s**2, rtol=1e-9, atol=1e-15)


def test_constant_wind_drifts_the_vehicle_downwind_through_drag() -> None:
    wind, drag = (2.0, -1.0, 0.0), 0.3
    sc = Scenario(start="rest", wind_ned_mps=wind, drag_nspm=drag)
    r = run(ConstantController(PARAMS.weight_n), Hover(yaw_rad=0.0), duration_s=3.0, scenario=sc)
    decay = 1.0 - np.exp(-drag * r.time_s / PARAMS.mass_kg)
    np.testing.assert_allclose(r.velocity_ned_mps[:, 0], wind[0] * decay, rtol=2e-3, atol=1e-12)
    np.testing.assert_allclose(r.velocity_ned_mps[:, 1], wind[1] * decay, rtol=2e-3, atol=1e-12)
    np.testing.assert_allclose(r.velocity_ned_mps[:, 2], 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="drag"):
        Scenario(wind_ned_mps=(1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="drag"):
        Scenario(gust_std_mps=1.0)


def test_gusts_are_seeded_and_disturb_the_flight() -> None:
    base = run(PDController(PARAMS), duration_s=4.0, scenario=Scenario(drag_nspm=0.3))
    sc = Scenario(drag_nspm=0.3, gust_std_mps=2.0, gust_time_constant_s=0.5, seed=3)
    a = run(PDController(PARAMS), duration_s=4.0, scenario=sc)
    b = run(PDController(PARAMS), duration_s=4.0, scenario=sc)
    c = run(
        PDController(PARAMS),
        duration_s=4.0,
        scenario=Scenario(drag_nspm=0.3, gust_std_mps=2.0, gust_time_constant_s=0.5, seed=4),
    )
    assert np.array_equal(a.position_ned_m, b.position_ned_m)
    assert not np.array_equal(a.position_ned_m, c.position_ned_m)
    assert base.metrics(0.0).position_max_m < 1e-12
    assert a.metrics(0.0).position_max_m > 1e-3


def test_sensor_noise_reaches_the_controller_only() -> None:
    std = (0.01, 0.02, 0.003, 0.05)
    sc = Scenario(
        position_noise_std_m=std[0],
        velocity_noise_std_mps=std[1],
        euler_noise_std_rad=std[2],
        rates_noise_std_radps=std[3],
        seed=11,
    )
    ctl = PDController(PARAMS)
    r = run(ctl, duration_s=4.0, scenario=sc)
    seen = ctl.seen
    assert len(seen) == r.steps == 1000
    diffs = {
        "pos": np.array([s.position_ned_m for s in seen]) - r.position_ned_m,
        "vel": np.array([s.velocity_ned_mps for s in seen]) - r.velocity_ned_mps,
        "eul": np.array([s.euler_rad for s in seen]) - r.euler_rad,
        "rat": np.array([s.rates_frd_radps for s in seen]) - r.rates_frd_radps,
    }
    diffs["eul"][:, 2] = (diffs["eul"][:, 2] + np.pi) % (2 * np.pi) - np.pi
    for (_, d), s in zip(diffs.items(), std):
        np.testing.assert_allclose(d.std(axis=0), s, rtol=0.12)
        assert abs(d.mean()) < 4 * s / math.sqrt(d.size)
    assert all(-math.pi <= s.euler_rad[2] < math.pi for s in seen)
    again = run(PDController(PARAMS), duration_s=4.0, scenario=sc)
    assert np.array_equal(again.position_ned_m, r.position_ned_m)
    clean = run(PDController(PARAMS), duration_s=4.0)
    assert r.metrics(0.0).position_rms_m > 100 * max(clean.metrics(0.0).position_rms_m, 1e-12)


def test_latency_delays_the_applied_command_by_whole_periods() -> None:
    sc = Scenario(start="rest", latency_steps=3, initial_position_error_ned_m=(0.0, 0.0, 0.3))
    r = run(PDController(PARAMS), duration_s=2.0, scenario=sc)
    np.testing.assert_array_equal(r.applied_thrust_n[3:], r.thrust_n[:-3])
    np.testing.assert_array_equal(r.applied_thrust_n[:3], r.thrust_n[0])
    np.testing.assert_array_equal(r.applied_torque_frd_nm[3:], r.torque_frd_nm[:-3])
    assert not np.array_equal(r.applied_thrust_n, r.thrust_n)
    # 120 ms of delay destabilises the PD attitude loop (about 10 rad/s): the delay acts on the flight
    tilt = {"initial_euler_error_rad": (0.05, 0.0, 0.0)}
    fine = run(PDController(PARAMS), Hover(duration_s=6.0), scenario=Scenario(**tilt))
    late = run(
        PDController(PARAMS),
        Hover(duration_s=6.0),
        scenario=Scenario(latency_steps=30, **tilt),
        max_position_error_m=5.0,
    )
    assert not fine.divergence and fine.metrics(3.0).position_max_m < 1e-3
    assert late.divergence


def test_motor_lag_is_first_order_on_thrust_and_torque() -> None:
    tau = 0.05
    sc = Scenario(start="rest", motor_time_constant_s=tau, initial_position_error_ned_m=(0.2, 0.0, 0.3))
    r = run(PDController(PARAMS), duration_s=2.0, scenario=sc)
    h = 1.0 / 250.0
    a = math.exp(-h / tau)
    mean = tau / h * (1 - a)
    cmd = np.column_stack([r.thrust_n, r.torque_frd_nm])
    applied = np.column_stack([r.applied_thrust_n, r.applied_torque_frd_nm])
    y = cmd[0].copy()
    for k in range(r.steps):
        np.testing.assert_allclose(applied[k], cmd[k] + (y - cmd[k]) * mean, rtol=1e-12, atol=1e-15)
        y = cmd[k] + (y - cmd[k]) * a
    assert np.abs(applied - cmd).max() > 1e-3  # the lag is visible


def test_actuator_limits_clip_and_flag() -> None:
    ctl = ConstantController(150.0, (0.8, -0.7, 0.1))
    r = run(ctl, duration_s=0.1)
    np.testing.assert_allclose(r.applied_thrust_n, 100.0)
    np.testing.assert_allclose(r.applied_torque_frd_nm, np.tile((0.5, -0.5, 0.1), (r.steps, 1)))
    assert np.all(r.thrust_n == 150.0)  # the controller's command is kept as it was
    lim = Limit(int(r.limits[0]))
    assert Limit.THRUST_HIGH in lim and Limit.TORQUE_X in lim and Limit.TORQUE_Y in lim
    assert Limit.TORQUE_Z not in lim
    assert r.saturated.all()
    assert r.metrics(0.0).saturated_s == pytest.approx(0.1 - 1 / 250, abs=1e-9)  # last sample has no length
    low = run(ConstantController(-150.0), duration_s=0.02)
    assert Limit.THRUST_LOW in Limit(int(low.limits[0]))
    np.testing.assert_allclose(low.applied_thrust_n, -100.0)  # the paper allows negative thrust
    # the controller's own flags pass through
    flagged = run(ConstantController(PARAMS.weight_n, limits=Limit.GUARD_U0), duration_s=0.02)
    assert np.all(flagged.limits == int(Limit.GUARD_U0)) and not flagged.saturated.any()


def test_physics_substeps_refine_the_same_flight() -> None:
    spiral = PaperSpiral(duration_s=5.0)
    one = simulate(PDController(PARAMS), spiral, PARAMS, physics_substeps=1)
    four = simulate(PDController(PARAMS), spiral, PARAMS, physics_substeps=4)
    diff = np.abs(one.position_ned_m - four.position_ned_m).max()
    assert 0.0 < diff < 1e-9
    assert four.physics_substeps == 4


def test_rate_sets_the_control_period() -> None:
    ctl = ConstantController(PARAMS.weight_n)
    r = run(ctl, duration_s=1.0, rate_hz=100.0)
    assert r.steps == ctl.calls == 100
    np.testing.assert_allclose(np.diff(r.time_s), 0.01)
    assert r.rate_hz == 100.0
    full = run(ConstantController(PARAMS.weight_n))
    assert full.steps == 1000 and full.time_s[-1] == pytest.approx(3.996)  # default: the trajectory's 4 s


def test_diagnostics_numeric_fields_become_arrays() -> None:
    r = run(ConstantController(PARAMS.weight_n), duration_s=0.04)
    assert set(r.diagnostics) == {"level", "pair"}
    np.testing.assert_array_equal(r.diagnostics["level"], np.arange(1, 11))
    assert r.diagnostics["pair"].shape == (10, 2)
    assert run(PDController(PARAMS), duration_s=0.04).diagnostics == {}


def test_on_step_sees_what_the_controller_saw() -> None:
    calls: list[tuple] = []
    sc = Scenario(position_noise_std_m=0.01, seed=2)
    ctl = PDController(PARAMS)
    r = run(ctl, duration_s=0.2, scenario=sc, on_step=lambda *a: calls.append(a))
    assert [c[0] for c in calls] == list(range(r.steps)) == list(range(50))
    assert [c[1] for c in calls] == ctl.seen  # the noisy state, as the controller got it
    assert all(c[2].time_s == c[1].time_s for c in calls)
    np.testing.assert_array_equal([c[3].command.thrust_n for c in calls], r.thrust_n)
    assert all(c[4] >= 0.0 for c in calls)


def test_metrics_come_from_the_shared_definition() -> None:
    sc = Scenario(start="rest", initial_position_error_ned_m=(0.3, 0.0, 0.0))
    r = run(PDController(PARAMS), duration_s=4.0, scenario=sc)
    m = r.metrics(settle_s=1.0)
    w = r.time_s >= 1.0
    err = np.linalg.norm(r.position_error_ned_m[w], axis=1)
    assert m.position_rms_m == pytest.approx(float(np.sqrt(np.mean(err**2))))
    assert m.position_max_m == pytest.approx(float(err.max()))
    assert m.settle_s == 1.0 and m.samples == int(w.sum())
    assert r.metrics(0.0).position_max_m == pytest.approx(0.3)
    assert r.position_error_ned_m[-1, 0] < 0.01  # PD pulls it in


# --- divergence and bad input --------------------------------------------------------------


def test_unstable_controller_diverges_and_stops_early() -> None:
    sc = Scenario(initial_position_error_ned_m=(0.1, 0.0, 0.0))
    r = run(
        PDController(PARAMS, kp=-4.0, kd=-3.0), Hover(duration_s=30.0), scenario=sc, max_position_error_m=5.0
    )
    assert r.divergence
    assert "position error" in (r.divergence_reason or "")
    assert r.divergence_time_s is not None and r.steps < 30 * 250
    assert r.steps == round(r.divergence_time_s * 250)
    assert np.isfinite(r.position_ned_m).all()
    ok = run(PDController(PARAMS), Hover(duration_s=2.0), scenario=sc)
    assert not ok.divergence and ok.divergence_reason is None and ok.divergence_time_s is None


def test_non_finite_state_stops_the_run() -> None:
    huge = PARAMS.with_(thrust_max_n=1e300, torque_max_nm=(1e300, 1e300, 1e300))
    r = simulate(ConstantController(1e300, (1e300, 0.0, 0.0)), HOVER, huge, max_position_error_m=1e308)
    assert r.divergence and r.divergence_reason == "state became non-finite"
    assert 0 < r.steps < 20 and np.isfinite(r.time_s).all()


def test_non_finite_command_stops_the_run() -> None:
    r = run(ConstantController(float("nan")), duration_s=1.0)
    assert r.divergence and "non-finite command" in (r.divergence_reason or "")
    assert r.steps == 0 and r.divergence_time_s == 0.0
    with pytest.raises(ValueError, match="no samples"):
        r.metrics()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rate_hz": 0.0}, "rate_hz"),
        ({"rate_hz": float("nan")}, "rate_hz"),
        ({"duration_s": -1.0}, "duration_s"),
        ({"duration_s": 1e-4}, "shorter than one control period"),
        ({"physics_substeps": 0}, "physics_substeps"),
        ({"physics_substeps": 2.5}, "physics_substeps"),
        ({"max_position_error_m": 0.0}, "max_position_error_m"),
        ({"duration_s": 1e9}, "at most 10000000"),
    ],
)
def test_simulate_rejects_bad_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        run(ConstantController(PARAMS.weight_n), **kwargs)


def test_simulate_rejects_wrong_types() -> None:
    with pytest.raises(ValueError, match="Controller protocol"):
        simulate(object(), HOVER, PARAMS)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="not a Trajectory"):
        simulate(ConstantController(1.0), "spiral", PARAMS)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="VehicleParams"):
        simulate(ConstantController(1.0), HOVER, {"mass_kg": 1})  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mass_scale": 0.0}, "mass_scale must be > 0"),
        ({"thrust_scale": float("inf")}, "thrust_scale must be a finite"),
        ({"inertia_scale": (1.0, -1.0, 1.0)}, "inertia_scale must be > 0"),
        ({"inertia_scale": (1.0, 1.0)}, "inertia_scale must be 3 numbers"),
        ({"gust_std_mps": -1.0}, "gust_std_mps must be >= 0"),
        ({"position_noise_std_m": float("nan")}, "finite"),
        ({"latency_steps": -1}, "latency_steps"),
        ({"latency_steps": 1.5}, "latency_steps"),
        ({"motor_time_constant_s": -0.1}, "motor_time_constant_s"),
        ({"start": "ground"}, "start must be"),
        ({"seed": -3}, "seed"),
        ({"initial_position_error_ned_m": (0.0, float("nan"), 0.0)}, "finite"),
    ],
)
def test_scenario_rejects_bad_values(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Scenario(**kwargs)


def test_scenario_to_dict_is_json_ready() -> None:
    import json

    d = Scenario(inertia_scale=2.0, wind_ned_mps=(1, 2, 3), drag_nspm=0.1).to_dict()
    assert d["inertia_scale"] == [2.0, 2.0, 2.0] and d["wind_ned_mps"] == [1.0, 2.0, 3.0]
    json.dumps(d)
