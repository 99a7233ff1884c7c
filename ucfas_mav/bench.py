"""Tracking benchmark: every controller on every reference, same vehicle, same disturbances.

Controllers (:data:`CONTROLLER_NAMES`):

* ``ucfas``: :class:`ucfas_mav.control.ucfas.UCFASController` with the paper's gains.
* ``ucfas-integral``: the same with :class:`~ucfas_mav.control.ucfas.IntegralAction`
  (the paper's poles plus an integral pole at -2 1/s in each loop).
* ``ucfas-dob``: the same with the disturbance observer
  (:class:`~ucfas_mav.control.observer.DisturbanceObserver` defaults), told nothing of the
  actuators.
* ``ucfas-comp``, ``ucfas-dob-comp``: ``ucfas`` and ``ucfas-dob`` told the scenario's motor
  lag and command delay (``VehicleParams.motor_time_constant_s``, ``command_latency_s``:
  the lag is led, the delay predicted over; :mod:`ucfas_mav.control.compensation`).
* ``geometric``: :class:`ucfas_mav.control.GeometricController` (Lee et al. 2010).
* ``cascade``: :class:`ucfas_mav.control.CascadeController` (PX4-style cascade).

All four are designed for the same linearised closed-loop poles (UC-FAS's
{-5, -6, -7, -8} on x and y, {-4, -5} on z and yaw; the baselines' docstrings say how).

References (:data:`REFERENCE_NAMES`, NED, all starting 1.5 m up or higher):

* ``spiral``: the paper's spiral (:class:`ucfas_mav.reference.trajectories.PaperSpiral` defaults:
  radius 3 m, 20 s a turn, climbing 0.05 m/s, yaw wave 30 deg at 0.1 Hz).
* ``circle``: radius 2 m, 8 s a turn (1.57 m/s, 1.23 m/s^2), constant yaw.
* ``figure8``: 2 m x 1 m figure-eight, 10 s period (up to 1.6 m/s^2), yaw wave 0.5 rad at 0.05 Hz.
* ``minsnap``: minimum-snap loop through (0,0,-1.5), (3,0,-2.5), (3,3,-1.5), (0,3,-2.5),
  (0,0,-1.5) with yaw 0, 0.5, 1, 0.5, 0 rad, the four segments filling the run.
* ``large-error``: the spiral, started 2 m north, 2 m west and 1 m below the reference
  with 1 rad of yaw error (``Scenario.initial_*_error``).

Per run (:class:`BenchResult`): RMS and max position error after ``settle_s`` (in process
the simulated true state; over MAVLink the published state the bridge saw, with the true
error from the vehicle's ground truth beside it, ``true rms``), yaw
error, saturation time, control effort (RMS thrust and torque), the peak error over the
whole run, the recovery time (until the error stays under 10 cm), the largest tilt,
divergence. :func:`run_bench` runs the cases in parallel processes
(``concurrent.futures.ProcessPoolExecutor``); :func:`format_table`, :func:`results_to_json`
and :func:`plot_rms` present them.

Noise level (``--noise LEVEL``): the std of the noise on the state the controller sees is
LEVEL times (5 mm, 1 cm/s, 2 mrad, 5 mrad/s) on position, velocity, Euler angles, rates
(:data:`NOISE_LEVEL_1`): level 1 is a good motion-capture + EKF estimate.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from pathlib import Path

from ucfas_mav.core.errors import UcfasError
from ucfas_mav.core.metrics import DEFAULT_SETTLE_S, TrackingMetrics
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.types import Controller
from ucfas_mav.reference.trajectories import FigureEight, Helix, MinimumSnap, PaperSpiral, Trajectory
from ucfas_mav.simulation import Scenario

CONTROLLER_NAMES = (
    "ucfas", "ucfas-integral", "ucfas-dob", "ucfas-comp", "ucfas-dob-comp", "geometric", "cascade",
)
#: Rows whose controller is told the scenario's actuator lag and delay.
COMPENSATED_SUFFIX = "-comp"
REFERENCE_NAMES = ("spiral", "circle", "figure8", "minsnap", "large-error")
TRANSPORTS = ("in-process", "mavlink")
#: MAVLink setpoint paths a bench run can fly.
OUTPUT_MODES = ("thrust-torque", "rates-thrust")
#: References a MAVLink flight cannot fly (its plan takes off to the reference's start).
MAVLINK_UNSUPPORTED_REFERENCES = ("large-error",)

#: Sensor-noise std at ``--noise 1``: position [m], velocity [m/s], Euler angles [rad], rates [rad/s].
NOISE_LEVEL_1 = (0.005, 0.01, 0.002, 0.005)
#: Drag used when wind or gusts are asked for without a drag coefficient [N s/m].
DEFAULT_WIND_DRAG_NSPM = 0.1
#: The large-error case's initial errors: position [m, NED] and Euler angles [rad].
LARGE_ERROR_POSITION_NED_M = (2.0, -2.0, 1.0)
LARGE_ERROR_EULER_RAD = (0.0, 0.0, 1.0)
DEFAULT_DURATION_S = 30.0
#: Error bound of the recovery time (``BenchResult.recovery_s``) [m].
RECOVERY_THRESHOLD_M = 0.1


class BenchError(UcfasError, ValueError):
    """Bad benchmark input (unknown controller or reference, bad numbers): a clear message."""


def make_controller(name: str, params: VehicleParams, rate_hz: float = 250.0) -> Controller:
    """A fresh controller by bench name (see :data:`CONTROLLER_NAMES`) for the vehicle ``params``."""
    from ucfas_mav.control.factory import ControllerChoiceError
    from ucfas_mav.control.factory import make_controller as build

    if name not in CONTROLLER_NAMES:
        raise BenchError(f"unknown controller {name!r}; choose from {', '.join(CONTROLLER_NAMES)}")
    try:
        return build(name.removesuffix(COMPENSATED_SUFFIX), params, rate_hz=rate_hz)
    except ControllerChoiceError as exc:
        raise BenchError(str(exc)) from None


def controller_params(name: str, params: VehicleParams, scenario: Scenario, rate_hz: float) -> VehicleParams:
    """The vehicle model a bench row's controller gets: ``params``, plus the scenario's motor lag and
    command delay (``latency_steps / rate_hz``) for the ``-comp`` rows."""
    if not name.endswith(COMPENSATED_SUFFIX):
        return params
    return params.with_(motor_time_constant_s=scenario.motor_time_constant_s,
                        command_latency_s=scenario.latency_steps / rate_hz)


def make_reference(name: str, duration_s: float) -> tuple[Trajectory, dict[str, object]]:
    """The reference trajectory by bench name and the scenario fields it sets (initial errors).

    Args:
        name: one of :data:`REFERENCE_NAMES`.
        duration_s: run length [s]; references are built to span it.
    """
    d = float(duration_s)
    if name == "spiral":
        return PaperSpiral(duration_s=d), {}
    if name == "circle":
        return Helix(
            radius_m=2.0, angular_rate_radps=2.0 * math.pi / 8.0, climb_rate_mps=0.0, duration_s=d
        ), {}
    if name == "figure8":
        return (
            FigureEight(
                amplitude_north_m=2.0,
                amplitude_east_m=1.0,
                period_s=10.0,
                yaw_amplitude_rad=0.5,
                yaw_frequency_hz=0.05,
                duration_s=d,
            ),
            {},
        )
    if name == "minsnap":
        waypoints = [(0.0, 0.0, -1.5), (3.0, 0.0, -2.5), (3.0, 3.0, -1.5), (0.0, 3.0, -2.5), (0.0, 0.0, -1.5)]
        seg = d / (len(waypoints) - 1)
        return MinimumSnap(waypoints, segment_times_s=[seg] * 4, yaw_rad=[0.0, 0.5, 1.0, 0.5, 0.0]), {}
    if name == "large-error":
        return PaperSpiral(duration_s=d), {
            "initial_position_error_ned_m": LARGE_ERROR_POSITION_NED_M,
            "initial_euler_error_rad": LARGE_ERROR_EULER_RAD,
        }
    raise BenchError(f"unknown reference {name!r}; choose from {', '.join(REFERENCE_NAMES)}")


def noise_scenario_fields(level: float) -> dict[str, float]:
    """Scenario noise fields for a noise ``level`` (>= 0; see :data:`NOISE_LEVEL_1`)."""
    if not (math.isfinite(level) and level >= 0.0):
        raise BenchError(f"noise level must be a finite number >= 0, got {level}")
    p, v, e, r = NOISE_LEVEL_1
    return {
        "position_noise_std_m": level * p,
        "velocity_noise_std_mps": level * v,
        "euler_noise_std_rad": level * e,
        "rates_noise_std_radps": level * r,
    }


@dataclass(frozen=True)
class BenchCase:
    """One run: a controller on a reference under a scenario.

    Attributes:
        controller, reference: bench names.
        params: the vehicle the controller assumes (the plant is this times the scenario's scales).
        scenario: disturbances and mismatches (the reference adds its initial errors).
        duration_s, rate_hz, settle_s: run length [s], control rate [Hz], excluded transient [s].
        transport: ``"in-process"`` (:func:`ucfas_mav.simulation.simulate`) or ``"mavlink"``
            (the bundled vehicle in lockstep through :class:`ucfas_mav.flight.bridge.Bridge`).
        output_mode: over MAVLink, ``"thrust-torque"`` or ``"rates-thrust"`` (body rates through
            the vehicle's PX4 rate loop, converted for it by the bridge).
    """

    controller: str
    reference: str
    params: VehicleParams
    scenario: Scenario = field(default_factory=Scenario)
    duration_s: float = DEFAULT_DURATION_S
    rate_hz: float = 250.0
    settle_s: float = DEFAULT_SETTLE_S
    transport: str = "in-process"
    output_mode: str = "thrust-torque"


@dataclass(frozen=True)
class BenchResult:
    """Outcome of one :class:`BenchCase`.

    Attributes:
        case: what was run.
        metrics: tracking metrics (None if the run failed before producing samples).
        peak_position_error_m: largest 3-D position error over the whole run, transient included [m].
        recovery_s: time from the start until the 3-D error stays below
            :data:`RECOVERY_THRESHOLD_M` for good [s] (0: never above; nan: still above at the end).
        max_tilt_deg: largest tilt of the body z axis from the vertical over the run [deg].
        diverged: the run stopped early (state blew up or the error exceeded the bound).
        divergence_reason: why, or None.
        divergence_time_s: when [s], or None.
        error: a failure message (the run could not be carried out), or None.
        wall_s: wall-clock time of the run [s].
    """

    case: BenchCase
    metrics: TrackingMetrics | None
    peak_position_error_m: float
    diverged: bool
    recovery_s: float = float("nan")
    max_tilt_deg: float = float("nan")
    divergence_reason: str | None = None
    divergence_time_s: float | None = None
    error: str | None = None
    wall_s: float = 0.0

    @property
    def status(self) -> str:
        """ "ok", "diverged" or "error"."""
        if self.error is not None:
            return "error"
        return "diverged" if self.diverged else "ok"


def build_cases(
    controllers: Sequence[str],
    references: Sequence[str],
    params: VehicleParams,
    scenario: Scenario,
    *,
    duration_s: float = DEFAULT_DURATION_S,
    rate_hz: float = 250.0,
    settle_s: float = DEFAULT_SETTLE_S,
    transport: str = "in-process",
    output_mode: str = "thrust-torque",
) -> list[BenchCase]:
    """Every controller on every reference (validated names, controller-major order)."""
    for c in controllers:
        if c not in CONTROLLER_NAMES:
            raise BenchError(f"unknown controller {c!r}; choose from {', '.join(CONTROLLER_NAMES)}")
    for r in references:
        if r not in REFERENCE_NAMES:
            raise BenchError(f"unknown reference {r!r}; choose from {', '.join(REFERENCE_NAMES)}")
    if not controllers or not references:
        raise BenchError("need at least one controller and one reference")
    for name, value in (("duration_s", duration_s), ("rate_hz", rate_hz)):
        if not (math.isfinite(value) and value > 0.0):
            raise BenchError(f"{name} must be a finite number > 0, got {value}")
    if not (math.isfinite(settle_s) and settle_s >= 0.0):
        raise BenchError(f"settle_s must be a finite number >= 0, got {settle_s}")
    if duration_s * rate_hz < 2:
        raise BenchError(f"duration {duration_s} s at {rate_hz} Hz gives fewer than 2 control steps")
    if transport not in TRANSPORTS:
        raise BenchError(f"transport must be one of {', '.join(TRANSPORTS)}, got {transport!r}")
    if output_mode not in OUTPUT_MODES:
        raise BenchError(f"output mode must be one of {', '.join(OUTPUT_MODES)}, got {output_mode!r}")
    if output_mode != "thrust-torque" and transport != "mavlink":
        raise BenchError(f"output mode {output_mode} needs the MAVLink transport (--mavlink)")
    if transport == "mavlink":
        check_mavlink_scenario(scenario)
        if rate_hz > 1000.0:
            raise BenchError("over MAVLink (lockstep) the control rate is at most 1000 Hz")
        unsupported = [r for r in references if r in MAVLINK_UNSUPPORTED_REFERENCES]
        if unsupported:
            raise BenchError(
                f"{', '.join(unsupported)} needs an initial error, which a MAVLink flight (takeoff to the "
                "reference start) cannot have"
            )
    return [
        BenchCase(c, r, params, scenario, float(duration_s), float(rate_hz), float(settle_s), transport,
                  output_mode)
        for c in controllers
        for r in references
    ]


def recovery_time_s(time_s: Sequence[float], error_m: Sequence[float], threshold_m: float) -> float:
    """Time from the first sample until ``error_m`` stays at or below ``threshold_m`` [s].

    0 when it never exceeds the bound, nan when it is above it at the last sample.
    """
    above = [i for i, e in enumerate(error_m) if not e <= threshold_m]  # nan counts as above
    if not above:
        return 0.0
    last = above[-1]
    if last == len(error_m) - 1:
        return float("nan")
    return float(time_s[last + 1] - time_s[0])


def peak_tilt_deg(euler_rad: Sequence[Sequence[float]]) -> float:
    """Largest angle between the body z axis and the vertical, cos(tilt) = cos(roll) cos(pitch) [deg]."""
    worst = 0.0
    for roll, pitch, _ in euler_rad:
        c = max(-1.0, min(1.0, math.cos(roll) * math.cos(pitch)))
        worst = max(worst, math.degrees(math.acos(c)))
    return worst


def run_case(case: BenchCase) -> BenchResult:
    """Run one case; never raises (a failure becomes ``BenchResult.error``)."""
    t0 = time.perf_counter()
    try:
        if case.transport == "mavlink":
            return _run_mavlink_case(case, t0)
        import numpy as np

        from ucfas_mav.simulation import simulate

        trajectory, extra = make_reference(case.reference, case.duration_s)
        scenario = replace(case.scenario, **extra) if extra else case.scenario
        model = controller_params(case.controller, case.params, scenario, case.rate_hz)
        controller = make_controller(case.controller, model, case.rate_hz)
        result = simulate(
            controller,
            trajectory,
            case.params,
            duration_s=case.duration_s,
            rate_hz=case.rate_hz,
            scenario=scenario,
        )
        metrics = result.metrics(settle_s=case.settle_s) if result.steps > 0 else None
        err = np.linalg.norm(result.position_error_ned_m, axis=1) if result.steps else np.zeros(1)
        return BenchResult(
            case=case,
            metrics=metrics,
            peak_position_error_m=float(np.max(err)),
            recovery_s=recovery_time_s(result.time_s, err, RECOVERY_THRESHOLD_M)
            if result.steps
            else math.nan,
            max_tilt_deg=peak_tilt_deg(result.euler_rad) if result.steps else math.nan,
            diverged=bool(result.divergence),
            divergence_reason=result.divergence_reason,
            divergence_time_s=result.divergence_time_s,
            wall_s=time.perf_counter() - t0,
        )
    except Exception as exc:  # one failed run must not lose the others
        return BenchResult(
            case=case,
            metrics=None,
            peak_position_error_m=float("nan"),
            diverged=False,
            error=f"{type(exc).__name__}: {exc}",
            wall_s=time.perf_counter() - t0,
        )


def run_bench(
    cases: Sequence[BenchCase],
    *,
    jobs: int | None = None,
    progress: Callable[[BenchResult, int, int], None] | None = None,
) -> list[BenchResult]:
    """Run the cases, ``jobs`` at a time in worker processes (default ``os.cpu_count()``).

    ``jobs = 1`` runs in this process. Results come back in the order of ``cases``;
    ``progress(result, done, total)`` is called as each finishes.
    """
    n = len(cases)
    jobs = (os.cpu_count() or 1) if jobs is None else int(jobs)
    if jobs < 1:
        raise BenchError(f"jobs must be >= 1, got {jobs}")
    results: list[BenchResult | None] = [None] * n
    if jobs == 1 or n == 1:
        for i, case in enumerate(cases):
            results[i] = run_case(case)
            if progress:
                progress(results[i], i + 1, n)  # type: ignore[arg-type]
        return results  # type: ignore[return-value]
    with ProcessPoolExecutor(max_workers=min(jobs, n)) as pool:
        futures = {pool.submit(run_case, case): i for i, case in enumerate(cases)}
        for done, fut in enumerate(as_completed(futures), start=1):
            i = futures[fut]
            try:
                results[i] = fut.result()
            except Exception as exc:  # a worker process died (run_case itself never raises)
                results[i] = BenchResult(
                    case=cases[i],
                    metrics=None,
                    peak_position_error_m=float("nan"),
                    diverged=False,
                    error=f"worker process failed: {type(exc).__name__}: {exc}",
                )
            if progress:
                progress(results[i], done, n)  # type: ignore[arg-type]
    return results  # type: ignore[return-value]


# --- over MAVLink: the bundled vehicle in lockstep ------------------------------------------


def check_mavlink_scenario(scenario: Scenario) -> None:
    """Raise :class:`BenchError` for scenario knobs the bundled vehicle cannot reproduce."""
    bad = []
    if scenario.torque_scale != 1.0:
        bad.append("torque_scale")
    if (
        any(scenario.initial_position_error_ned_m)
        or any(scenario.initial_euler_error_rad)
        or any(scenario.initial_velocity_error_ned_mps)
        or any(scenario.initial_rates_error_frd_radps)
    ):
        bad.append("initial errors (the flight takes off to the reference start)")
    if bad:
        raise BenchError(f"not available over MAVLink: {'; '.join(bad)}")


def mavlink_vehicle_config(params: VehicleParams, scenario: Scenario):  # -> sim_vehicle.config.VehicleConfig
    """The bundled vehicle's configuration for a case: the nominal vehicle times the scenario.

    Nominal: the default profile (ideal rotors) with ``params``' mass, gravity and inertia.
    Mass and inertia are scaled; ``thrust_scale`` scales the rotors' thrust coefficient
    (roll and pitch torque, made by thrust differences, with it). The vehicle reports its
    rotors' real scales over PARAM (UCF_THR_MAX, UCF_TRQ_MAX_*, MPC_THR_HOVER) and the bridge
    normalises its setpoints by them, as ``fly`` does on any autopilot: over MAVLink a thrust
    scale is a weaker vehicle the bridge is told about, not a model mismatch (in process it
    is one); wind and drag as given;
    gusts through the vehicle's Dryden model with W20 = 10 x gust std (sigma_w = 0.1 W20);
    sensor noise as given (attitude noise = the Euler-angle std); motor lag (on the rotor
    speeds); seed. The command delay is the link's (:func:`mavlink_link_args`).
    """
    from sim_vehicle.config import VehicleConfig

    nominal = VehicleConfig(
        mass_kg=params.mass_kg, gravity_mps2=params.gravity_mps2, inertia_kgm2=params.inertia_kgm2
    )
    sc = scenario
    jx, jy, jz = nominal.inertia_kgm2
    sx, sy, sz = sc.inertia_scale  # type: ignore[misc]
    return nominal.with_(
        mass_kg=nominal.mass_kg * sc.mass_scale,
        inertia_kgm2=(jx * sx, jy * sy, jz * sz),
        rotor_thrust_coeff_nps2=nominal.rotor_thrust_coeff_nps2 * sc.thrust_scale,
        motor_time_constant_s=sc.motor_time_constant_s,
        drag_coeff_nspm=sc.drag_nspm,
        wind_ned_mps=sc.wind_ned_mps,
        dryden_enabled=sc.gust_std_mps > 0.0,
        dryden_w20_mps=10.0 * sc.gust_std_mps,
        position_noise_std_m=sc.position_noise_std_m,
        velocity_noise_std_mps=sc.velocity_noise_std_mps,
        attitude_noise_std_rad=sc.euler_noise_std_rad,
        rates_noise_std_radps=sc.rates_noise_std_radps,
        seed=sc.seed,
    ), nominal


def mavlink_link_args(scenario: Scenario, rate_hz: float) -> tuple[str, ...]:
    """The bundled vehicle's link options for a case: ``latency_steps`` control periods of delay on
    the setpoints (client -> vehicle, none on the telemetry), on vehicle time in lockstep, so a
    setpoint computed from the state of time t acts from t + latency_steps periods, as in process."""
    if not scenario.latency_steps:
        return ()
    delay_us = scenario.latency_steps * round(1e6 / rate_hz)
    return ("--link-latency-ms", f"0,{delay_us / 1000.0!r}")


def _run_mavlink_case(case: BenchCase, t0: float) -> BenchResult:
    """Fly one case over MAVLink: bundled vehicle subprocess (lockstep), the handshake and the bridge.

    The session is the one ``ucfas-mav fly --config`` opens (:func:`ucfas_mav.flight.session.open_session`):
    the controller's model is the nominal vehicle (``case.params``' mass, gravity, inertia), told
    as a user's TOML; the actuator scales (UCF_THR_MAX, UCF_TRQ_MAX_*, MPC_THR_HOVER, the PX4 rate
    loop's parameters) are read over PARAM from the vehicle, as from a real autopilot. The vehicle
    is the nominal one times the scenario (:func:`mavlink_vehicle_config`). The flight plan takes
    off to the reference's start, flies it, holds and lands; the metrics are over the reference.
    """
    import tempfile

    import numpy as np

    from ucfas_mav.core.types import FlightPhase, StepRecord
    from ucfas_mav.flight.bridge import BridgeConfig
    from ucfas_mav.flight.session import open_session

    trajectory, extra = make_reference(case.reference, case.duration_s)
    if extra:
        raise BenchError(f"reference {case.reference!r} is not available over MAVLink")
    vehicle_cfg, nominal = mavlink_vehicle_config(case.params, case.scenario)
    nominal_params = VehicleParams(
        mass_kg=nominal.mass_kg,
        gravity_mps2=nominal.gravity_mps2,
        inertia_kgm2=nominal.inertia_kgm2,
        thrust_min_n=0.0,
        thrust_max_n=nominal.max_thrust_n,
        torque_max_nm=nominal.max_torque_nm,
    )
    times: list[float] = []
    errors: list[float] = []
    eulers: list[tuple[float, float, float]] = []

    def record(rec: StepRecord) -> None:
        if rec.phase is FlightPhase.TRACK:
            times.append(rec.state.time_s)
            errors.append(math.dist(rec.state.position_ned_m, rec.reference.position_ned_m))
            eulers.append(rec.state.euler_rad)

    with tempfile.TemporaryDirectory(prefix="ucfas-bench-") as tmp:
        cfg_path = Path(tmp) / "vehicle.toml"
        vehicle_cfg.save_toml(cfg_path)
        link = mavlink_link_args(case.scenario, case.rate_hz)
        with open_session(vehicle_args=("--config", str(cfg_path), "--quiet", *link)) as fs:
            ident = fs.identify(15.0)
            if not ident.bundled:
                raise BenchError(f"expected the bundled vehicle, found {ident.name}")
            session = fs.configure(rate_hz=case.rate_hz, output_mode=case.output_mode,
                                   user_params=nominal_params)
            model = controller_params(case.controller, session.params, case.scenario, case.rate_hz)
            controller = make_controller(case.controller, model, case.rate_hz)
            loop = BridgeConfig(rate_hz=case.rate_hz, settle_s=case.settle_s)
            flight = fs.bridge(controller, trajectory, loop, record_step=record).run()
    failed = flight.exit_code != 0 or flight.metrics is None
    return BenchResult(
        case=case,
        metrics=flight.metrics,
        peak_position_error_m=float(np.max(errors)) if errors else float("nan"),
        recovery_s=recovery_time_s(times, errors, RECOVERY_THRESHOLD_M) if errors else math.nan,
        max_tilt_deg=peak_tilt_deg(eulers) if eulers else math.nan,
        diverged=failed,
        divergence_reason=flight.message if failed else None,
        divergence_time_s=None,
        wall_s=time.perf_counter() - t0,
    )


# --- presentation ----------------------------------------------------------------------------


def _num(v: float | None, fmt: str = ".3g") -> str:
    if v is None or not math.isfinite(v):
        return "-"
    return format(v, fmt)


TABLE_COLUMNS = (
    "controller",
    "reference",
    "rms [m]",
    "max [m]",
    "true rms [m]",
    "peak [m]",
    "t<10cm [s]",
    "tilt max [deg]",
    "yaw rms [deg]",
    "yaw max [deg]",
    "sat [s]",
    "thrust rms [N]",
    "torque rms [N m]",
    "status",
)


def table_rows(results: Sequence[BenchResult]) -> list[list[str]]:
    """One row of strings per result, columns :data:`TABLE_COLUMNS`."""
    rows = []
    for r in results:
        m = r.metrics
        if r.error is not None:
            status = f"error: {r.error}"
        elif r.diverged:
            status = f"DIVERGED at {_num(r.divergence_time_s, '.2f')} s ({r.divergence_reason})"
        else:
            status = "ok"
        rows.append(
            [
                r.case.controller,
                r.case.reference,
                _num(m.position_rms_m if m else None),
                _num(m.position_max_m if m else None),
                _num(m.true_position_rms_m if m else None),
                _num(r.peak_position_error_m),
                _num(r.recovery_s, ".2f"),
                _num(r.max_tilt_deg, ".1f"),
                _num(math.degrees(m.yaw_rms_rad) if m else None),
                _num(math.degrees(m.yaw_max_rad) if m else None),
                _num(m.saturated_s if m else None, ".2f"),
                _num(m.effort_thrust_n_rms if m else None, ".4g"),
                _num(m.effort_torque_nm_rms if m else None),
                status,
            ]
        )
    return rows


def format_table(results: Sequence[BenchResult]) -> str:
    """Plain-text table, columns aligned (text left, numbers right)."""
    rows = table_rows(results)
    header = list(TABLE_COLUMNS)
    widths = [max(len(header[i]), *(len(row[i]) for row in rows)) for i in range(len(header))]
    left = {0, 1, len(header) - 1}

    def fmt(cells: list[str]) -> str:
        parts = [c.ljust(w) if i in left else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths))]
        return "  ".join(parts).rstrip()

    lines = [fmt(header), "  ".join("-" * w for w in widths)]
    lines += [fmt(row) for row in rows]
    return "\n".join(lines)


def _clean(obj: object) -> object:
    """JSON-safe: non-finite floats become None, tuples become lists."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def result_to_dict(r: BenchResult) -> dict[str, object]:
    """JSON-ready form of one result (non-finite numbers as null)."""
    return _clean(
        {
            "controller": r.case.controller,
            "reference": r.case.reference,
            "transport": r.case.transport,
            "status": r.status,
            "diverged": r.diverged,
            "divergence_reason": r.divergence_reason,
            "divergence_time_s": r.divergence_time_s,
            "error": r.error,
            "peak_position_error_m": r.peak_position_error_m,
            "recovery_s": r.recovery_s,
            "recovery_threshold_m": RECOVERY_THRESHOLD_M,
            "max_tilt_deg": r.max_tilt_deg,
            "wall_s": r.wall_s,
            "metrics": r.metrics.to_dict() if r.metrics is not None else None,
        }
    )  # type: ignore[return-value]


def results_to_json(results: Sequence[BenchResult], **extra: object) -> str:
    """The whole benchmark as a JSON document: set-up (from the first case) and one entry per run."""
    setup: dict[str, object] = {}
    if results:
        c = results[0].case
        setup = {
            "params": c.params.to_dict(),
            "scenario": c.scenario.to_dict(),
            "duration_s": c.duration_s,
            "rate_hz": c.rate_hz,
            "settle_s": c.settle_s,
            "transport": c.transport,
            "output_mode": c.output_mode,
        }
    doc = {"version": 1, "setup": setup, **extra, "results": [result_to_dict(r) for r in results]}
    return json.dumps(_clean(doc), indent=2, allow_nan=False)


def plot_rms(results: Sequence[BenchResult], path: str | Path) -> Path:
    """Grouped bar chart (log scale) of RMS position error per reference and controller; returns the path.

    Failed or diverged runs are drawn as hatched bars at the top of the axis, labelled.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    path = Path(path)
    refs = list(dict.fromkeys(r.case.reference for r in results))
    ctls = list(dict.fromkeys(r.case.controller for r in results))
    by_key = {(r.case.controller, r.case.reference): r for r in results}
    good = [
        r.metrics.position_rms_m
        for r in results
        if r.metrics is not None and r.status == "ok" and r.metrics.position_rms_m > 0
    ]
    top = max(good) * 10.0 if good else 1.0
    bottom = min(good) / 10.0 if good else 1e-3
    fig, ax = plt.subplots(figsize=(max(6.0, 1.6 * len(refs) + 2.0), 4.5))
    width = 0.8 / max(1, len(ctls))
    x = np.arange(len(refs))
    for j, c in enumerate(ctls):
        vals, failed = [], []
        for ref in refs:
            r = by_key.get((c, ref))
            ok = r is not None and r.status == "ok" and r.metrics is not None
            vals.append(max(r.metrics.position_rms_m, bottom) if ok else top)  # type: ignore[union-attr]
            failed.append(not ok)
        pos = x - 0.4 + width * (j + 0.5)
        bars = ax.bar(pos, vals, width, label=c)
        for b, f in zip(bars, failed):
            if f:
                b.set_hatch("//")
                b.set_alpha(0.4)
                ax.text(
                    b.get_x() + b.get_width() / 2, top, "fail", ha="center", va="top", fontsize=7, rotation=90
                )
    ax.set_yscale("log")
    ax.set_ylim(bottom, top * 1.5)
    ax.set_xticks(x)
    ax.set_xticklabels(refs)
    ax.set_ylabel("RMS position error after settling [m]")
    ax.set_title("Tracking benchmark")
    ax.grid(True, axis="y", which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
