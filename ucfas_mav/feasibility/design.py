"""Gain design for feasibility: choose the closed-loop eigenvalues (the lemma's F; Z = ones).

For the single-input loops here (the lemma's ``r = 1``) the gains depend on ``F``'s eigenvalues only
(``Upsilon = V F V^-1`` is a companion matrix, fixed by its characteristic polynomial; ``Z`` only
needs ``det V != 0``), so designing the gains is choosing each loop's poles.

* :func:`fastest_feasible_scale`: the largest factor ``s`` on a pole pattern (the paper's by
  default: z and yaw ``{-4, -5}``, x and y ``{-5, -6, -7, -8}``) for which a given envelope
  of starts and a given reference are inside R: the fastest convergence the bounds allow.
  Slower poles shrink the inputs the error response asks for, so feasibility is (for the
  bounds here) monotone in ``s`` and a bisection finds the edge.
* :func:`tradeoff`: the RoEA volume of each subsystem against the convergence rate (the
  slowest pole) over a range of scales: the report of what speed costs.
* :func:`design_poles`: the pole *shape* at a given convergence rate per loop (every pole's
  ``Re <= -rate``), searched to keep an envelope of starts (and a reference) inside R with the
  most margin; :func:`envelope_scale` measures how far an envelope can grow inside R, and
  :func:`shape_tradeoff` / :func:`plot_shape_tradeoff` compare the scaled paper pattern with the
  designed shape over convergence rates.

The envelope is decided at its vertices and at seeded interior draws. For the inputs
linear in the error (u0, u0', u0'', u1) the vertices are exact (each is linear in the start
at every t, so its extreme over a box is at a vertex); for roll, pitch, rates and u2 the
draws are a sample, not a proof over the whole box.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ucfas_mav.core.gains import GainDesignError, UCFASGains, parametric_gains
from ucfas_mav.feasibility.bounds import InputBounds
from ucfas_mav.feasibility.membership import FEASIBLE, FeasibilityProblem
from ucfas_mav.feasibility.roea import SUBSYSTEMS, volume_estimate

__all__ = [
    "DesignPoint",
    "PoleDesign",
    "ShapeTradeoffRow",
    "design_poles",
    "envelope_scale",
    "fastest_feasible_scale",
    "gains_for_poles",
    "gains_for_scale",
    "paper_rates",
    "plot_shape_tradeoff",
    "shape_tradeoff",
    "tradeoff",
]

PAPER_POLES = {"z": (-4.0, -5.0), "yaw": (-4.0, -5.0), "x": (-5.0, -6.0, -7.0, -8.0)}


def gains_for_scale(scale: float, pattern: dict[str, Sequence[float]] | None = None) -> UCFASGains:
    """Gains through the paper's lemma with ``F = diag(scale * poles)``, ``Z = [1 ... 1]``."""
    pat = pattern or PAPER_POLES

    def row(poles: Sequence[float]) -> tuple[float, ...]:
        f = np.diag([scale * p for p in poles])
        return parametric_gains(np.ones((1, len(poles))), f).row

    return UCFASGains(z=row(pat["z"]), yaw=row(pat["yaw"]), x=row(pat["x"]), y=row(pat.get("y", pat["x"])))


@dataclass(frozen=True)
class DesignPoint:
    """One design: the scale, its gains, the slowest pole's rate [1/s], and per-subsystem RoEA volumes."""

    scale: float
    gains: UCFASGains
    slowest_rate_per_s: float
    volumes: dict[str, float]
    fractions: dict[str, float]


def _envelope(half_widths: np.ndarray, draws: int, seed: int) -> np.ndarray:
    nz = np.nonzero(half_widths > 0)[0]
    corners = (
        np.array(list(itertools.product((-1.0, 1.0), repeat=nz.size)))
        if nz.size <= 12
        else np.empty((0, nz.size))
    )
    rng = np.random.default_rng(seed)
    pts = np.vstack([corners, rng.uniform(-1.0, 1.0, size=(draws, nz.size))]) if nz.size else np.zeros((1, 0))
    e0 = np.zeros((pts.shape[0], 12))
    e0[:, nz] = pts * half_widths[nz]
    return e0


def fastest_feasible_scale(
    bounds: InputBounds,
    gravity_mps2: float,
    envelope_half_widths: Sequence[float],
    reference: object | None = None,
    *,
    lo: float = 0.05,
    hi: float = 8.0,
    draws: int = 500,
    seed: int = 0,
    iterations: int = 24,
) -> tuple[float, UCFASGains]:
    """Largest pole scale in ``[lo, hi]`` whose design keeps the envelope ``|E0_k| <= w_k`` (12) in R.

    Raises:
        ValueError: not even ``lo`` is feasible (the reference itself, or the envelope, asks
            for more than the bounds give).
    """
    hw = np.asarray(envelope_half_widths, dtype=float)
    if hw.shape != (12,) or np.any(hw < 0):
        raise ValueError("the envelope needs 12 non-negative half widths (ERROR_COLUMNS order)")
    e0 = _envelope(hw, draws, seed)

    def ok(s: float) -> bool:
        prob = FeasibilityProblem(bounds, gains_for_scale(s), gravity_mps2, reference)
        return bool(np.all(prob.decide(e0).status == FEASIBLE))

    if not ok(lo):
        raise ValueError(f"even pole scale {lo} leaves part of the envelope or the reference outside R")
    if ok(hi):
        return hi, gains_for_scale(hi)
    a, b = lo, hi
    for _ in range(iterations):
        m = 0.5 * (a + b)
        a, b = (m, b) if ok(m) else (a, m)
    return a, gains_for_scale(a)


def tradeoff(
    bounds: InputBounds,
    gravity_mps2: float,
    scales: Sequence[float],
    boxes: dict[str, Sequence[float]],
    samples: int = 4000,
    seed: int = 0,
) -> list[DesignPoint]:
    """RoEA volume per subsystem box against the convergence rate, for each pole scale."""
    out = []
    for s in scales:
        gains = gains_for_scale(s)
        prob = FeasibilityProblem(bounds, gains, gravity_mps2)
        vols, fracs = {}, {}
        for name, hw in boxes.items():
            if name not in SUBSYSTEMS:
                raise ValueError(f"unknown subsystem {name!r}")
            est = volume_estimate(prob, name, hw, samples, seed)
            vols[name], fracs[name] = est.volume, est.fraction
        slowest = min(abs(max(PAPER_POLES[k])) for k in PAPER_POLES) * s
        out.append(DesignPoint(float(s), gains, float(slowest), vols, fracs))
    return out


# --- pole shape: the eigenvalues themselves, not only their scale ------------------------------

#: Loops of a pole design and their orders.
LOOP_ORDERS = {"z": 2, "yaw": 2, "x": 4, "y": 4}
#: Closest two poles of one loop may come, relative to its rate bound. The membership test's modal bounds
#: loosen as poles cluster (they carry the eigenvector matrix's condition number): at 5 % of the rate apart
#: a box of 0.1 m / 0.1 m/s stays unproven after two bisections, at 20 % it is proven without one.
_MIN_SEPARATION = 0.2
_MAX_POLE_FACTOR = 60.0


def paper_rates(scale: float = 1.0) -> dict[str, float]:
    """Each loop's convergence rate [1/s] (its slowest pole's |Re|) of the paper pattern times ``scale``."""
    return {k: scale * min(abs(p) for p in PAPER_POLES["x" if k == "y" else k]) for k in LOOP_ORDERS}


def _factor_poles(a: float, b: float, rate: float) -> list[complex]:
    """Roots of ``(s + rate)^2 + a (s + rate) + b`` (a, b > 0: both have Re < -rate)."""
    disc = a * a - 4.0 * b
    if disc >= 0.0:
        r = math.sqrt(disc)
        return [complex(-rate - 0.5 * (a - r)), complex(-rate - 0.5 * (a + r))]
    w = 0.5 * math.sqrt(-disc)
    return [complex(-rate - 0.5 * a, w), complex(-rate - 0.5 * a, -w)]


def _factor_params(poles: Sequence[complex], rate: float) -> list[float]:
    """Inverse of :func:`_factor_poles` per pair (log a, log b), poles paired in the given order."""
    out = []
    for p1, p2 in zip(poles[0::2], poles[1::2]):
        q1, q2 = complex(p1) + rate, complex(p2) + rate
        out += [math.log(-(q1 + q2).real), math.log((q1 * q2).real)]
    return out


def _separation_ok(poles: Sequence[complex], rate: float, min_separation: float) -> bool:
    p = np.asarray(poles)
    d = np.abs(p[:, None] - p[None, :])
    np.fill_diagonal(d, np.inf)
    return bool(d.min() >= min_separation * rate and np.abs(p).max() <= _MAX_POLE_FACTOR * rate)


def gains_for_poles(poles: dict[str, Sequence[complex]]) -> UCFASGains:
    """Gains through the paper's lemma (:func:`~ucfas_mav.core.gains.gains_from_poles`) for the given
    closed-loop poles [1/s] of each loop (``z``, ``yaw``: 2; ``x``, ``y``: 4; ``y`` defaults to ``x``).

    For these single-input loops (the lemma's ``r = 1``) ``Upsilon = V F V^-1`` is a companion matrix,
    fixed by its characteristic polynomial: the gains depend on ``F``'s eigenvalues only, and ``Z``
    is free only up to ``det V != 0``. The pole set is the whole of the design freedom.
    """
    return UCFASGains.from_poles(z=poles["z"], yaw=poles["yaw"], x=poles["x"], y=poles.get("y"))


def _gains_fast(poles: dict[str, Sequence[complex]]) -> UCFASGains:
    """The rows of :func:`gains_for_poles` from the characteristic polynomials in floating point (the
    search's many evaluations; the lemma's exact rational arithmetic is for the design returned)."""

    def row(ps: Sequence[complex]) -> tuple[float, ...]:
        return tuple(float(c) for c in np.real(np.poly(np.asarray(ps)))[:0:-1])

    return UCFASGains(z=row(poles["z"]), yaw=row(poles["yaw"]), x=row(poles["x"]),
                      y=row(poles.get("y", poles["x"])))


@dataclass(frozen=True)
class PoleDesign:
    """A pole design for an envelope of starts (and a reference) under the bounds.

    Attributes:
        gains: the designed gain rows.
        poles: each loop's closed-loop poles [1/s] (``z``, ``yaw``, ``x``, ``y``).
        rates_per_s: the convergence rate each loop was held to (every pole's Re <= -rate) [1/s].
        worst_margin: the smallest relative margin over the envelope's decided starts and all
            constraints, at the membership grid's points (1 = bounds unused, < 0 violated).
        feasible: every decided start of the envelope proven inside R (with up to ``refine``
            bisections; ``refine`` is the depth that proved it, or the last one tried).
        start_worst_margin: the same for the starting design (the paper's pattern at these rates).
        evaluations: membership evaluations the search used.
    """

    gains: UCFASGains
    poles: dict[str, tuple[complex, ...]]
    rates_per_s: dict[str, float]
    worst_margin: float
    feasible: bool
    start_worst_margin: float
    evaluations: int
    refine: int


def _worst_margin(prob: FeasibilityProblem, e0: np.ndarray) -> tuple[float, bool]:
    """The smallest relative margin over starts and constraints (grid points), and: all proven inside."""
    res = prob.decide(e0)
    return (float(np.min(res.margin)) if res.margin.size else 1.0), bool(np.all(res.status == FEASIBLE))


def design_poles(
    bounds: InputBounds,
    gravity_mps2: float,
    envelope_half_widths: Sequence[float],
    reference: object | None = None,
    *,
    rates_per_s: dict[str, float] | float | None = None,
    loops: Sequence[str] = ("z", "yaw", "x", "y"),
    tie_xy: bool = True,
    draws: int = 200,
    seed: int = 0,
    max_evaluations: int = 600,
    max_refine: int = 4,
    min_separation: float = _MIN_SEPARATION,
    problem_options: dict | None = None,
) -> PoleDesign:
    """Choose each loop's poles to keep the envelope ``|E0_k| <= w_k`` (12) inside R with the most margin.

    Every pole of loop ``k`` is held at ``Re <= -rates_per_s[k]`` (the convergence rate; default
    :func:`paper_rates` of scale 1, a float: the same for every loop), so the design keeps the
    rate and reshapes the pattern. Each loop's characteristic polynomial is parametrised as
    ``prod_j ((s + rate)^2 + a_j (s + rate) + b_j)`` with ``a_j, b_j > 0`` (every Hurwitz polynomial
    shifted by the rate: real pairs and complex pairs), searched in ``log a, log b`` by Nelder-Mead
    from the paper's pattern, maximising the worst relative margin over the envelope's vertices and
    ``draws`` seeded interior starts (:class:`FeasibilityProblem` decisions; unproven is outside).
    The search minimises the largest share of a constraint's free margin (its margin at zero error)
    the envelope uses, plus the share of starts left unproven; poles of one loop are kept at least
    ``min_separation`` times the rate apart (the membership test's modal bounds loosen as poles
    cluster, so a tighter cluster may hold a larger R than can be proven).

    The search decides without bisection (margins only); the design found is then decided with
    ``refine`` = 1, 2, ... up to ``max_refine`` bisections until its envelope is proven inside R
    (or a start is violated). ``problem_options``: further :class:`FeasibilityProblem` arguments.

    Loops not in ``loops`` keep the paper's pattern shifted to their rate. ``tie_xy``: ``y`` gets
    ``x``'s poles. The vertices are exact for the inputs linear in the error; for the attitude, its
    rates and ``u2`` the draws are a sample of the box, not a proof over it (as in
    :func:`fastest_feasible_scale`).

    Raises:
        ValueError: bad envelope, rates or loop names.
    """
    from scipy.optimize import minimize

    hw = np.asarray(envelope_half_widths, dtype=float)
    if hw.shape != (12,) or np.any(hw < 0) or not np.all(np.isfinite(hw)):
        raise ValueError("the envelope needs 12 finite non-negative half widths (ERROR_COLUMNS order)")
    if rates_per_s is None:
        rates = paper_rates(1.0)
    elif isinstance(rates_per_s, dict):
        rates = {k: float(rates_per_s.get(k, rates_per_s.get("x") if k == "y" else math.nan))
                 for k in LOOP_ORDERS}
    else:
        rates = dict.fromkeys(LOOP_ORDERS, float(rates_per_s))
    if not all(math.isfinite(v) and v > 0 for v in rates.values()):
        raise ValueError(f"every loop needs a positive finite rate, got {rates}")
    bad = set(loops) - set(LOOP_ORDERS)
    if bad or not loops:
        raise ValueError(f"loops must be among {tuple(LOOP_ORDERS)}, got {tuple(loops)}")
    free = [k for k in LOOP_ORDERS if k in loops and not (tie_xy and k == "y")]
    if tie_xy and "y" in loops and "x" not in free:
        free.append("x")
    if tie_xy:
        rates["y"] = rates["x"]
    e0 = _envelope(hw, draws, seed)
    opts = problem_options or {}

    def start_poles(k: str) -> list[complex]:
        # the paper's pattern scaled to the rate, a hair faster (b > 0 needs the slowest pole inside)
        pat = sorted(PAPER_POLES["x" if k == "y" else k])  # fastest first
        f = rates[k] / min(abs(p) for p in pat) * (1.0 + 1e-3)
        return [complex(f * p) for p in (pat[0], pat[-1], *pat[1:-1])]  # pair fastest with slowest

    base = {k: start_poles(k) for k in LOOP_ORDERS}
    sizes = [LOOP_ORDERS[k] for k in free]
    x0 = np.concatenate([_factor_params(base[k], rates[k]) for k in free])

    def poles_of(x: np.ndarray) -> dict[str, list[complex]]:
        out = dict(base)
        i = 0
        for k, n in zip(free, sizes):
            ps: list[complex] = []
            for j in range(n // 2):
                la, lb = x[i + 2 * j], x[i + 2 * j + 1]
                ps += _factor_poles(math.exp(min(la, 30.0)), math.exp(min(lb, 60.0)), rates[k])
            out[k] = ps
            i += n
        if tie_xy:
            out["y"] = out["x"]
        return out

    evaluations = 0
    cache: dict[bytes, float] = {}
    rows = np.vstack([np.zeros((1, 12)), e0])

    def objective(x: np.ndarray) -> float:
        # the largest share of a constraint's free margin (its margin at zero error, the reference's own)
        # the envelope uses, plus the share of starts left unproven: < 1 with none unproven is inside R,
        # and 1 / that is about how far the envelope could grow
        nonlocal evaluations
        key = np.round(x, 12).tobytes()
        if key in cache:
            return cache[key]
        ps = poles_of(x)
        val = 10.0
        if all(_separation_ok(ps[k], rates[k], min_separation) for k in free):
            evaluations += 1
            try:
                # the search reads margins: no bisection of unproven starts
                prob = FeasibilityProblem(bounds, _gains_fast(ps), gravity_mps2, reference,
                                          **{**opts, "refine": 0})
                res = prob.decide(rows)
                m0, m = res.margin[0], res.margin[1:].min(axis=0)
                free_margin = np.where(m0 > 0, m0, 1.0)
                val = float(np.max((m0 - m) / free_margin)) + float(np.mean(res.status[1:] != FEASIBLE))
            except (GainDesignError, FloatingPointError, np.linalg.LinAlgError):
                pass
        cache[key] = val
        return val

    start = _worst_margin(FeasibilityProblem(bounds, _gains_fast(base), gravity_mps2, reference, **opts),
                          e0)[0]
    res = minimize(objective, x0, method="Nelder-Mead",
                   options={"maxfev": max_evaluations, "xatol": 1e-4, "fatol": 1e-5, "adaptive": True,
                            "initial_simplex": x0 + 0.5 * np.vstack([np.zeros(x0.size), np.eye(x0.size)])})
    best = res.x if res.fun <= objective(x0) else x0
    ps = poles_of(best)
    gains = gains_for_poles(ps)
    for depth in range(int(opts.get("refine", 1)), max_refine + 1):
        prob = FeasibilityProblem(bounds, gains, gravity_mps2, reference, **{**opts, "refine": depth})
        worst, ok = _worst_margin(prob, e0)
        if ok or worst < 0:
            break
    poles = {k: tuple(v) for k, v in ps.items()}
    return PoleDesign(gains, poles, rates, worst, ok, start, evaluations, depth)


def envelope_scale(
    bounds: InputBounds,
    gravity_mps2: float,
    gains: UCFASGains,
    envelope_half_widths: Sequence[float],
    reference: object | None = None,
    *,
    draws: int = 200,
    seed: int = 0,
    hi: float = 64.0,
    iterations: int = 16,
    refine: int = 2,
) -> float:
    """The largest ``c`` in ``[0, hi]`` with the envelope ``c w`` decided inside R (vertices and draws,
    as :func:`design_poles`): the size of R along the envelope's shape (0: not even the reference alone)."""
    hw = np.asarray(envelope_half_widths, dtype=float)
    e0 = _envelope(hw, draws, seed)
    prob = FeasibilityProblem(bounds, gains, gravity_mps2, reference, refine=refine)

    def ok(c: float) -> bool:
        return bool(np.all(prob.decide(c * e0).status == FEASIBLE))

    if not ok(0.0):
        return 0.0
    if ok(hi):
        return hi
    a, b = 0.0, hi
    for _ in range(iterations):
        m = 0.5 * (a + b)
        a, b = (m, b) if ok(m) else (a, m)
    return a


@dataclass(frozen=True)
class ShapeTradeoffRow:
    """One convergence rate: the paper's pattern scaled to it against the pole shape designed for it.

    Attributes:
        scale: the paper pattern's scale; the loops' rates are :func:`paper_rates` of it [1/s].
        slowest_rate_per_s: the slowest loop's rate (z and yaw: 4 x scale) [1/s].
        paper_envelope_scale, designed_envelope_scale: :func:`envelope_scale` of each (the envelope
            ``c w`` kept inside R).
        paper_volume_fraction, designed_volume_fraction: Monte-Carlo share of the box ``w`` (X
            subsystem columns) proven inside R.
        design: the pole design.
    """

    scale: float
    slowest_rate_per_s: float
    paper_envelope_scale: float
    designed_envelope_scale: float
    paper_volume_fraction: float
    designed_volume_fraction: float
    design: PoleDesign


def shape_tradeoff(
    bounds: InputBounds,
    gravity_mps2: float,
    envelope_half_widths: Sequence[float],
    scales: Sequence[float],
    *,
    loops: Sequence[str] = ("x", "y"),
    draws: int = 100,
    samples: int = 2000,
    max_evaluations: int = 300,
    seed: int = 0,
) -> list[ShapeTradeoffRow]:
    """For each pattern scale: the paper pattern's region along the envelope against the designed shape's,
    at the same per-loop convergence rates.

    The shape is designed (:func:`design_poles`) for the envelope ``c w`` the scaled paper pattern just
    keeps inside R (``c`` its :func:`envelope_scale`; ``w`` itself when that is 0), so the search starts on
    the edge and asks for room beyond it."""
    hw = np.asarray(envelope_half_widths, dtype=float)
    cols = [k for k in range(12) if hw[k] > 0]
    rows = []
    for s in scales:
        rates = paper_rates(s)
        paper = gains_for_scale(s)
        c_paper = envelope_scale(bounds, gravity_mps2, paper, hw, draws=draws, seed=seed)
        d = design_poles(bounds, gravity_mps2, hw * (c_paper if c_paper > 0 else 1.0), rates_per_s=rates,
                         loops=loops, draws=draws, seed=seed, max_evaluations=max_evaluations)
        fr = []
        for gains in (paper, d.gains):
            prob = FeasibilityProblem(bounds, gains, gravity_mps2)
            rng = np.random.default_rng(seed)
            e0 = np.zeros((samples, 12))
            e0[:, cols] = rng.uniform(-1.0, 1.0, size=(samples, len(cols))) * hw[cols]
            fr.append(float(np.mean(prob.decide(e0).status == FEASIBLE)))
        rows.append(ShapeTradeoffRow(
            float(s), min(rates.values()), c_paper,
            envelope_scale(bounds, gravity_mps2, d.gains, hw, draws=draws, seed=seed),
            fr[0], fr[1], d))
    return rows


def plot_shape_tradeoff(rows: Sequence[ShapeTradeoffRow], path: str | Path) -> Path:
    """Slowest pole against the region's size along the envelope, paper pattern and designed shape (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rate = [r.slowest_rate_per_s for r in rows]
    fig, ax = plt.subplots(figsize=(4.2, 3.0), dpi=90)
    ax.semilogy(rate, [r.paper_envelope_scale for r in rows], "o-", label="paper pattern, scaled")
    ax.semilogy(rate, [r.designed_envelope_scale for r in rows], "s-", label="designed pole shape")
    ax.set_xlabel("convergence rate (slowest pole) [1/s]")
    ax.set_ylabel("envelope kept inside R [x w]")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    p = Path(path)
    fig.savefig(p)
    plt.close(fig)
    return p
