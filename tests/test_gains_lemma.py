"""The parametric design lemma, pole placement, and the UCFASGains container."""

from __future__ import annotations

import json
import random

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from ucfas_mav.core.gains import (
    GainDesign,
    GainDesignError,
    UCFASGains,
    companion_matrix,
    gains_from_poles,
    hurwitz,
    parametric_gains,
    polynomial_roots,
)


def _assert_same_set(got, want, tol: float) -> None:
    """Equal as multisets of complex numbers (nearest-match, robust to ordering of near-ties)."""
    rest = [complex(w) for w in want]
    assert len(got) == len(rest)
    for g in got:
        k = min(range(len(rest)), key=lambda i: abs(rest[i] - g))
        assert abs(rest[k] - g) <= tol * max(1.0, abs(g)), (got, want)
        rest.pop(k)


def test_paper_design_parameters_give_exactly_the_paper_gains() -> None:
    d0 = parametric_gains([1, 1], np.diag([-4.0, -5.0]))
    assert d0.row == (20.0, 9.0)
    d2 = parametric_gains([1, 1, 1, 1], np.diag([-5.0, -6.0, -7.0, -8.0]))
    assert d2.row == (1680.0, 1066.0, 251.0, 26.0)
    paper = UCFASGains.paper()
    assert paper.z == d0.row and paper.yaw == d0.row
    assert paper.x == d2.row and paper.y == d2.row
    np.testing.assert_allclose(sorted(d0.eigenvalues.real), [-5.0, -4.0], atol=1e-12)
    np.testing.assert_allclose(sorted(d2.eigenvalues.real), [-8.0, -7.0, -6.0, -5.0], atol=1e-9)
    assert d0.stable and d2.stable and d0.order == 2 and d2.order == 4


def test_lemma_relation_upsilon_equals_v_f_v_inverse() -> None:
    rng = np.random.default_rng(3)
    for m in (2, 3, 4, 5):
        for _ in range(20):
            # real F with a complex pair in real block form plus real eigenvalues
            eig = -rng.uniform(0.5, 10.0, size=m)
            f = np.diag(eig)
            if m >= 2:
                s, w = -rng.uniform(0.5, 5), rng.uniform(0.5, 5)
                f[:2, :2] = [[s, w], [-w, s]]
            z = rng.uniform(0.5, 2.0, size=(1, m))
            d = parametric_gains(z, f)
            np.testing.assert_allclose(d.closed_loop, d.V @ f @ np.linalg.inv(d.V), rtol=1e-8, atol=1e-8)
            np.testing.assert_allclose(d.closed_loop, companion_matrix(d.gains, m), rtol=0, atol=0)
            want = np.linalg.eigvals(f)
            _assert_same_set(d.eigenvalues, want, 1e-6)


def test_multi_input_lemma_r2() -> None:
    """r = 2, m = 2: block companion closed loop with the eigenvalues of F."""
    f = np.diag([-1.0, -2.0, -3.0, -4.0])
    z = np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0]])
    d = parametric_gains(z, f)
    assert d.gains.shape == (2, 4) and d.order == 2
    np.testing.assert_allclose(d.eigenvalues.real, [-4, -3, -2, -1], atol=1e-9)
    np.testing.assert_allclose(d.closed_loop, d.V @ f @ np.linalg.inv(d.V), atol=1e-9)
    with pytest.raises(GainDesignError, match="single-input"):
        _ = d.row


def test_complex_f_with_conjugate_symmetry_gives_real_gains() -> None:
    f = np.diag([-1 + 2j, -1 - 2j])
    d = parametric_gains([1, 1], f)
    assert d.row == pytest.approx((5.0, 2.0), rel=1e-12)  # s^2 + 2 s + 5
    with pytest.raises(GainDesignError, match="complex gain"):
        parametric_gains([1, 2j], np.diag([-1 + 2j, -3.0]))


@pytest.mark.parametrize(
    ("z", "f", "match"),
    [
        ([1, 1], np.diag([-4.0, -4.0]), "singular"),  # repeated eigenvalue, Z = ones
        ([1, 0], np.diag([-4.0, -5.0]), "singular"),  # mode -5 unobservable
        ([0, 0], np.diag([-4.0, -5.0]), "singular"),
        ([1, 1, 1], np.diag([-4.0, -5.0]), "F must be"),
        ([1, np.nan], np.diag([-4.0, -5.0]), "finite"),
        ([[1, 1, 1]], np.eye(3), "singular"),
    ],
)
def test_singular_or_malformed_design_is_refused(z, f, match: str) -> None:
    with pytest.raises(GainDesignError, match=match):
        parametric_gains(z, f)


def test_gains_from_poles_any_conjugate_set() -> None:
    rng = random.Random(17)
    for _ in range(50):
        m = rng.randint(1, 6)
        poles: list[complex] = []
        while len(poles) < m:
            if m - len(poles) >= 2 and rng.random() < 0.5:
                s, w = -rng.uniform(0.2, 8), rng.uniform(0.1, 6)
                poles += [complex(s, w), complex(s, -w)]
            else:
                poles.append(complex(-rng.uniform(0.2, 8), 0))
        d = gains_from_poles(poles)
        assert isinstance(d, GainDesign) and len(d.row) == m
        _assert_same_set(d.eigenvalues, poles, 1e-6)
        np.testing.assert_allclose(d.V, np.eye(m), atol=0)
        # coefficients are those of prod (s - p)
        np.testing.assert_allclose([1.0, *reversed(d.row)], np.real(np.poly(poles)), rtol=1e-12)


def test_gains_from_poles_repeated_and_paper_poles() -> None:
    assert gains_from_poles([-4, -5]).row == (20.0, 9.0)
    assert gains_from_poles([-5, -6, -7, -8]).row == (1680.0, 1066.0, 251.0, 26.0)
    assert gains_from_poles([-3, -3, -3]).row == (27.0, 27.0, 9.0)


@pytest.mark.parametrize(
    ("poles", "match"),
    [([], "at least one"), ([-1 + 1j, -2], "conjugate"), ([np.inf, -1], "finite"), (["a"], "numbers")],
)
def test_bad_poles_refused(poles, match: str) -> None:
    with pytest.raises(GainDesignError, match=match):
        gains_from_poles(poles)


def test_ucfas_gains_from_poles_eigenvalues_and_stability() -> None:
    g = UCFASGains.from_poles(z=[-4, -5], yaw=[-2 + 1j, -2 - 1j], x=[-5, -6, -7, -8])
    assert g.z == (20.0, 9.0) and g.yaw == pytest.approx((5.0, 4.0)) and g.y == g.x
    ev = g.eigenvalues()
    np.testing.assert_allclose(sorted(e.real for e in ev.z), [-5, -4], atol=1e-12)
    _assert_same_set(ev.yaw, [-2 - 1j, -2 + 1j], 1e-12)
    assert g.is_stable()
    assert not UCFASGains(z=(-1.0, 1.0), yaw=(1, 1), x=(1, 4, 6, 4), y=(1, 4, 6, 4)).is_stable()
    with pytest.raises(GainDesignError, match="needs 4 poles"):
        UCFASGains.from_poles(z=[-1, -2], yaw=[-1, -2], x=[-1, -2])


def test_ucfas_gains_validation_and_dict_round_trip() -> None:
    g = UCFASGains.from_poles(z=[-0.1, -7.3], yaw=[-1 / 3, -2.7], x=[-1.1, -2.2 + 0.3j, -2.2 - 0.3j, -9.9])
    back = UCFASGains.from_dict(json.loads(json.dumps(g.to_dict())))
    assert back == g  # exact floats
    with pytest.raises(GainDesignError, match="2 numbers"):
        UCFASGains(z=(1.0,), yaw=(1, 1), x=(1, 1, 1, 1), y=(1, 1, 1, 1))
    with pytest.raises(GainDesignError, match="finite"):
        UCFASGains(z=(1.0, float("nan")), yaw=(1, 1), x=(1, 1, 1, 1), y=(1, 1, 1, 1))
    with pytest.raises(GainDesignError, match="unknown: w"):
        UCFASGains.from_dict({**g.to_dict(), "w": [1]})
    with pytest.raises(GainDesignError, match="missing: y"):
        UCFASGains.from_dict({k: v for k, v in g.to_dict().items() if k != "y"})


def test_designed_loop_response_is_the_matrix_exponential() -> None:
    """Integrating e'' + a1 e' + a0 e = 0 reproduces expm(Upsilon t) e0 (sanity of the companion form)."""
    d = gains_from_poles([-4, -5])
    e0 = np.array([1.0, 0.0])
    ts = np.linspace(0, 2, 201)
    sol = scipy.integrate.solve_ivp(
        lambda _t, e: d.closed_loop @ e, (0, 2), e0, t_eval=ts, rtol=1e-11, atol=1e-13
    )
    want = np.array([scipy.linalg.expm(d.closed_loop * t) @ e0 for t in ts]).T
    np.testing.assert_allclose(sol.y, want, atol=1e-9)
    # closed form: e(t) = 5 e^{-4t} - 4 e^{-5t}
    np.testing.assert_allclose(want[0], 5 * np.exp(-4 * ts) - 4 * np.exp(-5 * ts), atol=1e-12)


def test_hurwitz_and_roots() -> None:
    assert hurwitz((20.0, 9.0)) and not hurwitz((20.0, -9.0)) and not hurwitz((0.0, 1.0))
    np.testing.assert_allclose(polynomial_roots((20.0, 9.0)).real, [-5.0, -4.0])


def test_gains_toml_round_trip_and_errors(tmp_path) -> None:
    g = UCFASGains.from_poles(z=[-1 / 3, -7.1], yaw=[-2, -3], x=[-1.1, -2.3, -3.7, -5.9])
    path = tmp_path / "gains.toml"
    g.save_toml(path)
    assert UCFASGains.load_toml(path) == g
    (tmp_path / "nested.toml").write_text(
        "[gains]\nz = [20, 9]\nyaw = [20, 9]\nx = [1680, 1066, 251, 26]\ny = [1680, 1066, 251, 26]\n"
    )
    assert UCFASGains.load_toml(tmp_path / "nested.toml") == UCFASGains.paper()
    with pytest.raises(GainDesignError, match="no such gains file"):
        UCFASGains.load_toml(tmp_path / "missing.toml")
    (tmp_path / "bad.toml").write_text("z = [1, \n")
    with pytest.raises(GainDesignError, match="not valid TOML"):
        UCFASGains.load_toml(tmp_path / "bad.toml")
    (tmp_path / "short.toml").write_text("z = [1.0]\nyaw = [1, 1]\nx = [1, 1, 1, 1]\ny = [1, 1, 1, 1]\n")
    with pytest.raises(GainDesignError, match=r"short\.toml: z gains must be 2 numbers"):
        UCFASGains.load_toml(tmp_path / "short.toml")
