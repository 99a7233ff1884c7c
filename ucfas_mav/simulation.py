"""In-process simulation of a controller flying a reference: the paper's experiment.

Plant: :class:`ucfas_mav.core.rigid_body.RigidBody` (NED/FRD, quaternion attitude,
fixed-step RK4). The controller runs every control period ``1 / rate_hz`` on the state
at that instant; its command is held (zero-order hold) for the period, over which the
plant takes ``physics_substeps`` RK4 steps. Between controller and plant
sit the actuator model and the scenario's disturbances (:class:`Scenario`):

    command -> clamp to the vehicle's limits (VehicleParams) -> delay (latency_steps)
            -> first-order motor lag -> x thrust_scale / torque_scale -> rigid body

Wind acts through linear drag on the air-relative velocity, F = -drag (v - wind), and
through the aerodynamic model of :mod:`ucfas_mav.core.aerodynamics` when the scenario
gives it coefficients (rotor H-force and inflow, translational lift, frame drag, ground
effect), evaluated at the start of each physics step from the airspeed, the body rates and
the rotor speeds of the exact Quad-X inverse mix of the produced thrust and torque
(geometry ``arm_length_m``, ``rotor_thrust_coeff_nps2``, ``rotor_moment_coeff_nmps2``).
An external force and torque, constant plus a ramp (``Scenario.force_*``, ``torque_*``),
act on the body as well (held over each substep at its midpoint time).
The state the controller sees may carry seeded Gaussian sensor noise; the arrays in
:class:`SimulationResult` are the true state.

A run stops early (``divergence`` set, with the reason) when the state becomes
non-finite, the controller returns a non-finite command, or the position error
exceeds ``max_position_error_m``.
"""

from __future__ import annotations

import math
import operator
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from time import perf_counter
from typing import Literal

import numpy as np

from ucfas_mav.core.aerodynamics import AeroCoefficients, Aerodynamics, QuadXGeometry
from ucfas_mav.core.frames import euler_zyx_to_quat, quat_rotate, quat_to_euler_zyx, wrap_pi
from ucfas_mav.core.metrics import DEFAULT_SETTLE_S, TrackingMetrics, tracking_metrics
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.rigid_body import RigidBody, RigidBodyState
from ucfas_mav.core.types import (
    SATURATION_MASK,
    ZERO3,
    Controller,
    ControlOutput,
    Limit,
    ReferenceSample,
    Vec3,
    VehicleState,
)
from ucfas_mav.reference.flatness import reference_attitude
from ucfas_mav.reference.trajectories import Trajectory

_TORQUE_BITS = (Limit.TORQUE_X, Limit.TORQUE_Y, Limit.TORQUE_Z)
#: ``on_step(step, state_seen, reference, output, compute_s)`` (see :func:`simulate`).
StepTap = Callable[[int, VehicleState, ReferenceSample, ControlOutput, float], None]
#: Longest run simulate() accepts (every step is kept in memory): 11 h at 250 Hz.
MAX_STEPS = 10_000_000


def _finite_vec3(name: str, value: object) -> Vec3:
    try:
        a, b, c = value  # type: ignore[misc]
        v = (float(a), float(b), float(c))
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 numbers, got {value!r}") from None
    if not all(math.isfinite(x) for x in v):
        raise ValueError(f"{name} must be finite, got {v}")
    return v


@dataclass(frozen=True)
class Scenario:
    """Differences between the ideal paper set-up and the simulated flight.

    Attributes:
        mass_scale, inertia_scale, thrust_scale, torque_scale: plant vs. controller
            model: plant mass = mass_scale * params.mass_kg, inertia per FRD axis
            (a number or 3 numbers), produced thrust/torque = scale * applied command.
        wind_ned_mps: constant wind [m/s, NED].
        gust_std_mps, gust_time_constant_s: Gauss-Markov gusts per NED axis (standard
            deviation [m/s], correlation time [s]), seeded.
        drag_nspm: linear drag on the air-relative velocity [N s/m]; wind needs it (or the
            aerodynamic model) > 0.
        rotor_drag_coeff_kgprad, rotor_inflow_coeff_kgprad, translational_lift_coeff_kgpm,
        parasitic_drag_coeff_kgpm, ground_effect_rotor_radius_m: the aerodynamic model
            (:class:`ucfas_mav.core.aerodynamics.AeroCoefficients`); all 0 = none.
        arm_length_m, rotor_thrust_coeff_nps2, rotor_moment_coeff_nmps2: the Quad-X
            geometry the aerodynamic model's rotor speeds come from (the bundled vehicle's).
        position_noise_std_m, velocity_noise_std_mps, euler_noise_std_rad,
        rates_noise_std_radps: white Gaussian noise on the state the controller sees
            [m, m/s, rad, rad/s], seeded.
        latency_steps: command delay in control periods (the first command fills it).
        motor_time_constant_s: first-order lag on thrust and torque [s] (0: none); its
            state starts at the first command.
        start: "reference": the state that flies the reference's first sample exactly
            (position, velocity, attitude and rates from differential flatness);
            "rest": at rest and level at the reference's start position and yaw.
        initial_position_error_ned_m, initial_velocity_error_ned_mps,
        initial_euler_error_rad, initial_rates_error_frd_radps: added to that start
            [m, m/s, rad (roll, pitch, yaw), rad/s].
        force_ned_n, force_rate_ned_nps: external force F(t) = force + rate * t on the body
            [N, N/s, NED].
        torque_frd_nm, torque_rate_frd_nmps: external torque likewise [N m, N m/s, FRD].
        seed: seed of every random stream (noise and gusts draw from separate streams).
    """

    mass_scale: float = 1.0
    inertia_scale: float | Vec3 = 1.0
    thrust_scale: float = 1.0
    torque_scale: float = 1.0
    wind_ned_mps: Vec3 = ZERO3
    gust_std_mps: float = 0.0
    gust_time_constant_s: float = 2.0
    drag_nspm: float = 0.0
    rotor_drag_coeff_kgprad: float = 0.0
    rotor_inflow_coeff_kgprad: float = 0.0
    translational_lift_coeff_kgpm: float = 0.0
    parasitic_drag_coeff_kgpm: Vec3 = ZERO3
    ground_effect_rotor_radius_m: float = 0.0
    arm_length_m: float = 0.17
    rotor_thrust_coeff_nps2: float = 3.0e-6
    rotor_moment_coeff_nmps2: float = 4.8e-8
    position_noise_std_m: float = 0.0
    velocity_noise_std_mps: float = 0.0
    euler_noise_std_rad: float = 0.0
    rates_noise_std_radps: float = 0.0
    latency_steps: int = 0
    motor_time_constant_s: float = 0.0
    start: Literal["reference", "rest"] = "reference"
    initial_position_error_ned_m: Vec3 = ZERO3
    initial_velocity_error_ned_mps: Vec3 = ZERO3
    initial_euler_error_rad: Vec3 = ZERO3
    initial_rates_error_frd_radps: Vec3 = ZERO3
    force_ned_n: Vec3 = ZERO3
    force_rate_ned_nps: Vec3 = ZERO3
    torque_frd_nm: Vec3 = ZERO3
    torque_rate_frd_nmps: Vec3 = ZERO3
    seed: int = 0

    def __post_init__(self) -> None:
        scalars = {
            "mass_scale": (self.mass_scale, True),
            "thrust_scale": (self.thrust_scale, True),
            "torque_scale": (self.torque_scale, True),
            "gust_time_constant_s": (self.gust_time_constant_s, True),
            "gust_std_mps": (self.gust_std_mps, False),
            "drag_nspm": (self.drag_nspm, False),
            "rotor_drag_coeff_kgprad": (self.rotor_drag_coeff_kgprad, False),
            "rotor_inflow_coeff_kgprad": (self.rotor_inflow_coeff_kgprad, False),
            "translational_lift_coeff_kgpm": (self.translational_lift_coeff_kgpm, False),
            "ground_effect_rotor_radius_m": (self.ground_effect_rotor_radius_m, False),
            "arm_length_m": (self.arm_length_m, True),
            "rotor_thrust_coeff_nps2": (self.rotor_thrust_coeff_nps2, True),
            "rotor_moment_coeff_nmps2": (self.rotor_moment_coeff_nmps2, True),
            "position_noise_std_m": (self.position_noise_std_m, False),
            "velocity_noise_std_mps": (self.velocity_noise_std_mps, False),
            "euler_noise_std_rad": (self.euler_noise_std_rad, False),
            "rates_noise_std_radps": (self.rates_noise_std_radps, False),
            "motor_time_constant_s": (self.motor_time_constant_s, False),
        }
        for name, (value, strictly) in scalars.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"Scenario.{name} must be a finite number, got {value!r}")
            if (strictly and value <= 0) or value < 0:
                raise ValueError(f"Scenario.{name} must be {'> 0' if strictly else '>= 0'}, got {value}")
            object.__setattr__(self, name, float(value))
        inertia = self.inertia_scale
        if isinstance(inertia, (int, float)) and not isinstance(inertia, bool):
            inertia = (inertia, inertia, inertia)
        inertia = _finite_vec3("Scenario.inertia_scale", inertia)
        if any(v <= 0 for v in inertia):
            raise ValueError(f"Scenario.inertia_scale must be > 0, got {inertia}")
        object.__setattr__(self, "inertia_scale", inertia)
        for name in ("wind_ned_mps", "parasitic_drag_coeff_kgpm", "initial_position_error_ned_m",
                     "initial_velocity_error_ned_mps", "initial_euler_error_rad",
                     "initial_rates_error_frd_radps", "force_ned_n", "force_rate_ned_nps", "torque_frd_nm",
                     "torque_rate_frd_nmps"):
            object.__setattr__(self, name, _finite_vec3(f"Scenario.{name}", getattr(self, name)))
        lat = self.latency_steps
        if isinstance(lat, bool) or not isinstance(lat, int) or lat < 0:
            raise ValueError(f"Scenario.latency_steps must be an integer >= 0, got {self.latency_steps!r}")
        if self.start not in ("reference", "rest"):
            raise ValueError(f"Scenario.start must be 'reference' or 'rest', got {self.start!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"Scenario.seed must be an integer >= 0, got {self.seed!r}")
        if any(v < 0 for v in self.parasitic_drag_coeff_kgpm):
            raise ValueError(
                f"Scenario.parasitic_drag_coeff_kgpm must be >= 0, got {self.parasitic_drag_coeff_kgpm}"
            )
        windy = any(self.wind_ned_mps) or self.gust_std_mps > 0
        if windy and self.drag_nspm <= 0 and self.aero_coefficients().is_ideal:
            raise ValueError(
                "wind acts on the vehicle through drag: set Scenario.drag_nspm > 0 (e.g. 0.1 N s/m) or "
                "the aerodynamic coefficients"
            )

    def aero_coefficients(self) -> AeroCoefficients:
        """The scenario's aerodynamic coefficients (all zero: none)."""
        return AeroCoefficients.of(self)

    def rotor_geometry(self) -> QuadXGeometry:
        """The Quad-X geometry of the aerodynamic model."""
        return QuadXGeometry(
            self.arm_length_m, self.rotor_thrust_coeff_nps2, self.rotor_moment_coeff_nmps2
        )

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form (tuples become lists)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


@dataclass(frozen=True)
class SimulationResult:
    """Time series of one simulated run (N control steps; true state, not the noisy one).

    Attributes:
        time_s: (N,) control instants [s].
        position_ned_m, velocity_ned_mps: (N, 3) [m, m/s, NED].
        euler_rad: (N, 3) Z-Y-X roll, pitch, yaw of FRD in NED [rad] (yaw wrapped to (-pi, pi]).
        rates_frd_radps: (N, 3) [rad/s, FRD].
        reference_position_ned_m, reference_velocity_ned_mps, reference_acceleration_ned_mps2: (N, 3).
        reference_yaw_rad, reference_yaw_rate_radps: (N,) [rad, rad/s] (continuous).
        thrust_n, torque_frd_nm: (N,), (N, 3) the controller's commands [N, N m FRD].
        applied_thrust_n, applied_torque_frd_nm: what the plant produced, mean over each
            control period (after clamp, delay, lag and scale) [N, N m FRD].
        limits: (N,) int bit sets of :class:`ucfas_mav.core.types.Limit` (the controller's, plus
            the vehicle's clamp).
        diagnostics: one array per numeric field of the controller's diagnostics
            dataclass (e.g. "u0", "u2"), empty if it has none.
        divergence: the run stopped early; divergence_reason / divergence_time_s say why, when.
        controller_name, rate_hz, physics_substeps, params, scenario: the set-up.
    """

    time_s: np.ndarray
    position_ned_m: np.ndarray
    velocity_ned_mps: np.ndarray
    euler_rad: np.ndarray
    rates_frd_radps: np.ndarray
    reference_position_ned_m: np.ndarray
    reference_velocity_ned_mps: np.ndarray
    reference_acceleration_ned_mps2: np.ndarray
    reference_yaw_rad: np.ndarray
    reference_yaw_rate_radps: np.ndarray
    thrust_n: np.ndarray
    torque_frd_nm: np.ndarray
    applied_thrust_n: np.ndarray
    applied_torque_frd_nm: np.ndarray
    limits: np.ndarray
    diagnostics: Mapping[str, np.ndarray]
    divergence: bool
    divergence_reason: str | None
    divergence_time_s: float | None
    controller_name: str
    rate_hz: float
    physics_substeps: int
    params: VehicleParams
    scenario: Scenario = field(default_factory=Scenario)

    @property
    def steps(self) -> int:
        """Number of control steps simulated."""
        return int(self.time_s.size)

    @property
    def saturated(self) -> np.ndarray:
        """(N,) bool: an actuator limit clipped the command at that step."""
        return (self.limits & SATURATION_MASK) != 0

    @property
    def yaw_unwrapped_rad(self) -> np.ndarray:
        """(N,) flown yaw made continuous [rad], starting within pi of the reference."""
        yaw = np.unwrap(self.euler_rad[:, 2])
        if yaw.size:
            yaw = yaw + 2.0 * np.pi * np.round((self.reference_yaw_rad[0] - yaw[0]) / (2.0 * np.pi))
        return yaw

    @property
    def position_error_ned_m(self) -> np.ndarray:
        """(N, 3) flown minus reference position [m, NED]."""
        return self.position_ned_m - self.reference_position_ned_m

    def reference_euler_rad(self) -> np.ndarray:
        """(N, 3) reference roll, pitch (differential flatness, :func:`reference_attitude`) and yaw [rad].

        Rows whose reference acceleration asks for no upright thrust are NaN.
        """
        out = np.full((self.steps, 3), np.nan)
        g = self.params.gravity_mps2
        for i, (acc, yaw) in enumerate(zip(self.reference_acceleration_ned_mps2.tolist(),
                                           self.reference_yaw_rad.tolist())):
            try:
                euler, _ = reference_attitude(ReferenceSample(0.0, ZERO3, acceleration_ned_mps2=tuple(acc),
                                                              yaw_rad=yaw), g)
            except ValueError:
                continue
            out[i] = euler
        return out

    def metrics(self, settle_s: float = DEFAULT_SETTLE_S) -> TrackingMetrics:
        """Tracking metrics (errors after ``settle_s`` [s]); see :mod:`ucfas_mav.core.metrics`."""
        if self.steps == 0:
            raise ValueError("the run has no samples")
        return tracking_metrics(
            self.time_s,
            self.position_ned_m,
            self.reference_position_ned_m,
            self.euler_rad[:, 2],
            self.reference_yaw_rad,
            saturated=self.saturated,
            thrust_n=self.thrust_n,
            torque_frd_nm=self.torque_frd_nm,
            settle_s=settle_s,
        )


def _diagnostic_fields(diag: object) -> tuple[str, ...]:
    """Numeric (float, int or tuple of numbers) fields of a diagnostics dataclass."""
    if diag is None or not is_dataclass(diag):
        return ()
    names = []
    for f in fields(diag):
        v = getattr(diag, f.name)
        if isinstance(v, (int, float)) or (
            isinstance(v, tuple) and v and all(isinstance(x, (int, float)) for x in v)
        ):
            names.append(f.name)
    return tuple(names)


def simulate(
    controller: Controller,
    trajectory: Trajectory,
    params: VehicleParams,
    *,
    duration_s: float | None = None,
    rate_hz: float = 250.0,
    physics_substeps: int = 1,
    scenario: Scenario | None = None,
    max_position_error_m: float = 50.0,
    on_step: StepTap | None = None,
) -> SimulationResult:
    """Fly ``trajectory`` with ``controller`` on the simulated vehicle ``params``.

    Args:
        controller: any :class:`ucfas_mav.core.types.Controller` (reset before the run).
        trajectory: the reference (NED).
        params: the vehicle: its mass, inertia and gravity (times the scenario's scales)
            make the plant, its thrust and torque limits clamp the commands.
        duration_s: simulated time [s]; default the trajectory's duration.
        rate_hz: control rate [Hz]; the command is held for 1 / rate_hz.
        physics_substeps: RK4 steps of the plant per control period (>= 1).
        scenario: disturbances and mismatches (default: none, the paper's ideal set-up).
        max_position_error_m: position error beyond which the run is declared diverged [m].
        on_step: called after every control step with (step index, the state the controller
            saw, the reference sample, its output, compute time [s]): e.g. to record the run.
    """
    scenario = scenario or Scenario()
    if not isinstance(controller, Controller):
        raise ValueError(f"{controller!r} does not implement the Controller protocol (name, compute, reset)")
    if not isinstance(trajectory, Trajectory):
        raise ValueError(f"{trajectory!r} is not a Trajectory")
    if not isinstance(params, VehicleParams):
        raise ValueError(f"params must be a VehicleParams, got {params!r}")
    duration = trajectory.duration_s if duration_s is None else float(duration_s)
    if not math.isfinite(duration) or duration <= 0.0:
        raise ValueError(f"duration_s must be > 0, got {duration_s}")
    rate = float(rate_hz)
    if not math.isfinite(rate) or rate <= 0.0:
        raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
    if isinstance(physics_substeps, bool) or not isinstance(physics_substeps, int) or physics_substeps < 1:
        raise ValueError(f"physics_substeps must be an integer >= 1, got {physics_substeps!r}")
    if not math.isfinite(max_position_error_m) or max_position_error_m <= 0.0:
        raise ValueError(f"max_position_error_m must be > 0, got {max_position_error_m}")
    n_steps = round(duration * rate)
    if n_steps < 1:
        raise ValueError(f"duration_s = {duration} s is shorter than one control period (1/{rate} s)")
    if n_steps > MAX_STEPS:
        raise ValueError(f"{n_steps} control steps requested; at most {MAX_STEPS} are kept in memory")
    dt = 1.0 / rate
    h = dt / physics_substeps
    sc = scenario
    g = params.gravity_mps2

    # --- plant and its initial state ---------------------------------------------------
    jx, jy, jz = params.inertia_kgm2
    sx, sy, sz = sc.inertia_scale  # type: ignore[misc]
    body = RigidBody(params.mass_kg * sc.mass_scale, (jx * sx, jy * sy, jz * sz), g)
    ref0 = trajectory.sample(0.0)
    if sc.start == "reference":
        euler0, rates0 = reference_attitude(ref0, g)
        vel0 = ref0.velocity_ned_mps
    else:
        euler0, rates0, vel0 = (0.0, 0.0, ref0.yaw_rad), ZERO3, ZERO3
    e_p, e_v, e_e, e_w = (sc.initial_position_error_ned_m, sc.initial_velocity_error_ned_mps,
                          sc.initial_euler_error_rad, sc.initial_rates_error_frd_radps)
    body.state = RigidBodyState(
        (ref0.position_ned_m[0] + e_p[0], ref0.position_ned_m[1] + e_p[1], ref0.position_ned_m[2] + e_p[2]),
        (vel0[0] + e_v[0], vel0[1] + e_v[1], vel0[2] + e_v[2]),
        euler_zyx_to_quat(euler0[0] + e_e[0], euler0[1] + e_e[1], euler0[2] + e_e[2]),
        (rates0[0] + e_w[0], rates0[1] + e_w[1], rates0[2] + e_w[2]),
    )
    step = body.step

    # --- random streams (separate, so enabling one does not change another) --------------
    ss_noise, ss_gust = np.random.SeedSequence(sc.seed).spawn(2)
    noise_std = (sc.position_noise_std_m, sc.velocity_noise_std_mps, sc.euler_noise_std_rad,
                 sc.rates_noise_std_radps)
    noisy = any(s > 0 for s in noise_std)
    noise_rows: list[list[float]] = []
    if noisy:
        scale = np.repeat(np.array(noise_std), 3)
        noise_rows = (np.random.default_rng(ss_noise).standard_normal((n_steps, 12)) * scale).tolist()
    gust_rows: list[list[float]] = []
    if sc.gust_std_mps > 0:
        a = math.exp(-dt / sc.gust_time_constant_s)
        white = np.random.default_rng(ss_gust).standard_normal((n_steps, 3)) * sc.gust_std_mps
        gust = np.empty_like(white)
        gust[0] = white[0]
        b = math.sqrt(1.0 - a * a)
        for k in range(1, n_steps):
            gust[k] = a * gust[k - 1] + b * white[k]
        gust_rows = gust.tolist()
    drag = sc.drag_nspm
    wind = sc.wind_ned_mps
    f0, f1, m0, m1 = sc.force_ned_n, sc.force_rate_ned_nps, sc.torque_frd_nm, sc.torque_rate_frd_nmps
    external = any(f0) or any(f1) or any(m0) or any(m1)
    aero_model = Aerodynamics(sc.rotor_geometry(), sc.aero_coefficients())
    aero = None if aero_model.is_ideal else aero_model
    speeds_of = sc.rotor_geometry().rotor_speeds_radps

    # --- actuator chain -------------------------------------------------------------------
    t_lo, t_hi = params.thrust_min_n, params.thrust_max_n
    tq_max = params.torque_max_nm
    delay: deque[tuple[float, float, float, float]] | None = (
        deque(maxlen=sc.latency_steps + 1) if sc.latency_steps > 0 else None
    )
    tau_m = sc.motor_time_constant_s
    lag_a = math.exp(-h / tau_m) if tau_m > 0 else 0.0
    # mean of u + (y0 - u) e^(-s/tau) over a substep: u + (y0 - u) * lag_mean
    lag_mean = tau_m / h * (1.0 - lag_a) if tau_m > 0 else 0.0
    lag_state: list[float] | None = None
    k_thrust, k_torque = sc.thrust_scale, sc.torque_scale

    controller.reset()
    rec_state: list[tuple[float, ...]] = []
    rec_ref: list[tuple[float, ...]] = []
    rec_cmd: list[tuple[float, ...]] = []
    rec_limits: list[int] = []
    rec_diag: list[tuple[object, ...]] = []
    diag_names: tuple[str, ...] | None = None
    diag_get = None
    divergence_reason: str | None = None
    divergence_time: float | None = None
    isfinite = math.isfinite
    max_err2 = max_position_error_m * max_position_error_m  # inf, not OverflowError, for huge bounds

    for k in range(n_steps):
        t = k * dt
        st = body.state
        pos, vel, quat, rates = st.position_ned_m, st.velocity_ned_mps, st.quat_frd_to_ned, st.rates_frd_radps
        euler = quat_to_euler_zyx(quat)
        ref = trajectory.sample(t)
        rp = ref.position_ned_m
        ex, ey, ez = pos[0] - rp[0], pos[1] - rp[1], pos[2] - rp[2]
        err2 = ex * ex + ey * ey + ez * ez
        # one sum carries any NaN/inf (a finite overflow to inf is a divergence as well)
        total = (vel[0] + vel[1] + vel[2] + quat[0] + quat[1] + quat[2] + quat[3]
                 + rates[0] + rates[1] + rates[2])
        if not (isfinite(err2) and isfinite(total)):
            divergence_reason, divergence_time = "state became non-finite", t
            break
        if err2 > max_err2:
            divergence_reason = f"position error {math.sqrt(err2):.3g} m exceeds {max_position_error_m:g} m"
            divergence_time = t
            break
        if noisy:
            n = noise_rows[k]
            seen = VehicleState(
                t,
                (pos[0] + n[0], pos[1] + n[1], pos[2] + n[2]),
                (vel[0] + n[3], vel[1] + n[4], vel[2] + n[5]),
                (euler[0] + n[6], euler[1] + n[7], wrap_pi(euler[2] + n[8])),
                (rates[0] + n[9], rates[1] + n[10], rates[2] + n[11]),
            )
        else:
            seen = VehicleState(t, pos, vel, euler, rates)
        if on_step is None:
            out = controller.compute(seen, ref)
        else:
            c0 = perf_counter()
            out = controller.compute(seen, ref)
            on_step(k, seen, ref, out, perf_counter() - c0)
        cmd = out.command
        thrust = cmd.thrust_n
        tx, ty, tz = cmd.torque_frd_nm
        limits = int(out.limits)
        if not (isfinite(thrust) and isfinite(tx) and isfinite(ty) and isfinite(tz)):
            divergence_reason, divergence_time = "controller returned a non-finite command", t
            break
        # the vehicle's actuator limits
        if thrust > t_hi:
            thrust_c, limits = t_hi, limits | Limit.THRUST_HIGH
        elif thrust < t_lo:
            thrust_c, limits = t_lo, limits | Limit.THRUST_LOW
        else:
            thrust_c = thrust
        torque_c = [tx, ty, tz]
        for i in range(3):
            m = tq_max[i]
            if torque_c[i] > m:
                torque_c[i], limits = m, limits | _TORQUE_BITS[i]
            elif torque_c[i] < -m:
                torque_c[i], limits = -m, limits | _TORQUE_BITS[i]
        applied = (thrust_c, torque_c[0], torque_c[1], torque_c[2])
        if delay is not None:
            if not delay:
                delay.extend([applied] * sc.latency_steps)
            delay.append(applied)
            applied = delay.popleft()
        # plant over one control period (motor lag and drag per substep)
        if tau_m > 0 and lag_state is None:
            lag_state = list(applied)
        mean_out = [0.0, 0.0, 0.0, 0.0]
        for sub in range(physics_substeps):
            if lag_state is not None:
                u = [applied[i] + (lag_state[i] - applied[i]) * lag_mean for i in range(4)]
                lag_state = [applied[i] + (lag_state[i] - applied[i]) * lag_a for i in range(4)]
            else:
                u = applied
            f_thrust = u[0] * k_thrust
            f_tx, f_ty, f_tz = u[1] * k_torque, u[2] * k_torque, u[3] * k_torque
            if external:
                ts = t + (sub + 0.5) * h
                ext_f = (f0[0] + f1[0] * ts, f0[1] + f1[1] * ts, f0[2] + f1[2] * ts)
                e_tx, e_ty, e_tz = m0[0] + m1[0] * ts, m0[1] + m1[1] * ts, m0[2] + m1[2] * ts
            else:
                ext_f, e_tx, e_ty, e_tz = ZERO3, 0.0, 0.0, 0.0
            if aero is not None:
                gw = gust_rows[k] if gust_rows else ZERO3
                bs = body.state
                v = bs.velocity_ned_mps
                qw, qx, qy, qz = q_b = bs.quat_frd_to_ned
                air = (v[0] - wind[0] - gw[0], v[1] - wind[1] - gw[1], v[2] - wind[2] - gw[2])
                fa, ma = aero.wrench(quat_rotate((qw, -qx, -qy, -qz), air), bs.rates_frd_radps,
                                     speeds_of(f_thrust, (f_tx, f_ty, f_tz)), -bs.position_ned_m[2])
                fn = quat_rotate(q_b, fa)
                step(h, f_thrust, (f_tx + ma[0] + e_tx, f_ty + ma[1] + e_ty, f_tz + ma[2] + e_tz),
                     (fn[0] - drag * air[0] + ext_f[0], fn[1] - drag * air[1] + ext_f[1],
                      fn[2] - drag * air[2] + ext_f[2]))
            elif drag > 0.0:
                gw = gust_rows[k] if gust_rows else ZERO3
                v = body.state.velocity_ned_mps
                step(h, f_thrust, (f_tx + e_tx, f_ty + e_ty, f_tz + e_tz),
                     (-drag * (v[0] - wind[0] - gw[0]) + ext_f[0],
                      -drag * (v[1] - wind[1] - gw[1]) + ext_f[1],
                      -drag * (v[2] - wind[2] - gw[2]) + ext_f[2]))
            elif external:
                step(h, f_thrust, (f_tx + e_tx, f_ty + e_ty, f_tz + e_tz), ext_f)
            else:
                step(h, f_thrust, (f_tx, f_ty, f_tz))
            mean_out[0] += f_thrust
            mean_out[1] += f_tx
            mean_out[2] += f_ty
            mean_out[3] += f_tz
        inv = 1.0 / physics_substeps
        rec_state.append((*pos, *vel, *euler, *rates))
        rec_ref.append(
            (*rp, *ref.velocity_ned_mps, *ref.acceleration_ned_mps2, ref.yaw_rad, ref.yaw_rate_radps)
        )
        rec_cmd.append((cmd.thrust_n, tx, ty, tz, mean_out[0] * inv, mean_out[1] * inv, mean_out[2] * inv,
                        mean_out[3] * inv))
        rec_limits.append(limits)
        if diag_names is None:
            diag_names = _diagnostic_fields(out.diagnostics)
            diag_get = operator.attrgetter(*diag_names) if diag_names else None
        if diag_get is not None:
            try:
                values = diag_get(out.diagnostics)
            except AttributeError:
                values = (math.nan,) * len(diag_names)
            rec_diag.append(values if len(diag_names) > 1 else (values,))

    n = len(rec_state)
    s = np.array(rec_state, dtype=float).reshape(n, 12)
    r = np.array(rec_ref, dtype=float).reshape(n, 11)
    c = np.array(rec_cmd, dtype=float).reshape(n, 8)
    diagnostics: dict[str, np.ndarray] = {}
    if diag_names and rec_diag:
        for i, name in enumerate(diag_names):
            try:
                diagnostics[name] = np.array([row[i] for row in rec_diag], dtype=float)
            except (TypeError, ValueError):
                continue
    return SimulationResult(
        time_s=np.arange(n) * dt,
        position_ned_m=s[:, 0:3],
        velocity_ned_mps=s[:, 3:6],
        euler_rad=s[:, 6:9],
        rates_frd_radps=s[:, 9:12],
        reference_position_ned_m=r[:, 0:3],
        reference_velocity_ned_mps=r[:, 3:6],
        reference_acceleration_ned_mps2=r[:, 6:9],
        reference_yaw_rad=r[:, 9],
        reference_yaw_rate_radps=r[:, 10],
        thrust_n=c[:, 0],
        torque_frd_nm=c[:, 1:4],
        applied_thrust_n=c[:, 4],
        applied_torque_frd_nm=c[:, 5:8],
        limits=np.array(rec_limits, dtype=np.int64),
        diagnostics=diagnostics,
        divergence=divergence_reason is not None,
        divergence_reason=divergence_reason,
        divergence_time_s=divergence_time,
        controller_name=str(getattr(controller, "name", type(controller).__name__)),
        rate_hz=rate,
        physics_substeps=physics_substeps,
        params=params,
        scenario=sc,
    )
