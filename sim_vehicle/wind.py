"""Wind: constant mean wind plus Dryden gusts (MIL-F-8785C, low-altitude form), seeded.

Gust components (u along the mean wind's horizontal direction, north if there is none; v
horizontal, 90 deg to the right of u; w along NED +z) are the outputs of the Dryden shaping
filters driven by white noise, with V the mean wind speed (floored at 1 m/s: frozen
turbulence carried past a hovering vehicle)::

    H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u / V) s)
    H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) (L_v / V) s) / (1 + (L_v / V) s)^2
    H_w(s) = sigma_w sqrt(L_w / (pi V)) (1 + sqrt(3) (L_w / V) s) / (1 + (L_w / V) s)^2

Low altitude (h in ft, evaluated at ``dryden_altitude_m``, held constant): L_w = h,
L_u = L_v = h / (0.177 + 0.000823 h)^1.2, sigma_w = 0.1 W20,
sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4 (W20: wind speed at 20 ft).

The filters are discretised exactly (state transition e^(A dt), process-noise covariance the
exact integral of e^(A t) B B^T e^(A^T t) over the step), so every component is stationary
with variance sigma^2 and autocorrelation, for lag tau and T = L / V:

    R_u(tau) = sigma_u^2 e^(-tau/T),   R_v,w(tau) = sigma^2 (1 - tau / (2T)) e^(-tau/T)

whatever the step. The filter states start from their stationary distribution. The gusts
are advanced every ``GUST_UPDATE_PERIOD_S`` (10 ms, by the exact transition over the elapsed
time) and held in between: their bandwidth (V / L, well under 1 Hz at low altitude) is
far below 100 Hz, and it keeps the 1 kHz physics step cheap. Drag (applied
by the plant) is linear: force_ned = -c (v_ned - wind_ned).
"""

from __future__ import annotations

import math
import random

from sim_vehicle.config import VehicleConfig

Vec3 = tuple[float, float, float]

FT_M = 0.3048
_SQRT3 = math.sqrt(3.0)
#: Period at which the gust filters are advanced [s] (held in between).
GUST_UPDATE_PERIOD_S = 0.01


def dryden_parameters(altitude_m: float, w20_mps: float) -> tuple[float, float, float, float]:
    """MIL-F-8785C low-altitude scales: (L_u = L_v [m], L_w [m], sigma_u = sigma_v, sigma_w [m/s])."""
    h_ft = max(altitude_m, 3.048) / FT_M
    den = 0.177 + 0.000823 * h_ft
    l_uv_m = h_ft / den ** 1.2 * FT_M
    l_w_m = h_ft * FT_M
    sigma_w = 0.1 * w20_mps
    sigma_uv = sigma_w / den ** 0.4
    return l_uv_m, l_w_m, sigma_uv, sigma_w


def _exp_moment(n: int, c: float, h: float) -> float:
    """Integral of tau^n e^(-c tau) over [0, h] (series for small c h: no cancellation)."""
    ch = c * h
    if ch < 0.5:
        total = 0.0
        term = 1.0  # (-c)^k / k!
        for k in range(30):
            total += term * h ** (n + k + 1) / (n + k + 1)
            term *= -c / (k + 1)
        return total
    e = math.exp(-ch)
    if n == 0:
        return (1.0 - e) / c
    if n == 1:
        return (1.0 - e * (1.0 + ch)) / (c * c)
    return (2.0 - e * (2.0 + 2.0 * ch + ch * ch)) / (c * c * c)


class _SecondOrder:
    """Exact discretisation of the Dryden v/w filter: x1' = x2, x2' = -l^2 x1 - 2 l x2 + eta."""

    __slots__ = ("_c", "_dt", "a11", "a12", "a21", "a22", "l11", "l21", "l22", "t", "x1", "x2")

    def __init__(self, t_s: float, sigma: float) -> None:
        self.t = t_s
        #: Output y = c (x1 + sqrt(3) T x2); stationary var(x1) = T^3/4, var(x2) = T/4.
        self._c = sigma / math.sqrt(t_s ** 3)
        self._dt = -1.0
        self.x1 = 0.0
        self.x2 = 0.0

    def start(self, rng: random.Random) -> None:
        t = self.t
        self.x1 = rng.gauss(0.0, math.sqrt(t ** 3 / 4.0))
        self.x2 = rng.gauss(0.0, math.sqrt(t / 4.0))

    def _discretise(self, dt: float) -> None:
        lam = 1.0 / self.t
        e = math.exp(-lam * dt)
        self.a11 = e * (1.0 + lam * dt)
        self.a12 = e * dt
        self.a21 = -e * lam * lam * dt
        self.a22 = e * (1.0 - lam * dt)
        c = 2.0 * lam
        i0 = _exp_moment(0, c, dt)
        i1 = _exp_moment(1, c, dt)
        i2 = _exp_moment(2, c, dt)
        q11 = i2
        q12 = i1 - lam * i2
        q22 = i0 - 2.0 * lam * i1 + lam * lam * i2
        self.l11 = math.sqrt(q11)
        self.l21 = q12 / self.l11 if self.l11 > 0.0 else 0.0
        self.l22 = math.sqrt(max(q22 - self.l21 * self.l21, 0.0))
        self._dt = dt

    def step(self, dt: float, n1: float, n2: float) -> float:
        if dt != self._dt:
            self._discretise(dt)
        x1, x2 = self.x1, self.x2
        self.x1 = self.a11 * x1 + self.a12 * x2 + self.l11 * n1
        self.x2 = self.a21 * x1 + self.a22 * x2 + self.l21 * n1 + self.l22 * n2
        return self.output()

    def output(self) -> float:
        return self._c * (self.x1 + _SQRT3 * self.t * self.x2)

    def autocorrelation(self, lag_s: float) -> float:
        """Theoretical R(lag) / sigma^2 = (1 - lag/(2T)) e^(-lag/T)."""
        t = self.t
        return (1.0 - lag_s / (2.0 * t)) * math.exp(-lag_s / t)


class Wind:
    """Mean wind plus optional Dryden gusts, advanced by :meth:`step`.

    Args:
        config: supplies ``wind_ned_mps``, ``dryden_enabled``, ``dryden_w20_mps``,
            ``dryden_altitude_m``.
        seed: seed of the gust noise (the plant passes its own seed-derived stream).

    Attributes:
        wind_ned_mps: current wind (mean + gust) in NED [m/s].
    """

    __slots__ = (
        "_a_u",
        "_b_u_dt",
        "_cos",
        "_dt_u",
        "_gusts",
        "_pending_s",
        "_rng",
        "_sigma_u",
        "_sin",
        "_t_u",
        "_u",
        "_v",
        "_w",
        "airspeed_ref_mps",
        "mean_ned_mps",
        "scale_lengths_m",
        "sigmas_mps",
        "wind_ned_mps",
    )

    def __init__(self, config: VehicleConfig, seed: int = 0) -> None:
        self.mean_ned_mps: Vec3 = config.wind_ned_mps
        wn, we, _ = self.mean_ned_mps
        horiz = math.hypot(wn, we)
        if horiz > 1e-9:
            self._cos, self._sin = wn / horiz, we / horiz
        else:
            self._cos, self._sin = 1.0, 0.0
        self.airspeed_ref_mps = max(math.sqrt(sum(v * v for v in self.mean_ned_mps)), 1.0)
        self._gusts = bool(config.dryden_enabled and config.dryden_w20_mps > 0.0)
        l_uv, l_w, s_uv, s_w = dryden_parameters(config.dryden_altitude_m, config.dryden_w20_mps)
        self.scale_lengths_m = (l_uv, l_uv, l_w)
        self.sigmas_mps = (s_uv, s_uv, s_w) if self._gusts else (0.0, 0.0, 0.0)
        vref = self.airspeed_ref_mps
        self._t_u = l_uv / vref
        self._sigma_u = s_uv
        self._v = _SecondOrder(l_uv / vref, s_uv)
        self._w = _SecondOrder(l_w / vref, s_w)
        self._dt_u = -1.0
        self._a_u = 0.0
        self._b_u_dt = 0.0
        self._rng = random.Random(seed)
        self._u = 0.0
        self._pending_s = 0.0
        self.reset(seed)

    @property
    def gusts_enabled(self) -> bool:
        """True when Dryden gusts are on."""
        return self._gusts

    @property
    def time_constants_s(self) -> Vec3:
        """Filter time constants T = L / V for (u, v, w) [s]."""
        return (self._t_u, self._v.t, self._w.t)

    def reset(self, seed: int | None = None) -> None:
        """Restart the gust stream (same seed -> same gusts); filters start stationary."""
        if seed is not None:
            self._rng = random.Random(seed)
        self._pending_s = 0.0
        if self._gusts:
            self._u = self._rng.gauss(0.0, self._sigma_u)
            self._v.start(self._rng)
            self._w.start(self._rng)
        self.wind_ned_mps = self._compose()

    def _compose(self) -> Vec3:
        mn, me, md = self.mean_ned_mps
        if not self._gusts:
            return (mn, me, md)
        u = self._u
        v = self._v.output()
        w = self._w.output()
        c, s = self._cos, self._sin
        return (mn + c * u - s * v, me + s * u + c * v, md + w)

    def gust_uvw_mps(self) -> Vec3:
        """Current gust components (u, v, w) in the wind axes [m/s] (zeros without gusts)."""
        if not self._gusts:
            return (0.0, 0.0, 0.0)
        return (self._u, self._v.output(), self._w.output())

    def step(self, dt_s: float) -> Vec3:
        """Advance time by ``dt_s`` [s]; returns the wind in NED [m/s].

        The gust filters move every :data:`GUST_UPDATE_PERIOD_S` of accumulated time.
        """
        if not self._gusts:
            return self.wind_ned_mps
        pending = self._pending_s + dt_s
        if pending < GUST_UPDATE_PERIOD_S - 1e-12:
            self._pending_s = pending
            return self.wind_ned_mps
        self._pending_s = 0.0
        return self.advance(pending)

    def advance(self, dt_s: float) -> Vec3:
        """Advance the gust filters by exactly ``dt_s`` [s] now; returns the wind in NED [m/s]."""
        if not self._gusts:
            return self.wind_ned_mps
        if dt_s != self._dt_u:
            self._dt_u = dt_s
            self._a_u = math.exp(-dt_s / self._t_u)
            self._b_u_dt = self._sigma_u * math.sqrt(-math.expm1(-2.0 * dt_s / self._t_u))
        g = self._rng.gauss
        self._u = self._a_u * self._u + self._b_u_dt * g(0.0, 1.0)
        self._v.step(dt_s, g(0.0, 1.0), g(0.0, 1.0))
        self._w.step(dt_s, g(0.0, 1.0), g(0.0, 1.0))
        self.wind_ned_mps = w = self._compose()
        return w
