"""Constant bounds on the UC-FAS virtual inputs, derived from the vehicle.

The paper constrains ``u0, u0', u0''`` (U0), ``u1`` (U1) and ``u2`` (U2) by constant
bounds and the attitude by (b1), (b2) (``|phi|, |theta| < pi/2``), and leaves the
numbers to the user. :func:`derive_bounds` derives them from :class:`VehicleParams`
and three design choices: a tilt limit ``beta`` (|roll|, |pitch| <= beta < pi/2, a
tightening of (b1), (b2)), a bound ``E`` on each Euler rate, and the motor time constant.
The derivation holds on the set where ``|phi|, |theta| <= beta`` and ``|phi'|, |theta'|,
|psi'| <= E``; the membership test checks those two along the response as well, so a
response it accepts keeps thrust and torques inside the vehicle's limits.

Derivation (model frame, ZYX; ``s = sin(beta)``, ``c2 = cos(beta)^2``):

* Thrust ``T = m u0 / (cos(phi) cos(theta))`` with ``cos(phi) cos(theta)`` in
  ``[c2, 1]``: ``T`` in ``[T_min, T_max]`` whenever ``u0`` in
  ``[max(T_min/m, u0_floor), c2 T_max / m]``. The floor (> 0) keeps ``G_X`` non-singular
  (the paper's ``u0 != 0``) and is the controller's own guard. Conservative by the
  factor ``c2`` when the vehicle flies level.
* Torques ``tau = J Lambda' + Lambda x J Lambda`` with ``Lambda' = M^-1 (ubar - Mdot Lambda)``
  and ``ubar = (u2_1, u2_2, u1) = Phi''``. Each term is bounded by the triangle inequality
  with the worst trigonometric factor on the tilt box:
  ``|Mdot Lambda|`` is ``<= E^2 (tan beta + sec beta), E^2, E^2 (sec beta + tan beta)``
  per row, body rates ``|p|, |q|, |r| <= E (1 + s)``, the gyroscopic term
  ``|(J_j - J_k) q r| <= |J_j - J_k| E^2 (1 + s)^2``, and ``M^-1`` maps a box
  ``(b1, b2, b3)`` into ``(b1 + s b3, b2 + s b3, b3 + s b2)``. What is left of each axis'
  torque after the rate terms, divided by its inertia, is the budget ``c_i``
  [rad/s^2]; the yaw input gets ``yaw_share`` of ``c_3`` and roll/pitch the largest
  ``b`` with ``b + s b3 <= c_1, c_2`` and ``s b + b3 <= c_3``. Conservative: every
  worst case is taken at once (all rates at ``E``, the corner of the tilt box, opposite
  signs), and the box is a box although the true torque set is a polytope.
* Motor lag: a first-order lag of time constant ``tau_m`` driven by commands inside
  ``[T_min, T_max]`` changes its thrust at most at ``Tdot = (T_max - max(T_min, 0)) / tau_m``,
  and the jerk of its step response is at most ``Tdot / tau_m``; the designed response is
  taken as realisable when ``|T'| <= Tdot`` and ``|T''| <= Tdot / tau_m``. With
  ``T = m u0 / C``, ``C = cos(phi) cos(theta)``, ``|C'| <= 2 s E``,
  ``|C''| <= 4 E^2 + 2 s b_rp``: ``|u0'| <= c2 (Tdot/m) - 2 s E u0_max / c2`` and
  ``|u0''| <= c2 (Tdot/(m tau_m)) - (2 |u0'|max |C'|max + u0_max |C''|max) / c2
  - 2 u0_max |C'|max^2 / c2^2``. These are sufficient conditions, not the lag's exact
  reachable set (the lag's own limit on ``T''`` is a convention: a lag driven by
  arbitrary commands has none). ``tau_m = 0`` (an ideal vehicle, the paper's): no
  bound on ``u0'`` or ``u0''`` (infinite).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from ucfas_mav.core.errors import UcfasError
from ucfas_mav.core.params import VehicleParams

__all__ = ["BoundsError", "InputBounds", "derive_bounds"]


class BoundsError(UcfasError, ValueError):
    """Design choices for which no non-empty input box exists (or invalid arguments)."""


@dataclass(frozen=True, slots=True)
class InputBounds:
    """The paper's constant input bounds plus the two assumptions they rest on.

    Attributes:
        u0_min_mps2, u0_max_mps2: bounds on ``u0`` [m/s^2] (``u0_min > 0``).
        u0_dot_max_mps3: bound on ``|u0'|`` [m/s^3] (inf: none).
        u0_ddot_max_mps4: bound on ``|u0''|`` [m/s^4] (inf: none).
        u1_max_radps2: bound on ``|u1| = |psi''|`` [rad/s^2].
        u2_max_radps2: bounds on ``|u2_1| = |phi''|``, ``|u2_2| = |theta''|`` [rad/s^2].
        tilt_max_rad: bound on ``|phi|, |theta|`` [rad] (tightened (b1), (b2)).
        euler_rate_max_radps: bound on ``|phi'|, |theta'|, |psi'|`` [rad/s] (inf: none;
            then the torque budget assumed no rate terms and is not a guarantee).
    """

    u0_min_mps2: float
    u0_max_mps2: float
    u0_dot_max_mps3: float
    u0_ddot_max_mps4: float
    u1_max_radps2: float
    u2_max_radps2: tuple[float, float]
    tilt_max_rad: float
    euler_rate_max_radps: float

    def __post_init__(self) -> None:
        vals = [self.u0_min_mps2, self.u0_max_mps2, self.u0_dot_max_mps3, self.u0_ddot_max_mps4,
                self.u1_max_radps2, *self.u2_max_radps2, self.tilt_max_rad, self.euler_rate_max_radps]
        if any(not isinstance(v, (int, float)) or math.isnan(v) for v in vals):
            raise BoundsError(f"bounds must be numbers, got {self}")
        if not 0.0 < self.u0_min_mps2 < self.u0_max_mps2:
            raise BoundsError(f"need 0 < u0_min < u0_max, got {self.u0_min_mps2}, {self.u0_max_mps2}")
        if min(self.u0_dot_max_mps3, self.u0_ddot_max_mps4, self.u1_max_radps2, *self.u2_max_radps2,
               self.euler_rate_max_radps) <= 0.0:
            raise BoundsError(f"every bound must be positive, got {self}")
        if not 0.0 < self.tilt_max_rad < 0.5 * math.pi:
            raise BoundsError(f"tilt_max_rad must be in (0, pi/2), got {self.tilt_max_rad}")
        object.__setattr__(self, "u2_max_radps2", tuple(float(v) for v in self.u2_max_radps2))

    def to_dict(self) -> dict[str, object]:
        """JSON-safe form (infinity as the string "inf")."""
        d = asdict(self)
        d["u2_max_radps2"] = list(self.u2_max_radps2)
        return {k: ("inf" if isinstance(v, float) and math.isinf(v) else v) for k, v in d.items()}


def derive_bounds(
    params: VehicleParams,
    *,
    tilt_max_rad: float = math.radians(35.0),
    euler_rate_max_radps: float = 3.0,
    motor_time_constant_s: float = 0.0,
    yaw_share: float = 0.5,
    u0_floor_mps2: float | None = None,
) -> InputBounds:
    """Bounds on u0, u0', u0'', u1, u2 for ``params`` (see the module docstring for the derivation).

    Args:
        params: the vehicle (mass, inertia, thrust range, torque limits).
        tilt_max_rad: roll/pitch limit ``beta`` [rad], in (0, pi/2).
        euler_rate_max_radps: Euler-rate limit ``E`` [rad/s] (> 0).
        motor_time_constant_s: first-order motor lag [s] (0: ideal actuators).
        yaw_share: share of the yaw axis' torque budget given to ``u1`` (0, 1).
        u0_floor_mps2: smallest ``u0`` [m/s^2]; default the controller's 0.05 g.

    Raises:
        BoundsError: the choices leave no torque or thrust-rate budget (lower E or beta).
    """
    beta = float(tilt_max_rad)
    e = float(euler_rate_max_radps)
    tau_m = float(motor_time_constant_s)
    if not 0.0 < beta < 0.5 * math.pi:
        raise BoundsError(f"tilt_max_rad must be in (0, pi/2), got {tilt_max_rad!r}")
    if not (e > 0.0 and math.isfinite(e)):
        raise BoundsError(f"euler_rate_max_radps must be positive and finite, got {euler_rate_max_radps!r}")
    if not (tau_m >= 0.0 and math.isfinite(tau_m)):
        raise BoundsError(f"motor_time_constant_s must be >= 0, got {motor_time_constant_s!r}")
    if not 0.0 < yaw_share < 1.0:
        raise BoundsError(f"yaw_share must be in (0, 1), got {yaw_share!r}")
    m, g = params.mass_kg, params.gravity_mps2
    floor = 0.05 * g if u0_floor_mps2 is None else float(u0_floor_mps2)
    s = math.sin(beta)
    sec = 1.0 / math.cos(beta)
    tb = math.tan(beta)
    c2 = math.cos(beta) ** 2
    u0_min = max(params.thrust_min_n / m, floor)
    u0_max = c2 * params.thrust_max_n / m
    if u0_max <= g:
        raise BoundsError(
            f"at {math.degrees(beta):.1f} deg tilt the thrust limit {params.thrust_max_n} N cannot hold the "
            "weight: lower tilt_max_rad"
        )
    # torque budget per axis after the rate-dependent terms [rad/s^2]
    jx, jy, jz = params.inertia_kgm2
    md = (e * e * (tb + sec), e * e, e * e * (sec + tb))
    md_body = (md[0] + s * md[2], md[1] + s * md[2], md[2] + s * md[1])  # through M^-1
    w2 = (e * (1.0 + s)) ** 2
    gyro = (abs(jy - jz) * w2, abs(jz - jx) * w2, abs(jx - jy) * w2)
    budget = [
        (params.torque_max_nm[i] - gyro[i]) / jj - md_body[i]
        for i, jj in enumerate((jx, jy, jz))
    ]
    if min(budget) <= 0.0:
        raise BoundsError(
            f"the Euler-rate limit {e} rad/s uses the whole torque budget {budget} rad/s^2: lower it"
        )
    b3 = yaw_share * budget[2]
    b_rp = min(budget[0] - s * b3, budget[1] - s * b3, (budget[2] - b3) / s)
    if b_rp <= 0.0:
        raise BoundsError(f"no roll/pitch budget left (yaw share {yaw_share}): lower yaw_share or the tilt")
    if tau_m > 0.0:
        tdot = (params.thrust_max_n - max(params.thrust_min_n, 0.0)) / tau_m
        cd1 = 2.0 * s * e
        cd2 = 4.0 * e * e + 2.0 * s * b_rp
        u0d_max = c2 * tdot / m - cd1 * u0_max / c2
        u0dd_max = (c2 * tdot / (m * tau_m) - (2.0 * u0d_max * cd1 + u0_max * cd2) / c2
                    - 2.0 * u0_max * cd1**2 / c2**2)
        if u0d_max <= 0.0 or u0dd_max <= 0.0:
            raise BoundsError(
                f"motor lag {tau_m} s leaves no thrust-rate budget at E = {e} rad/s: "
                "lower the rate or tilt limit"
            )
    else:
        u0d_max = u0dd_max = math.inf
    return InputBounds(
        u0_min_mps2=u0_min,
        u0_max_mps2=u0_max,
        u0_dot_max_mps3=u0d_max,
        u0_ddot_max_mps4=u0dd_max,
        u1_max_radps2=b3,
        u2_max_radps2=(b_rp, b_rp),
        tilt_max_rad=beta,
        euler_rate_max_radps=e,
    )
