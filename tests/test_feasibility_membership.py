"""Membership in R against brute force: the linear closed loop integrated densely, attitude from the
thrust direction and its derivatives by finite differences (independent of the closed forms)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from support.feasibility_brute import brute as _brute
from support.feasibility_brute import brute_violation as _brute_violation

from ucfas_mav.core.gains import UCFASGains
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.feasibility.bounds import derive_bounds
from ucfas_mav.feasibility.membership import CONSTRAINTS, FEASIBLE, UNPROVEN, VIOLATED, FeasibilityProblem
from ucfas_mav.feasibility.response import LoopResponse, extrema_2
from ucfas_mav.reference.trajectories import Helix, Transition, make_trajectory

G = 9.8
DT = 5e-4


@pytest.fixture(scope="module")
def paper_problem():
    p = VehicleParams.paper()
    bounds = derive_bounds(p, motor_time_constant_s=0.03)
    return FeasibilityProblem(bounds, UCFASGains.paper(), p.gravity_mps2)


def test_extrema_2_exact_against_dense_sampling():
    rng = np.random.default_rng(1)
    t = np.linspace(0.0, 8.0, 400001)
    cases = [("real", np.array([-4.0, -5.0])), ("repeated", np.array([-3.0, -3.0])),
             ("complex", np.array([-1.0 + 4.0j, -1.0 - 4.0j]))]
    for kind, lam in cases:
        a, b = rng.normal(size=50), rng.normal(size=50)
        sup, inf = extrema_2(lam, a, b, kind)
        for i in range(50):
            if kind == "real":
                y = a[i] * np.exp(lam[0].real * t) + b[i] * np.exp(lam[1].real * t)
            elif kind == "repeated":
                y = (a[i] + b[i] * t) * np.exp(lam[0].real * t)
            else:
                y = np.exp(lam[0].real * t) * (a[i] * np.cos(4.0 * t) + b[i] * np.sin(4.0 * t))
            assert sup[i] == pytest.approx(max(y.max(), 0.0), abs=1e-9)
            assert inf[i] == pytest.approx(min(y.min(), 0.0), abs=1e-9)


def test_expm_small_matches_scipy():
    from ucfas_mav.feasibility.response import expm_small

    lp = LoopResponse.of(UCFASGains.paper().x)
    for t in (1e-4, 0.02, 0.3, 2.0, 10.0):
        want = scipy.linalg.expm(lp.upsilon * t)
        assert np.max(np.abs(expm_small(lp.upsilon * t) - want)) <= 1e-12 * max(1.0, np.abs(want).max())


def test_functionals_are_derivatives_of_the_response():
    lp = LoopResponse.of(UCFASGains.paper().x)
    e0 = np.array([0.3, -0.2, 0.5, 1.0])
    h = 1e-4
    phi = lp.transition(np.array([0.2 - h, 0.2, 0.2 + h]))
    for k in range(6):
        vals = [lp.functional(k) @ (ph @ e0) for ph in phi]
        nxt = lp.functional(k + 1) @ (phi[1] @ e0)
        assert (vals[2] - vals[0]) / (2 * h) == pytest.approx(nxt, rel=1e-6, abs=1e-6)


def test_point_channels_match_brute_force(paper_problem):
    """The closed-form chain (roll, pitch, Euler rates, u2) equals the independent computation."""
    e0 = np.array([0.1, -0.2, 0.3, 0.1, 0.15, -0.1, 0.2, 0.4, -0.1, 0.05, -0.3, 0.2])
    q = _brute(paper_problem, e0, None, 1.0)[0]
    t = np.arange(0.0, 1.0, DT)
    times = paper_problem.times_s[(paper_problem.times_s > 0.01) & (paper_problem.times_s < 0.9)]
    sel = np.isin(paper_problem.times_s, times)
    blocks = {"z": e0[0:2], "psi": e0[2:4], "x": e0[4:8], "y": e0[8:12]}
    pts = [(paper_problem._rows[j] @ blocks[name] + paper_problem._ref[:, j])[sel][None, :]
           for j, (name, _) in enumerate(paper_problem._signals)]
    pv = paper_problem._nonlinear(pts)
    for c, name in enumerate(CONSTRAINTS):
        got = pv[c][0]
        want = np.interp(times, t, q[c])
        scale = max(1.0, float(np.abs(want).max()))
        assert np.max(np.abs(got - want)) < 1e-3 * scale, name


def _check_against_brute(problem, e0s, reference, horizon_s, res=None):
    res = problem.decide(e0s) if res is None else res
    counts = np.bincount(res.status, minlength=3)
    q = _brute(problem, e0s, reference, horizon_s)
    outside = _brute_violation(problem, q, 5e-3)  # finite-difference error allowance
    inside_narrowed = ~_brute_violation(problem, q, -5e-3)
    for i, e0 in enumerate(e0s):
        if res.status[i] == FEASIBLE:
            assert not outside[i].any(), (e0, [CONSTRAINTS[k] for k in np.nonzero(outside[i])[0]])
        elif res.status[i] == VIOLATED:
            assert not inside_narrowed[i, res.constraint[i]], (e0, CONSTRAINTS[res.constraint[i]])
    return counts


def test_stabilisation_decisions_agree_with_brute_force(paper_problem):
    rng = np.random.default_rng(7)
    scale = np.array([0.6, 1.0, 1.0, 1.0, 0.4, 1.0, 2.0, 8.0, 0.4, 1.0, 2.0, 8.0])
    e0s = rng.uniform(-1.0, 1.0, size=(200, 12)) * scale
    counts = _check_against_brute(paper_problem, e0s, None, 4.0)
    assert counts[FEASIBLE] >= 5 and counts[VIOLATED] >= 5  # both outcomes exercised
    assert counts[UNPROVEN] <= 0.1 * counts.sum()


def test_tracking_includes_the_reference():
    p = VehicleParams.paper()
    ref = Transition.rest_to_rest((0.0, 0.0, -1.5), (3.0, -2.0, -3.0), 3.0, 0.0, 1.0)
    prob = FeasibilityProblem(derive_bounds(p), UCFASGains.paper(), p.gravity_mps2, ref, step_s=0.01)
    # zero error: the reference's own inputs decide
    v = prob.verdict(np.zeros(12))
    q = _brute(prob, np.zeros(12), ref, 5.0)
    assert not _brute_violation(prob, q, 5e-3).any()
    assert v.feasible
    # the same transition in a quarter of the time needs 18x the acceleration
    fast = Transition.rest_to_rest((0.0, 0.0, -1.5), (3.0, -2.0, -3.0), 0.7, 0.0, 1.0)
    probf = FeasibilityProblem(derive_bounds(p), UCFASGains.paper(), p.gravity_mps2, fast, step_s=0.005)
    vf = probf.verdict(np.zeros(12))
    assert vf.status == "violated" and 0.0 <= vf.time_s <= 0.7
    q_fast = _brute(probf, np.zeros(12), fast, 2.0)
    assert _brute_violation(probf, q_fast, -5e-3)[0, CONSTRAINTS.index(vf.constraint)]
    assert vf.constraint in vf.message() and "t = " in vf.message()
    rng = np.random.default_rng(3)
    scale = np.array([0.3, 0.5, 0.5, 0.5, 0.2, 0.5, 1.0, 4.0, 0.2, 0.5, 1.0, 4.0])
    counts = _check_against_brute(prob, rng.uniform(-1, 1, size=(40, 12)) * scale, ref, 5.0)
    assert counts[FEASIBLE] >= 3 and counts[VIOLATED] >= 3


def test_bad_input_is_a_clear_error(paper_problem):
    with pytest.raises(ValueError, match="12 columns"):
        paper_problem.decide(np.zeros((3, 11)))
    with pytest.raises(ValueError, match="finite"):
        paper_problem.decide(np.full(12, math.nan))


def test_tracking_tail_certificate_agrees_with_the_full_grid():
    """Deciding the transient and certifying the rest once per reference gives the full grid's verdicts:
    the same violations (and times), every full-grid feasible start feasible, the same margins."""
    p = VehicleParams.paper()
    bounds = derive_bounds(p, motor_time_constant_s=0.03)
    spiral = make_trajectory("spiral", duration_s=12.0)
    prob = FeasibilityProblem(bounds, UCFASGains.paper(), p.gravity_mps2, spiral)
    rng = np.random.default_rng(11)
    scale = np.array([0.5, 1.0, 1.0, 1.0, 0.3, 1.0, 2.0, 8.0, 0.3, 1.0, 2.0, 8.0])
    e0 = rng.uniform(-1.0, 1.0, size=(120, 12)) * scale * rng.choice([0.1, 0.5, 1.0], size=(120, 1))
    fast = prob.decide(e0)
    cut = prob._cuts(e0)
    assert (cut > 0).mean() > 0.9 and cut.max() < prob.times_s.size // 2  # the shortcut is taken
    full = prob._decide_chunked(e0, None)
    assert np.array_equal(fast.status == VIOLATED, full.status == VIOLATED)
    assert np.all(fast.status[full.status == FEASIBLE] == FEASIBLE)
    v = full.status == VIOLATED
    assert np.array_equal(fast.time_s[v], full.time_s[v])
    assert np.array_equal(fast.constraint[v], full.constraint[v])
    assert np.sum(fast.status == FEASIBLE) >= 10 and np.sum(v) >= 10
    # feasible starts: margins over the coarse grid's points, a subset of the full grid's (no smaller than
    # the full grid's; the reference's own margin after the cut), and close to them
    f = full.status == FEASIBLE
    assert np.all(fast.margin[f] >= full.margin[f] - 1e-6)
    assert np.allclose(fast.margin[f], full.margin[f], atol=1e-2)
    # a start whose error is still large at the last candidate cut: the full grid decides (violated)
    assert prob._cuts(np.full((1, 12), 1e20))[0] == -1
    assert prob.verdict(np.full(12, 1e20)).status == "violated"


def test_unproven_starts_are_decided_on_bisected_grids():
    p = VehicleParams.paper()
    bounds = derive_bounds(p, motor_time_constant_s=0.03)
    rng = np.random.default_rng(2)
    scale = np.array([0.5, 1.0, 1.0, 1.0, 0.3, 1.0, 2.0, 8.0, 0.3, 1.0, 2.0, 8.0])
    e0 = rng.uniform(-1.0, 1.0, size=(3000, 12)) * scale
    coarse = FeasibilityProblem(bounds, UCFASGains.paper(), p.gravity_mps2, refine=0).decide(e0)
    fine = FeasibilityProblem(bounds, UCFASGains.paper(), p.gravity_mps2, refine=2).decide(e0)
    was = coarse.status == UNPROVEN
    assert was.sum() > 100
    assert np.array_equal(fine.status[~was], coarse.status[~was])  # a decision stands
    assert (fine.status == UNPROVEN).sum() < 0.35 * was.sum()  # most bisected to a decision
    assert (fine.status[was] == FEASIBLE).any() and (fine.status[was] == VIOLATED).any()
    with pytest.raises(ValueError, match="refine"):
        FeasibilityProblem(bounds, UCFASGains.paper(), p.gravity_mps2, refine=-1)


def _exact_u0_range(z: float, zd: float):
    """(min, max) over t >= 0 of u0 - g = z'' for the paper's z loop (poles -4, -5), 60 digits."""
    import mpmath as mp

    with mp.workdps(60):
        z, zd = mp.mpf(z), mp.mpf(zd)
        a, b = 16 * (5 * z + zd), 25 * (-4 * z - zd)  # z'' = a e^{-4t} + b e^{-5t}
        cands = [a + b, mp.mpf(0)]
        if a != 0 and -b * 5 / (a * 4) > 0:
            t = mp.log(-b * 5 / (a * 4))
            if t > 0:
                cands.append(a * mp.e ** (-4 * t) + b * mp.e ** (-5 * t))
        return min(cands), max(cands)


def test_closed_form_extrema_round_outward(paper_problem):
    # starts on the edge of R_z, found by bisecting to the last float along random directions: for some,
    # the float decision would say inside while the exact extreme (60 digits) is outside the u0 bounds
    import mpmath as mp

    prob = paper_problem
    rng = np.random.default_rng(1)
    d = rng.normal(size=(40, 2))
    a, b = np.zeros(40), np.full(40, 100.0)
    e0 = np.zeros((40, 12))
    for _ in range(64):
        m = 0.5 * (a + b)
        e0[:, :2] = m[:, None] * d
        inside = prob.decide(e0).status != VIOLATED
        a, b = np.where(inside, m, a), np.where(inside, b, m)
    e0[:, :2] = a[:, None] * d
    res = prob.decide(e0)
    lo, hi, g = prob._lo[0], prob._hi[0], mp.mpf(prob.g)
    exact_out = 0
    for i in range(40):
        mn, mx = _exact_u0_range(*e0[i, :2])
        if g + mx > hi or g + mn < lo:
            exact_out += 1
            assert res.status[i] != FEASIBLE, (e0[i, :2], float(g + mx - hi), float(g + mn - lo))
    assert exact_out >= 3  # the case arises: without the widening these are called feasible
    # the widening costs nothing visible: a start a millionth inside the edge is proven
    e0[:, :2] *= 1.0 - 1e-6
    assert np.all(prob.decide(e0).status == FEASIBLE)


def _tracking_problems():
    p = VehicleParams.paper()
    bounds = derive_bounds(p, motor_time_constant_s=0.03)
    gentle = make_trajectory("spiral", duration_s=10.0)
    # a quick helix (1.2 rad/s on 2 m: 2.9 m/s^2 centripetal) with a yaw wave: the reference's own
    # variation over a coarse interval is a large part of the enclosures
    quick = Helix(radius_m=2.0, angular_rate_radps=1.2, climb_rate_mps=0.3, yaw_amplitude_rad=0.6,
                  yaw_frequency_hz=0.3, duration_s=6.0)
    return [(FeasibilityProblem(bounds, UCFASGains.paper(), p.gravity_mps2, ref), ref)
            for ref in (gentle, quick)]


def test_tracking_coarse_stage_agrees_with_the_whole_grids():
    """The coarse-first decision against the reference path (whole grids only, refined as before): the
    same violations with the same first witness, every feasible start still feasible, no new unproven
    start; most starts are decided on the coarse grid; one start decided alone is decided the same."""
    rng = np.random.default_rng(5)
    scale = np.array([0.5, 1.0, 1.0, 1.0, 0.3, 1.0, 2.0, 8.0, 0.3, 1.0, 2.0, 8.0])
    for prob, _ in _tracking_problems():
        e0 = rng.uniform(-1.0, 1.0, size=(400, 12)) * scale * rng.choice([0.05, 0.3, 0.6, 1.0], size=(400, 1))
        fast = prob.decide(e0)
        ref = prob._decide_reference(e0)
        v = ref.status == VIOLATED
        assert np.array_equal(fast.status == VIOLATED, v)
        assert np.array_equal(fast.time_s[v], ref.time_s[v])
        assert np.array_equal(fast.constraint[v], ref.constraint[v])
        assert np.all(fast.status[ref.status == FEASIBLE] == FEASIBLE)
        assert np.all(ref.status[fast.status == UNPROVEN] == UNPROVEN)
        f = ref.status == FEASIBLE
        assert np.allclose(fast.margin[f], ref.margin[f], atol=2e-2)
        coarse = prob._stage(e0, True)
        # proven on this grid and its coarse points (a subset): margins no smaller than the whole grid's
        f0 = f & (prob._stage(e0, False).status == FEASIBLE) & (coarse.status == FEASIBLE)
        assert np.all(fast.margin[f0] >= ref.margin[f0] - 1e-6)
        counts = np.bincount(ref.status, minlength=3)
        assert counts[FEASIBLE] >= 40 and counts[VIOLATED] >= 40, counts  # both outcomes exercised
        assert np.mean(coarse.status == UNPROVEN) < 0.1  # the coarse grid decides most starts
        for i in rng.choice(400, size=5, replace=False):
            one = prob.decide(e0[i:i + 1])
            assert one.status[0] == fast.status[i] and one.constraint[0] == fast.constraint[i]


def test_tracking_coarse_decisions_agree_with_brute_force():
    """Decided on the coarse grid (with the reference's hull per coarse interval), checked against the
    linear closed loop stepped densely along the quick helix."""
    prob, ref = _tracking_problems()[1]
    rng = np.random.default_rng(9)
    scale = np.array([0.3, 0.5, 0.5, 0.5, 0.2, 0.5, 1.0, 4.0, 0.2, 0.5, 1.0, 4.0])
    e0s = rng.uniform(-1, 1, size=(40, 12)) * scale * rng.choice([0.2, 0.6, 1.0], size=(40, 1))
    coarse = prob._stage(e0s, True)  # the coarse stage alone
    assert np.mean(coarse.status != UNPROVEN) >= 0.8
    counts = _check_against_brute(prob, e0s, ref, 6.0, coarse)
    assert counts[FEASIBLE] >= 3 and counts[VIOLATED] >= 3, counts
    _check_against_brute(prob, e0s, ref, 6.0)  # and the whole decision
