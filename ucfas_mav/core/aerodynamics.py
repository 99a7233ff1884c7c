"""Quadrotor aerodynamics beyond ideal rotors: rotor drag, inflow, translational lift, frame drag,
ground effect.

I/O-free and plain floats (one call costs a few microseconds), shared by the bundled
vehicle's plant (:mod:`sim_vehicle.plant`) and the in-process plant
(:mod:`ucfas_mav.simulation`). Both give it the rotor speeds they have (the bundled vehicle
its lagged per-rotor speeds; the in-process plant the speeds of the exact Quad-X inverse mix
of its applied thrust and torque, :meth:`QuadXGeometry.rotor_speeds_radps`).

Frames: body FRD, rotors in the body x-y plane through the centre of mass at
``r_i = (s_xi a, s_yi a, 0)``, a = arm / sqrt(2), PX4 ``quad_x`` order (1 front right,
2 rear left, 3 front left, 4 rear right); ideal thrust ``k_f w_i^2`` along body -z.

The model is RotorPy's (``rotorpy/vehicles/multirotor.py``, ``Multirotor.compute_body_wrench``,
spencerfolk/rotorpy; Folk et al., "RotorPy", 2023) written in FRD. With the body airspeed
``v = R^T (v_ned - wind_ned)`` [m/s FRD] and the local airspeed of rotor i
``v_i = v + w_body x r_i``:

* rotor drag (H-force) and induced inflow, per rotor, at its hub:
  ``H_i = -w_i (k_d v_ix, k_d v_iy, k_z v_iz)`` [N FRD]. The in-plane part is the blade
  H-force, linear in rotor speed times in-plane air velocity; the axial part is the thrust
  change with inflow (climbing, v_iz < 0 in FRD, loses thrust; descending gains it).
* translational lift: extra thrust ``k_h (v_ix^2 + v_iy^2)`` along body -z.
* parasitic (frame) drag at the centre of mass: ``D = -|v| diag(c_Dx, c_Dy, c_Dz) v``.
* ground effect (optional, Cheeseman & Bennett 1955, as used for multirotors by
  Sanchez-Cuevas et al., "Characterization of the aerodynamic ground effect...", ICUAS 2017):
  each rotor's thrust times ``1 / (1 - (R / (4 h))^2)`` at rotor-plane height h above the
  ground (tilt ignored); ``R / (4 h)`` is capped at 1/2 (factor 4/3, reached at h = R/2),
  where the formula leaves its validity and would diverge at h = R/4.

Moments: ``sum_i r_i x F_i`` over the per-rotor forces above. The flapping moment of RotorPy
(``k_flap``) is not modelled (zero in every RotorPy parameter set).

:meth:`Aerodynamics.wrench` returns the *additional* force and moment (FRD) on top of the
ideal rotor wrench; with zero airspeed, zero rates and no ground effect it is exactly zero,
so the ideal model is recovered bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

Vec3 = tuple[float, float, float]
Rotor4 = tuple[float, float, float, float]

#: Rotor positions (x, y) in FRD in units of the moment arm a (PX4 quad_x order).
QUAD_X_POSITIONS_A: tuple[tuple[float, float], ...] = ((1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0))
#: Spin seen from above (+1 CCW: yaw reaction +z FRD), PX4 quad_x order.
QUAD_X_SPIN: Rotor4 = (1.0, 1.0, -1.0, -1.0)
#: Largest R / (4 h) the ground-effect factor is evaluated at (factor 4/3).
GROUND_EFFECT_RATIO_CAP = 0.5

_ZERO: Vec3 = (0.0, 0.0, 0.0)


def _check(name: str, value: float, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if value < 0.0 or (positive and value == 0.0):
        raise ValueError(f"{name} must be {'> 0' if positive else '>= 0'}, got {value}")
    return float(value)


@dataclass(frozen=True, slots=True)
class QuadXGeometry:
    """Quad-X rotor geometry and coefficients (the bundled vehicle's defaults).

    Attributes:
        arm_length_m: centre of mass to each rotor axis [m].
        rotor_thrust_coeff_nps2: k_f, rotor thrust k_f w^2 [N/(rad/s)^2].
        rotor_moment_coeff_nmps2: k_m, rotor yaw reaction k_m w^2 [N m/(rad/s)^2].
    """

    arm_length_m: float = 0.17
    rotor_thrust_coeff_nps2: float = 3.0e-6
    rotor_moment_coeff_nmps2: float = 4.8e-8

    def __post_init__(self) -> None:
        for name in ("arm_length_m", "rotor_thrust_coeff_nps2", "rotor_moment_coeff_nmps2"):
            object.__setattr__(self, name, _check(name, getattr(self, name), positive=True))

    @property
    def moment_arm_m(self) -> float:
        """a = arm / sqrt(2): each rotor's distance from the body x and y axes [m]."""
        return self.arm_length_m / math.sqrt(2.0)

    @property
    def rotor_positions_frd_m(self) -> tuple[Vec3, ...]:
        """Rotor hub positions in FRD [m], PX4 quad_x order."""
        a = self.moment_arm_m
        return tuple((sx * a, sy * a, 0.0) for sx, sy in QUAD_X_POSITIONS_A)

    def rotor_thrusts_n(self, thrust_n: float, torque_frd_nm: Vec3) -> Rotor4:
        """Exact inverse of the Quad-X mix (no limits): per-rotor thrusts [N] making
        ``thrust_n`` [N] along body -z and ``torque_frd_nm`` [N m], the unsaturated
        allocation of :mod:`sim_vehicle.rotors` (F_i = T/4 - s_yi tau_x/(4a) + s_xi tau_y/(4a)
        + spin_i tau_z/(4 k_m/k_f))."""
        tx, ty, tz = torque_frd_nm
        a = self.moment_arm_m
        kappa = self.rotor_moment_coeff_nmps2 / self.rotor_thrust_coeff_nps2
        t = 0.25 * thrust_n
        x = 0.25 * tx / a
        y = 0.25 * ty / a
        z = 0.25 * tz / kappa
        return (t - x + y + z, t + x - y + z, t + x + y - z, t - x - y - z)

    def rotor_speeds_radps(self, thrust_n: float, torque_frd_nm: Vec3) -> Rotor4:
        """Rotor speeds [rad/s] of :meth:`rotor_thrusts_n` (a negative rotor thrust counts as 0)."""
        ik = 1.0 / self.rotor_thrust_coeff_nps2
        f1, f2, f3, f4 = self.rotor_thrusts_n(thrust_n, torque_frd_nm)
        return (
            math.sqrt(f1 * ik) if f1 > 0.0 else 0.0,
            math.sqrt(f2 * ik) if f2 > 0.0 else 0.0,
            math.sqrt(f3 * ik) if f3 > 0.0 else 0.0,
            math.sqrt(f4 * ik) if f4 > 0.0 else 0.0,
        )


@dataclass(frozen=True, slots=True)
class AeroCoefficients:
    """Aerodynamic coefficients (RotorPy's names in brackets); all zero is the ideal vehicle.

    Attributes:
        rotor_drag_coeff_kgprad: [k_d] in-plane H-force per rotor speed per in-plane airspeed
            [N/((rad/s)(m/s))] = [kg/rad].
        rotor_inflow_coeff_kgprad: [k_z] axial force change per rotor speed per axial airspeed
            [kg/rad].
        translational_lift_coeff_kgpm: [k_h] extra thrust per in-plane airspeed squared, per
            rotor [N/(m/s)^2] = [kg/m].
        parasitic_drag_coeff_kgpm: [c_Dx, c_Dy, c_Dz] frame drag along FRD x, y, z
            [N/(m/s)^2] = [kg/m].
        ground_effect_rotor_radius_m: rotor radius R for the ground effect [m]; 0 = off.
    """

    rotor_drag_coeff_kgprad: float = 0.0
    rotor_inflow_coeff_kgprad: float = 0.0
    translational_lift_coeff_kgpm: float = 0.0
    parasitic_drag_coeff_kgpm: Vec3 = _ZERO
    ground_effect_rotor_radius_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("rotor_drag_coeff_kgprad", "rotor_inflow_coeff_kgprad", "translational_lift_coeff_kgpm",
                     "ground_effect_rotor_radius_m"):
            object.__setattr__(self, name, _check(name, getattr(self, name)))
        try:
            cx, cy, cz = self.parasitic_drag_coeff_kgpm
        except (TypeError, ValueError):
            raise ValueError(
                f"parasitic_drag_coeff_kgpm must be 3 numbers, got {self.parasitic_drag_coeff_kgpm!r}"
            ) from None
        object.__setattr__(self, "parasitic_drag_coeff_kgpm", tuple(
            _check("parasitic_drag_coeff_kgpm", v) for v in (cx, cy, cz)))

    @classmethod
    def of(cls, source: object) -> AeroCoefficients:
        """The coefficients of a configuration that holds them as attributes of the same names
        (the bundled vehicle's config, a simulation scenario)."""
        return cls(**{f.name: getattr(source, f.name) for f in fields(cls)})

    @property
    def is_ideal(self) -> bool:
        """True when every coefficient is zero (no aerodynamic wrench at all)."""
        return not (self.rotor_drag_coeff_kgprad or self.rotor_inflow_coeff_kgprad
                    or self.translational_lift_coeff_kgpm or any(self.parasitic_drag_coeff_kgpm)
                    or self.ground_effect_rotor_radius_m)


def ground_effect_factor(height_m: float, rotor_radius_m: float) -> float:
    """Thrust in ground effect over thrust out of it, 1 / (1 - (R / (4 h))^2), R / (4 h) capped
    at :data:`GROUND_EFFECT_RATIO_CAP` (h <= R/2, on the ground included); 1 when R = 0."""
    if rotor_radius_m <= 0.0:
        return 1.0
    cap = GROUND_EFFECT_RATIO_CAP
    rho = cap if height_m * 4.0 * cap <= rotor_radius_m else rotor_radius_m / (4.0 * height_m)
    return 1.0 / (1.0 - rho * rho)


class Aerodynamics:
    """The aerodynamic wrench of a Quad-X vehicle (see the module docstring for the model).

    Args:
        geometry: rotor positions and thrust coefficient.
        coefficients: the aerodynamic coefficients.
    """

    __slots__ = ("_a", "_cd", "_ge_r", "_kd", "_kf", "_kh", "_kz", "coefficients", "geometry", "is_ideal")

    def __init__(self, geometry: QuadXGeometry, coefficients: AeroCoefficients) -> None:
        self.geometry = geometry
        self.coefficients = coefficients
        self.is_ideal = coefficients.is_ideal
        self._a = geometry.moment_arm_m
        self._kf = geometry.rotor_thrust_coeff_nps2
        self._kd = coefficients.rotor_drag_coeff_kgprad
        self._kz = coefficients.rotor_inflow_coeff_kgprad
        self._kh = coefficients.translational_lift_coeff_kgpm
        self._cd = coefficients.parasitic_drag_coeff_kgpm
        self._ge_r = coefficients.ground_effect_rotor_radius_m

    def wrench(
        self,
        airspeed_frd_mps: Vec3,
        rates_frd_radps: Vec3,
        rotor_speeds_radps: Rotor4,
        height_m: float = math.inf,
    ) -> tuple[Vec3, Vec3]:
        """Aerodynamic (force [N], moment [N m]) in FRD, beyond the ideal rotor wrench.

        Args:
            airspeed_frd_mps: velocity of the body relative to the air, R^T (v - wind) [m/s FRD].
            rates_frd_radps: body rates (p, q, r) [rad/s FRD].
            rotor_speeds_radps: rotor speeds [rad/s], PX4 quad_x order.
            height_m: rotor-plane height above the ground [m] (ground effect only).
        """
        if self.is_ideal:
            return _ZERO, _ZERO
        u, v, w = airspeed_frd_mps
        p, q, r = rates_frd_radps
        a = self._a
        kd, kz, kh = self._kd, self._kz, self._kh
        fx = fy = fz = 0.0
        mx = my = mz = 0.0
        ge = ground_effect_factor(height_m, self._ge_r) - 1.0 if self._ge_r > 0.0 else 0.0
        kf = self._kf
        for (sx, sy), wi in zip(QUAD_X_POSITIONS_A, rotor_speeds_radps):
            rx, ry = sx * a, sy * a
            # local airspeed v + omega x r, r = (rx, ry, 0)
            lu = u - r * ry
            lv = v + r * rx
            lw = w + p * ry - q * rx
            hx = -wi * kd * lu
            hy = -wi * kd * lv
            hz = -wi * kz * lw - kh * (lu * lu + lv * lv) - ge * kf * wi * wi
            fx += hx
            fy += hy
            fz += hz
            # r x F with r_z = 0
            mx += ry * hz
            my -= rx * hz
            mz += rx * hy - ry * hx
        cx, cy, cz = self._cd
        if cx or cy or cz:
            speed = math.sqrt(u * u + v * v + w * w)
            fx -= speed * cx * u
            fy -= speed * cy * v
            fz -= speed * cz * w
        return (fx, fy, fz), (mx, my, mz)
