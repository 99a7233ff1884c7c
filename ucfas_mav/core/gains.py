"""Gains of the UC-FAS tracking controller and the paper's parametric design lemma.

Every UC-FAS loop closes to a linear error ODE

    e^(m) + a_{m-1} e^(m-1) + ... + a_1 e' + a_0 e = 0,

written, as in the paper, with the gain row ``A = [a_0, a_1, ..., a_{m-1}]`` (so
``A0 = [20 9]`` means ``e'' + 9 e' + 20 e = 0``). The z and yaw loops have m = 2,
the x and y loops m = 4 (the integral option adds one order to each, see
:mod:`ucfas_mav.control.ucfas`).

Parametric design lemma (Duan, quoted by the paper): for any ``F`` (m r x m r) and
``Z`` (r x m r) with ``V = [Z; Z F; ...; Z F^(m-1)]`` non-singular,

    A = -Z F^m V^-1   gives   Upsilon(A) = V F V^-1,

where ``Upsilon(A)`` is the (block) companion matrix of the error ODE: the closed-loop
eigenvalues are those of ``F``. :func:`parametric_gains` implements it (exactly, in
rational arithmetic, for real inputs), :func:`gains_from_poles` designs from desired
poles (any set closed under complex conjugation, repeated poles included).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np
import tomli_w
from numpy.typing import ArrayLike

from ucfas_mav.core.errors import UcfasError
from ucfas_mav.core.toml_file import read_toml

__all__ = [
    "GainDesign",
    "GainDesignError",
    "LoopEigenvalues",
    "UCFASGains",
    "companion_matrix",
    "gains_from_poles",
    "hurwitz",
    "parametric_gains",
    "polynomial_roots",
]

#: V with a reciprocal condition number below this is refused as singular.
_RCOND_MIN = 1e-12
#: Largest m r for which the exact (rational) lemma is used.
_EXACT_MAX_N = 12


class GainDesignError(UcfasError, ValueError):
    """A gain design that cannot be carried out (singular V, bad shapes, bad poles, unstable gains)."""


@dataclass(frozen=True)
class GainDesign:
    """Result of one gain design (like python-control's design results: everything you need to check it).

    Attributes:
        gains: ``A`` (r x m r), the gain matrix ``[A_0 A_1 ... A_{m-1}]`` in paper order.
        V: the lemma's ``V`` (m r x m r).
        Z: the lemma's ``Z`` (r x m r).
        F: the lemma's ``F`` (m r x m r).
        order: m, the order of the error ODE.
        closed_loop: ``Upsilon(A)``, the closed-loop (block companion) matrix (m r x m r).
        eigenvalues: eigenvalues of ``closed_loop`` (sorted by real part, then imaginary part).
    """

    gains: np.ndarray
    V: np.ndarray
    Z: np.ndarray
    F: np.ndarray
    order: int
    closed_loop: np.ndarray
    eigenvalues: np.ndarray

    @property
    def row(self) -> tuple[float, ...]:
        """The gain row ``(a_0, ..., a_{m-1})`` as plain floats (single-input loops, r = 1)."""
        if self.gains.shape[0] != 1:
            r = self.gains.shape[0]
            raise GainDesignError(f"row needs a single-input loop (r = 1); this design has r = {r}")
        return tuple(float(v) for v in self.gains[0])

    @property
    def stable(self) -> bool:
        """True when every closed-loop eigenvalue has a negative real part."""
        return bool(np.all(self.eigenvalues.real < 0.0))


def _as_matrix(name: str, value: ArrayLike) -> np.ndarray:
    arr = np.asarray(value)
    if arr.ndim == 1:
        arr = arr.reshape(1, -1)
    if arr.ndim != 2 or arr.size == 0:
        raise GainDesignError(f"{name} must be a non-empty matrix, got shape {np.shape(value)}")
    if not np.issubdtype(arr.dtype, np.number):
        raise GainDesignError(f"{name} must be numeric, got dtype {arr.dtype}")
    if not np.all(np.isfinite(arr)):
        raise GainDesignError(f"{name} must be finite")
    return arr


def companion_matrix(gains: np.ndarray, order: int) -> np.ndarray:
    """``Upsilon(A)``: the block companion matrix of ``e^(m) + A_{m-1} e^(m-1) + ... + A_0 e = 0``.

    ``gains`` is ``A`` (r x m r); the state is ``[e; e'; ...; e^(m-1)]`` (each block r long).
    """
    r = gains.shape[0]
    n = r * order
    ups = np.zeros((n, n), dtype=gains.dtype)
    ups[: n - r, r:] = np.eye(n - r, dtype=gains.dtype)
    ups[n - r :, :] = -gains
    return ups


def _sorted_eigs(mat: np.ndarray) -> np.ndarray:
    eig = np.linalg.eigvals(mat.astype(complex))
    return eig[np.lexsort((eig.imag, eig.real))]


def _exact_solve_right(b_rows: list[list[Fraction]], v: list[list[Fraction]]) -> list[list[Fraction]] | None:
    """Solve ``X V = B`` exactly (Gauss-Jordan on V^T); None when V is singular."""
    n = len(v)
    # X V = B  <=>  V^T X^T = B^T
    a = [[v[j][i] for j in range(n)] for i in range(n)]
    rhs = [[b_rows[k][i] for k in range(len(b_rows))] for i in range(n)]
    for col in range(n):
        piv = next((i for i in range(col, n) if a[i][col] != 0), None)
        if piv is None:
            return None
        a[col], a[piv] = a[piv], a[col]
        rhs[col], rhs[piv] = rhs[piv], rhs[col]
        inv = 1 / a[col][col]
        a[col] = [x * inv for x in a[col]]
        rhs[col] = [x * inv for x in rhs[col]]
        for i in range(n):
            if i != col and a[i][col] != 0:
                f = a[i][col]
                a[i] = [x - f * y for x, y in zip(a[i], a[col])]
                rhs[i] = [x - f * y for x, y in zip(rhs[i], rhs[col])]
    # rhs is X^T (n x k)
    return [[rhs[i][k] for i in range(n)] for k in range(len(b_rows))]


def _exact_matmul(a: list[list[Fraction]], b: list[list[Fraction]]) -> list[list[Fraction]]:
    return [[sum((a[i][k] * b[k][j] for k in range(len(b))), Fraction(0)) for j in range(len(b[0]))]
            for i in range(len(a))]


def parametric_gains(Z: ArrayLike, F: ArrayLike) -> GainDesign:
    """The paper's parametric design lemma: ``A = -Z F^m V^-1``, ``V = [Z; Z F; ...; Z F^(m-1)]``.

    Args:
        Z: parameter matrix, r x (m r) (a 1-D array is one row, r = 1).
        F: the desired closed-loop matrix, (m r) x (m r); its eigenvalues become the
            closed-loop eigenvalues. Real (a complex pair as a real 2x2 block
            ``[[s, w], [-w, s]]``) or complex with a real resulting A.

    Returns:
        A :class:`GainDesign`. For real Z and F the gains are computed in exact rational
        arithmetic from the given binary floats, then rounded once (so the paper's
        Z = [1 1], F = diag(-4, -5) gives exactly [20, 9]).

    Raises:
        GainDesignError: bad shapes, non-finite entries, singular or ill-conditioned V,
            or complex data giving a complex A.
    """
    z = _as_matrix("Z", Z)
    f = _as_matrix("F", F)
    r, n = z.shape
    if f.shape != (n, n):
        raise GainDesignError(f"F must be {n} x {n} to match Z ({r} x {n}), got {f.shape[0]} x {f.shape[1]}")
    if n % r != 0:
        raise GainDesignError(f"Z must be r x (m r); {r} x {n} is not")
    m = n // r
    is_complex = np.iscomplexobj(z) or np.iscomplexobj(f)
    zc = z.astype(complex if is_complex else float)
    fc = f.astype(complex if is_complex else float)
    blocks = [zc]
    for _ in range(1, m):
        blocks.append(blocks[-1] @ fc)
    v = np.vstack(blocks)
    zfm = blocks[-1] @ fc
    # Numerical conditioning check (scale-invariant): refuse singular/ill-conditioned V.
    try:
        sv = np.linalg.svd(v, compute_uv=False)
    except np.linalg.LinAlgError as exc:  # pragma: no cover - svd of a finite matrix converges
        raise GainDesignError(f"V could not be factorized: {exc}") from exc
    if sv[0] == 0.0 or sv[-1] / sv[0] < _RCOND_MIN:
        raise GainDesignError(
            f"V = [Z; Z F; ...; Z F^{m - 1}] is singular (reciprocal condition number "
            f"{(sv[-1] / sv[0]) if sv[0] else 0.0:.3g}); choose Z so that (F^T, Z^T) is observable, "
            "e.g. non-zero entries for every eigenvalue of a diagonal F, distinct eigenvalues for Z = ones"
        )
    if not is_complex and n <= _EXACT_MAX_N:
        # Recompute Z F^k exactly from Z and F (the float blocks above were rounded).
        fq = [[Fraction(float(x)) for x in row] for row in fc]
        cur = [[Fraction(float(x)) for x in row] for row in zc]
        rows: list[list[Fraction]] = [*cur]
        for _ in range(1, m):
            cur = _exact_matmul(cur, fq)
            rows.extend(cur)
        zfm_q = _exact_matmul(cur, fq)
        vq = rows
        bq = [[-x for x in row] for row in zfm_q]
        xq = _exact_solve_right(bq, vq)
        if xq is None:
            raise GainDesignError(f"V = [Z; Z F; ...; Z F^{m - 1}] is singular (exactly)")
        a = np.array([[float(x) for x in row] for row in xq])
        v = np.array([[float(x) for x in row] for row in vq])
    else:
        a = np.linalg.solve(v.T, -zfm.T).T
        if is_complex:
            scale = max(1.0, float(np.max(np.abs(a))))
            if np.max(np.abs(a.imag)) > 1e-9 * scale:
                raise GainDesignError(
                    "complex Z, F give a complex gain matrix A; use conjugate-symmetric data "
                    "(or the real block form of F)"
                )
            a = a.real.copy()
    ups = companion_matrix(a, m)
    return GainDesign(gains=a, V=v, Z=z, F=f, order=m, closed_loop=ups, eigenvalues=_sorted_eigs(ups))


def _validate_poles(poles: Sequence[complex] | ArrayLike) -> np.ndarray:
    try:
        p = np.asarray(poles, dtype=complex).ravel()
    except (TypeError, ValueError) as exc:
        raise GainDesignError(f"poles must be numbers, got {poles!r}") from exc
    if p.size == 0:
        raise GainDesignError("at least one pole is needed")
    if not np.all(np.isfinite(p)):
        raise GainDesignError(f"poles must be finite, got {p.tolist()}")
    # Conjugate closure (with multiplicity), to a relative tolerance.
    scale = max(1.0, float(np.max(np.abs(p))))
    remaining = list(p)
    while remaining:
        s = remaining.pop(0)
        if abs(s.imag) <= 1e-12 * scale:
            continue
        j = min(range(len(remaining)), key=lambda k: abs(remaining[k] - s.conjugate()), default=None)
        if j is None or abs(remaining[j] - s.conjugate()) > 1e-9 * scale:
            raise GainDesignError(f"complex pole {s} has no conjugate partner (need conjugate-closed poles)")
        remaining.pop(j)
    return p


def gains_from_poles(poles: Sequence[complex] | ArrayLike) -> GainDesign:
    """Design a single-input loop (r = 1) whose closed-loop eigenvalues are ``poles``.

    The characteristic polynomial ``prod (s - p_i) = s^m + c_{m-1} s^(m-1) + ... + c_0``
    gives the row ``A = [c_0, ..., c_{m-1}]``. Carried out through the lemma with
    ``F`` = that polynomial's companion matrix and ``Z = [1, 0, ..., 0]`` (then V = I),
    so repeated poles work too.

    Raises:
        GainDesignError: empty, non-finite or not conjugate-closed poles.
    """
    p = _validate_poles(poles)
    coeffs = np.real(np.poly(p))  # [1, c_{m-1}, ..., c_0]
    m = p.size
    row = coeffs[1:][::-1].astype(float)  # [c_0, ..., c_{m-1}]
    f = companion_matrix(row.reshape(1, -1), m)
    z = np.zeros((1, m))
    z[0, 0] = 1.0
    return parametric_gains(z, f)


def polynomial_roots(row: Sequence[float]) -> np.ndarray:
    """Roots of ``s^m + a_{m-1} s^(m-1) + ... + a_0`` for a paper-order row ``[a_0, ..., a_{m-1}]``."""
    coeffs = [1.0, *reversed([float(a) for a in row])]
    roots = np.roots(coeffs)
    return roots[np.lexsort((roots.imag, roots.real))]


def hurwitz(row: Sequence[float]) -> bool:
    """True when the error ODE with paper-order row ``[a_0, ..., a_{m-1}]`` is asymptotically stable.

    Roots within ``1e-9 |root|`` of the imaginary axis count as marginal (not stable), so
    rounding noise cannot pass e.g. ``(s + 1)(s^2 + 1)``.
    """
    roots = polynomial_roots(row)
    return bool(np.all(roots.real < -1e-9 * np.maximum(1.0, np.abs(roots))))


def _row(name: str, values: object, length: int) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in values)  # type: ignore[attr-defined]
    except (TypeError, ValueError) as exc:
        raise GainDesignError(f"{name} gains must be {length} numbers, got {values!r}") from exc
    if len(out) != length:
        raise GainDesignError(f"{name} gains must be {length} numbers [a0 ... a{length - 1}], got {len(out)}")
    if not all(math.isfinite(v) for v in out):
        raise GainDesignError(f"{name} gains must be finite, got {out}")
    return out


@dataclass(frozen=True, slots=True)
class LoopEigenvalues:
    """Closed-loop eigenvalues of each UC-FAS loop [1/s], sorted by real part."""

    z: tuple[complex, ...]
    yaw: tuple[complex, ...]
    x: tuple[complex, ...]
    y: tuple[complex, ...]


@dataclass(frozen=True, slots=True)
class UCFASGains:
    """Gain rows of the four UC-FAS loops, paper order ``[a_0, a_1, ...]``.

    Attributes:
        z: ``A0`` of the altitude loop ``zbar'' + a1 zbar' + a0 zbar = 0`` [1/s^2, 1/s].
        yaw: ``A1`` of the yaw loop (same form).
        x: ``A2^x`` of ``xbar'''' + a3 xbar''' + a2 xbar'' + a1 xbar' + a0 xbar = 0``.
        y: ``A2^y`` of the y loop (same form).
    """

    z: tuple[float, float]
    yaw: tuple[float, float]
    x: tuple[float, float, float, float]
    y: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "z", _row("z", self.z, 2))
        object.__setattr__(self, "yaw", _row("yaw", self.yaw, 2))
        object.__setattr__(self, "x", _row("x", self.x, 4))
        object.__setattr__(self, "y", _row("y", self.y, 4))

    @classmethod
    def paper(cls) -> UCFASGains:
        """The paper's gains: A0 = A1 = [20 9], A2^x = A2^y = [1680 1066 251 26]."""
        a2 = (1680.0, 1066.0, 251.0, 26.0)
        return cls(z=(20.0, 9.0), yaw=(20.0, 9.0), x=a2, y=a2)

    @classmethod
    def from_poles(
        cls,
        *,
        z: Sequence[complex],
        yaw: Sequence[complex],
        x: Sequence[complex],
        y: Sequence[complex] | None = None,
    ) -> UCFASGains:
        """Gains placing the closed-loop poles [1/s]: 2 for z and yaw, 4 for x and y (y defaults to x's)."""
        for name, poles, n in (("z", z, 2), ("yaw", yaw, 2), ("x", x, 4), ("y", x if y is None else y, 4)):
            if len(poles) != n:
                raise GainDesignError(f"{name} needs {n} poles, got {len(poles)}")
        return cls(
            z=gains_from_poles(z).row,  # type: ignore[arg-type]
            yaw=gains_from_poles(yaw).row,  # type: ignore[arg-type]
            x=gains_from_poles(x).row,  # type: ignore[arg-type]
            y=gains_from_poles(x if y is None else y).row,  # type: ignore[arg-type]
        )

    def eigenvalues(self) -> LoopEigenvalues:
        """Closed-loop eigenvalues of each loop [1/s]."""
        return LoopEigenvalues(
            z=tuple(complex(v) for v in polynomial_roots(self.z)),
            yaw=tuple(complex(v) for v in polynomial_roots(self.yaw)),
            x=tuple(complex(v) for v in polynomial_roots(self.x)),
            y=tuple(complex(v) for v in polynomial_roots(self.y)),
        )

    def is_stable(self) -> bool:
        """True when every loop is Hurwitz (all eigenvalues in the open left half plane)."""
        return all(hurwitz(r) for r in (self.z, self.yaw, self.x, self.y))

    def to_dict(self) -> dict[str, list[float]]:
        """JSON-safe plain form ``{"z": [a0, a1], "yaw": [...], "x": [...], "y": [...]}``."""
        return {"z": list(self.z), "yaw": list(self.yaw), "x": list(self.x), "y": list(self.y)}

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> UCFASGains:
        """Inverse of :meth:`to_dict`; unknown or missing keys are a :class:`GainDesignError`."""
        if not isinstance(data, dict):
            raise GainDesignError(f"gains must be a mapping, got {type(data).__name__}")
        keys = {"z", "yaw", "x", "y"}
        if set(data) != keys:
            extra, missing = set(data) - keys, keys - set(data)
            raise GainDesignError(
                "gains mapping needs exactly keys z, yaw, x, y"
                + (f"; unknown: {', '.join(sorted(extra))}" if extra else "")
                + (f"; missing: {', '.join(sorted(missing))}" if missing else "")
            )
        return cls(z=data["z"], yaw=data["yaw"], x=data["x"], y=data["y"])  # type: ignore[arg-type]

    def save_toml(self, path: str | Path) -> None:
        """Write the gains as TOML (``z = [20.0, 9.0]`` ...; floats round-trip exactly)."""
        Path(path).write_text(tomli_w.dumps(self.to_dict()))

    @classmethod
    def load_toml(cls, path: str | Path) -> UCFASGains:
        """Read gains from TOML (top level, or a ``[gains]`` table); errors are :class:`GainDesignError`."""
        data = read_toml(path, GainDesignError, "gains file", table="gains")
        try:
            return cls.from_dict(data)
        except GainDesignError as exc:
            raise GainDesignError(f"{path}: {exc}") from exc
