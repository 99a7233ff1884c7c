"""Gain design for feasibility: choose the closed-loop eigenvalues (the lemma's F; Z = ones).

Two questions, both answered with :class:`FeasibilityProblem` decisions:

* :func:`fastest_feasible_scale`: the largest factor ``s`` on a pole pattern (the paper's by
  default: z and yaw ``{-4, -5}``, x and y ``{-5, -6, -7, -8}``) for which a given envelope
  of starts and a given reference are inside R: the fastest convergence the bounds allow.
  Slower poles shrink the inputs the error response asks for, so feasibility is (for the
  bounds here) monotone in ``s`` and a bisection finds the edge.
* :func:`tradeoff`: the RoEA volume of each subsystem against the convergence rate (the
  slowest pole) over a range of scales: the report of what speed costs.

The envelope is decided at its vertices and at seeded interior draws. For the inputs
linear in the error (u0, u0', u0'', u1) the vertices are exact (each is linear in the start
at every t, so its extreme over a box is at a vertex); for roll, pitch, rates and u2 the
draws are a sample, not a proof over the whole box.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ucfas_mav.core.gains import UCFASGains, parametric_gains
from ucfas_mav.feasibility.bounds import InputBounds
from ucfas_mav.feasibility.membership import FEASIBLE, FeasibilityProblem
from ucfas_mav.feasibility.roea import SUBSYSTEMS, volume_estimate

__all__ = ["DesignPoint", "fastest_feasible_scale", "gains_for_scale", "tradeoff"]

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
