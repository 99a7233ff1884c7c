"""Known actuator dynamics for UC-FAS: a first-order motor lag and a transport delay.

Actuator model (the controller's own, from :class:`~ucfas_mav.core.params.VehicleParams`)::

    a command u sent at t_s takes effect at t_s + D        (D = command_latency_s)
    the produced thrust and torques y follow y' = (u_eff - y) / tau_m   (tau_m = motor_time_constant_s)

**Lag lead.** ``(tau_m s + 1)^-1 (1 + tau_m s) = 1``: commanding ``u = y* + tau_m y*'``
makes the lag's output follow ``y*``. UC-FAS knows the thrust's derivative analytically:
``T = m u0 / (cos(phi) cos(theta))`` gives ``T' = T (u0'/u0 + tan(phi) phi' + tan(theta) theta')``
(Euler rates from the body rates, Z-Y-X). The torque's derivative would need the fifth
derivative of the position chain; it is taken as the backward difference of the law's own
(unsaturated) torque over the last control step.

**Delay prediction.** The command computed at t acts from t + D. The controller keeps the
commands it sent, knows which of them act over [t, t + D] (and its lag model's output at
t), and integrates its rigid-body model (:class:`~ucfas_mav.core.rigid_body.RigidBody`,
RK4, with the disturbance observer's force and torque estimates when it has one) from the
measured state to t + D; the law then runs on that predicted state against the reference
at t + D (:func:`shift_reference`, Taylor from the sample's derivatives: exact for the
position up to the snap, for the yaw up to its second derivative).

The observer sees the measured state; its model of the applied command over each control
interval is this module's (:meth:`ActuatorModel.mean_applied`), so a known lag or delay is
not taken for a disturbance.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass, field

from ucfas_mav.core.frames import euler_zyx_to_quat, quat_to_euler_zyx
from ucfas_mav.core.rigid_body import RigidBody, RigidBodyState
from ucfas_mav.core.types import ReferenceSample, VehicleState

__all__ = ["ActuatorModel", "shift_reference"]

Cmd = tuple[float, float, float, float]  # thrust [N], FRD torques [N m]

#: Longest RK4 step of the prediction [s].
MAX_PREDICTION_STEP_S = 0.005


def shift_reference(ref: ReferenceSample, dt_s: float) -> ReferenceSample:
    """The reference ``dt_s`` [s] later, by Taylor expansion of its derivatives (snap held)."""
    if dt_s == 0.0:
        return ref
    h = dt_s
    h2, h3, h4 = h * h / 2.0, h * h * h / 6.0, h ** 4 / 24.0
    p, v, a, j, s = (ref.position_ned_m, ref.velocity_ned_mps, ref.acceleration_ned_mps2, ref.jerk_ned_mps3,
                     ref.snap_ned_mps4)
    return ReferenceSample(
        ref.time_s + h,
        tuple(p[i] + v[i] * h + a[i] * h2 + j[i] * h3 + s[i] * h4 for i in range(3)),  # type: ignore[arg-type]
        tuple(v[i] + a[i] * h + j[i] * h2 + s[i] * h3 for i in range(3)),  # type: ignore[arg-type]
        tuple(a[i] + j[i] * h + s[i] * h2 for i in range(3)),  # type: ignore[arg-type]
        tuple(j[i] + s[i] * h for i in range(3)),  # type: ignore[arg-type]
        s,
        ref.yaw_rad + ref.yaw_rate_radps * h + ref.yaw_accel_radps2 * h2,
        ref.yaw_rate_radps + ref.yaw_accel_radps2 * h,
        ref.yaw_accel_radps2,
    )


def _lag_mean(span_s: float, tau_s: float) -> float:
    """Weight of the initial lag output in its mean over ``span_s``: tau/s (1 - exp(-s/tau))."""
    if tau_s <= 0.0 or span_s <= 0.0:
        return 0.0
    return tau_s / span_s * (1.0 - math.exp(-span_s / tau_s))


@dataclass
class ActuatorModel:
    """The commands in flight and the lag's output (module doc).

    Attributes:
        tau_s: motor time constant [s] (0: no lag).
        delay_s: transport delay [s] (0: none).
        idle: the command assumed before the first one is known (hover weight, no torque).
    """

    tau_s: float
    delay_s: float
    idle: Cmd
    sent: deque[tuple[float, Cmd]] = field(default_factory=deque)
    y: Cmd | None = None  # lag output at t_y
    t_y: float = 0.0

    def reset(self) -> None:
        self.sent.clear()
        self.y = None

    def effective(self, t: float) -> Cmd:
        """The command acting at time ``t`` (the first one sent before any took effect)."""
        cmd = self.sent[0][1] if self.sent else self.idle
        for ts, c in self.sent:
            if ts + self.delay_s <= t + 1e-12:
                cmd = c
            else:
                break
        return cmd

    def _segments(self, t0: float, t1: float) -> list[tuple[float, Cmd]]:
        """(duration, command acting) pieces of [t0, t1]."""
        d = self.delay_s
        cuts = sorted({ts + d for ts, _ in self.sent if t0 + 1e-12 < ts + d < t1 - 1e-12})
        return [(b - a, self.effective(a)) for a, b in itertools.pairwise([t0, *cuts, t1]) if b > a]

    def _evolve(self, y: Cmd, u: Cmd, span: float) -> Cmd:
        if self.tau_s <= 0.0:
            return u
        e = math.exp(-span / self.tau_s)
        return tuple(u[i] + (y[i] - u[i]) * e for i in range(4))  # type: ignore[return-value]

    def advance(self, t: float) -> Cmd:
        """Bring the lag output to ``t`` [s] and return it."""
        if self.y is None:  # nothing sent yet: the lag starts at the first command
            return self.effective(t)
        y = self.y
        if t > self.t_y:
            for span, u in self._segments(self.t_y, t):
                y = self._evolve(y, u, span)
        self.y, self.t_y = y, max(t, self.t_y)
        return y

    def mean_applied(self, t: float, span_s: float) -> Cmd:
        """Mean produced command over [t, t + span_s] (the lag output at t known: :meth:`advance`)."""
        y = self.y if self.y is not None else self.effective(t)
        u = self.effective(t)
        w = _lag_mean(span_s, self.tau_s)
        return tuple(u[i] + (y[i] - u[i]) * w for i in range(4))  # type: ignore[return-value]

    def push(self, t: float, cmd: Cmd) -> None:
        """Record a command sent at ``t`` [s]; forget those no longer acting at or after ``t``."""
        self.sent.append((t, cmd))
        if self.y is None:
            self.y, self.t_y = cmd, t
        while len(self.sent) > 1 and self.sent[1][0] + self.delay_s <= t + 1e-12:
            self.sent.popleft()  # sent[0] stays: the command acting at t

    def predict(
        self, body: RigidBody, state: VehicleState, force_ned_n: tuple[float, float, float],
        torque_frd_nm: tuple[float, float, float],
    ) -> VehicleState:
        """The state ``delay_s`` after ``state`` under the commands in flight (RK4, lag included)."""
        t0 = state.time_s
        quat = euler_zyx_to_quat(*state.euler_rad)
        body.state = RigidBodyState(state.position_ned_m, state.velocity_ned_mps, quat, state.rates_frd_radps)
        y = self.y if self.y is not None else self.effective(t0)
        fx, fy, fz = force_ned_n
        dx, dy, dz = torque_frd_nm
        for span, u in self._segments(t0, t0 + self.delay_s):
            n = max(1, math.ceil(span / MAX_PREDICTION_STEP_S - 1e-9))
            h = span / n
            w = _lag_mean(h, self.tau_s)
            for _ in range(n):
                m = u if self.tau_s <= 0.0 else tuple(u[i] + (y[i] - u[i]) * w for i in range(4))
                body.step(h, m[0], (m[1] + dx, m[2] + dy, m[3] + dz), (fx, fy, fz))
                y = self._evolve(y, u, h)
        s = body.state
        euler = quat_to_euler_zyx(s.quat_frd_to_ned)
        return VehicleState(t0 + self.delay_s, s.position_ned_m, s.velocity_ned_mps, euler, s.rates_frd_radps)
