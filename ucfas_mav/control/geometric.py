"""Geometric SE(3) tracking controller of Lee, Leok and McClamroch (CDC 2010), NED/FRD.

Lee's paper takes the inertial e3 pointing down and the thrust along -b3, which is
exactly MAVLink's NED world and FRD body, so the law is used as printed:

    m x'' = m g e3 - f R e3,            J W' + W x J W = M
    A    = -k_x e_x - k_v e_v - m g e3 + m x_d''          (NED force, [N])
    f    = -A . R e3                                      (thrust along -b3, [N])
    b3c  = -A / |A|
    M    = -k_R e_R - k_W e_W + W x J W - J (W^ R^T R_c W_c - R^T R_c W_c')

with e_x = x - x_d, e_v = v - v_d, e_R = (R_c^T R - R^T R_c)^v / 2,
e_W = W - R^T R_c W_c (W = body rates FRD). The commanded attitude R_c = [b1c b2c b3c]
takes its heading from the reference yaw through the Z-Y-X-consistent construction
(Faessler et al. 2018): y_c = (-sin psi, cos psi, 0), b1c = y_c x b3c / |y_c x b3c|,
b2c = b3c x b1c, so the Z-Y-X yaw of R_c is exactly the reference yaw (Lee's own
b1d projection tilts it slightly); the proof of Lee's theorem is unchanged because
it holds for any smooth b1d not parallel to b3c.

Full feed-forward: W_c and W_c' are the exact time derivatives of R_c along the
closed-loop trajectory, in closed form (no numeric differentiation):

    A'   = -k_x e_v - k_v e_a + m x_d'''      e_a = (g e3 - f R e3 / m) - x_d''
    f'   = -(A' . R e3 + A . R W^ e3)          (0 while thrust is saturated)
    A''  = -k_x e_a - k_v e_j + m x_d''''     e_j = -(f' R e3 + f R W^ e3) / m - x_d'''

then b3c', b3c'' from the derivatives of a normalised vector, b1c', b1c'' likewise from
y_c', y_c'' (yaw rate and yaw acceleration), and W_c^ = R_c^T R_c',
W_c'^ = R_c^T R_c'' - W_c^ W_c^.

Gains (method): for the linearised hover dynamics, this law with exact feed-forward
makes the closed loop block triangular: each translational axis obeys
m e'' + k_v e' + k_x e = 0 and each body axis's attitude error J d'' + k_W d' + k_R d = 0.
So the closed-loop poles are exactly the roots of those quadratics, and
:meth:`GeometricGains.matched` places them on UC-FAS's design poles: per horizontal axis
{-5, -6} translational and {-7, -8} tilt (together UC-FAS's X/Y set {-5, -6, -7, -8}),
z {-4, -5} and yaw {-4, -5} (UC-FAS's A0 = A1 = [20, 9]).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ucfas_mav.control._common import clamp_command, hover_thrust_n, reference_is_finite
from ucfas_mav.core.errors import UcfasError
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.types import ControlOutput, Limit, ReferenceSample, Vec3, VehicleState

Mat3 = tuple[Vec3, Vec3, Vec3]  # three column vectors (b1, b2, b3)

_E3: Vec3 = (0.0, 0.0, 1.0)
_ZERO: Vec3 = (0.0, 0.0, 0.0)


# --- small vector helpers (plain floats: this runs at 250 Hz-1 kHz) ------------------


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _lin(*terms: tuple[float, Vec3]) -> Vec3:
    """Linear combination sum(c_i v_i)."""
    x = y = z = 0.0
    for c, v in terms:
        x += c * v[0]
        y += c * v[1]
        z += c * v[2]
    return (x, y, z)


def _normalized_with_derivatives(v: Vec3, vd: Vec3, vdd: Vec3) -> tuple[Vec3, Vec3, Vec3, float]:
    """u = v/|v| and its first two time derivatives given v', v''; also returns |v|."""
    n2 = _dot(v, v)
    n = math.sqrt(n2)
    inv = 1.0 / n
    inv3 = inv * inv * inv
    s1 = _dot(v, vd)
    s2 = _dot(vd, vd) + _dot(v, vdd)
    u = (v[0] * inv, v[1] * inv, v[2] * inv)
    ud = _lin((inv, vd), (-s1 * inv3, v))
    udd = _lin((inv, vdd), (-2.0 * s1 * inv3, vd), (-s2 * inv3 + 3.0 * s1 * s1 * inv3 * inv * inv, v))
    return u, ud, udd, n


def rotation_from_euler_zyx(euler_rad: Vec3) -> Mat3:
    """Columns (b1, b2, b3) of R = Rz(yaw) Ry(pitch) Rx(roll): FRD axes expressed in NED."""
    phi, theta, psi = euler_rad
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    b1 = (ct * cp, ct * sp, -st)
    b2 = (sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct)
    b3 = (cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct)
    return (b1, b2, b3)


@dataclass(frozen=True, slots=True)
class CommandedAttitude:
    """Commanded attitude and its exact derivatives.

    Attributes:
        rotation: columns (b1c, b2c, b3c) of R_c, FRD axes of the commanded body in NED.
        rotation_dot, rotation_ddot: columns of R_c' [1/s] and R_c'' [1/s^2].
        rates_frd_radps: W_c, commanded body rates (FRD) [rad/s].
        rates_dot_frd_radps2: W_c', commanded body angular acceleration (FRD) [rad/s^2].
    """

    rotation: Mat3
    rotation_dot: Mat3
    rotation_ddot: Mat3
    rates_frd_radps: Vec3
    rates_dot_frd_radps2: Vec3


class AttitudeSingularityError(UcfasError, ValueError):
    """The commanded attitude is undefined (zero force, or thrust axis along the heading)."""


def commanded_attitude(
    force_ned_n: Vec3,
    force_dot_ned_nps: Vec3,
    force_ddot_ned_nps2: Vec3,
    yaw_rad: float,
    yaw_rate_radps: float,
    yaw_accel_radps2: float,
    *,
    min_force_n: float = 1e-9,
    min_heading_sine: float = 1e-6,
) -> CommandedAttitude:
    """R_c, W_c, W_c' from the desired force A (and A', A'') and the reference yaw.

    Args:
        force_ned_n: A = -k_x e_x - k_v e_v - m g e3 + m x_d'' in NED [N]; b3c = -A/|A|.
        force_dot_ned_nps, force_ddot_ned_nps2: A' [N/s] and A'' [N/s^2] in NED.
        yaw_rad, yaw_rate_radps, yaw_accel_radps2: reference Z-Y-X yaw and derivatives.

    Raises:
        AttitudeSingularityError: |A| < min_force_n or |y_c x b3c| < min_heading_sine.
    """
    if _dot(force_ned_n, force_ned_n) < min_force_n * min_force_n:
        raise AttitudeSingularityError("desired force is zero: thrust direction undefined")
    neg = -1.0
    b3, b3d, b3dd, _ = _normalized_with_derivatives(
        (neg * force_ned_n[0], neg * force_ned_n[1], neg * force_ned_n[2]),
        (neg * force_dot_ned_nps[0], neg * force_dot_ned_nps[1], neg * force_dot_ned_nps[2]),
        (neg * force_ddot_ned_nps2[0], neg * force_ddot_ned_nps2[1], neg * force_ddot_ned_nps2[2]),
    )
    cp, sp = math.cos(yaw_rad), math.sin(yaw_rad)
    w, wd = yaw_rate_radps, yaw_accel_radps2
    yc = (-sp, cp, 0.0)
    yc_d = (-cp * w, -sp * w, 0.0)
    yc_dd = (-cp * wd + sp * w * w, -sp * wd - cp * w * w, 0.0)
    v = _cross(yc, b3)
    if _dot(v, v) < min_heading_sine * min_heading_sine:
        raise AttitudeSingularityError("thrust axis along the heading's y axis: heading undefined")
    vd = _lin((1.0, _cross(yc_d, b3)), (1.0, _cross(yc, b3d)))
    vdd = _lin((1.0, _cross(yc_dd, b3)), (2.0, _cross(yc_d, b3d)), (1.0, _cross(yc, b3dd)))
    b1, b1d, b1dd, _ = _normalized_with_derivatives(v, vd, vdd)
    b2 = _cross(b3, b1)
    b2d = _lin((1.0, _cross(b3d, b1)), (1.0, _cross(b3, b1d)))
    b2dd = _lin((1.0, _cross(b3dd, b1)), (2.0, _cross(b3d, b1d)), (1.0, _cross(b3, b1dd)))
    # W^ = R^T R': (3,2) = b3.b2', (1,3) = b1.b3', (2,1) = b2.b1' (antisymmetric average).
    wx = 0.5 * (_dot(b3, b2d) - _dot(b2, b3d))
    wy = 0.5 * (_dot(b1, b3d) - _dot(b3, b1d))
    wz = 0.5 * (_dot(b2, b1d) - _dot(b1, b2d))
    # W'^ = R^T R'' - W^ W^ ; W^W^ is symmetric, so the antisymmetric part of R^T R'' is W'^.
    ax = 0.5 * (_dot(b3, b2dd) - _dot(b2, b3dd))
    ay = 0.5 * (_dot(b1, b3dd) - _dot(b3, b1dd))
    az = 0.5 * (_dot(b2, b1dd) - _dot(b1, b2dd))
    return CommandedAttitude(
        rotation=(b1, b2, b3),
        rotation_dot=(b1d, b2d, b3d),
        rotation_ddot=(b1dd, b2dd, b3dd),
        rates_frd_radps=(wx, wy, wz),
        rates_dot_frd_radps2=(ax, ay, az),
    )


@dataclass(frozen=True, slots=True)
class GeometricGains:
    """Gains of the geometric controller (diagonal).

    Attributes:
        position_npm: k_x per NED axis [N/m].
        velocity_nspm: k_v per NED axis [N s/m].
        attitude_nmprad: k_R per FRD body axis [N m/rad].
        rate_nmsprad: k_W per FRD body axis [N m s/rad].
    """

    position_npm: Vec3
    velocity_nspm: Vec3
    attitude_nmprad: Vec3
    rate_nmsprad: Vec3

    def __post_init__(self) -> None:
        for name in ("position_npm", "velocity_nspm", "attitude_nmprad", "rate_nmsprad"):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != 3 or any(not math.isfinite(x) or x <= 0.0 for x in v):
                raise ValueError(f"GeometricGains.{name} must be three positive finite numbers, got {v}")
            object.__setattr__(self, name, v)

    @classmethod
    def from_poles(
        cls,
        params: VehicleParams,
        *,
        xy: tuple[float, float] = (-5.0, -6.0),
        z: tuple[float, float] = (-4.0, -5.0),
        tilt: tuple[float, float] = (-7.0, -8.0),
        yaw: tuple[float, float] = (-4.0, -5.0),
    ) -> GeometricGains:
        """Gains placing the linearised hover closed-loop poles (real, negative, rad/s).

        m s^2 + k_v s + k_x has roots ``xy`` (north, east) and ``z`` (down);
        J s^2 + k_W s + k_R has roots ``tilt`` (roll, pitch) and ``yaw``.
        """
        for name, pair in (("xy", xy), ("z", z), ("tilt", tilt), ("yaw", yaw)):
            if len(pair) != 2 or any(not math.isfinite(p) or p >= 0.0 for p in pair):
                raise ValueError(f"{name} poles must be two negative finite numbers, got {pair}")

        def coeffs(pair: tuple[float, float]) -> tuple[float, float]:
            return pair[0] * pair[1], -(pair[0] + pair[1])  # (a0, a1) of s^2 + a1 s + a0

        m = params.mass_kg
        jx, jy, jz = params.inertia_kgm2
        (xa0, xa1), (za0, za1) = coeffs(xy), coeffs(z)
        (ta0, ta1), (ya0, ya1) = coeffs(tilt), coeffs(yaw)
        return cls(
            position_npm=(m * xa0, m * xa0, m * za0),
            velocity_nspm=(m * xa1, m * xa1, m * za1),
            attitude_nmprad=(jx * ta0, jy * ta0, jz * ya0),
            rate_nmsprad=(jx * ta1, jy * ta1, jz * ya1),
        )

    @classmethod
    def matched(cls, params: VehicleParams) -> GeometricGains:
        """Gains matching UC-FAS's paper design poles (see the module docstring)."""
        return cls.from_poles(params)

    def eigenvalues(self, params: VehicleParams) -> dict[str, tuple[complex, complex]]:
        """Linearised hover closed-loop poles per axis: keys north, east, down, roll, pitch, yaw."""
        out: dict[str, tuple[complex, complex]] = {}
        m = params.mass_kg
        for i, axis in enumerate(("north", "east", "down")):
            out[axis] = _quadratic_roots(m, self.velocity_nspm[i], self.position_npm[i])
        for i, axis in enumerate(("roll", "pitch", "yaw")):
            out[axis] = _quadratic_roots(
                params.inertia_kgm2[i], self.rate_nmsprad[i], self.attitude_nmprad[i]
            )
        return out

    def to_dict(self) -> dict[str, list[float]]:
        """JSON-ready form."""
        return {k: list(getattr(self, k)) for k in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> GeometricGains:
        """Inverse of :meth:`to_dict`."""
        return cls(**{k: tuple(data[k]) for k in cls.__dataclass_fields__})  # type: ignore[arg-type]


def _quadratic_roots(a: float, b: float, c: float) -> tuple[complex, complex]:
    disc = complex(b * b - 4.0 * a * c) ** 0.5
    r1, r2 = (-b + disc) / (2.0 * a), (-b - disc) / (2.0 * a)
    return (r1, r2) if r1.real >= r2.real else (r2, r1)


@dataclass(frozen=True, slots=True)
class GeometricDiagnostics:
    """Internals of one geometric-controller step.

    Attributes:
        force_ned_n: desired force A [N] (NED).
        thrust_unsat_n: f before saturation [N].
        torque_unsat_frd_nm: M before saturation [N m] (FRD).
        attitude_error: e_R (FRD, dimensionless, ~ rotation angle for small errors).
        rate_error_frd_radps: e_W [rad/s] (FRD).
        commanded_rates_frd_radps: W_c [rad/s] (FRD).
        commanded_rates_dot_frd_radps2: W_c' [rad/s^2] (FRD).
        commanded_rotation: columns (b1c, b2c, b3c) of R_c in NED.
    """

    force_ned_n: Vec3
    thrust_unsat_n: float
    torque_unsat_frd_nm: Vec3
    attitude_error: Vec3
    rate_error_frd_radps: Vec3
    commanded_rates_frd_radps: Vec3
    commanded_rates_dot_frd_radps2: Vec3
    commanded_rotation: Mat3


class GeometricController:
    """Lee-Leok-McClamroch geometric tracking controller (implements ``types.Controller``).

    Args:
        params: vehicle parameters (mass, inertia, gravity, thrust and torque limits).
        gains: controller gains; default :meth:`GeometricGains.matched`.
    """

    name = "geometric"

    def __init__(self, params: VehicleParams, gains: GeometricGains | None = None) -> None:
        self.params = params
        self.gains = gains if gains is not None else GeometricGains.matched(params)

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def to_config(self) -> dict[str, object]:
        """JSON-safe configuration (params and gains)."""
        return {"controller": self.name, "params": self.params.to_dict(), "gains": self.gains.to_dict()}

    @classmethod
    def from_config(cls, config: dict[str, object]) -> GeometricController:
        """Inverse of :meth:`to_config`."""
        return cls(
            VehicleParams.from_dict(dict(config["params"])),  # type: ignore[arg-type]
            GeometricGains.from_dict(dict(config["gains"])),  # type: ignore[arg-type]
        )

    # -- helpers ------------------------------------------------------------------------

    def _fallback(self, state: VehicleState, guard: Limit) -> ControlOutput:
        """Bounded command when the law cannot be evaluated: hover thrust, rate damping."""
        p = self.params
        hover = hover_thrust_n(p)
        rates = state.rates_frd_radps
        if all(math.isfinite(w) for w in rates):
            kw = self.gains.rate_nmsprad
            torque = (-kw[0] * rates[0], -kw[1] * rates[1], -kw[2] * rates[2])
        else:
            torque = _ZERO
        command, limits = clamp_command(self.params, hover, torque)
        return ControlOutput(command, limits | guard, None)

    # -- the control law ----------------------------------------------------------------

    def compute(self, state: VehicleState, reference: ReferenceSample) -> ControlOutput:
        """Thrust [N] and FRD torque [N m] for one state (NED/FRD) and reference sample (NED)."""
        if not state.is_finite() or not reference_is_finite(reference):
            return self._fallback(state, Limit.GUARD_NONFINITE)
        p, k = self.params, self.gains
        m, g = p.mass_kg, p.gravity_mps2
        jx, jy, jz = p.inertia_kgm2
        kr, kw = k.attitude_nmprad, k.rate_nmsprad
        x, v = state.position_ned_m, state.velocity_ned_mps
        xd, vd, ad = reference.position_ned_m, reference.velocity_ned_mps, reference.acceleration_ned_mps2
        jd, sd = reference.jerk_ned_mps3, reference.snap_ned_mps4
        b1, b2, b3 = rotation_from_euler_zyx(state.euler_rad)
        om = state.rates_frd_radps

        kx0, kx1, kx2 = k.position_npm
        kv0, kv1, kv2 = k.velocity_nspm
        # e_x, e_v and the desired force A = -k_x e_x - k_v e_v - m g e3 + m x_d(2)
        ex0, ex1, ex2 = x[0] - xd[0], x[1] - xd[1], x[2] - xd[2]
        ev0, ev1, ev2 = v[0] - vd[0], v[1] - vd[1], v[2] - vd[2]
        f0 = -kx0 * ex0 - kv0 * ev0 + m * ad[0]
        f1 = -kx1 * ex1 - kv1 * ev1 + m * ad[1]
        f2 = -kx2 * ex2 - kv2 * ev2 + m * ad[2] - m * g
        force = (f0, f1, f2)
        thrust_unsat = -(f0 * b3[0] + f1 * b3[1] + f2 * b3[2])
        thrust_applied = min(max(thrust_unsat, p.thrust_min_n), p.thrust_max_n)
        thrust_saturated = thrust_applied != thrust_unsat

        # b3' = R (W x e3) = W_y b1 - W_x b2
        b3d0 = om[1] * b1[0] - om[0] * b2[0]
        b3d1 = om[1] * b1[1] - om[0] * b2[1]
        b3d2 = om[1] * b1[2] - om[0] * b2[2]
        # e_a = (g e3 - f R e3 / m) - x_d(2);  A' = -k_x e_v - k_v e_a + m x_d(3)
        fm = thrust_applied / m
        ea0, ea1, ea2 = -fm * b3[0] - ad[0], -fm * b3[1] - ad[1], g - fm * b3[2] - ad[2]
        fd0 = -kx0 * ev0 - kv0 * ea0 + m * jd[0]
        fd1 = -kx1 * ev1 - kv1 * ea1 + m * jd[1]
        fd2 = -kx2 * ev2 - kv2 * ea2 + m * jd[2]
        # f' = -(A' . R e3 + A . R W^ e3), zero while the thrust is held at a limit
        thrust_dot = (
            0.0
            if thrust_saturated
            else -(fd0 * b3[0] + fd1 * b3[1] + fd2 * b3[2] + f0 * b3d0 + f1 * b3d1 + f2 * b3d2)
        )
        # e_j = -(f' R e3 + f R W^ e3) / m - x_d(3);  A'' = -k_x e_a - k_v e_j + m x_d(4)
        fdm = thrust_dot / m
        ej0 = -fdm * b3[0] - fm * b3d0 - jd[0]
        ej1 = -fdm * b3[1] - fm * b3d1 - jd[1]
        ej2 = -fdm * b3[2] - fm * b3d2 - jd[2]
        force_dot = (fd0, fd1, fd2)
        force_ddot = (
            -kx0 * ea0 - kv0 * ej0 + m * sd[0],
            -kx1 * ea1 - kv1 * ej1 + m * sd[1],
            -kx2 * ea2 - kv2 * ej2 + m * sd[2],
        )

        try:
            cmd = commanded_attitude(
                force,
                force_dot,
                force_ddot,
                reference.yaw_rad,
                reference.yaw_rate_radps,
                reference.yaw_accel_radps2,
            )
        except AttitudeSingularityError:
            guard = Limit.GUARD_U0 if f0 * f0 + f1 * f1 + f2 * f2 < 1e-18 else Limit.GUARD_ATTITUDE
            out = self._fallback(state, guard)
            command, limits = clamp_command(self.params, thrust_unsat, out.command.torque_frd_nm)
            return ControlOutput(command, limits | guard, None)
        c1, c2, c3 = cmd.rotation
        wc, wcd = cmd.rates_frd_radps, cmd.rates_dot_frd_radps2
        # P = R_c^T R: P_ij = bc_i . b_j
        p00, p01, p02 = _dot(c1, b1), _dot(c1, b2), _dot(c1, b3)
        p10, p11, p12 = _dot(c2, b1), _dot(c2, b2), _dot(c2, b3)
        p20, p21, p22 = _dot(c3, b1), _dot(c3, b2), _dot(c3, b3)
        # e_R = (R_c^T R - R^T R_c)^v / 2
        e_r = (0.5 * (p21 - p12), 0.5 * (p02 - p20), 0.5 * (p10 - p01))
        # R^T R_c y = P^T y, for W_c and W_c'
        pw0 = p00 * wc[0] + p10 * wc[1] + p20 * wc[2]
        pw1 = p01 * wc[0] + p11 * wc[1] + p21 * wc[2]
        pw2 = p02 * wc[0] + p12 * wc[1] + p22 * wc[2]
        pwd0 = p00 * wcd[0] + p10 * wcd[1] + p20 * wcd[2]
        pwd1 = p01 * wcd[0] + p11 * wcd[1] + p21 * wcd[2]
        pwd2 = p02 * wcd[0] + p12 * wcd[1] + p22 * wcd[2]
        w0, w1, w2 = om
        e_w = (w0 - pw0, w1 - pw1, w2 - pw2)
        # M = -k_R e_R - k_W e_W + W x J W - J (W x (R^T R_c W_c) - R^T R_c W_c')
        torque = (
            -kr[0] * e_r[0] - kw[0] * e_w[0] + (jz - jy) * w1 * w2 - jx * (w1 * pw2 - w2 * pw1 - pwd0),
            -kr[1] * e_r[1] - kw[1] * e_w[1] + (jx - jz) * w2 * w0 - jy * (w2 * pw0 - w0 * pw2 - pwd1),
            -kr[2] * e_r[2] - kw[2] * e_w[2] + (jy - jx) * w0 * w1 - jz * (w0 * pw1 - w1 * pw0 - pwd2),
        )
        if not math.isfinite(thrust_unsat + torque[0] + torque[1] + torque[2]):
            return self._fallback(state, Limit.GUARD_NONFINITE)
        command, limits = clamp_command(self.params, thrust_unsat, torque)
        diag = GeometricDiagnostics(
            force_ned_n=force,
            thrust_unsat_n=thrust_unsat,
            torque_unsat_frd_nm=torque,
            attitude_error=e_r,
            rate_error_frd_radps=e_w,
            commanded_rates_frd_radps=wc,
            commanded_rates_dot_frd_radps2=wcd,
            commanded_rotation=cmd.rotation,
        )
        return ControlOutput(command, limits, diag)
