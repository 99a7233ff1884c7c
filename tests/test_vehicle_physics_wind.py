"""Wind: MIL-F-8785C low-altitude Dryden scales, exact discretisation, spectra, determinism."""

from __future__ import annotations

import math

import pytest

from sim_vehicle.config import VehicleConfig
from sim_vehicle.wind import Wind, _exp_moment, _SecondOrder, dryden_parameters

GUSTY = VehicleConfig().with_(wind_ned_mps=(0.0, 30.0, 0.0), dryden_enabled=True, dryden_w20_mps=10.0)


def test_dryden_low_altitude_scales() -> None:
    # At 1000 ft the low-altitude form meets the medium-altitude one: L_u = L_w = 1000 ft, sigma_u = sigma_w.
    l_uv, l_w, s_uv, s_w = dryden_parameters(304.8, 10.0)
    assert l_uv == pytest.approx(304.8, rel=1e-12)
    assert l_w == pytest.approx(304.8, rel=1e-12)
    assert s_w == pytest.approx(1.0, rel=1e-12)
    assert s_uv == pytest.approx(1.0, rel=1e-12)
    # At 10 m = 32.81 ft: L_w = h, L_u = h / (0.177 + 0.000823 h)^1.2, sigma ratio ^0.4.
    h = 10.0 / 0.3048
    l_uv, l_w, s_uv, s_w = dryden_parameters(10.0, 4.0)
    assert l_w == pytest.approx(10.0, rel=1e-12)
    assert l_uv == pytest.approx(h / (0.177 + 0.000823 * h) ** 1.2 * 0.3048, rel=1e-12)
    assert s_w == pytest.approx(0.4, rel=1e-12)
    assert s_uv / s_w == pytest.approx(1.0 / (0.177 + 0.000823 * h) ** 0.4, rel=1e-12)


@pytest.mark.parametrize(("c", "h"), [(0.3, 0.001), (0.3, 2.0), (2.0, 0.01), (20.0, 0.5)])
def test_exp_moments_against_quadrature(c: float, h: float) -> None:
    n_int = 2000
    for n in (0, 1, 2):
        xs = [h * i / n_int for i in range(n_int + 1)]
        ys = [x**n * math.exp(-c * x) for x in xs]
        simpson = h / n_int / 3.0 * (ys[0] + ys[-1] + 4 * sum(ys[1:-1:2]) + 2 * sum(ys[2:-1:2]))
        assert _exp_moment(n, c, h) == pytest.approx(simpson, rel=1e-10)


@pytest.mark.parametrize("dt", [0.001, 0.01, 0.3, 3.0])
def test_second_order_discretisation_keeps_the_stationary_covariance(dt: float) -> None:
    f = _SecondOrder(2.0, 1.0)
    f._discretise(dt)
    t = f.t
    p11, p22 = t**3 / 4.0, t / 4.0  # continuous stationary covariance (P12 = 0)
    # Q = L L^T; check P = Phi P Phi^T + Q.
    q11 = f.l11**2
    q12 = f.l11 * f.l21
    q22 = f.l21**2 + f.l22**2
    n11 = f.a11**2 * p11 + f.a12**2 * p22 + q11
    n12 = f.a11 * f.a21 * p11 + f.a12 * f.a22 * p22 + q12
    n22 = f.a21**2 * p11 + f.a22**2 * p22 + q22
    assert n11 == pytest.approx(p11, rel=1e-10)
    assert n12 == pytest.approx(0.0, abs=1e-10 * p11)
    assert n22 == pytest.approx(p22, rel=1e-10)


def test_discrete_autocorrelation_is_drydens() -> None:
    """C Phi^k P C^T / sigma^2 equals (1 - tau / 2T) e^(-tau/T) at every lag tau = k dt."""
    f = _SecondOrder(1.5, 1.0)
    dt = 0.05
    f._discretise(dt)
    t = f.t
    c1, c2 = f._c, f._c * math.sqrt(3.0) * t
    p = ((t**3 / 4.0, 0.0), (0.0, t / 4.0))
    m = ((1.0, 0.0), (0.0, 1.0))
    for k in range(0, 120):
        # row vector C Phi^k
        r1 = c1 * m[0][0] + c2 * m[1][0]
        r2 = c1 * m[0][1] + c2 * m[1][1]
        cov = r1 * (p[0][0] * c1) + r2 * (p[1][1] * c2)
        assert cov == pytest.approx(f.autocorrelation(k * dt), abs=1e-12)
        assert f.autocorrelation(k * dt) == pytest.approx((1 - k * dt / (2 * t)) * math.exp(-k * dt / t))
        m = (
            (f.a11 * m[0][0] + f.a12 * m[1][0], f.a11 * m[0][1] + f.a12 * m[1][1]),
            (f.a21 * m[0][0] + f.a22 * m[1][0], f.a21 * m[0][1] + f.a22 * m[1][1]),
        )


def _autocorr(x: list[float], lag: int) -> float:
    n = len(x) - lag
    return sum(x[i] * x[i + lag] for i in range(n)) / n


DT_SERIES = 0.05


@pytest.fixture(scope="module")
def gust_series() -> tuple[Wind, list[float], list[float], list[float]]:
    w = Wind(GUSTY, seed=5)
    us, vs, ws = [], [], []
    for _ in range(40000):  # 2000 s
        w.advance(DT_SERIES)
        u, v, z = w.gust_uvw_mps()
        us.append(u)
        vs.append(v)
        ws.append(z)
    return w, us, vs, ws


def test_gust_spectra_match_dryden(gust_series) -> None:
    """Welch PSD of the gusts against the Dryden forms (one-sided, per rad/s)."""
    import numpy as np
    from scipy.signal import welch

    w, us, vs, ws = gust_series
    su, sv, sw = w.sigmas_mps
    tu, tv, tw = w.time_constants_s

    def phi_u(om: np.ndarray, s: float, t: float) -> np.ndarray:
        return s * s * 2.0 * t / np.pi / (1.0 + (t * om) ** 2)

    def phi_vw(om: np.ndarray, s: float, t: float) -> np.ndarray:
        x = (t * om) ** 2
        return s * s * t / np.pi * (1.0 + 3.0 * x) / (1.0 + x) ** 2

    for xs, phi, s, t in ((us, phi_u, su, tu), (vs, phi_vw, sv, tv), (ws, phi_vw, sw, tw)):
        f, psd_hz = welch(np.asarray(xs), fs=1.0 / DT_SERIES, nperseg=2048)
        om = 2.0 * np.pi * f
        psd = psd_hz / (2.0 * np.pi)  # per rad/s
        for f0 in (0.05, 0.2, 1.0, 3.0):
            band = (f > f0 / 1.25) & (f < f0 * 1.25)
            ratio = psd[band].mean() / phi(om[band], s, t).mean()
            assert ratio == pytest.approx(1.0, abs=0.3), (f0, ratio)


def test_gust_statistics_roughly_match(gust_series) -> None:
    w, us, vs, ws = gust_series
    dt = DT_SERIES
    su, sv, sw = w.sigmas_mps
    tu, tv, tw = w.time_constants_s
    for xs, s, rel in ((us, su, 0.25), (vs, sv, 0.25), (ws, sw, 0.1)):
        mean = sum(xs) / len(xs)
        assert abs(mean) < 0.3 * s
        var = _autocorr(xs, 0)
        assert var == pytest.approx(s * s, rel=rel)
    # Correlation at lag T: e^-1 for u, e^-1 / 2 for v and w.
    lag_u = round(tu / dt)
    assert _autocorr(us, lag_u) / _autocorr(us, 0) == pytest.approx(math.exp(-1.0), abs=0.12)
    lag_v = round(tv / dt)
    assert _autocorr(vs, lag_v) / _autocorr(vs, 0) == pytest.approx(0.5 * math.exp(-1.0), abs=0.12)
    lag_w = round(tw / dt)
    assert _autocorr(ws, lag_w) / _autocorr(ws, 0) == pytest.approx(0.5 * math.exp(-1.0), abs=0.06)


def test_gusts_are_seeded_and_reproducible() -> None:
    a, b, c = Wind(GUSTY, seed=1), Wind(GUSTY, seed=1), Wind(GUSTY, seed=2)
    sa = [a.step(0.001) for _ in range(3000)]
    sb = [b.step(0.001) for _ in range(3000)]
    sc = [c.step(0.001) for _ in range(3000)]
    assert sa == sb
    assert sa != sc
    a.reset(1)
    assert [a.step(0.001) for _ in range(3000)] == sa
    # Held between 10 ms gust updates, moving at them.
    assert sa[0] == sa[8] and sa[9] != sa[8]


def test_mean_wind_and_gust_axes() -> None:
    calm = Wind(VehicleConfig().with_(wind_ned_mps=(1.0, 2.0, -0.5)))
    assert [calm.step(0.001) for _ in range(100)] == [(1.0, 2.0, -0.5)] * 100
    w = Wind(GUSTY, seed=3)  # mean wind blowing to the east
    w.advance(0.01)
    u, v, z = w.gust_uvw_mps()
    n, e, d = w.wind_ned_mps
    assert (n, e, d) == pytest.approx((-v, 30.0 + u, z), abs=1e-12)
