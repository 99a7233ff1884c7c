"""Reference trajectories with analytic derivatives (position to 4th order, yaw to 2nd), in NED.

Every generator is a :class:`Trajectory`: ``duration_s`` and ``sample(t_s) ->
ReferenceSample``. Positions are NED (x north, y east, z down: an altitude h is
``z = -h``); yaw is the Z-Y-X yaw of the FRD body relative to NED (0 = nose north,
positive = turning east), continuous (never wrapped).

Outside ``[0, duration_s]`` a trajectory holds its nearest end point at rest: the
position and yaw of that end, every derivative zero (``time_s`` is the asked time).

The paper's experiment (:class:`PaperSpiral`, defaults; the paper gives no numbers):

* horizontal circle of radius 3 m about the NED origin, one turn every 20 s
  (0.314 rad/s, 0.94 m/s, centripetal 0.30 m/s^2), starting due north of the centre
  and turning north -> east (clockwise seen from above);
* climbing at 0.05 m/s from 1.5 m altitude (z = -1.5 m) to 6.5 m at t = 100 s;
* yaw wave 30 deg (pi/6 rad) amplitude, 0.1 Hz, about yaw 0 (north).

That needs about 1.7 deg of tilt, 6.2 N of thrust (0.625 kg) and under 1e-3 N m of
torque: unsaturated by the paper's 0.5 N m limit and well inside a real vehicle's
thrust (twice its weight is common).
"""

from __future__ import annotations

import abc
import bisect
import itertools
import math
import warnings
from collections.abc import Sequence

import numpy as np
import scipy.linalg

from ucfas_mav.core.types import ZERO3, ReferenceSample, Vec3

TRAJECTORY_NAMES = ("spiral", "hover", "circle", "helix", "figure8", "minsnap")

#: Position derivatives carried by a ReferenceSample (0 = position ... 4 = snap).
_POS_ORDERS = 5
#: Yaw derivatives carried by a ReferenceSample (0 = yaw ... 2 = yaw acceleration).
_YAW_ORDERS = 3


# --- validation helpers ------------------------------------------------------------


def _finite(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    return v


def _positive(name: str, value: object) -> float:
    v = _finite(name, value)
    if v <= 0.0:
        raise ValueError(f"{name} must be > 0, got {v}")
    return v


def _vec3(name: str, value: object) -> Vec3:
    try:
        a, b, c = value  # type: ignore[misc]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 numbers (north, east, down), got {value!r}") from None
    return (_finite(f"{name}[0]", a), _finite(f"{name}[1]", b), _finite(f"{name}[2]", c))


def _at_rest(sample: ReferenceSample, t_s: float) -> ReferenceSample:
    return ReferenceSample(t_s, sample.position_ned_m, yaw_rad=sample.yaw_rad)


# --- base ---------------------------------------------------------------------------


class Trajectory(abc.ABC):
    """A reference: ``sample(t_s)`` for ``t_s`` in ``[0, duration_s]`` (held at rest outside).

    Attributes:
        duration_s: length of the reference [s].
    """

    duration_s: float

    @abc.abstractmethod
    def _evaluate(self, t_s: float) -> ReferenceSample:
        """The sample at ``0 <= t_s <= duration_s`` with ``time_s = t_s``."""

    def describe(self) -> dict[str, object]:
        """JSON-safe description (``{"type": ..., parameters}``) for logs and reports.

        Subclasses list their parameters; this default gives the class name and duration.
        """
        return {"type": type(self).__name__, "duration_s": self.duration_s}

    def sample(self, t_s: float) -> ReferenceSample:
        """Reference sample at time ``t_s`` [s] (NED; see the module docstring)."""
        if not math.isfinite(t_s):
            raise ValueError(f"trajectory time must be finite, got {t_s}")
        if t_s < 0.0:
            return _at_rest(self._evaluate(0.0), t_s)
        if t_s > self.duration_s:
            return _at_rest(self._evaluate(self.duration_s), t_s)
        return self._evaluate(t_s)

    @property
    def start(self) -> ReferenceSample:
        """The sample at t = 0."""
        return self._evaluate(0.0)

    @property
    def end(self) -> ReferenceSample:
        """The sample at t = duration_s (with its derivatives)."""
        return self._evaluate(self.duration_s)


# --- yaw law shared by the analytic shapes ----------------------------------------------


class _YawWave:
    """yaw(t) = offset + amplitude sin(2 pi f t + phase) [rad]."""

    __slots__ = ("amplitude", "frequency_hz", "offset", "omega", "phase")

    def __init__(self, offset_rad: float, amplitude_rad: float, frequency_hz: float, phase_rad: float):
        self.offset = _finite("yaw_rad", offset_rad)
        self.amplitude = _finite("yaw_amplitude_rad", amplitude_rad)
        self.frequency_hz = _finite("yaw_frequency_hz", frequency_hz)
        if self.frequency_hz < 0.0:
            raise ValueError(f"yaw_frequency_hz must be >= 0, got {self.frequency_hz}")
        self.phase = _finite("yaw_phase_rad", phase_rad)
        self.omega = 2.0 * math.pi * self.frequency_hz

    def __call__(self, t_s: float) -> tuple[float, float, float]:
        if self.amplitude == 0.0:
            return self.offset, 0.0, 0.0
        w = self.omega
        arg = w * t_s + self.phase
        s, c = math.sin(arg), math.cos(arg)
        a = self.amplitude
        return self.offset + a * s, a * w * c, -a * w * w * s

    def describe(self) -> dict[str, object]:
        return {
            "yaw_rad": self.offset,
            "yaw_amplitude_rad": self.amplitude,
            "yaw_frequency_hz": self.frequency_hz,
            "yaw_phase_rad": self.phase,
        }


# --- analytic shapes ------------------------------------------------------------------


class Hover(Trajectory):
    """Hold a point: position ``position_ned_m`` [m, NED], yaw ``yaw_rad`` [rad], for ``duration_s``."""

    def __init__(self, position_ned_m: Sequence[float] = (0.0, 0.0, -1.5), yaw_rad: float = 0.0,
                 duration_s: float = 10.0) -> None:
        self.position_ned_m = _vec3("position_ned_m", position_ned_m)
        self.yaw_rad = _finite("yaw_rad", yaw_rad)
        self.duration_s = _positive("duration_s", duration_s)

    def _evaluate(self, t_s: float) -> ReferenceSample:
        return ReferenceSample(t_s, self.position_ned_m, yaw_rad=self.yaw_rad)

    def describe(self) -> dict[str, object]:
        return {"type": "hover", "position_ned_m": list(self.position_ned_m), "yaw_rad": self.yaw_rad,
                "duration_s": self.duration_s}


class Helix(Trajectory):
    """Circle in the horizontal plane, climbing at a constant rate (zero climb = a circle).

    north = c_n + R cos(w t + phase), east = c_e + R sin(w t + phase),
    altitude = -c_d + climb t (z_ned = c_d - climb t); yaw = yaw_rad + A sin(2 pi f t + phi).

    Args:
        center_ned_m: centre of the circle at t = 0 [m, NED] (its z is the start height, negative up).
        radius_m: radius R >= 0 [m].
        angular_rate_radps: w [rad/s]; positive turns north -> east (clockwise seen from above).
        climb_rate_mps: altitude rate [m/s], positive climbing.
        phase_rad: angle of the start point from north, towards east [rad].
        yaw_rad, yaw_amplitude_rad, yaw_frequency_hz, yaw_phase_rad: the yaw wave [rad, rad, Hz, rad].
        duration_s: length [s].
    """

    kind = "helix"

    def __init__(
        self,
        center_ned_m: Sequence[float] = (0.0, 0.0, -1.5),
        radius_m: float = 2.0,
        angular_rate_radps: float = 2.0 * math.pi / 20.0,
        climb_rate_mps: float = 0.05,
        phase_rad: float = 0.0,
        yaw_rad: float = 0.0,
        yaw_amplitude_rad: float = 0.0,
        yaw_frequency_hz: float = 0.0,
        yaw_phase_rad: float = 0.0,
        duration_s: float = 60.0,
    ) -> None:
        self.center_ned_m = _vec3("center_ned_m", center_ned_m)
        self.radius_m = _finite("radius_m", radius_m)
        if self.radius_m < 0.0:
            raise ValueError(f"radius_m must be >= 0, got {self.radius_m}")
        self.angular_rate_radps = _finite("angular_rate_radps", angular_rate_radps)
        self.climb_rate_mps = _finite("climb_rate_mps", climb_rate_mps)
        self.phase_rad = _finite("phase_rad", phase_rad)
        self._yaw = _YawWave(yaw_rad, yaw_amplitude_rad, yaw_frequency_hz, yaw_phase_rad)
        self.duration_s = _positive("duration_s", duration_s)

    def _evaluate(self, t_s: float) -> ReferenceSample:
        w = self.angular_rate_radps
        r = self.radius_m
        arg = w * t_s + self.phase_rad
        c, s = math.cos(arg), math.sin(arg)
        rw = r * w
        rw2 = rw * w
        rw3 = rw2 * w
        rw4 = rw3 * w
        cn, ce, cd = self.center_ned_m
        vz = -self.climb_rate_mps
        yaw, yaw_rate, yaw_acc = self._yaw(t_s)
        return ReferenceSample(
            t_s,
            (cn + r * c, ce + r * s, cd + vz * t_s),
            (-rw * s, rw * c, vz),
            (-rw2 * c, -rw2 * s, 0.0),
            (rw3 * s, -rw3 * c, 0.0),
            (rw4 * c, rw4 * s, 0.0),
            yaw,
            yaw_rate,
            yaw_acc,
        )

    def describe(self) -> dict[str, object]:
        return {
            "type": self.kind,
            "center_ned_m": list(self.center_ned_m),
            "radius_m": self.radius_m,
            "angular_rate_radps": self.angular_rate_radps,
            "climb_rate_mps": self.climb_rate_mps,
            "phase_rad": self.phase_rad,
            **self._yaw.describe(),
            "duration_s": self.duration_s,
        }


class PaperSpiral(Helix):
    """The paper's 3-D spiral with a trigonometric yaw wave (numbers chosen here; module docstring).

    A :class:`Helix` about the NED origin: radius 3 m, one turn per 20 s, climbing 0.05 m/s
    from 1.5 m altitude, yaw = (pi/6) sin(2 pi 0.1 t), 100 s. Every number can be changed.
    """

    kind = "spiral"

    def __init__(
        self,
        radius_m: float = 3.0,
        angular_rate_radps: float = 2.0 * math.pi / 20.0,
        climb_rate_mps: float = 0.05,
        start_altitude_m: float = 1.5,
        center_ne_m: Sequence[float] = (0.0, 0.0),
        phase_rad: float = 0.0,
        yaw_rad: float = 0.0,
        yaw_amplitude_rad: float = math.pi / 6.0,
        yaw_frequency_hz: float = 0.1,
        yaw_phase_rad: float = 0.0,
        duration_s: float = 100.0,
    ) -> None:
        try:
            cn, ce = center_ne_m
        except (TypeError, ValueError):
            raise ValueError(f"center_ne_m must be 2 numbers (north, east), got {center_ne_m!r}") from None
        alt = _finite("start_altitude_m", start_altitude_m)
        super().__init__(
            center_ned_m=(cn, ce, -alt),
            radius_m=radius_m,
            angular_rate_radps=angular_rate_radps,
            climb_rate_mps=climb_rate_mps,
            phase_rad=phase_rad,
            yaw_rad=yaw_rad,
            yaw_amplitude_rad=yaw_amplitude_rad,
            yaw_frequency_hz=yaw_frequency_hz,
            yaw_phase_rad=yaw_phase_rad,
            duration_s=duration_s,
        )
        self.start_altitude_m = alt

    def describe(self) -> dict[str, object]:
        d = super().describe()
        d["start_altitude_m"] = self.start_altitude_m
        return d


class FigureEight(Trajectory):
    """Horizontal figure-eight (Lissajous 1:2) at constant altitude.

    north = c_n + a_n sin(w t), east = c_e + a_e sin(2 w t), z = c_d, w = 2 pi / period;
    yaw = yaw_rad + A sin(2 pi f t + phi).

    Args:
        center_ned_m: crossing point [m, NED].
        amplitude_north_m, amplitude_east_m: half-extent along north, east [m].
        period_s: time of one full eight [s].
        yaw_*: the yaw wave [rad, rad, Hz, rad].
        duration_s: length [s].
    """

    def __init__(
        self,
        center_ned_m: Sequence[float] = (0.0, 0.0, -1.5),
        amplitude_north_m: float = 2.0,
        amplitude_east_m: float = 1.0,
        period_s: float = 20.0,
        yaw_rad: float = 0.0,
        yaw_amplitude_rad: float = 0.0,
        yaw_frequency_hz: float = 0.0,
        yaw_phase_rad: float = 0.0,
        duration_s: float = 60.0,
    ) -> None:
        self.center_ned_m = _vec3("center_ned_m", center_ned_m)
        self.amplitude_north_m = _finite("amplitude_north_m", amplitude_north_m)
        self.amplitude_east_m = _finite("amplitude_east_m", amplitude_east_m)
        self.period_s = _positive("period_s", period_s)
        self._w = 2.0 * math.pi / self.period_s
        self._yaw = _YawWave(yaw_rad, yaw_amplitude_rad, yaw_frequency_hz, yaw_phase_rad)
        self.duration_s = _positive("duration_s", duration_s)

    def _evaluate(self, t_s: float) -> ReferenceSample:
        w = self._w
        an, ae = self.amplitude_north_m, self.amplitude_east_m
        s1, c1 = math.sin(w * t_s), math.cos(w * t_s)
        w2 = 2.0 * w
        s2, c2 = math.sin(w2 * t_s), math.cos(w2 * t_s)
        cn, ce, cd = self.center_ned_m
        yaw, yaw_rate, yaw_acc = self._yaw(t_s)
        return ReferenceSample(
            t_s,
            (cn + an * s1, ce + ae * s2, cd),
            (an * w * c1, ae * w2 * c2, 0.0),
            (-an * w**2 * s1, -ae * w2**2 * s2, 0.0),
            (-an * w**3 * c1, -ae * w2**3 * c2, 0.0),
            (an * w**4 * s1, ae * w2**4 * s2, 0.0),
            yaw,
            yaw_rate,
            yaw_acc,
        )

    def describe(self) -> dict[str, object]:
        return {
            "type": "figure8",
            "center_ned_m": list(self.center_ned_m),
            "amplitude_north_m": self.amplitude_north_m,
            "amplitude_east_m": self.amplitude_east_m,
            "period_s": self.period_s,
            **self._yaw.describe(),
            "duration_s": self.duration_s,
        }


# --- piecewise polynomials ------------------------------------------------------------


def _derivative_tables(coeffs: np.ndarray, seg_time_s: float, orders: int) -> np.ndarray:
    """Rows of d^r/dt^r p(tau) in powers of tau (tau = t / T), r = 0..orders-1.

    ``coeffs`` has shape (degree+1, channels) in increasing powers of tau. Returns shape
    (orders, channels, degree+1): value[r, ch] = table[r, ch] @ tau**arange(degree+1).
    """
    n = coeffs.shape[0]
    out = np.zeros((orders, coeffs.shape[1], n))
    for r in range(orders):
        scale = seg_time_s ** (-r)
        for i in range(n - r):
            # d^r/dtau^r tau^(i+r) = (i+r)!/i! tau^i
            out[r, :, i] = coeffs[i + r, :] * (math.factorial(i + r) / math.factorial(i)) * scale
    return out


class _PolySegments:
    """Piecewise polynomials in normalized time on knots t_0 < t_1 < ... (4 channels: N, E, D, yaw)."""

    __slots__ = ("_exps", "_knots", "_pos_tables", "_seg_times", "_yaw_tables")

    def __init__(self, knots_s: list[float], pos_coeffs: list[np.ndarray], yaw_coeffs: list[np.ndarray]):
        self._knots = knots_s
        self._seg_times = [b - a for a, b in itertools.pairwise(knots_s)]
        self._pos_tables = [
            _derivative_tables(c, T, _POS_ORDERS).reshape(_POS_ORDERS * 3, -1)
            for c, T in zip(pos_coeffs, self._seg_times)
        ]
        self._yaw_tables = [
            _derivative_tables(c, T, _YAW_ORDERS).reshape(_YAW_ORDERS, -1)
            for c, T in zip(yaw_coeffs, self._seg_times)
        ]
        self._exps = (
            np.arange(pos_coeffs[0].shape[0], dtype=float),
            np.arange(yaw_coeffs[0].shape[0], dtype=float),
        )

    def end_values(self, k: int, tau: float) -> np.ndarray:
        """(5, 3) position derivatives 0-4 of segment k at normalized time tau (physical units)."""
        return (self._pos_tables[k] @ (tau ** self._exps[0])).reshape(_POS_ORDERS, 3)

    def worst_join(self) -> float:
        """Largest jump of derivatives 0-4 across the knots, relative to each derivative's size."""
        ends = [(self.end_values(k, 0.0), self.end_values(k, 1.0)) for k in range(len(self._seg_times))]
        scale = np.maximum(np.max([np.abs(np.stack(e)).max(axis=(0, 2)) for e in ends], axis=0), 1e-300)
        worst = 0.0
        for k in range(len(ends) - 1):
            jump = np.abs(ends[k][1] - ends[k + 1][0]).max(axis=1) / scale
            worst = max(worst, float(jump.max()))
        return worst

    def evaluate(self, t_s: float) -> ReferenceSample:
        k = min(max(bisect.bisect_right(self._knots, t_s) - 1, 0), len(self._seg_times) - 1)
        tau = (t_s - self._knots[k]) / self._seg_times[k]
        p = (self._pos_tables[k] @ (tau ** self._exps[0])).tolist()
        y = (self._yaw_tables[k] @ (tau ** self._exps[1])).tolist()
        return ReferenceSample(
            t_s,
            (p[0], p[1], p[2]),
            (p[3], p[4], p[5]),
            (p[6], p[7], p[8]),
            (p[9], p[10], p[11]),
            (p[12], p[13], p[14]),
            y[0],
            y[1],
            y[2],
        )


def _minimum_snap_coefficients(points: np.ndarray, seg_times_s: np.ndarray) -> list[np.ndarray]:
    """Minimum-snap spline through ``points`` (shape (n+1, channels)), rest to rest.

    The minimiser of the integral of the squared 4th derivative with fixed waypoints,
    zero velocity, acceleration and jerk at both ends is degree 7 on each segment and
    C^6 at interior knots (Euler-Lagrange: p^(8) = 0; natural conditions at knots). One
    square linear system in normalized time tau = (t - t_k) / T_k, solved with scipy.
    """
    n_seg = len(seg_times_s)
    deg = 8  # coefficients per segment
    size = deg * n_seg
    a = np.zeros((size, size))
    b = np.zeros((size, points.shape[1]))

    def drow(r: int, tau: float) -> np.ndarray:
        # d^r/dtau^r of [1, tau, ..., tau^7]
        row = np.zeros(deg)
        for i in range(r, deg):
            row[i] = math.factorial(i) / math.factorial(i - r) * tau ** (i - r)
        return row

    eq = 0
    for k in range(n_seg):
        cols = slice(deg * k, deg * (k + 1))
        a[eq, cols] = drow(0, 0.0)
        b[eq] = points[k]
        eq += 1
        a[eq, cols] = drow(0, 1.0)
        b[eq] = points[k + 1]
        eq += 1
    for r in (1, 2, 3):  # rest at both ends
        a[eq, 0:deg] = drow(r, 0.0)
        eq += 1
        a[eq, deg * (n_seg - 1):] = drow(r, 1.0)
        eq += 1
    for k in range(n_seg - 1):  # C^6 at interior knots, rows scaled by T_k^r
        ratio = seg_times_s[k] / seg_times_s[k + 1]
        for r in range(1, 7):
            a[eq, deg * k: deg * (k + 1)] = drow(r, 1.0)
            a[eq, deg * (k + 1): deg * (k + 2)] = -(ratio**r) * drow(r, 0.0)
            eq += 1
    assert eq == size
    # Ruiz equilibration (rows and columns to unit max): segment times that differ by 100x
    # make the raw system's condition number 1e22, the equilibrated one's 1e8.
    m, row_scale, col_scale = a, np.ones(size), np.ones(size)
    for _ in range(20):
        dr = 1.0 / np.sqrt(np.abs(m).max(axis=1))
        dc = 1.0 / np.sqrt(np.abs(m).max(axis=0))
        m = dr[:, None] * m * dc[None, :]
        row_scale *= dr
        col_scale *= dc
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", scipy.linalg.LinAlgWarning)  # MinimumSnap checks the result
        try:
            coeffs = col_scale[:, None] * scipy.linalg.solve(m, row_scale[:, None] * b)
        except (scipy.linalg.LinAlgError, ValueError) as exc:
            raise ValueError(f"minimum snap system is singular ({exc})") from None
    return [coeffs[deg * k: deg * (k + 1)] for k in range(n_seg)]


class MinimumSnap(Trajectory):
    """Minimum-snap spline through waypoints, starting and ending at rest (scipy linear solve).

    Degree-7 polynomials per segment, C^6 at the waypoints (so continuous to the 4th
    derivative the controller uses), zero velocity, acceleration and jerk at both ends.
    Yaw follows the same minimum-snap law through per-waypoint yaw values (or is constant).

    Args:
        waypoints_ned_m: at least 2 points [m, NED], shape (n, 3).
        segment_times_s: n-1 positive segment durations [s], within about 100x of each other
            (beyond that the knots cannot be joined to 1e-8 relative and it is refused); or
        average_speed_mps: the mean speed [m/s]: segment time = segment length / speed
            (consecutive waypoints must then differ).
        yaw_rad: None (0), one yaw for the whole path, or one yaw per waypoint [rad].
    """

    def __init__(
        self,
        waypoints_ned_m: Sequence[Sequence[float]],
        segment_times_s: Sequence[float] | None = None,
        average_speed_mps: float | None = None,
        yaw_rad: float | Sequence[float] | None = None,
    ) -> None:
        try:
            pts = [_vec3(f"waypoints_ned_m[{i}]", w) for i, w in enumerate(waypoints_ned_m)]
        except TypeError:
            raise ValueError("waypoints_ned_m must be a sequence of (north, east, down) points") from None
        if len(pts) < 2:
            raise ValueError(f"minimum snap needs at least 2 waypoints, got {len(pts)}")
        points = np.array(pts, dtype=float)
        n_seg = len(pts) - 1
        if (segment_times_s is None) == (average_speed_mps is None):
            raise ValueError("give exactly one of segment_times_s or average_speed_mps")
        if segment_times_s is not None:
            times = [_positive(f"segment_times_s[{i}]", v) for i, v in enumerate(segment_times_s)]
            if len(times) != n_seg:
                raise ValueError(
                    f"segment_times_s needs {n_seg} values for {len(pts)} waypoints, got {len(times)}"
                )
        else:
            speed = _positive("average_speed_mps", average_speed_mps)
            lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
            for i, length in enumerate(lengths):
                if length <= 1e-9:
                    raise ValueError(
                        f"waypoints {i} and {i + 1} coincide: give segment_times_s instead of a speed"
                    )
            times = [float(length / speed) for length in lengths]
        if yaw_rad is None:
            yaws = [0.0] * len(pts)
        elif isinstance(yaw_rad, (int, float, np.floating, np.integer)) and not isinstance(yaw_rad, bool):
            yaws = [_finite("yaw_rad", yaw_rad)] * len(pts)
        else:
            yaws = [_finite(f"yaw_rad[{i}]", v) for i, v in enumerate(yaw_rad)]  # type: ignore[union-attr]
            if len(yaws) != len(pts):
                raise ValueError(f"yaw_rad needs one value per waypoint ({len(pts)}), got {len(yaws)}")
        self.waypoints_ned_m: tuple[Vec3, ...] = tuple(pts)
        self.segment_times_s: tuple[float, ...] = tuple(times)
        self.yaw_waypoints_rad: tuple[float, ...] = tuple(yaws)
        self.knots_s: tuple[float, ...] = tuple(float(v) for v in np.concatenate(([0.0], np.cumsum(times))))
        self.duration_s = self.knots_s[-1]
        if max(times) > 1e6 * min(times):
            raise ValueError(
                f"minimum snap is ill-conditioned for segment times that differ by a factor "
                f"{max(times) / min(times):.3g}: keep them within about 100x of each other"
            )
        data = np.column_stack([points, np.array(yaws)])
        coeffs = _minimum_snap_coefficients(data, np.array(times))
        self._poly = _PolySegments(list(self.knots_s), [c[:, :3] for c in coeffs], [c[:, 3:] for c in coeffs])
        # accept only a spline that is what it claims: C^4 at the knots, through the waypoints
        worst = self._poly.worst_join() if all(np.all(np.isfinite(c)) for c in coeffs) else math.inf
        miss = max((math.dist(self._poly.evaluate(t).position_ned_m, p) for t, p in zip(self.knots_s, pts)),
                   default=0.0)
        size = max(1.0, float(np.abs(points).max()))
        if not (worst <= 1e-8 and miss <= 1e-9 * size):
            ratio = max(times) / min(times)
            raise ValueError(
                f"minimum snap is ill-conditioned for these segment times (they differ by a factor "
                f"{ratio:.3g}; relative jump at a knot {worst:.2g}, waypoint miss {miss:.2g} m): "
                "keep them within about 100x of each other"
            )

    def _evaluate(self, t_s: float) -> ReferenceSample:
        return self._poly.evaluate(t_s)

    def describe(self) -> dict[str, object]:
        return {
            "type": "minsnap",
            "waypoints_ned_m": [list(p) for p in self.waypoints_ned_m],
            "segment_times_s": list(self.segment_times_s),
            "yaw_rad": list(self.yaw_waypoints_rad),
            "duration_s": self.duration_s,
        }


def _hermite_coefficients(start: Sequence[float], end: Sequence[float], duration_s: float) -> np.ndarray:
    """Polynomial in tau in [0, 1] matching derivatives 0..m-1 (per second) at both ends.

    ``start``/``end``: shape (m, channels), derivative r of each channel [unit/s^r].
    Returns coefficients (2m, channels), increasing powers of tau.
    """
    s = np.asarray(start, dtype=float)
    e = np.asarray(end, dtype=float)
    m = s.shape[0]
    n = 2 * m
    a = np.zeros((n, n))
    rhs = np.zeros((n, s.shape[1]))
    for r in range(m):
        scale = duration_s**r
        for i in range(r, n):
            f = math.factorial(i) / math.factorial(i - r)
            a[r, i] = f * (1.0 if i == r else 0.0)
            a[m + r, i] = f
        rhs[r] = s[r] * scale
        rhs[m + r] = e[r] * scale
    return scipy.linalg.solve(a, rhs)


def _sample_rows(s: ReferenceSample) -> tuple[list[list[float]], list[list[float]]]:
    pos = [list(s.position_ned_m), list(s.velocity_ned_mps), list(s.acceleration_ned_mps2),
           list(s.jerk_ned_mps3), list(s.snap_ned_mps4)]
    yaw = [[s.yaw_rad], [s.yaw_rate_radps], [s.yaw_accel_radps2]]
    return pos, yaw


def _check_sample(name: str, s: ReferenceSample) -> None:
    pos, yaw = _sample_rows(s)
    for row in (*pos, *yaw):
        for v in row:
            if not math.isfinite(v):
                raise ValueError(f"{name} has a non-finite value: {s}")


class Transition(Trajectory):
    """Smooth connection between two reference samples over ``duration_s``.

    Degree-9 polynomial per axis matching position derivatives 0-4 at both ends, and a
    degree-5 polynomial for yaw matching yaw, yaw rate and yaw acceleration: joined to
    the samples it connects, the reference stays C^4 in position and C^2 in yaw.

    Args:
        start, end: the samples to join (their ``time_s`` is ignored).
        duration_s: transition time [s].
    """

    def __init__(self, start: ReferenceSample, end: ReferenceSample, duration_s: float) -> None:
        _check_sample("start", start)
        _check_sample("end", end)
        self.duration_s = _positive("duration_s", duration_s)
        self.start_sample = start
        self.end_sample = end
        p0, y0 = _sample_rows(start)
        p1, y1 = _sample_rows(end)
        pos = _hermite_coefficients(p0, p1, self.duration_s)
        yaw = _hermite_coefficients(y0, y1, self.duration_s)
        self._poly = _PolySegments([0.0, self.duration_s], [pos], [yaw])

    @classmethod
    def rest_to_rest(cls, start_ned_m: Sequence[float], end_ned_m: Sequence[float], duration_s: float,
                     start_yaw_rad: float = 0.0, end_yaw_rad: float | None = None) -> Transition:
        """From rest at ``start_ned_m`` to rest at ``end_ned_m`` [m, NED]; yaw start -> end [rad]."""
        y0 = _finite("start_yaw_rad", start_yaw_rad)
        y1 = y0 if end_yaw_rad is None else _finite("end_yaw_rad", end_yaw_rad)
        return cls(
            ReferenceSample(0.0, _vec3("start_ned_m", start_ned_m), yaw_rad=y0),
            ReferenceSample(0.0, _vec3("end_ned_m", end_ned_m), yaw_rad=y1),
            duration_s,
        )

    def _evaluate(self, t_s: float) -> ReferenceSample:
        return self._poly.evaluate(t_s)

    def describe(self) -> dict[str, object]:
        def as_dict(s: ReferenceSample) -> dict[str, object]:
            pos, yaw = _sample_rows(s)
            return {"derivatives_ned": pos, "yaw_derivatives": [v[0] for v in yaw]}

        return {"type": "transition", "start": as_dict(self.start_sample), "end": as_dict(self.end_sample),
                "duration_s": self.duration_s}


# --- composition ------------------------------------------------------------------------


class Piecewise(Trajectory):
    """Trajectories flown one after the other; piece i starts when piece i-1 ends.

    Args:
        pieces: at least one trajectory.
        continuity_tol: largest allowed jump in position [m] and yaw [rad] between the end
            of one piece and the start of the next; None skips the check.
    """

    def __init__(self, pieces: Sequence[Trajectory], *, continuity_tol: float | None = 1e-6) -> None:
        self.pieces: tuple[Trajectory, ...] = tuple(pieces)
        if not self.pieces:
            raise ValueError("Piecewise needs at least one trajectory")
        for i, p in enumerate(self.pieces):
            if not isinstance(p, Trajectory):
                raise ValueError(f"piece {i} is not a Trajectory: {p!r}")
        if continuity_tol is not None:
            tol = _finite("continuity_tol", continuity_tol)
            for i in range(len(self.pieces) - 1):
                a, b = self.pieces[i].end, self.pieces[i + 1].start
                jump = math.dist(a.position_ned_m, b.position_ned_m)
                yaw_jump = abs(a.yaw_rad - b.yaw_rad)
                if jump > tol or yaw_jump > tol:
                    raise ValueError(
                        f"pieces {i} and {i + 1} do not join: position jump {jump:.3g} m, "
                        f"yaw jump {yaw_jump:.3g} rad (tolerance {tol:g}); insert a Transition"
                    )
        starts = [0.0]
        for p in self.pieces:
            starts.append(starts[-1] + p.duration_s)
        self.start_times_s: tuple[float, ...] = tuple(starts[:-1])
        self.duration_s = starts[-1]

    def piece_index(self, t_s: float) -> int:
        """Index of the piece flown at time ``t_s`` (clamped to the first / last piece)."""
        return min(max(bisect.bisect_right(self.start_times_s, t_s) - 1, 0), len(self.pieces) - 1)

    def _evaluate(self, t_s: float) -> ReferenceSample:
        i = self.piece_index(t_s)
        s = self.pieces[i].sample(t_s - self.start_times_s[i])
        return ReferenceSample(t_s, s.position_ned_m, s.velocity_ned_mps, s.acceleration_ned_mps2,
                               s.jerk_ned_mps3, s.snap_ned_mps4, s.yaw_rad, s.yaw_rate_radps,
                               s.yaw_accel_radps2)

    def describe(self) -> dict[str, object]:
        return {"type": "piecewise", "pieces": [p.describe() for p in self.pieces],
                "duration_s": self.duration_s}


class Shifted(Trajectory):
    """A trajectory moved in space and time: sample(t) = inner.sample(t - t0_s) + offset.

    Args:
        trajectory: the inner trajectory.
        offset_ned_m: added to every position [m, NED].
        t0_s: time at which the inner trajectory's t = 0 is flown [s]; for t < t0_s the
            inner start is held at rest. Duration = inner duration + t0_s (must be > 0).
        yaw_offset_rad: added to yaw [rad].
    """

    def __init__(self, trajectory: Trajectory, offset_ned_m: Sequence[float] = ZERO3, t0_s: float = 0.0,
                 yaw_offset_rad: float = 0.0) -> None:
        if not isinstance(trajectory, Trajectory):
            raise ValueError(f"Shifted needs a Trajectory, got {trajectory!r}")
        self.inner = trajectory
        self.offset_ned_m = _vec3("offset_ned_m", offset_ned_m)
        self.t0_s = _finite("t0_s", t0_s)
        self.yaw_offset_rad = _finite("yaw_offset_rad", yaw_offset_rad)
        self.duration_s = trajectory.duration_s + self.t0_s
        if self.duration_s <= 0.0:
            raise ValueError(f"t0_s = {self.t0_s} leaves nothing of the {trajectory.duration_s} s trajectory")

    def _evaluate(self, t_s: float) -> ReferenceSample:
        s = self.inner.sample(t_s - self.t0_s)
        p = s.position_ned_m
        o = self.offset_ned_m
        return ReferenceSample(t_s, (p[0] + o[0], p[1] + o[1], p[2] + o[2]), s.velocity_ned_mps,
                               s.acceleration_ned_mps2, s.jerk_ned_mps3, s.snap_ned_mps4,
                               s.yaw_rad + self.yaw_offset_rad, s.yaw_rate_radps, s.yaw_accel_radps2)

    def describe(self) -> dict[str, object]:
        return {"type": "shifted", "trajectory": self.inner.describe(),
                "offset_ned_m": list(self.offset_ned_m), "t0_s": self.t0_s,
                "yaw_offset_rad": self.yaw_offset_rad, "duration_s": self.duration_s}


# --- registry -------------------------------------------------------------------------


def make_trajectory(name: str, **opts: object) -> Trajectory:
    """Build a trajectory by registry name (one of :data:`TRAJECTORY_NAMES`) and its options.

    ``circle`` is a :class:`Helix` with zero climb (``climb_rate_mps`` is not accepted).
    Unknown names or options raise ValueError naming what is accepted.
    """
    import inspect

    factories: dict[str, type[Trajectory]] = {
        "spiral": PaperSpiral,
        "hover": Hover,
        "circle": Helix,
        "helix": Helix,
        "figure8": FigureEight,
        "minsnap": MinimumSnap,
    }
    if name not in factories:
        raise ValueError(f"unknown trajectory {name!r}; choose one of {', '.join(TRAJECTORY_NAMES)}")
    cls = factories[name]
    accepted = [p for p in inspect.signature(cls.__init__).parameters if p != "self"]
    if name == "circle":
        accepted.remove("climb_rate_mps")
    unknown = sorted(set(opts) - set(accepted))
    if unknown:
        raise ValueError(
            f"unknown option(s) {', '.join(unknown)} for trajectory {name!r}; accepted: {', '.join(accepted)}"
        )
    if name == "circle":
        opts = {**opts, "climb_rate_mps": 0.0}
    if name == "minsnap" and "waypoints_ned_m" not in opts:
        raise ValueError(
            "trajectory 'minsnap' needs waypoints_ned_m (and segment_times_s or average_speed_mps)"
        )
    try:
        traj = cls(**opts)  # type: ignore[arg-type]
    except TypeError as exc:
        raise ValueError(f"bad options for trajectory {name!r}: {exc}") from None
    if name == "circle":
        traj.kind = "circle"  # type: ignore[attr-defined]
    return traj
