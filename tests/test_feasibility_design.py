"""Pole-shape design for feasibility: the lemma's freedom, the design against the scaled paper pattern
(membership, brute force of the linear loop, eigenvalues of the nonlinear loop's Jacobian)."""

from __future__ import annotations

import numpy as np
import pytest
from support.closed_loop import closed_loop_jacobian
from support.feasibility_brute import brute, brute_violation

from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core.gains import gains_from_poles, parametric_gains
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.types import ReferenceSample
from ucfas_mav.feasibility.bounds import derive_bounds
from ucfas_mav.feasibility.design import (
    _envelope,
    _factor_params,
    _factor_poles,
    design_poles,
    envelope_scale,
    fastest_feasible_scale,
    gains_for_poles,
    gains_for_scale,
    paper_rates,
    plot_shape_tradeoff,
    shape_tradeoff,
)
from ucfas_mav.feasibility.membership import FEASIBLE, VIOLATED, FeasibilityProblem

PARAMS = VehicleParams.paper()
G = PARAMS.gravity_mps2


def test_single_input_lemma_depends_on_the_spectrum_only():
    # any Z with det V != 0 and any F similar to diag(poles) give the same A: the poles are the freedom
    rng = np.random.default_rng(3)
    poles = np.array([-5.0, -6.5, -7.0, -9.0])
    want = np.array(gains_from_poles(poles).row)
    for _ in range(5):
        t = rng.normal(size=(4, 4))
        f = t @ np.diag(poles) @ np.linalg.inv(t)
        a = np.array(parametric_gains(rng.normal(size=(1, 4)), f).row)
        np.testing.assert_allclose(a, want, rtol=1e-8)
    # a complex pair as the real block [[s, w], [-w, s]]
    f = np.array([[-3.0, 2.0], [-2.0, -3.0]])
    assert parametric_gains(np.ones((1, 2)), f).row == pytest.approx(gains_from_poles([-3 + 2j, -3 - 2j]).row)


def test_pole_parametrisation_keeps_the_rate_and_round_trips():
    for a, b in ((3.0, 1.0), (0.5, 2.0), (2.0, 1.0)):  # real pair, complex pair, repeated
        ps = _factor_poles(a, b, 4.0)
        assert max(p.real for p in ps) < -4.0
        np.testing.assert_allclose(_factor_params(ps, 4.0), [np.log(a), np.log(b)], atol=1e-12)
    assert paper_rates(2.0) == {"z": 8.0, "yaw": 8.0, "x": 10.0, "y": 10.0}
    with pytest.raises(ValueError):
        design_poles(derive_bounds(PARAMS), G, np.ones(11))
    with pytest.raises(ValueError):
        design_poles(derive_bounds(PARAMS), G, np.zeros(12), loops=("roll",))


@pytest.mark.slow
def test_designed_shape_is_feasible_where_the_scaled_pattern_is_not():
    bounds = derive_bounds(PARAMS)
    hw = np.zeros(12)
    hw[4], hw[5] = 1.0, 1.0  # x: 1 m and 1 m/s
    edge, _ = fastest_feasible_scale(bounds, G, hw, draws=40, iterations=10)
    scale = 0.81
    assert scale > 1.1 * edge  # the paper pattern's fastest for this envelope is about 0.70
    rates = paper_rates(scale)
    d = design_poles(bounds, G, hw, rates_per_s=rates, loops=("x",), tie_xy=False, draws=40,
                     max_evaluations=150)
    assert d.feasible and d.worst_margin > 0.05 and d.start_worst_margin < 0
    for k, ps in d.poles.items():
        assert max(p.real for p in ps) <= -rates[k] + 1e-12
    e0 = _envelope(hw, 40, 0)
    paper = FeasibilityProblem(bounds, gains_for_scale(scale), G)
    designed = FeasibilityProblem(bounds, d.gains, G, refine=d.refine)
    assert np.any(paper.decide(e0).status == VIOLATED)
    assert np.all(designed.decide(e0).status == FEASIBLE)
    # brute force of the linear loops: the paper pattern leaves the bounds, the design stays inside
    assert brute_violation(paper, brute(paper, e0, None, 4.0), -5e-3).any()
    assert not brute_violation(designed, brute(designed, e0, None, 4.0), 5e-3).any()
    # the nonlinear closed loop at hover has exactly the designed poles
    ctl = UCFASController(PARAMS, d.gains)
    jac = closed_loop_jacobian(ctl, ReferenceSample(0.0, (0.2, -0.1, -1.5), yaw_rad=0.4), PARAMS)
    got = np.sort_complex(np.linalg.eigvals(jac))
    want = np.sort_complex(np.concatenate([np.asarray(d.poles[k]) for k in ("z", "yaw", "x", "y")]))
    np.testing.assert_allclose(got, want, atol=1e-4 * np.abs(want).max())
    assert gains_for_poles(d.poles) == d.gains
    assert envelope_scale(bounds, G, d.gains, hw, draws=40, iterations=8) >= 1.0


@pytest.mark.slow
def test_shape_tradeoff_table_and_plot(tmp_path):
    hw = np.zeros(12)
    hw[4], hw[5] = 1.0, 1.0
    rows = shape_tradeoff(derive_bounds(PARAMS), G, hw, [0.6, 0.81], loops=("x",), draws=20, samples=300,
                          max_evaluations=80)
    assert [r.slowest_rate_per_s for r in rows] == pytest.approx([2.4, 3.24])
    assert rows[0].paper_envelope_scale > rows[1].paper_envelope_scale
    assert rows[1].designed_envelope_scale > rows[1].paper_envelope_scale
    assert rows[1].designed_volume_fraction >= rows[1].paper_volume_fraction
    assert plot_shape_tradeoff(rows, tmp_path / "t.png").stat().st_size > 1000
