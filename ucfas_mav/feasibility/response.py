"""Closed-form responses ``e^{Upsilon t} E0`` of the UC-FAS error loops, and their extrema.

Each loop's error obeys ``e^(m) + a_{m-1} e^(m-1) + ... + a_0 e = 0`` (paper-order row
``[a_0 ... a_{m-1}]``), i.e. ``E' = Upsilon E`` with ``E = [e, e', ..., e^(m-1)]`` and the
companion matrix ``Upsilon`` (:func:`ucfas_mav.core.gains.companion_matrix`). Every
derivative ``e^(k)`` is a linear functional ``c_k^T E(t)``: ``c_k`` is the k-th unit
row for ``k < m`` and ``c_k = -A Upsilon^(k-m)`` from ``k = m`` on. So every constrained
input that is linear in the error (``u0, u0', u0'', u1``) is ``r(t) + c^T e^{Upsilon t} E0``.

:func:`extrema_2` gives the exact supremum and infimum over ``t >= 0`` of such a
functional for a second-order loop (real distinct, repeated, or complex eigenvalues), from
the roots of its derivative; the limit ``t -> inf`` (0) is included.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ucfas_mav.core.gains import GainDesignError, companion_matrix, hurwitz

__all__ = ["LoopResponse", "expm_small", "expm_small_batch", "extrema_2"]


@dataclass(frozen=True)
class LoopResponse:
    """Linear response of one error loop ``e^(m) + ... + a_0 e = 0``.

    Attributes:
        row: paper-order gain row ``(a_0, ..., a_{m-1})``.
        upsilon: companion matrix (m x m).
        eigenvalues: its eigenvalues [1/s].
    """

    row: tuple[float, ...]
    upsilon: np.ndarray
    eigenvalues: np.ndarray

    @classmethod
    def of(cls, row: Sequence[float]) -> LoopResponse:
        """Response of the loop with gain row ``row`` (must be Hurwitz)."""
        r = tuple(float(v) for v in row)
        if not hurwitz(r):
            raise GainDesignError(f"gain row {r} is not Hurwitz")
        ups = companion_matrix(np.asarray(r, dtype=float).reshape(1, -1), len(r))
        return cls(r, ups, np.linalg.eigvals(ups))

    @property
    def order(self) -> int:
        """m, the loop's order."""
        return len(self.row)

    def functional(self, k: int) -> np.ndarray:
        """``c_k`` (m,) with ``e^(k)(t) = c_k . E(t)``, for ``k >= 0``."""
        m = self.order
        if k < m:
            c = np.zeros(m)
            c[k] = 1.0
            return c
        return -np.asarray(self.row) @ np.linalg.matrix_power(self.upsilon, k - m)

    def transition(self, times_s: np.ndarray) -> np.ndarray:
        """``e^{Upsilon t}`` for each time (K, m, m), for increasing times.

        Stepped: ``e^{Upsilon t_(k+1)} = e^{Upsilon (t_(k+1) - t_k)} e^{Upsilon t_k}``, one matrix
        exponential per distinct step, all in one batch (steps equal to 1e-12 s share one: a uniform
        grid needs one; the time error this makes is below 1e-12 s per step).
        """
        t = np.asarray(times_s, dtype=float).ravel()
        out = np.empty((t.size, self.order, self.order))
        dts = np.round(np.diff(np.concatenate([[0.0], t])), 12)
        uniq, inv = np.unique(dts, return_inverse=True)
        steps = expm_small_batch(self.upsilon[None, :, :] * uniq[:, None, None])
        cur = np.eye(self.order)
        for k, j in enumerate(inv.tolist()):
            if dts[k] != 0.0:
                cur = steps[j] @ cur
            out[k] = cur
        return out

    def sup_norm_gain(self, c: np.ndarray, horizon_s: float, samples: int = 4001) -> float:
        """``sup_{0 <= tau <= horizon} ||c^T e^{Upsilon tau}||_2`` from a dense sampling, inflated.

        The sampled function is smooth with a derivative bounded by ``||c^T Upsilon e^{Upsilon tau}||``;
        the result adds that bound times half the sampling step, so it is an upper bound.
        """
        taus = np.linspace(0.0, float(horizon_s), samples)
        phis = self.transition(taus)
        vals = np.linalg.norm(np.einsum("i,kij->kj", c, phis), axis=1)
        dvals = np.linalg.norm(np.einsum("i,kij->kj", c @ self.upsilon, phis), axis=1)
        step = taus[1] - taus[0] if samples > 1 else 0.0
        return float(vals.max() + 0.5 * step * dvals.max())


def expm_small(a: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small matrix: scaling and squaring with an 18-term Taylor sum.

    With ``||a / 2^s||_1 <= 1/2`` the truncated tail is below ``0.5^19 / 19! ~ 1e-23`` relative;
    agrees with ``scipy.linalg.expm`` to rounding (tested) and avoids its per-call overhead,
    which dominates for the 2x2 and 4x4 loops here.
    """
    return expm_small_batch(np.asarray(a, dtype=float)[None])[0]


def expm_small_batch(a: np.ndarray) -> np.ndarray:
    """:func:`expm_small` of each matrix of a stack (K, m, m), each with its own scaling ``s_k``."""
    a = np.asarray(a, dtype=float)
    norm = np.abs(a).sum(axis=1).max(axis=1)  # 1-norm of each
    with np.errstate(divide="ignore"):
        s = np.where(norm > 0.5, np.ceil(np.log2(np.maximum(norm, 1e-300) / 0.5)), 0.0).astype(int)
    s = np.maximum(s, 0)
    b = a / np.ldexp(1.0, s)[:, None, None]
    term = np.broadcast_to(np.eye(a.shape[1]), a.shape).copy()
    out = term.copy()
    for k in range(1, 19):
        term = term @ b / k
        out = out + term
    for i in range(int(s.max()) if s.size else 0):
        sq = s > i
        out[sq] = out[sq] @ out[sq]
    return out


def extrema_2(
    lam: np.ndarray, alpha: np.ndarray, beta: np.ndarray, kind: str
) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``(sup, inf)`` over ``t >= 0`` of a second-order modal sum (batched), limit 0 included.

    ``kind``:
      * ``"real"``: ``y = alpha e^{l1 t} + beta e^{l2 t}``, ``lam = (l1, l2)`` real, distinct;
      * ``"repeated"``: ``y = (alpha + beta t) e^{l t}``, ``lam = (l, l)``;
      * ``"complex"``: ``y = e^{s t} (alpha cos(w t) + beta sin(w t))``, ``lam = (s + i w, s - i w)``.
    ``alpha``, ``beta``: (N,) coefficients. Critical points come from ``y' = 0`` in closed form.
    """
    a = np.asarray(alpha, dtype=float)
    b = np.asarray(beta, dtype=float)
    y0 = a + b if kind == "real" else a.copy()
    cands = [y0, np.zeros_like(a)]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if kind == "real":
            l1, l2 = float(np.real(lam[0])), float(np.real(lam[1]))
            # y' = 0  <=>  e^{(l1 - l2) t} = -b l2 / (a l1)
            ratio = -b * l2 / (a * l1)
            t = np.log(ratio) / (l1 - l2)
            ok = (ratio > 0) & np.isfinite(t) & (t > 0)
            ts = np.where(ok, t, 0.0)
            yc = a * np.exp(l1 * ts) + b * np.exp(l2 * ts)
            cands.append(np.where(ok, yc, y0))
        elif kind == "repeated":
            lr = float(np.real(lam[0]))
            # y' = (a l + b + b l t) e^{l t} = 0
            t = -(a * lr + b) / (b * lr)
            ok = np.isfinite(t) & (t > 0)
            ts = np.where(ok, t, 0.0)
            yc = (a + b * ts) * np.exp(lr * ts)
            cands.append(np.where(ok, yc, y0))
        elif kind == "complex":
            s, w = float(np.real(lam[0])), abs(float(np.imag(lam[0])))
            # y' = e^{st} ((s a + w b) cos wt + (s b - w a) sin wt) = 0
            #   <=> tan(wt) = -(s a + w b)/(s b - w a)
            p = s * a + w * b
            q = s * b - w * a
            t1 = np.arctan2(-p, q) / w  # a root of p cos + q sin, in (-pi/w, pi/w]
            t1 = np.where(t1 <= 0, t1 + np.pi / w, t1)
            for k in range(2):  # the first two critical points carry the global max and min (decaying)
                tk = t1 + k * np.pi / w
                cands.append(np.exp(s * tk) * (a * np.cos(w * tk) + b * np.sin(w * tk)))
        else:
            raise ValueError(f"unknown kind {kind!r}")
    stack = np.stack(cands)
    return stack.max(axis=0), stack.min(axis=0)
