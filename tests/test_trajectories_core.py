"""Reference trajectories: analytic derivatives (finite differences, sympy), minimum snap, composition."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import sympy as sp

from ucfas_mav.core.types import ReferenceSample
from ucfas_mav.reference.trajectories import (
    TRAJECTORY_NAMES,
    FigureEight,
    Helix,
    Hover,
    MinimumSnap,
    PaperSpiral,
    Piecewise,
    Shifted,
    Trajectory,
    Transition,
    make_trajectory,
)

RNG = np.random.default_rng(1234)
WAYPOINTS = [(0.0, 0.0, -1.0), (2.0, 1.0, -2.0), (3.0, -1.0, -1.5), (1.0, -2.0, -1.0), (0.5, 0.5, -2.5)]


def pos_derivs(s: ReferenceSample) -> np.ndarray:
    """(5, 3): position, velocity, acceleration, jerk, snap."""
    return np.array(
        [s.position_ned_m, s.velocity_ned_mps, s.acceleration_ned_mps2, s.jerk_ned_mps3, s.snap_ned_mps4]
    )


def yaw_derivs(s: ReferenceSample) -> np.ndarray:
    return np.array([s.yaw_rad, s.yaw_rate_radps, s.yaw_accel_radps2])


def fd(traj: Trajectory, t: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """5-point central differences of the position derivatives 0-3 and yaw 0-1."""
    samples = [traj.sample(t + k * h) for k in (-2, -1, 1, 2)]
    p = [pos_derivs(s) for s in samples]
    y = [yaw_derivs(s) for s in samples]
    dp = (p[0] - 8 * p[1] + 8 * p[2] - p[3]) / (12 * h)
    dy = (y[0] - 8 * y[1] + 8 * y[2] - y[3]) / (12 * h)
    return dp[:4], dy[:2]


def assert_derivatives_match_fd(
    traj: Trajectory, times: np.ndarray, h: float = 1e-3, rtol: float = 1e-7
) -> None:
    for t in times:
        s = traj.sample(float(t))
        dp, dy = fd(traj, float(t), h)
        analytic_p = pos_derivs(s)[1:]
        analytic_y = yaw_derivs(s)[1:]
        scale_p = max(1.0, float(np.abs(pos_derivs(s)).max()))
        scale_y = max(1.0, float(np.abs(yaw_derivs(s)).max()))
        np.testing.assert_allclose(analytic_p, dp, atol=rtol * scale_p, rtol=0, err_msg=f"t={t}")
        np.testing.assert_allclose(analytic_y, dy, atol=rtol * scale_y, rtol=0, err_msg=f"t={t}")


def all_trajectories() -> list[Trajectory]:
    spiral = PaperSpiral()
    return [
        spiral,
        Hover((1.0, 2.0, -3.0), yaw_rad=0.3),
        Helix(
            (1.0, -1.0, -2.0),
            radius_m=1.5,
            angular_rate_radps=-0.7,
            climb_rate_mps=-0.2,
            phase_rad=0.4,
            yaw_rad=0.1,
            yaw_amplitude_rad=0.3,
            yaw_frequency_hz=0.2,
            yaw_phase_rad=1.0,
        ),
        FigureEight((0.5, 0.5, -2.0), 2.0, 1.0, period_s=12.0, yaw_amplitude_rad=0.4, yaw_frequency_hz=0.15),
        MinimumSnap(WAYPOINTS, segment_times_s=[2.0, 3.0, 1.5, 4.0], yaw_rad=[0.0, 1.0, -0.5, 0.2, 2.0]),
        Transition(spiral.sample(37.0), ReferenceSample(0.0, (0.0, 0.0, -2.0), yaw_rad=0.7), 6.0),
        Shifted(spiral, (1.0, -2.0, 0.5), t0_s=-10.0, yaw_offset_rad=0.5),
    ]


@pytest.mark.parametrize("traj", all_trajectories(), ids=lambda t: type(t).__name__)
def test_derivatives_match_finite_differences(traj: Trajectory) -> None:
    times = RNG.uniform(0.01, traj.duration_s - 0.01, 25)
    assert_derivatives_match_fd(traj, times)


def test_minimum_snap_derivatives_across_knots() -> None:
    ms = MinimumSnap(WAYPOINTS, segment_times_s=[2.0, 3.0, 1.5, 4.0])
    knots = np.array(ms.knots_s[1:-1])
    assert_derivatives_match_fd(ms, np.concatenate([knots, knots + 1e-4, knots - 1e-4]), rtol=2e-7)


def test_helix_and_spiral_closed_forms_against_sympy() -> None:
    t = sp.symbols("t", real=True)
    cases = [
        (PaperSpiral(), (0.0, 0.0, -1.5), 3.0, 2 * sp.pi / 20, 0.05, 0.0, (0.0, sp.pi / 6, 0.1, 0.0)),
        (
            Helix((1.0, -1.0, -2.0), 1.5, -0.7, -0.2, 0.4, 0.1, 0.3, 0.2, 1.0),
            (1.0, -1.0, -2.0),
            1.5,
            -0.7,
            -0.2,
            0.4,
            (0.1, 0.3, 0.2, 1.0),
        ),
    ]
    for traj, c, r, w, climb, phase, (y0, ya, yf, yp) in cases:
        expr = [c[0] + r * sp.cos(w * t + phase), c[1] + r * sp.sin(w * t + phase), c[2] - climb * t]
        yaw = y0 + ya * sp.sin(2 * sp.pi * yf * t + yp)
        check_against_sympy(traj, t, expr, yaw)


def test_figure_eight_closed_form_against_sympy() -> None:
    t = sp.symbols("t", real=True)
    traj = FigureEight(
        (0.5, 0.5, -2.0),
        2.0,
        1.0,
        period_s=12.0,
        yaw_rad=0.2,
        yaw_amplitude_rad=0.4,
        yaw_frequency_hz=0.15,
        yaw_phase_rad=0.3,
    )
    w = 2 * sp.pi / 12
    expr = [0.5 + 2.0 * sp.sin(w * t), 0.5 + 1.0 * sp.sin(2 * w * t), sp.Float(-2.0) + 0 * t]
    yaw = 0.2 + 0.4 * sp.sin(2 * sp.pi * 0.15 * t + 0.3)
    check_against_sympy(traj, t, expr, yaw)


def check_against_sympy(traj: Trajectory, t: sp.Symbol, expr: list[sp.Expr], yaw: sp.Expr) -> None:
    fns = [[sp.lambdify(t, sp.diff(e, t, k)) for e in expr] for k in range(5)]
    yfns = [sp.lambdify(t, sp.diff(yaw, t, k)) for k in range(3)]
    for tv in RNG.uniform(0.0, traj.duration_s, 15):
        s = traj.sample(float(tv))
        want = np.array([[float(f(tv)) for f in row] for row in fns])
        np.testing.assert_allclose(pos_derivs(s), want, atol=1e-12, rtol=1e-12)
        np.testing.assert_allclose(yaw_derivs(s), [float(f(tv)) for f in yfns], atol=1e-12, rtol=1e-12)


def test_paper_spiral_documented_numbers_and_gentle() -> None:
    sp_ = PaperSpiral()
    assert sp_.duration_s == 100.0
    s0 = sp_.sample(0.0)
    assert s0.position_ned_m == pytest.approx((3.0, 0.0, -1.5))  # due north of the centre, 1.5 m up
    assert sp_.sample(100.0).position_ned_m[2] == pytest.approx(-6.5)  # altitude is -z
    assert sp_.sample(20.0).position_ned_m[:2] == pytest.approx((3.0, 0.0), abs=1e-12)  # one turn per 20 s
    assert s0.velocity_ned_mps[1] > 0  # north -> east
    yaws = np.array([sp_.sample(t).yaw_rad for t in np.linspace(0, 100, 2001)])
    assert yaws.max() == pytest.approx(math.pi / 6, rel=1e-4)
    assert sp_.sample(10.0).yaw_rad == pytest.approx(0.0, abs=1e-12)  # 0.1 Hz
    # Gentle: tilt < 2 deg, thrust within 1 % of the weight, torque far below 0.5 N m.
    g, m, jz = 9.8, 0.625, 0.0036894
    for t in np.linspace(0, 100, 501):
        s = sp_.sample(float(t))
        a = np.array(s.acceleration_ned_mps2)
        f = np.array([0, 0, g]) - a
        assert math.degrees(math.acos(f[2] / np.linalg.norm(f))) < 2.0
        assert m * np.linalg.norm(f) < 1.01 * m * g
        assert jz * abs(s.yaw_accel_radps2) < 1e-3


def test_minimum_snap_passes_waypoints_and_rests_at_ends() -> None:
    yaws = [0.0, 1.0, -0.5, 0.2, 2.0]
    ms = MinimumSnap(WAYPOINTS, segment_times_s=[2.0, 3.0, 1.5, 4.0], yaw_rad=yaws)
    assert ms.duration_s == pytest.approx(10.5)
    for knot, wp, yaw in zip(ms.knots_s, WAYPOINTS, yaws):
        s = ms.sample(knot)
        np.testing.assert_allclose(s.position_ned_m, wp, atol=1e-10)
        assert s.yaw_rad == pytest.approx(yaw, abs=1e-10)
    for t in (0.0, ms.duration_s):
        s = ms.sample(t)
        np.testing.assert_allclose(pos_derivs(s)[1:4], 0.0, atol=1e-9)
        assert s.yaw_rate_radps == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("times", [[2.0, 3.0, 1.5, 4.0], [0.5, 50.0, 1.0, 20.0]], ids=["even", "100x"])
def test_minimum_snap_continuous_to_fourth_derivative_at_knots(times: list[float]) -> None:
    ms = MinimumSnap(WAYPOINTS, segment_times_s=times, yaw_rad=[0.0, 1.0, -0.5, 0.2, 2.0])
    for knot, wp in zip(ms.knots_s, WAYPOINTS):
        np.testing.assert_allclose(ms.sample(knot).position_ned_m, wp, atol=1e-9)
    eps = 1e-9
    for knot in ms.knots_s[1:-1]:
        left, right = ms.sample(knot - eps), ms.sample(knot + eps)
        np.testing.assert_allclose(pos_derivs(left), pos_derivs(right), atol=1e-7)
        np.testing.assert_allclose(yaw_derivs(left), yaw_derivs(right), atol=1e-7)
    # the jump test can fail: a spline that is only C^2 jumps in jerk by far more than this
    jerk_scale = max(abs(v) for t in np.linspace(0, ms.duration_s, 200) for v in ms.sample(t).jerk_ned_mps3)
    assert jerk_scale > 0.1


def _snap_cost(n_seg: int, times: list[float]) -> np.ndarray:
    """Cost matrix of the integral of snap squared per segment (physical time, degree 7)."""
    deg = 8
    q = np.zeros((deg * n_seg, deg * n_seg))
    for k, big_t in enumerate(times):
        for i in range(4, deg):
            for j in range(4, deg):
                ci = math.factorial(i) / math.factorial(i - 4)
                cj = math.factorial(j) / math.factorial(j - 4)
                q[deg * k + i, deg * k + j] = ci * cj * big_t ** (i + j - 7) / (i + j - 7)
    return q


def test_minimum_snap_is_the_qp_minimiser() -> None:
    """Solve min int snap^2 subject to waypoints, rest ends and C^3 joins (KKT, physical time)."""
    times = [2.0, 3.0, 1.5, 4.0]
    pts = np.array(WAYPOINTS)
    n_seg, deg = len(times), 8
    q = _snap_cost(n_seg, times)

    def row(k: int, r: int, t: float) -> np.ndarray:
        v = np.zeros(deg * n_seg)
        for i in range(r, deg):
            v[deg * k + i] = math.factorial(i) / math.factorial(i - r) * t ** (i - r)
        return v

    rows, rhs = [], []
    for k in range(n_seg):
        rows += [row(k, 0, 0.0), row(k, 0, times[k])]
        rhs += [pts[k], pts[k + 1]]
    for r in (1, 2, 3):
        rows += [row(0, r, 0.0), row(n_seg - 1, r, times[-1])]
        rhs += [np.zeros(3), np.zeros(3)]
    for k in range(n_seg - 1):
        for r in (1, 2, 3):
            rows.append(row(k, r, times[k]) - row(k + 1, r, 0.0))
            rhs.append(np.zeros(3))
    a = np.array(rows)
    b = np.array(rhs)
    kkt = np.block([[2 * q, a.T], [a, np.zeros((len(a), len(a)))]])
    sol = np.linalg.solve(kkt, np.vstack([np.zeros((deg * n_seg, 3)), b]))[: deg * n_seg]
    ms = MinimumSnap(WAYPOINTS, segment_times_s=times)
    knots = np.concatenate([[0.0], np.cumsum(times)])
    for t in np.linspace(0.0, knots[-1], 97):
        k = min(int(np.searchsorted(knots, t, side="right") - 1), n_seg - 1)
        tl = t - knots[k]
        want = sum(sol[deg * k + i] * tl**i for i in range(deg))
        np.testing.assert_allclose(ms.sample(float(t)).position_ned_m, want, atol=1e-7)


def test_minimum_snap_average_speed_sets_segment_times() -> None:
    ms = MinimumSnap(WAYPOINTS, average_speed_mps=0.5, yaw_rad=0.3)
    lengths = np.linalg.norm(np.diff(np.array(WAYPOINTS), axis=0), axis=1)
    np.testing.assert_allclose(ms.segment_times_s, lengths / 0.5)
    assert ms.duration_s == pytest.approx(lengths.sum() / 0.5)
    assert all(ms.sample(t).yaw_rad == pytest.approx(0.3) for t in (0.0, 3.3, ms.duration_s))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"waypoints_ned_m": [(0, 0, -1)], "segment_times_s": []}, "at least 2 waypoints"),
        ({"waypoints_ned_m": [], "average_speed_mps": 1.0}, "at least 2 waypoints"),
        ({"waypoints_ned_m": [(0, 0, -1), (1, float("nan"), -1)], "segment_times_s": [1.0]}, "finite"),
        ({"waypoints_ned_m": [(0, 0, -1), (1, 0, float("inf"))], "segment_times_s": [1.0]}, "finite"),
        ({"waypoints_ned_m": [(0, 0, -1), (1, 0)], "segment_times_s": [1.0]}, "3 numbers"),
        ({"waypoints_ned_m": [(0, 0, -1), (1, 0, -1)], "segment_times_s": [0.0]}, "> 0"),
        ({"waypoints_ned_m": [(0, 0, -1), (1, 0, -1)], "segment_times_s": [-1.0]}, "> 0"),
        ({"waypoints_ned_m": [(0, 0, -1), (1, 0, -1)], "segment_times_s": [float("nan")]}, "finite"),
        ({"waypoints_ned_m": [(0, 0, -1), (1, 0, -1)], "segment_times_s": [1.0, 2.0]}, "needs 1 values"),
        ({"waypoints_ned_m": [(0, 0, -1), (1, 0, -1)]}, "exactly one"),
        (
            {"waypoints_ned_m": [(0, 0, -1), (1, 0, -1)], "segment_times_s": [1.0], "average_speed_mps": 1.0},
            "exactly one",
        ),
        ({"waypoints_ned_m": [(0, 0, -1), (1, 0, -1)], "average_speed_mps": 0.0}, "> 0"),
        ({"waypoints_ned_m": [(0, 0, -1), (0, 0, -1)], "average_speed_mps": 1.0}, "coincide"),
        (
            {"waypoints_ned_m": [(0, 0, -1), (1, 0, -1)], "segment_times_s": [1.0], "yaw_rad": [0.0]},
            "one value per waypoint",
        ),
        (
            {"waypoints_ned_m": [(0, 0, 0), (1, 0, 0), (2, 0, 0)], "segment_times_s": [1e-7, 1e7]},
            "ill-conditioned",
        ),
        (
            {"waypoints_ned_m": [(0, 0, -1), (1, 0, -1)], "segment_times_s": [1.0], "yaw_rad": float("nan")},
            "finite",
        ),
    ],
)
def test_minimum_snap_bad_input(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        MinimumSnap(**kwargs)


def test_transition_matches_both_ends_and_joins_smoothly() -> None:
    spiral = PaperSpiral()
    start = spiral.sample(42.0)
    end = ReferenceSample(
        0.0, (0.0, 0.0, -2.0), (0.1, 0.0, 0.0), (0.0, 0.05, 0.0), yaw_rad=0.7, yaw_rate_radps=0.1
    )
    tr = Transition(start, end, 8.0)
    np.testing.assert_allclose(pos_derivs(tr.sample(0.0)), pos_derivs(start), atol=1e-11)
    np.testing.assert_allclose(yaw_derivs(tr.sample(0.0)), yaw_derivs(start), atol=1e-11)
    np.testing.assert_allclose(pos_derivs(tr.sample(8.0)), pos_derivs(end), atol=1e-10)
    np.testing.assert_allclose(yaw_derivs(tr.sample(8.0)), yaw_derivs(end), atol=1e-10)
    # spiral to 42 s, then the transition: C^4 across the join
    pw = Piecewise([Shifted(PaperSpiral(duration_s=42.0)), tr])
    assert pw.duration_s == pytest.approx(50.0)
    left, right = pw.sample(42.0 - 1e-9), pw.sample(42.0 + 1e-9)
    np.testing.assert_allclose(pos_derivs(left), pos_derivs(right), atol=1e-7)
    np.testing.assert_allclose(yaw_derivs(left), yaw_derivs(right), atol=1e-7)


def test_transition_rest_to_rest() -> None:
    tr = Transition.rest_to_rest((0.0, 0.0, 0.0), (3.0, 4.0, -2.0), 5.0, start_yaw_rad=0.2, end_yaw_rad=1.2)
    mid = tr.sample(2.5)
    np.testing.assert_allclose(mid.position_ned_m, (1.5, 2.0, -1.0), atol=1e-12)  # symmetric polynomial
    assert mid.yaw_rad == pytest.approx(0.7)
    for t in (0.0, 5.0):
        np.testing.assert_allclose(pos_derivs(tr.sample(t))[1:], 0.0, atol=1e-10)
    with pytest.raises(ValueError, match="non-finite"):
        Transition(ReferenceSample(0.0, (0.0, 0.0, float("nan"))), ReferenceSample(0.0, (0, 0, 0)), 1.0)
    with pytest.raises(ValueError, match="> 0"):
        Transition.rest_to_rest((0, 0, 0), (1, 1, 1), 0.0)


def test_piecewise_sequence_and_continuity_check() -> None:
    hover = Hover((3.0, 0.0, -1.5), duration_s=4.0)
    spiral = PaperSpiral(duration_s=30.0)
    pw = Piecewise([hover, spiral])
    assert pw.duration_s == pytest.approx(34.0)
    assert pw.piece_index(3.9) == 0 and pw.piece_index(4.1) == 1
    assert pw.sample(10.0).position_ned_m == pytest.approx(spiral.sample(6.0).position_ned_m)
    assert pw.sample(10.0).time_s == 10.0
    with pytest.raises(ValueError, match="do not join"):
        Piecewise([Hover((0.0, 0.0, -1.5)), spiral])
    Piecewise([Hover((0.0, 0.0, -1.5)), spiral], continuity_tol=None)  # explicit opt-out
    with pytest.raises(ValueError, match="at least one"):
        Piecewise([])


def test_shifted_in_space_and_time() -> None:
    spiral = PaperSpiral()
    sh = Shifted(spiral, (1.0, 2.0, -3.0), t0_s=5.0, yaw_offset_rad=0.25)
    assert sh.duration_s == pytest.approx(105.0)
    s, ref = sh.sample(12.0), spiral.sample(7.0)
    np.testing.assert_allclose(s.position_ned_m, np.add(ref.position_ned_m, [1.0, 2.0, -3.0]))
    assert s.velocity_ned_mps == ref.velocity_ned_mps
    assert s.yaw_rad == pytest.approx(ref.yaw_rad + 0.25)
    before = sh.sample(2.0)  # inner start held at rest
    np.testing.assert_allclose(before.position_ned_m, (4.0, 2.0, -4.5), atol=1e-12)
    assert before.velocity_ned_mps == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="leaves nothing"):
        Shifted(spiral, t0_s=-100.0)


def test_outside_the_duration_holds_the_end_at_rest() -> None:
    spiral = PaperSpiral(duration_s=10.0)
    late = spiral.sample(12.0)
    assert late.time_s == 12.0
    assert late.position_ned_m == spiral.sample(10.0).position_ned_m
    assert late.yaw_rad == spiral.sample(10.0).yaw_rad
    for v in (late.velocity_ned_mps, late.acceleration_ned_mps2, late.jerk_ned_mps3, late.snap_ned_mps4):
        assert v == (0.0, 0.0, 0.0)
    assert late.yaw_rate_radps == 0.0 and late.yaw_accel_radps2 == 0.0
    early = spiral.sample(-1.0)
    assert early.position_ned_m == spiral.sample(0.0).position_ned_m
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match="finite"):
            spiral.sample(bad)


def test_registry_builds_every_name() -> None:
    for name in TRAJECTORY_NAMES:
        opts = {"waypoints_ned_m": WAYPOINTS, "average_speed_mps": 1.0} if name == "minsnap" else {}
        traj = make_trajectory(name, **opts)
        assert isinstance(traj, Trajectory) and traj.duration_s > 0
        d = traj.describe()
        assert d["type"] == name
        json.dumps(d)  # JSON-safe
    assert isinstance(make_trajectory("spiral"), PaperSpiral)
    circle = make_trajectory("circle", radius_m=1.0, duration_s=5.0)
    assert all(circle.sample(t).velocity_ned_mps[2] == 0.0 for t in (0.0, 2.0))
    assert circle.sample(3.0).position_ned_m[2] == circle.sample(0.0).position_ned_m[2]
    assert make_trajectory("spiral", duration_s=7.0).duration_s == 7.0


@pytest.mark.parametrize(
    ("name", "opts", "match"),
    [
        ("spline", {}, "unknown trajectory 'spline'; choose one of spiral, hover"),
        ("spiral", {"radius": 2.0}, "unknown option.*radius.*accepted: radius_m"),
        ("circle", {"climb_rate_mps": 0.1}, "unknown option.*climb_rate_mps"),
        ("minsnap", {}, "needs waypoints_ned_m"),
        ("spiral", {"radius_m": float("nan")}, "radius_m must be finite"),
        ("spiral", {"radius_m": -1.0}, "radius_m must be >= 0"),
        ("helix", {"duration_s": 0.0}, "duration_s must be > 0"),
        ("hover", {"position_ned_m": (0.0, 0.0)}, "3 numbers"),
        ("figure8", {"period_s": -2.0}, "period_s must be > 0"),
        ("spiral", {"yaw_frequency_hz": -0.1}, "yaw_frequency_hz must be >= 0"),
        ("spiral", {"start_altitude_m": "high"}, "must be a number"),
    ],
)
def test_registry_and_constructors_reject_bad_input(name: str, opts: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make_trajectory(name, **opts)


def test_a_user_subclass_needs_only_evaluate() -> None:
    class Line(Trajectory):
        duration_s = 2.0

        def _evaluate(self, t_s: float) -> ReferenceSample:
            return ReferenceSample(t_s, (t_s, 0.0, -1.0), (1.0, 0.0, 0.0))

    line = Line()
    assert line.describe() == {"type": "Line", "duration_s": 2.0}
    assert line.sample(3.0).position_ned_m == (2.0, 0.0, -1.0) and line.sample(3.0).velocity_ned_mps == (
        0,
        0,
        0,
    )
    assert Piecewise([line, Hover((2.0, 0.0, -1.0), duration_s=1.0)]).duration_s == 3.0
